"""The ``relight bench`` subcommand; ``add_parsers(subparsers)`` registers it (argparse only at import)."""

from __future__ import annotations


def cmd_bench(args) -> int:
    import os

    from ..cli import UsageError

    parent = os.path.dirname(os.path.abspath(args.output))
    if os.path.exists(args.output) and not os.path.isdir(args.output):
        raise UsageError(f"{args.output}: exists and is not a folder")
    if not os.path.isdir(parent):
        raise UsageError(f"output folder's parent does not exist: {parent}")
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise UsageError("relight bench draws its chart with matplotlib: pip install 'relight[bench]'") from None
    from .run import run

    run(args.output, quick=args.quick)
    return 0


def add_parsers(sub) -> None:
    p = sub.add_parser(
        "bench",
        help="speed against accuracy of every method, and where each breaks down (JSON, CSV, PNG)",
        description="Accuracy against spectral ground truth (reflection and relighting), speed on a 4K image, "
        "a stability study and the speed/error chart. Needs matplotlib (relight[bench]).",
    )
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="folder for bench.json, *.csv, *.png")
    p.add_argument("--quick", action="store_true", help="small image and a subset of sets (under a minute)")
    p.set_defaults(run=cmd_bench)
