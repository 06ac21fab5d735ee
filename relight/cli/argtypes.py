"""The parser class of every ``relight`` table (one-line usage errors) and the ``r,g,b`` argument type."""

from __future__ import annotations

import argparse


class Parser(argparse.ArgumentParser):
    """argparse with one-line usage errors (exit code 2)."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see `{self.prog} --help`)\n")


def rgb_triple(text: str) -> tuple[float, float, float]:
    """argparse type for ``r,g,b``: :func:`relight.colorimetry.illuminants.parse_rgb`, with argparse's error."""
    from relight.colorimetry.illuminants import parse_rgb  # here, not at the top: --help loads no numpy-side module

    from ..errors import UsageError

    try:
        return parse_rgb(text)
    except UsageError:
        raise argparse.ArgumentTypeError(f"expected three numbers r,g,b, got {text!r}") from None
