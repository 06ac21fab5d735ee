"""``relight example``: :func:`relight.example.run` and its two lines of output."""

from __future__ import annotations


def cmd_example(args) -> int:
    from .. import example

    result = example.run(args.output, overwrite=args.overwrite, panel_width=args.panel_width)
    source, target = example.triple_text(example.SOURCE), example.triple_text(example.TARGET)
    print(f"wrote {result['exr']} (bilinear, {source} -> {target}, {example.SPACE})")
    print(
        f"wrote {result['sheet']}: original | classical | bilinear | CAT16 | dE00 bilinear vs classical "
        f"(mean {result['mean']:.1f}, 95th percentile {result['p95']:.1f})"
    )
    return 0
