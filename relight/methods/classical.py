"""``classical``: the component-wise divide and multiply, von Kries in the working space."""

from __future__ import annotations

import numpy as np

from .base import Context, Method, Plan, fmt, is_map, rgb_or_map


def _classical(source, target, ctx: Context) -> Plan:
    s, t = np.asarray(source.rgb, float), np.asarray(target.rgb, float)
    if is_map(source) or is_map(target):
        old, new = rgb_or_map(source), rgb_or_map(target)

        def per_pixel(c, old=old, new=new):
            with np.errstate(divide="ignore", invalid="ignore"):
                return (c * (np.asarray(new, c.dtype) / np.asarray(old, c.dtype))).astype(c.dtype, copy=False)

        return Plan("classical: c * new / old per channel and pixel", per_pixel=per_pixel)
    if (s == 0).any():
        raise ValueError(f"classical cannot divide by the old illuminant {s.tolist()}: a channel is zero")
    return Plan(f"classical: diag({fmt(t / s)})", matrix=np.diag(t / s))


CLASSICAL = Method("classical", "RGB", "component-wise divide/multiply: von Kries in the working space", _classical)
METHODS = (CLASSICAL,)
