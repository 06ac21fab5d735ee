"""``classical``: the component-wise divide and multiply, von Kries in the working space.

It divides channel by channel and has no regularised form, so an old light (any form: r,g,b, name, CCT,
SPD or each pixel of a map) whose channels are too unequal for ⊘'s conditioning policy is refused
(:func:`relight.colorimetry.guard.check_divisor`).
"""

from __future__ import annotations

import numpy as np

from relight.colorimetry import guard

from .base import Context, Method, Plan, fmt, is_map, rgb_or_map


def _check(source, target, ctx: Context) -> tuple[str, ...]:
    guard.check_divisor(source, "classical", ctx.threshold)
    return ()


def _classical(source, target, ctx: Context) -> Plan:
    _check(source, target, ctx)
    s, t = np.asarray(source.rgb, float), np.asarray(target.rgb, float)
    if is_map(source) or is_map(target):
        old, new = rgb_or_map(source), rgb_or_map(target)

        def per_pixel(c, old=old, new=new):
            with np.errstate(divide="ignore", invalid="ignore"):
                return (c * (np.asarray(new, c.dtype) / np.asarray(old, c.dtype))).astype(c.dtype, copy=False)

        return Plan("classical: c * new / old per channel and pixel", per_pixel=per_pixel)
    return Plan(f"classical: diag({fmt(t / s)})", matrix=np.diag(t / s))


CLASSICAL = Method(
    "classical", "RGB", "component-wise divide/multiply: von Kries in the working space", _classical, _check
)
METHODS = (CLASSICAL,)
