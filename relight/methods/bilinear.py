"""``bilinear``: the paper's relight, (c ⊘ old) ⊗ new with the 27 coefficients (Granier & Damez 2004)."""

from __future__ import annotations

import warnings

from relight.maths import operators
from relight.maths.coefficients import Coefficients

from .base import LRU, Context, Method, Plan, fmt, is_map, rgb_or_map

#: Coefficients computed per working space (name, RGB->XYZ matrix, observer): bounded, see :class:`LRU`.
COMPUTED = LRU()


def coefficients_for(ctx: Context) -> Coefficients:
    """The context's coefficients, else those computed for its working space (cached per matrix)."""
    if ctx.coefficients is not None:
        return ctx.coefficients
    from relight.colorimetry.coefficient_table import for_space

    key = (ctx.space.name, ctx.space.rgb_to_xyz.tobytes(), ctx.cmfs)
    return COMPUTED.get(key, lambda: for_space(ctx.space, cmfs=ctx.cmfs))


def _bilinear(source, target, ctx: Context) -> Plan:
    k = coefficients_for(ctx)
    if is_map(source) or is_map(target):
        old, new = rgb_or_map(source), rgb_or_map(target)

        def per_pixel(c, old=old, new=new):
            return operators.divide_multiply(c, old, new, k, threshold=ctx.threshold)

        return Plan(f"bilinear per pixel: (c ⊘ old) ⊗ new with {k.name}", per_pixel=per_pixel)
    with warnings.catch_warnings(record=True) as caught:  # an ill-conditioned old light: kept as a note
        warnings.simplefilter("always", operators.IllConditionedWarning)
        div = operators.division_matrix(source.rgb, k, threshold=ctx.threshold)
    m = operators.multiplication_matrix(target.rgb, k) @ div
    notes = tuple(str(w.message) for w in caught)
    return Plan(f"bilinear: (c ⊘ {fmt(source.rgb)}) ⊗ {fmt(target.rgb)} with {k.name}", matrix=m, warnings=notes)


BILINEAR = Method("bilinear", "RGB", "Granier & Damez 2004: (c ⊘ old) ⊗ new with 27 coefficients", _bilinear)
METHODS = (BILINEAR,)
