"""``relight bench``: :func:`relight.bench.benchmark`."""

from __future__ import annotations


def cmd_bench(args) -> int:
    from ..bench import benchmark

    benchmark(args.output, quick=args.quick)
    return 0
