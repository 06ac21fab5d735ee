"""``relight ocio export``, ``relight ocio shots`` and ``relight ocio spaces``: the arguments to
:mod:`relight.ocio`'s functions."""

from __future__ import annotations

import sys

from ..errors import UsageError


def looks_of(args) -> list:
    """The relights the arguments ask for, as :class:`relight.ocio.Look` (request, name) pairs."""
    from ..ocio import Look, load_preset
    from ..request import RelightRequest

    sources, targets, names = args.source or [], args.target or [], args.name or []
    if len(sources) != len(targets):
        raise UsageError(f"give --from and --to in pairs (got {len(sources)} --from, {len(targets)} --to)")
    if names and len(names) != len(sources):
        raise UsageError(f"give one --name per --from/--to pair (got {len(names)} for {len(sources)})")
    if not sources and not args.preset and not args.primaries:
        raise UsageError("nothing to export: give --from and --to, or --preset FILE")
    common = dict(
        space=args.space, method=args.method, coefficients=args.coefficients, alpha=args.alpha, blend=args.blend
    )
    looks = []
    for i, (s, t) in enumerate(zip(sources, targets, strict=True)):
        source, chart = _measured(args, s)  # --from chart|region:...|estimate: measured on --plate
        looks.append(Look(RelightRequest(source, t, chart=chart, **common), names[i] if names else None))
    if args.preset:
        looks += load_preset(args.preset)
    return looks


def _measured(args, source) -> tuple:
    """``(source, chart)`` of a relight: a ``--from chart|region:...|estimate`` measured on ``--plate`` (its
    r,g,b, and for chart-fit the chart found), else the light as given and no chart."""
    from ..light import is_plate_light

    if not is_plate_light(source):
        return source, None
    if not getattr(args, "plate", None):
        raise UsageError(f"--from {source} is measured on an image: give it with --plate IMAGE")
    from relight.files.plate import plate_light

    from ..methods import get as get_method
    from ..methods.chart import Chart

    try:
        needs_chart = get_method(args.method).needs == "chart"
    except ValueError:  # an unknown method: the export's check names it
        needs_chart = False
    reading, _ = plate_light(args.plate, source, space=args.space, config=args.config)
    print(f"relight: old light from {reading.source} of {args.plate}: {reading.triple()}", file=sys.stderr)
    return reading.triple(), Chart.of(reading) if needs_chart and reading.chart is not None else None


def _options(args) -> dict:
    """The options ``relight ocio export`` and ``relight ocio shots`` share, as :func:`relight.ocio.build`'s."""
    mode = "fragment" if args.fragment else "clf" if args.clf_only else "config"
    return dict(
        primaries=args.primaries,
        bake=args.bake,
        bake_size=args.bake_size,
        bake_layout=args.bake_layout,
        flavour=args.clf_flavour,
        mode=mode,
        clf_search_path=args.clf_search_path,
    )


def _report(ex) -> None:
    from .. import ocio

    for look in ex.looks:
        lmt = f", {look.lmt_clf} (ACES2065-1)" if look.lmt_clf in ex.groups else ""
        print(f"look {look.name}: {look.clf} (working space {look.space}){lmt}")
        if look.bake is not None:
            print(f"  baked: {look.bake.summary()}")
    names = {p.name for p in ex.written}
    made = [n for n in (ocio.CONFIG_FILE, ocio.ARCHIVE_FILE, ocio.FRAGMENT_CONFIG, ocio.LOOKS_SNIPPET) if n in names]
    made += [ocio.MERGE_FILE] if ocio.MERGE_FILE in names else []
    print(f"wrote {len(ex.written)} files to {ex.folder}" + (f": {', '.join(made)}" if made else ""))
    for warning in ex.warnings:
        print(f"relight: warning: {warning}", file=sys.stderr)


def cmd_export(args) -> int:
    from .. import ocio

    # ocio.export checks every request (RelightRequest.checked, in the config it extends) and the output
    # folder before it plans or writes anything
    ex = ocio.export(
        looks_of(args),
        args.output,
        config=args.config,
        preview_view=args.preview_view,
        archive=not args.no_archive,
        overwrite=args.overwrite,
        **_options(args),
    )
    _report(ex)
    return 0


def cmd_shots(args) -> int:
    from .. import ocio

    defaults = {k: v for k, v in dict(method=args.method, coefficients=args.coefficients).items() if v is not None}
    shots = ocio.load_shots(args.table, **defaults)
    out = ocio.export_target(args.output, args.overwrite)
    ex = ocio.build_shots(shots, config=args.config, space=args.space, look_name=args.name, **_options(args))
    ocio.finish(ex, out, archive=not args.no_archive)
    _report(ex)
    print(f"look {args.name}: {ocio.SHOTS_DIR}/${{{ocio.SHOT_VARIABLE}}}_relight.clf ({len(shots)} shots)")
    return 0


def cmd_spaces(args) -> int:
    from ..ocio import NoWorkingSpace, spaces_report

    try:
        report = spaces_report(args.config, primaries=args.primaries)
    except NoWorkingSpace as exc:
        _print_spaces(exc.report, args.json)
        raise
    _print_spaces(report, args.json)
    return 0


def _print_spaces(report: dict, as_json: bool) -> None:
    if as_json:
        import json

        print(json.dumps(report, indent=2))
        return
    print(f"config: {report['config']} (profile {report['profile']})")
    for role, cs in report["roles"].items():
        print(f"role {role}: {cs}")
    for how in report["xyz_routes"] or ["(none: no aces_interchange or cie_xyz_d65_interchange role)"]:
        print(f"route to CIE XYZ: {how}")
    for line in report.get("missing_files", ()):
        print(line)
    if not report["spaces"]:
        print("no working space (scene-linear colour space)")
    for s in report["spaces"]:
        mark = " [inactive]" if s["inactive"] else ""
        aliases = f"  (aliases: {', '.join(s['aliases'])})" if s["aliases"] else ""
        print(f"\n{s['name']}{mark}{aliases}")
        if "error" in s:
            print(f"  {s['error']}")
            continue
        print(f"  RGB -> XYZ (D65), column vectors, through the {s['route']}:")
        for row in s["rgb_to_xyz_d65"]:
            print("    " + "  ".join(f"{v: .12f}" for v in row))
