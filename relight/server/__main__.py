"""``python -m relight.server [--host H] [--port P] [limits flags]``: the same as ``relight serve``."""

from __future__ import annotations

import sys


def main(argv=None) -> int:
    from ..cli import Parser, UsageError
    from .commands import add_parsers

    parser = Parser(prog="relight")
    add_parsers(parser.add_subparsers(dest="command", required=True, parser_class=Parser))
    args = parser.parse_args(["serve", *(sys.argv[1:] if argv is None else argv)])
    try:
        return args.run(args)
    except UsageError as exc:
        print(f"relight: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
