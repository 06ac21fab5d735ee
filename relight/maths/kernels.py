"""Compiled loops behind the operators: one 3x3 matrix on every pixel, and per-pixel ⊗ / ⊘.

numba, because no library applies a *different* 3x3 matrix to every pixel, and because for one shared
matrix it measured faster than OpenCV, OCIO and numpy (``benchmarks/bench_operators.py``).
Pixels are interleaved (N, 3) rows. The per-pixel kernels copy a block of pixels into planar scratch
rows so that the arithmetic runs on contiguous lanes (AVX2), then write the block back from a separate scratch
(reading and writing the same scratch rows defeats vectorisation).

``fastmath`` leaves out ``nnan``/``ninf`` so that NaN and Inf keep IEEE semantics and stay local to
their pixels.
"""

from __future__ import annotations

from relight.maths.numba_cache import configure

configure()  # numba caches in a user folder, never in the package (relight.maths.numba_cache)

import numba  # noqa: E402
import numpy as np  # noqa: E402

FAST = {"contract", "arcp", "afn", "reassoc", "nsz"}


def constants(dtype, tau: float) -> np.ndarray:
    """(1, √27, tau) in the pixels' dtype, for the division kernels."""
    return np.array([1.0, 27.0**0.5, tau], dtype=dtype)


BLOCK = 256  # pixels per planar block: the scratch rows stay in L1


@numba.njit(parallel=True, fastmath=FAST, cache=True)
def apply_matrix(src, m, out):  # pragma: no cover - compiled
    """out[i] = m @ src[i] for (N, 3) rows that do not overlap (see apply_matrix_in_place)."""
    m00, m01, m02 = m[0, 0], m[0, 1], m[0, 2]
    m10, m11, m12 = m[1, 0], m[1, 1], m[1, 2]
    m20, m21, m22 = m[2, 0], m[2, 1], m[2, 2]
    for i in numba.prange(src.shape[0]):
        r, g, b = src[i, 0], src[i, 1], src[i, 2]
        out[i, 0] = m00 * r + m01 * g + m02 * b
        out[i, 1] = m10 * r + m11 * g + m12 * b
        out[i, 2] = m20 * r + m21 * g + m22 * b


@numba.njit(parallel=True, fastmath=FAST, cache=True)
def apply_matrix_in_place(rows, m):  # pragma: no cover - compiled
    """rows[i] = m @ rows[i]. Each block is copied first: with source and target the same array the
    plain loop cannot be vectorised (1.6x slower, measured in benchmarks/bench_operators.py)."""
    m00, m01, m02 = m[0, 0], m[0, 1], m[0, 2]
    m10, m11, m12 = m[1, 0], m[1, 1], m[1, 2]
    m20, m21, m22 = m[2, 0], m[2, 1], m[2, 2]
    n = rows.shape[0]
    for blk in numba.prange((n + BLOCK - 1) // BLOCK):
        lo = blk * BLOCK
        hi = min(lo + BLOCK, n)
        p = rows[lo:hi].copy()
        for i in range(hi - lo):
            r, g, b = p[i, 0], p[i, 1], p[i, 2]
            rows[lo + i, 0] = m00 * r + m01 * g + m02 * b
            rows[lo + i, 1] = m10 * r + m11 * g + m12 * b
            rows[lo + i, 2] = m20 * r + m21 * g + m22 * b


@numba.njit(fastmath=FAST, inline="always")
def _product(a0, a1, a2, k, x0, x1, x2):  # pragma: no cover - compiled
    """(sum_e a_e K_e) @ x: the paper's a ⊗ x."""
    y0 = (a0 * k[0, 0, 0] + a1 * k[1, 0, 0] + a2 * k[2, 0, 0]) * x0
    y0 += (a0 * k[0, 0, 1] + a1 * k[1, 0, 1] + a2 * k[2, 0, 1]) * x1
    y0 += (a0 * k[0, 0, 2] + a1 * k[1, 0, 2] + a2 * k[2, 0, 2]) * x2
    y1 = (a0 * k[0, 1, 0] + a1 * k[1, 1, 0] + a2 * k[2, 1, 0]) * x0
    y1 += (a0 * k[0, 1, 1] + a1 * k[1, 1, 1] + a2 * k[2, 1, 1]) * x1
    y1 += (a0 * k[0, 1, 2] + a1 * k[1, 1, 2] + a2 * k[2, 1, 2]) * x2
    y2 = (a0 * k[0, 2, 0] + a1 * k[1, 2, 0] + a2 * k[2, 2, 0]) * x0
    y2 += (a0 * k[0, 2, 1] + a1 * k[1, 2, 1] + a2 * k[2, 2, 1]) * x1
    y2 += (a0 * k[0, 2, 2] + a1 * k[1, 2, 2] + a2 * k[2, 2, 2]) * x2
    return y0, y1, y2


@numba.njit(fastmath=FAST, inline="always")
def _quotient(a0, a1, a2, k, x0, x1, x2, consts):  # pragma: no cover - compiled
    """(sum_e a_e K_e)⁻¹ @ x by the adjugate, and whether the matrix is well conditioned.

    Conditioned means 3√3 |det A| / ||A||_F³ > tau (1 for a scaled rotation, 0 singular). Written
    with ||A||_F³ rather than its square so that float32 holds divisors up to about 1e12; beyond, the
    test overflows to False and the caller redoes the pixel in float64.
    """
    one, c27, tau = consts[0], consts[1], consts[2]  # in the pixels' dtype: no float64 promotion
    m00 = a0 * k[0, 0, 0] + a1 * k[1, 0, 0] + a2 * k[2, 0, 0]
    m01 = a0 * k[0, 0, 1] + a1 * k[1, 0, 1] + a2 * k[2, 0, 1]
    m02 = a0 * k[0, 0, 2] + a1 * k[1, 0, 2] + a2 * k[2, 0, 2]
    m10 = a0 * k[0, 1, 0] + a1 * k[1, 1, 0] + a2 * k[2, 1, 0]
    m11 = a0 * k[0, 1, 1] + a1 * k[1, 1, 1] + a2 * k[2, 1, 1]
    m12 = a0 * k[0, 1, 2] + a1 * k[1, 1, 2] + a2 * k[2, 1, 2]
    m20 = a0 * k[0, 2, 0] + a1 * k[1, 2, 0] + a2 * k[2, 2, 0]
    m21 = a0 * k[0, 2, 1] + a1 * k[1, 2, 1] + a2 * k[2, 2, 1]
    m22 = a0 * k[0, 2, 2] + a1 * k[1, 2, 2] + a2 * k[2, 2, 2]
    c00 = m11 * m22 - m12 * m21
    c01 = m02 * m21 - m01 * m22
    c02 = m01 * m12 - m02 * m11
    c10 = m12 * m20 - m10 * m22
    c11 = m00 * m22 - m02 * m20
    c12 = m02 * m10 - m00 * m12
    c20 = m10 * m21 - m11 * m20
    c21 = m01 * m20 - m00 * m21
    c22 = m00 * m11 - m01 * m10
    det = m00 * c00 + m01 * c10 + m02 * c20
    norm2 = m00 * m00 + m01 * m01 + m02 * m02 + m10 * m10 + m11 * m11 + m12 * m12
    norm2 += m20 * m20 + m21 * m21 + m22 * m22
    margin = c27 * abs(det) - tau * norm2 * np.sqrt(norm2)  # > 0 when conditioned; NaN otherwise
    f = one / det
    y0 = (c00 * x0 + c01 * x1 + c02 * x2) * f
    y1 = (c10 * x0 + c11 * x1 + c12 * x2) * f
    y2 = (c20 * x0 + c21 * x1 + c22 * x2) * f
    return y0, y1, y2, margin


@numba.njit(parallel=True, fastmath=FAST, cache=True)
def multiply_pixels(a, b, k, out):  # pragma: no cover - compiled
    """out[i] = a[i] ⊗ b[i]."""
    n = a.shape[0]
    for blk in numba.prange((n + BLOCK - 1) // BLOCK):
        lo = blk * BLOCK
        w = min(BLOCK, n - lo)
        p = np.empty((6, BLOCK), dtype=out.dtype)
        for j in range(w):
            for ch in range(3):
                p[ch, j] = a[lo + j, ch]
                p[3 + ch, j] = b[lo + j, ch]
        o = np.empty((3, BLOCK), dtype=out.dtype)
        for j in range(w):
            o[0, j], o[1, j], o[2, j] = _product(p[0, j], p[1, j], p[2, j], k, p[3, j], p[4, j], p[5, j])
        for j in range(w):
            for ch in range(3):
                out[lo + j, ch] = o[ch, j]


@numba.njit(parallel=True, fastmath=FAST, cache=True)
def divide_pixels(c, a, k, consts, out, bad):  # pragma: no cover - compiled
    """out[i] = c[i] ⊘ a[i]; bad[i] = 1 where the divisor's matrix is ill-conditioned or not finite.

    ``bad`` must come zeroed (``np.zeros``: its pages are then only touched where a pixel is flagged,
    which saved 11 ms a 4K frame in page faults). Returns the number of flagged pixels.
    """
    n = c.shape[0]
    flagged = 0
    for blk in numba.prange((n + BLOCK - 1) // BLOCK):
        lo = blk * BLOCK
        w = min(BLOCK, n - lo)
        p = np.empty((6, BLOCK), dtype=out.dtype)
        for j in range(w):
            for ch in range(3):
                p[ch, j] = a[lo + j, ch]
                p[3 + ch, j] = c[lo + j, ch]
        o = np.empty((4, BLOCK), dtype=out.dtype)
        for j in range(w):
            o[0, j], o[1, j], o[2, j], o[3, j] = _quotient(
                p[0, j], p[1, j], p[2, j], k, p[3, j], p[4, j], p[5, j], consts
            )
        for j in range(w):
            for ch in range(3):
                out[lo + j, ch] = o[ch, j]
            if not o[3, j] > 0:
                bad[lo + j] = 1
                flagged += 1
    return flagged


@numba.njit(parallel=True, fastmath=FAST, cache=True)
def divide_multiply_pixels(c, a, b, k, consts, out, bad):  # pragma: no cover - compiled
    """out[i] = (c[i] ⊘ a[i]) ⊗ b[i] in one pass: a relight with per-pixel lights (section 7.2).

    ``bad`` and the return value as in :func:`divide_pixels`.
    """
    n = c.shape[0]
    flagged = 0
    for blk in numba.prange((n + BLOCK - 1) // BLOCK):
        lo = blk * BLOCK
        w = min(BLOCK, n - lo)
        p = np.empty((9, BLOCK), dtype=out.dtype)
        for j in range(w):
            for ch in range(3):
                p[ch, j] = a[lo + j, ch]
                p[3 + ch, j] = b[lo + j, ch]
                p[6 + ch, j] = c[lo + j, ch]
        o = np.empty((4, BLOCK), dtype=out.dtype)
        for j in range(w):
            y0, y1, y2, o[3, j] = _quotient(p[0, j], p[1, j], p[2, j], k, p[6, j], p[7, j], p[8, j], consts)
            o[0, j], o[1, j], o[2, j] = _product(p[3, j], p[4, j], p[5, j], k, y0, y1, y2)
        for j in range(w):
            for ch in range(3):
                out[lo + j, ch] = o[ch, j]
            if not o[3, j] > 0:
                bad[lo + j] = 1
                flagged += 1
    return flagged
