"""``relight ocio export`` and ``relight ocio spaces``: the arguments to :mod:`relight.ocio`'s functions."""

from __future__ import annotations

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
    if not sources and not args.preset:
        raise UsageError("nothing to export: give --from and --to, or --preset FILE")
    common = dict(
        space=args.space, method=args.method, coefficients=args.coefficients, alpha=args.alpha, blend=args.blend
    )
    looks = [
        Look(RelightRequest(s, t, **common), names[i] if names else None)
        for i, (s, t) in enumerate(zip(sources, targets, strict=True))
    ]
    if args.preset:
        looks += load_preset(args.preset)
    return looks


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
    )
    for look in ex.looks:
        print(f"look {look.name}: {look.clf} (working space {look.space}), {look.lmt_clf} (ACES2065-1)")
    print(
        f"wrote {len(ex.written)} files to {ex.folder}: {ocio.CONFIG_FILE}"
        + ("" if args.no_archive else f", {ocio.ARCHIVE_FILE}")
    )
    return 0


def cmd_spaces(args) -> int:
    import json

    from ..ocio import spaces_report

    report = spaces_report(args.config)
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    print(f"config: {report['config']}")
    for role, cs in report["roles"].items():
        print(f"role {role}: {cs}")
    for s in report["spaces"]:
        if "error" in s:
            print(f"\n{s['name']}: {s['error']}")
            continue
        print(f"\n{s['name']}" + (f"  (aliases: {', '.join(s['aliases'])})" if s["aliases"] else ""))
        print("  RGB -> XYZ (D65), column vectors:")
        for row in s["rgb_to_xyz_d65"]:
            print("    " + "  ".join(f"{v: .12f}" for v in row))
    return 0
