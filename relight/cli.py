"""The ``relight`` command. Each subcommand imports what it needs when it runs, so ``--help`` is instant."""

from __future__ import annotations

import argparse
import sys


class UsageError(Exception):
    """Bad input from the user: printed as one line, exit code 2."""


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
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.run(args)
    except UsageError as exc:
        print(f"relight: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    sys.exit(main())
