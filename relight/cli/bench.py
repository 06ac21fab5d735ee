"""``relight bench``: :func:`relight.bench.benchmark`."""

from __future__ import annotations


def cmd_bench(args) -> int:
    from ..bench import benchmark

    benchmark(args.output, quick=args.quick, stability_only=args.stability_only)
    return 0
