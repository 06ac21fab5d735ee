"""The compiled form of :mod:`relight.maths.half_product`: decode, product and rounding in one pass.

The rounding policy and the non-finite rules are :mod:`relight.maths.half_product`'s; this module does
the same arithmetic, in the same order, a block of pixels at a time on the halves' bits: the inputs
decoded through a table of every half's float64 value, the product summed in float64, the rounding to
half done with branch-free integer and float operations (:func:`_round_block`) so that its loops
vectorise. No ``fastmath``: the rounding relies on IEEE order of operations (and no fused multiply-add),
which is also what makes the result the same, bit for bit, as the numpy form's. The cache goes where
:mod:`relight.maths.numba_cache` says, never into the package.
"""

from __future__ import annotations

from relight.maths.numba_cache import configure

configure()

import numba  # noqa: E402  (after the cache folder is set)
import numpy as np  # noqa: E402

__all__ = ["HALF_TO_FLOAT64", "relight_half", "round_block_bits", "round_to_half_bits", "warm_up"]

#: Every half's float64 value, indexed by its 16 bits (512 KiB: it stays in the L2 cache).
HALF_TO_FLOAT64 = np.arange(65536, dtype=np.uint32).astype(np.uint16).view(np.float16).astype(np.float64)

BLOCK = 1024  # pixels per block: the float64 scratch of a block stays in L1


SIGN = np.int64(-0x8000000000000000)
EXPONENT = np.int64(0x7FF0000000000000)
SMALLEST_NORMAL = np.int64((1023 - 14) << 52)  # the bits of 2**-14, half's smallest normal
PLACE = np.int64(42 << 52)  # 2**42 times: a half's last place is 2**-10 of its leading bit
TWO_24, TWO_52 = 2.0**24, 2.0**52


@numba.njit(inline="always")
def _round_block(y, yb, c, cb, sign, size):  # pragma: no cover - compiled
    """``yb[:size]`` := the half bits nearest (ties to even) to the float64 values ``y[:size]`` (``yb`` is
    ``y``'s bits; ``c``/``cb`` and ``sign`` scratch). Branch-free, so that each loop vectorises:

    - a normal half: adding C = 2**(e + 42), e the value's exponent, and taking C away again rounds the
      value to a multiple of 2**(e - 10), half's last place, by the FPU's own ties-to-even rounding; the
      result is a half, whose bits are float64's shifted (65520 and above round to 2**16, which is Inf);
    - a subnormal one (below 2**-14): 2**52 + value * 2**24 rounds the same way, and its low bits are the
      half's."""
    for k in range(size):
        sign[k] = (yb[k] >> 48) & 0x8000
        cb[k] = max(yb[k] & EXPONENT, SMALLEST_NORMAL) + PLACE  # C, for the value's magnitude
    for k in range(size):
        a = abs(y[k])
        y[k] = (a + c[k]) - c[k] if a >= 2.0**-14 else a * TWO_24 + TWO_52
    for k in range(size):
        bits = yb[k]
        h = (bits & 0x7FF) if (bits >> 52) == 0x433 else min((bits >> 42) - (1008 << 10), 0x7C00)
        yb[k] = h | sign[k]


@numba.njit(inline="always")
def _to_half(bits):  # pragma: no cover - compiled
    """The half nearest (ties to even) to the float64 whose bits (as int64) are given, as int64 half bits
    (the scalar form of :func:`_round_block`, for the rounding test)."""
    sign = (bits >> 48) & 0x8000
    e = ((bits >> 52) & 0x7FF) - 1023
    m = (bits & 0xFFFFFFFFFFFFF) | (1 << 52)  # value = m * 2**(e - 52)
    eh = max(e, -14)  # the half's exponent: -14 for subnormals
    shift = min(42 + eh - e, 60)  # m's bits below the half's last place (60: nothing is left)
    n = m >> shift
    rest = m & ((1 << shift) - 1)
    tie = 1 << (shift - 1)
    n += (rest > tie) | ((rest == tie) & (n & 1))
    h = ((eh + 14) << 10) + n  # n in [1024, 2048] for normals (2048 carries), [0, 1024] below
    h = min(h, 0x7C00) if e < 16 else 0x7C00  # 65520 and above round to Inf
    h = h if (bits & 0x7FFFFFFFFFFFFFFF) != 0 else 0
    return sign | h


@numba.njit(cache=True)
def round_to_half_bits(values, out):  # pragma: no cover - compiled
    """``out[i]``: the half bits nearest to the finite float64 ``values[i]`` (the policy's rounding alone)."""
    bits = values.view(np.int64)
    for i in range(values.size):
        out[i] = _to_half(bits[i])


@numba.njit(cache=True)
def _relight_block(r, g, b, m, diagonal, lut, lo, size, y, c, sign):  # pragma: no cover - compiled
    """Pixels ``lo`` to ``lo + size`` (at most BLOCK) relit in place, with the scratch ``y``, ``c``, ``sign``
    (3 * BLOCK each); the number of pixels that overflowed. A function of its own, not inlined into the
    parallel loop: compiled alone, LLVM makes it faster (7 % on one thread, 12 % on two, on a 4K frame)."""
    m00, m01, m02 = m[0, 0], m[0, 1], m[0, 2]
    m10, m11, m12 = m[1, 0], m[1, 1], m[1, 2]
    m20, m21, m22 = m[2, 0], m[2, 1], m[2, 2]
    yb, cb = y.view(np.int64), c.view(np.int64)
    for k in range(size):  # decode and product, planar: y = (R..., G..., B...)
        x0, x1, x2 = lut[r[lo + k]], lut[g[lo + k]], lut[b[lo + k]]
        if diagonal:  # each channel alone (0 x Inf in another channel would be NaN)
            y[k], y[BLOCK + k], y[2 * BLOCK + k] = m00 * x0, m11 * x1, m22 * x2
        else:
            y[k] = (m00 * x0 + m01 * x1) + m02 * x2
            y[BLOCK + k] = (m10 * x0 + m11 * x1) + m12 * x2
            y[2 * BLOCK + k] = (m20 * x0 + m21 * x1) + m22 * x2
    _round_block(y, yb, c, cb, sign, 3 * BLOCK)
    count = 0
    for k in range(size):  # the non-finite rule, the overflow count, the store
        i = lo + k
        h0, h1, h2 = yb[k], yb[BLOCK + k], yb[2 * BLOCK + k]
        f0, f1, f2 = (r[i] & 0x7C00) != 0x7C00, (g[i] & 0x7C00) != 0x7C00, (b[i] & 0x7C00) != 0x7C00
        i0, i1, i2 = (h0 & 0x7C00) == 0x7C00, (h1 & 0x7C00) == 0x7C00, (h2 & 0x7C00) == 0x7C00
        if diagonal:  # each channel alone: a non-finite one stays as it was
            k0, k1, k2 = f0, f1, f2
            count += (f0 & i0) | (f1 & i1) | (f2 & i2)
        else:  # a pixel with a non-finite channel keeps its colour
            k0 = k1 = k2 = f0 & f1 & f2
            count += k0 & (i0 | i1 | i2)
        r[i] = h0 if k0 else r[i]
        g[i] = h1 if k1 else g[i]
        b[i] = h2 if k2 else b[i]
    return count


@numba.njit(parallel=True, cache=True)
def _relight_planes(r, g, b, m, diagonal, lut):  # pragma: no cover - compiled
    n = r.size
    blocks = (n + BLOCK - 1) // BLOCK
    over = np.zeros(blocks, np.int64)
    for blk in numba.prange(blocks):
        lo = blk * BLOCK
        y, c = np.empty(3 * BLOCK, np.float64), np.empty(3 * BLOCK, np.float64)
        sign = np.empty(3 * BLOCK, np.int64)
        over[blk] = _relight_block(r, g, b, m, diagonal, lut, lo, min(lo + BLOCK, n) - lo, y, c, sign)
    return over.sum()


@numba.njit(cache=True)
def round_block_bits(values, out):  # pragma: no cover - compiled
    """``out``: the half bits of ``values`` (float64) by the kernel's own block rounding (for the test)."""
    n = values.size
    y = np.empty(3 * BLOCK, np.float64)
    c = np.empty(3 * BLOCK, np.float64)
    sign = np.empty(3 * BLOCK, np.int64)
    yb, cb = y.view(np.int64), c.view(np.int64)
    for lo in range(0, n, 3 * BLOCK):
        size = min(n - lo, 3 * BLOCK)
        y[:size] = values[lo : lo + size]
        _round_block(y, yb, c, cb, sign, size)
        out[lo : lo + size] = yb[:size]


def relight_half(r: np.ndarray, g: np.ndarray, b: np.ndarray, m: np.ndarray, diagonal: bool) -> int:
    """The kernel on three 1-D uint16 views (any stride) of half channels, in place; the overflow count."""
    return int(_relight_planes(r, g, b, m, diagonal, HALF_TO_FLOAT64))


def warm_up() -> None:
    """Load (or compile, once per cache) the kernel for planar channels, the OpenEXR bindings' (interleaved
    ones, a streamed band's, load on first use: each form costs its own load)."""
    relight_half(*(np.ones(4, np.uint16) for _ in range(3)), np.eye(3), True)
