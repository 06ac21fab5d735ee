"""The ``relight`` command. Each subcommand imports what it needs when it runs, so ``--help`` is instant."""

from __future__ import annotations

import argparse
import sys


class UsageError(Exception):
    """Bad input from the user: printed as one line, exit code 2."""


class Failure(Exception):
    """The job could not be done (an unreadable file, a failed write): one line, exit code 1."""


def _triple(text: str) -> tuple[float, float, float]:
    try:
        values = tuple(float(v) for v in text.replace(" ", "").split(","))
    except ValueError:
        values = ()
    if len(values) != 3:
        raise argparse.ArgumentTypeError(f"expected three numbers r,g,b, got {text!r}")
    return values


def _load_coefficients(args):
    import relight

    try:
        k = relight.coefficients(args.space, cmfs=args.cmfs, white=args.white, config=args.config)
        if args.alpha is not None:
            k = k.with_transfer(args.alpha)
        if args.blend is not None:
            k = k.blend(args.blend)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    return k


def cmd_coefficients(args) -> int:
    k = _load_coefficients(args)
    if args.json:
        print(k.to_json(indent=2))
    elif args.compare:
        import relight

        try:
            other = relight.coefficients(args.compare, cmfs=args.cmfs, white=args.white, config=args.config)
        except ValueError as exc:
            raise UsageError(str(exc)) from None
        print(comparison_table(k, other))
    else:
        print(k)
    return 0


def comparison_table(a, b) -> str:
    """A markdown table of every k^c_{e,d} of ``a`` beside ``b``, with the largest difference."""
    import numpy as np

    rows = [f"| k^c_(e,d) | {a.name} | {b.name} | difference |", "|---|---:|---:|---:|"]
    for e in range(3):
        for c in range(3):
            for d in range(3):
                x, y = a.K[e, c, d], b.K[e, c, d]
                rows.append(f"| k^{'rgb'[c]}_({'rgb'[e]},{'rgb'[d]}) | {x:.6f} | {y:.6f} | {x - y:+.6f} |")
    diff = np.abs(a.K - b.K)
    e, c, d = np.unravel_index(diff.argmax(), diff.shape)
    rows.append("")
    rows.append(
        f"max |difference| = {diff.max():.6f} at k^{'rgb'[c]}_({'rgb'[e]},{'rgb'[d]}); mean = {diff.mean():.6f}"
    )
    return "\n".join(rows)


# --- relight apply / info / methods / illuminants ---------------------------------------------------

DEFAULT_FILE_SPACES = {"png": "srgb_tx", "jpeg": "srgb_tx", "bmp": "srgb_tx", "targa": "srgb_tx"}
DEFAULT_LINEAR_SPACE = "lin_rec709"  # OpenEXR's default chromaticities; also for HDR and float TIFF


def input_space_of(image, args) -> tuple[str, str]:
    """The pixels' colour space: --input-space, else the file's metadata, else a documented default."""
    from .io import detected_space

    if args.input_space:
        return args.input_space, "--input-space"
    name, reason = detected_space(image.parts[0].spec, image.format_name)
    if name:
        return name, reason
    default = DEFAULT_FILE_SPACES.get(image.format_name, DEFAULT_LINEAR_SPACE)
    return default, f"{reason}; default for {image.format_name} files"


def _plan(args, input_space, shape):
    from .engine import plan_relight

    try:
        return plan_relight(
            args.source,
            args.target,
            space=args.space,
            method=args.method,
            input_space=input_space,
            coefficients=args.coefficients,
            alpha=args.alpha,
            blend=args.blend,
            config=args.config,
            shape=shape,
        )
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def cmd_apply(args) -> int:
    import numpy as np

    from .io import ImageError, colour_channel_groups, read_image, write_image

    try:
        image = read_image(args.input)
    except ImageError as exc:
        raise Failure(str(exc)) from None
    space, reason = input_space_of(image, args)
    plans = {}
    for part in image.parts:
        groups = colour_channel_groups(part.spec)
        shape = part.pixels.shape[:2]
        if groups and shape not in plans:
            plans[shape] = _plan(args, space, shape)
        for _, idx in groups:
            rgb = np.ascontiguousarray(part.pixels[..., idx])
            part.pixels[..., idx] = plans[shape].apply(rgb, out=rgb)
    plan = next(iter(plans.values()))
    if args.verbose:
        print(f"input space: {space} ({reason})", file=sys.stderr)
        print(plan.describe(), file=sys.stderr)
    for note in plan.plan.warnings:
        print(f"relight: warning: {note}", file=sys.stderr)
    from .spaces import load_config

    cs = load_config(args.config).getColorSpace(space)
    interop = cs.getInteropID() if cs is not None and hasattr(cs, "getInteropID") else None
    attributes = {
        "relight:method": plan.method,
        "relight:from": f"{plan.source.name} {list(map(float, plan.source.rgb))}",
        "relight:to": f"{plan.target.name} {list(map(float, plan.target.rgb))}",
        "relight:space": plan.space.name,
    }
    try:
        write_image(
            args.output, image, overwrite=args.overwrite, color_interop_id=interop or None, attributes=attributes
        )
    except FileExistsError as exc:
        raise UsageError(str(exc)) from None
    except ImageError as exc:
        raise Failure(str(exc)) from None
    return 0


def cmd_info(args) -> int:
    from .io import ImageError, colour_channel_groups, read_image

    try:
        image = read_image(args.input, require_colour=False)
    except ImageError as exc:
        raise Failure(str(exc)) from None
    space, reason = input_space_of(image, args)
    print(f"{image.path}: {image.format_name}, {len(image.parts)} part(s)")
    print(f"colour space: {space} ({reason})")
    for i, part in enumerate(image.parts):
        h, w = part.pixels.shape[:2]
        groups = [prefix or "RGB" for prefix, _ in colour_channel_groups(part.spec)]
        print(f"part {i}: {w}x{h}, channels {', '.join(part.channel_names)} ({', '.join(sorted(set(part.formats)))})")
        print(f"  relit: {', '.join(groups) or 'nothing (no R, G, B channels)'}")
    return 0


def cmd_methods(args) -> int:
    from .methods import methods

    for m in methods():
        print(f"{m.name:<20} needs {m.needs:<5} {m.summary}")
    return 0


def cmd_illuminants(args) -> int:
    from .illuminants import names

    print("\n".join(names()))
    print("also: r,g,b in the working space, a CCT such as 3200K, an SPD CSV file, or an image map", file=sys.stderr)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="relight", description="Colour reflection and relighting with bilinear colour operators."
    )
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("coefficients", help="print the 27 bilinear coefficients of a working space")
    p.add_argument(
        "--space",
        default="lin_rec709",
        help="working space of the OCIO config, or a preset (iso_rgb_rr5227, classical); default lin_rec709",
    )
    p.add_argument("--cmfs", default="1931", help="CIE observer: 1931 (2°, default), 1964 (10°), 2015 (2°)")
    p.add_argument(
        "--white",
        default="D65",
        help="white whose SPD weights the inner products: D65 "
        "(default; the white of the config's spaces) or E (the paper's unweighted form)",
    )
    p.add_argument("--config", help="an OCIO config file (default: OCIO's built-in studio config)")
    control = p.add_mutually_exclusive_group()
    control.add_argument("--alpha", type=_triple, help="energy transferred to r,g,b (section 6), e.g. 0,0,1")
    control.add_argument("--blend", type=float, help="0 = classical product, 1 = these coefficients")
    out = p.add_mutually_exclusive_group()
    out.add_argument("--json", action="store_true", help="print the coefficients as JSON")
    out.add_argument("--compare", metavar="OTHER", help="entry-by-entry table against another space or preset")
    p.set_defaults(run=cmd_coefficients)

    p = sub.add_parser("apply", help="relight an image file from one illuminant to another")
    p.add_argument("input", help="image file (EXR, HDR, TIFF, PNG, JPEG)")
    p.add_argument("-o", "--output", required=True, help="output file; refused if it exists without --overwrite")
    p.add_argument("--from", dest="source", required=True, help="old illuminant: r,g,b, a name, 3200K, SPD CSV, map")
    p.add_argument("--to", dest="target", required=True, help="new illuminant, same forms as --from")
    p.add_argument("--space", default="lin_rec709", help="working space (default lin_rec709)")
    p.add_argument("--input-space", help="the file's colour space (default: from its metadata)")
    p.add_argument("--method", default="bilinear", help="see `relight methods` (default bilinear)")
    p.add_argument("--coefficients", help="bilinear coefficients preset, e.g. iso_rgb_rr5227 (default: computed)")
    p.add_argument("--config", help="an OCIO config file (default: OCIO's built-in studio config)")
    control = p.add_mutually_exclusive_group()
    control.add_argument("--alpha", type=_triple, help="bilinear: energy transferred to r,g,b (section 6)")
    control.add_argument("--blend", type=float, help="bilinear: 0 = classical, 1 = native coefficients")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output file")
    p.add_argument("-v", "--verbose", action="store_true", help="say what was detected and planned")
    p.set_defaults(run=cmd_apply)

    p = sub.add_parser("info", help="show an image's parts, channels and detected colour space")
    p.add_argument("input")
    p.add_argument("--input-space", help=argparse.SUPPRESS)
    p.set_defaults(run=cmd_info)

    sub.add_parser("methods", help="list the relight methods and what each needs").set_defaults(run=cmd_methods)
    sub.add_parser("illuminants", help="list the illuminant names").set_defaults(run=cmd_illuminants)

    from .render.commands import add_parsers  # argparse only: the renderer loads when a command runs

    add_parsers(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.run(args)
    except UsageError as exc:
        print(f"relight: error: {exc}", file=sys.stderr)
        return 2
    except Failure as exc:
        print(f"relight: error: {exc}", file=sys.stderr)
        return 1
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    sys.exit(main())
