"""The ``relight ocio`` subcommands; ``add_parsers(subparsers)`` registers them.

``relight ocio export`` writes relights as CLF files, ACES LMT variants and an OCIO config with one Look
each (plus its ``.ocioz`` archive); ``relight ocio spaces`` lists a config's working spaces and matrices.
"""

from __future__ import annotations

from .cli import UsageError, rgb_triple


def _specs(args):
    from .ocio import RelightSpec, load_preset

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
    specs = [
        RelightSpec(s, t, name=names[i] if names else None, **common)
        for i, (s, t) in enumerate(zip(sources, targets, strict=True))
    ]
    if args.preset:
        specs += load_preset(args.preset)
    return specs


def cmd_export(args) -> int:
    import os
    import shutil
    import tempfile

    from . import ocio

    out = os.path.abspath(args.output)
    if os.path.isfile(out):
        raise UsageError(f"-o must be a folder, {out} is a file")
    if os.path.isdir(out) and os.listdir(out) and not args.overwrite:
        raise UsageError(f"{out} is not empty; pass --overwrite to write into it")
    parent = os.path.dirname(out)
    if not os.path.isdir(parent):
        raise UsageError(f"output folder's parent does not exist: {parent}")
    try:
        ex = ocio.build(_specs(args), config=args.config, preview_view=args.preview_view)
        tmp = tempfile.mkdtemp(prefix=".relight-ocio-", dir=parent)  # nothing partial is left in -o
        try:
            written = ocio.write(ex, tmp, archive=not args.no_archive)
            os.makedirs(out, exist_ok=True)
            for path in written:
                os.replace(path, os.path.join(out, path.name))
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    except ValueError as exc:
        raise UsageError(str(exc).splitlines()[0]) from None
    for look in ex.looks:
        print(f"look {look.name}: {look.clf} (working space {look.space}), {look.lmt_clf} (ACES2065-1)")
    print(
        f"wrote {len(written)} files to {out}: {ocio.CONFIG_FILE}"
        + ("" if args.no_archive else f", {ocio.ARCHIVE_FILE}")
    )
    return 0


def cmd_spaces(args) -> int:
    import json

    from .ocio import spaces_report

    try:
        report = spaces_report(args.config)
    except ValueError as exc:
        raise UsageError(str(exc).splitlines()[0]) from None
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


def add_parsers(sub) -> None:
    """Register ``relight ocio export`` and ``relight ocio spaces`` on the main parser's subparsers."""
    p = sub.add_parser("ocio", help="export relights as OCIO looks and CLF files; list a config's working spaces")
    osub = p.add_subparsers(dest="ocio_command", required=True, parser_class=type(p))

    e = osub.add_parser(
        "export",
        help="write CLF files, ACES LMTs and an OCIO config with one Look per relight",
        description="Each relight is one exact 3x3 matrix in its working space. Repeat --from/--to (and --name) "
        "for several relights in one config, or list them in a --preset JSON/YAML file.",
    )
    e.add_argument("--from", dest="source", action="append", help="old illuminant: r,g,b, a name, 3200K, SPD CSV")
    e.add_argument("--to", dest="target", action="append", help="new illuminant, same forms as --from")
    e.add_argument("--space", default="lin_rec709", help="working space (default lin_rec709)")
    e.add_argument("--method", default="bilinear", help="a matrix method, see `relight methods` (default bilinear)")
    e.add_argument("--coefficients", help="bilinear coefficients preset, e.g. iso_rgb_rr5227 (default: computed)")
    control = e.add_mutually_exclusive_group()
    control.add_argument("--alpha", type=rgb_triple, help="bilinear: energy transferred to r,g,b (section 6)")
    control.add_argument("--blend", type=float, help="bilinear: 0 = classical, 1 = native coefficients")
    e.add_argument("--config", help="the OCIO config to extend (default: the built-in studio config for OCIO 2.1)")
    e.add_argument("--name", action="append", help="look name (letters, digits, _ . -), one per --from/--to")
    e.add_argument("--preset", help="a JSON or YAML list of relights: {from, to, space, method, name, ...}")
    e.add_argument("--preview-view", action="store_true", help="add a view per look to the default display")
    e.add_argument("--no-archive", action="store_true", help="do not write the .ocioz archive")
    e.add_argument("--overwrite", action="store_true", help="write into a non-empty output folder")
    e.add_argument("-o", "--output", required=True, help="output folder")
    e.set_defaults(run=cmd_export)

    s = osub.add_parser("spaces", help="list a config's working spaces, roles and RGB->XYZ matrices")
    s.add_argument("--config", help="an OCIO config file (default: OCIO's built-in studio config)")
    s.add_argument("--json", action="store_true", help="print JSON")
    s.set_defaults(run=cmd_spaces)
