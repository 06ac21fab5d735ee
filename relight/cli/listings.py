"""``relight coefficients``, ``relight methods`` and ``relight illuminants``."""

from __future__ import annotations

import sys

from ..errors import RelightError, UsageError


def _coefficients(space, args):
    """``relight.maths.coefficients`` for the command's options; its ValueErrors are the user's (a bad name)."""
    import relight

    try:
        return relight.coefficients(space, cmfs=args.cmfs, white=args.white, config=args.config)
    except RelightError:
        raise
    except ValueError as exc:
        raise UsageError(exc) from None


def cmd_coefficients(args) -> int:
    k = _coefficients(args.space, args)
    try:
        if args.alpha is not None:
            k = k.with_transfer(args.alpha)
        if args.blend is not None:
            k = k.blend(args.blend)
    except RelightError:
        raise
    except ValueError as exc:
        raise UsageError(exc) from None
    if args.json:
        print(k.to_json(indent=2))
    elif args.compare:
        print(comparison_table(k, _coefficients(args.compare, args)))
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


def cmd_methods(args) -> int:
    from ..methods import methods

    for m in methods():
        print(f"{m.name:<20} needs {m.needs:<5} {m.summary}")
    return 0


def cmd_illuminants(args) -> int:
    from relight.colorimetry.illuminants import names

    print("\n".join(names()))
    print("also: r,g,b in the working space, a CCT such as 3200K, an SPD CSV file, or an image map", file=sys.stderr)
    return 0
