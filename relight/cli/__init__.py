"""The ``relight`` command: parse, run one subcommand, report its error as one line.

- :mod:`.parser`: every argparse table and the ``r,g,b`` argument type;
- :mod:`.listings` (coefficients, methods, illuminants), :mod:`.files` (apply, info), :mod:`.ocio`,
  :mod:`.example`, :mod:`.scenes` (render, radiosity), :mod:`.bench`, :mod:`.serve`: each turns the
  parsed arguments into a call of a front's plain function (``relight.example.run``,
  ``relight.ocio.export``, ``relight.scenes.figures.render``, ``relight.bench.benchmark``, ...).

Errors are typed (:mod:`relight.errors`): :func:`main` prints a :class:`~relight.errors.RelightError` as
``relight: error: <message>`` and exits with its ``exit_code`` (1 a failure, 2 a usage error); ``--debug``
adds the traceback. Each subcommand imports what it needs when it runs, so ``--help`` is instant.
Nothing of relight imports this package.
"""

from __future__ import annotations

import os
import sys
import traceback

from ..errors import RelightError, describe, safe_text
from .argtypes import rgb_triple
from .parser import build_parser

__all__ = ["build_parser", "main", "rgb_triple"]


def _error(text: str, debug: bool) -> None:
    if debug:
        traceback.print_exc()
    print(f"relight: error: {safe_text(text)}", file=sys.stderr)


def _serve_argv(argv: list[str]) -> tuple[list[str], bool] | None:
    """``relight [--debug] serve ARGS...``: (ARGS, debug), every argument after ``serve`` untouched."""
    i = 0
    while i < len(argv) and argv[i] == "--debug":
        i += 1
    if i < len(argv) and argv[i] == "serve":
        return argv[i + 1 :], i > 0
    return None


def main(argv=None) -> int:
    # colour-science warns about optional packages relight does not use (a plot library, ...): the
    # command keeps them out of its output, workers included (they inherit the environment). An
    # application sets its own; `import relight` leaves os.environ alone.
    os.environ.setdefault("COLOUR_SCIENCE__FILTER_USAGE_WARNINGS", "True")
    argv = list(sys.argv[1:] if argv is None else argv)
    serve_argv = _serve_argv(argv)
    if serve_argv is not None:
        from .serve import serve

        argv_rest, debug = serve_argv
        command = lambda: serve(argv_rest)  # noqa: E731
    else:
        args = build_parser().parse_args(argv)
        debug = getattr(args, "debug", False)
        command = lambda: args.run(args)  # noqa: E731
    try:
        return command()
    except RelightError as exc:
        _error(str(exc), debug)
        return exc.exit_code
    except KeyboardInterrupt:
        if debug:
            traceback.print_exc()
        print("relight: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0
    except OSError as exc:  # a file system error nobody turned into a RelightError: still the file and why
        where = safe_text(exc.filename) if exc.filename is not None else None
        _error(f"{where}: {exc.strerror or describe(exc)}" if where else describe(exc), debug)
        return 1
    except Exception as exc:  # a bug, or a failure nobody turned into a message: still one line
        _error(f"{describe(exc)} (--debug shows the traceback)", debug)
        return 1
