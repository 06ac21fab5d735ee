"""The compiled per-pixel loops of the spectral methods: Smits 1999 (:mod:`relight.methods.spectral`) and
the root-polynomial fit (:mod:`relight.methods.rootpoly`).

Smits: one pass over interleaved (N, 3) rows: the pixel's reflectance estimate in linear Rec.709, Smits' three
non-zero basis weights (smallest channel -> white, middle - smallest -> the secondary opposite the
smallest channel, largest - middle -> the primary of the largest), and the relit colour
``gain * c + D @ w``. It equals :func:`relight.methods.spectral.smits_weights` followed by the matrix product,
without the (N, 7) weights in memory. ``fastmath`` keeps IEEE NaN/Inf (as :mod:`relight.maths.kernels`).
"""

from __future__ import annotations

from relight.maths.numba_cache import configure

configure()  # numba caches in a user folder, never in the package (relight.maths.numba_cache)

import numba  # noqa: E402
import numpy as np  # noqa: E402

from relight.maths.kernels import FAST  # noqa: E402


@numba.njit(parallel=True, fastmath=FAST, cache=True)
def smits_relight(src, p, gain, d, out):  # pragma: no cover - compiled
    """out[i] = gain * src[i] + d @ w(p @ src[i]); d is (3, 7) in the order white, c, m, y, r, g, b."""
    for i in numba.prange(src.shape[0]):
        c0, c1, c2 = src[i, 0], src[i, 1], src[i, 2]
        x0 = p[0, 0] * c0 + p[0, 1] * c1 + p[0, 2] * c2
        x1 = p[1, 0] * c0 + p[1, 1] * c1 + p[1, 2] * c2
        x2 = p[2, 0] * c0 + p[2, 1] * c1 + p[2, 2] * c2
        lo, imin = x0, 0
        if x1 < lo:
            lo, imin = x1, 1
        if x2 < lo:
            lo, imin = x2, 2
        hi, imax = x0, 0
        if x1 > hi:
            hi, imax = x1, 1
        if x2 > hi:
            hi, imax = x2, 2
        mid = x0 + x1 + x2 - lo - hi
        ws, wp = mid - lo, hi - mid
        for ch in range(3):
            v = src[i, ch] * gain[ch] + lo * d[ch, 0] + ws * d[ch, 1 + imin] + wp * d[ch, 4 + imax]
            out[i, ch] = v


@numba.njit(parallel=True, fastmath=FAST, cache=True)
def rootpoly_relight(src, m, out):  # pragma: no cover - compiled
    """out[i] = m @ (r, g, b, ±√|rg|, ±√|gb|, ±√|rb|) of src[i]; m is (3, 6). Equals
    :func:`relight.methods.rootpoly.terms` followed by the product."""
    for i in numba.prange(src.shape[0]):
        r, g, b = src[i, 0], src[i, 1], src[i, 2]
        sr = np.sign(r) * np.sqrt(np.abs(r))  # √|x|·√|y|, not √|xy|: no overflow or underflow of the product
        sg = np.sign(g) * np.sqrt(np.abs(g))
        sb = np.sign(b) * np.sqrt(np.abs(b))
        t3, t4, t5 = sr * sg, sg * sb, sr * sb
        for ch in range(3):
            out[i, ch] = m[ch, 0] * r + m[ch, 1] * g + m[ch, 2] * b + m[ch, 3] * t3 + m[ch, 4] * t4 + m[ch, 5] * t5
