"""The parser class of every ``relight`` table (one-line usage errors) and the ``r,g,b`` argument type."""

from __future__ import annotations

import argparse


class Formatter(argparse.HelpFormatter):
    """argparse's help formatter, told the terminal's width as ``shutil.get_terminal_size`` finds it, without
    importing shutil: argparse makes a formatter for every option it adds, and shutil (with bz2 and lzma)
    is 3 ms of every run's start."""

    def __init__(self, prog, indent_increment=2, max_help_position=24, width=None):
        if width is None:
            width = _columns() - 2
        super().__init__(prog, indent_increment, max_help_position, width)


def _columns() -> int:
    import os
    import sys

    try:
        columns = int(os.environ.get("COLUMNS", "0"))
    except ValueError:
        columns = 0
    if columns <= 0:
        try:
            columns = os.get_terminal_size(sys.__stdout__.fileno()).columns
        except (AttributeError, ValueError, OSError):
            columns = 0
    return columns or 80


class Parser(argparse.ArgumentParser):
    """argparse with one-line usage errors (exit code 2), and the :class:`Formatter`.

    argparse takes a value that starts with ``-`` and is not one number (``-1,-1,-1``) for an option, and
    says only that the option expected a value: the error then says to attach it (``--from=-1,-1,-1``).
    """

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", Formatter)
        super().__init__(*args, **kwargs)

    def parse_known_args(self, args=None, namespace=None):
        import sys

        self._argv = list(sys.argv[1:] if args is None else args)
        return super().parse_known_args(args, namespace)

    def error(self, message):
        hint = _attach_hint(message, getattr(self, "_argv", []))  # a subcommand's parser records its own
        self.exit(2, f"{self.prog}: error: {message}{hint} (see `{self.prog} --help`)\n")


def _attach_hint(message: str, argv: list[str]) -> str:
    """``; write --from=-1,-1,-1`` when argparse refused an option's value that starts with ``-``."""
    import re

    found = re.match(r"argument ([^:]+): expected one argument", message)
    if not found:
        return ""
    names = found.group(1).split("/")
    for i, token in enumerate(argv[:-1]):
        value = argv[i + 1]
        if token in names and value.startswith("-") and re.fullmatch(r"[-+0-9.eE,;\s()\[\]]+", value):
            return f": a value that starts with '-' must be attached, write {token}={value}"
    return ""


def rgb_triple(text: str) -> tuple[float, float, float]:
    """argparse type for ``r,g,b``: :func:`relight.colorimetry.illuminants.parse_rgb`, with argparse's error."""
    from relight.colorimetry.illuminants import parse_rgb  # here, not at the top: --help loads no numpy-side module

    from ..errors import UsageError

    try:
        return parse_rgb(text)
    except UsageError:
        raise argparse.ArgumentTypeError(f"expected three numbers r,g,b, got {text!r}") from None
