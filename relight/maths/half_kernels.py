"""The compiled form of :mod:`relight.maths.half_product`: decode, product and rounding in one pass, on F16C.

The rounding policy and the non-finite rules are :mod:`relight.maths.half_product`'s; this module does the
same arithmetic in the same order, one pixel at a time in a loop that LLVM vectorises, with the CPU's own
half conversions (x86's F16C: ``vcvtph2ps``, ``vcvtps2ph``), reached through three small LLVM intrinsics:

- **decode**: a half's bits to float64, exactly (``fpext``);
- **rounding**: the float64 sum to float32 *rounded to odd* (rounded toward zero, its last bit set when
  that was inexact), then float32 to half, to nearest, ties to even (``fptrunc``). Rounding to odd first
  makes the two roundings one: float32 keeps 13 bits more than half (a subnormal half more still), at
  least the two a double rounding needs (Boldo & Melquiond, "Emulation of FMA and correctly rounded sums:
  proved algorithms using rounding to odd", IEEE Trans. Computers 57(4), 2008). The result is the half
  nearest the float64 sum, ties to even, as numpy's float64-to-half conversion gives it.

It replaced a kernel that decoded through a table of every half's float64 value and rounded with float64
arithmetic: 2.2x faster on a 4K frame (``benchmarks/bench_files.py --io``: 36 against 78 ms), the same
bits. No ``fastmath``: the rounding relies on IEEE order of operations and no fused multiply-add.

A CPU without F16C (or numba told to compile for a generic one) cannot lower the intrinsics:
:func:`available` says so, and :mod:`relight.maths.half_product` keeps its numpy form, which computes the
same bits. The cache goes where :mod:`relight.maths.numba_cache` says, never into the package.
"""

from __future__ import annotations

from relight.maths.numba_cache import configure

configure()

import numba  # noqa: E402  (after the cache folder is set)
import numpy as np  # noqa: E402
from llvmlite import ir  # noqa: E402
from numba import types  # noqa: E402
from numba.extending import intrinsic  # noqa: E402

__all__ = ["available", "relight_half", "round_to_half_bits", "warm_up"]

BLOCK = 1 << 16  # pixels per parallel task


def available() -> bool:
    """Whether numba compiles for this CPU and it has F16C (every x86-64 CPU since 2012 or so)."""
    import llvmlite.binding as llvm

    if numba.config.CPU_NAME not in (None, "host"):  # a portable (generic) target: no F16C assumed
        return False
    features = numba.config.CPU_FEATURES or llvm.get_host_cpu_features().flatten()
    return "+f16c" in features.split(",")


@intrinsic
def _half_to_float64(typingctx, bits):
    """The float64 value of a half's bits (uint16): exact."""

    def codegen(context, builder, signature, args):
        return builder.fpext(builder.bitcast(args[0], ir.HalfType()), ir.DoubleType())

    return types.float64(types.uint16), codegen


@intrinsic
def _float32_to_half(typingctx, x):
    """The bits of the half nearest (ties to even) to a float32."""

    def codegen(context, builder, signature, args):
        return builder.bitcast(builder.fptrunc(args[0], ir.HalfType()), ir.IntType(16))

    return types.uint16(types.float32), codegen


@intrinsic
def _rounded_to_odd(typingctx, nearest, y):
    """float64 ``y`` rounded to odd as a float32, from ``nearest`` (y rounded to nearest): one below it in
    magnitude when it rounded away from zero, and its last bit set, when y was not exact in float32."""

    def codegen(context, builder, signature, args):
        nearest, y = args
        back = builder.fpext(nearest, ir.DoubleType())
        fabs = builder.module.declare_intrinsic("llvm.fabs", [ir.DoubleType()])
        inexact = builder.fcmp_ordered("!=", back, y)
        away = builder.fcmp_ordered(">", builder.call(fabs, [back]), builder.call(fabs, [y]))
        i32 = ir.IntType(32)
        bits = builder.bitcast(nearest, i32)
        bits = builder.sub(bits, builder.zext(builder.and_(inexact, away), i32))
        bits = builder.or_(bits, builder.zext(inexact, i32))
        return builder.bitcast(bits, ir.FloatType())

    return types.float32(types.float32, types.float64), codegen


@numba.njit(inline="always")
def _to_half(y):  # pragma: no cover - compiled
    """The bits of the half nearest (ties to even) to the finite float64 ``y``."""
    return _float32_to_half(_rounded_to_odd(np.float32(y), y))


@numba.njit(inline="always")
def _special(bits):  # pragma: no cover - compiled
    """Whether half bits are NaN or Inf (every exponent bit set)."""
    return (bits & 0x7C00) == 0x7C00


@numba.njit(inline="always")
def _finite(bits):  # pragma: no cover - compiled
    """Whether half bits are finite."""
    return (bits & 0x7C00) != 0x7C00


@numba.njit(cache=True)
def _relight_range(r, g, b, m, diagonal):  # pragma: no cover - compiled
    """The pixels of three 1-D views relit in place; the number of finite pixels that overflowed to Inf. A
    function of its own, on views whose loops start at 0: so LLVM vectorises it (a loop from ``lo`` to
    ``hi`` over the whole arrays ran 3x slower)."""
    count = 0
    if diagonal:  # each channel alone (0 x Inf in another channel would be NaN); a NaN or Inf one stays
        m00, m11, m22 = m[0, 0], m[1, 1], m[2, 2]
        for i in range(r.size):
            u0, u1, u2 = r[i], g[i], b[i]
            h0 = _to_half(m00 * _half_to_float64(u0))
            h1 = _to_half(m11 * _half_to_float64(u1))
            h2 = _to_half(m22 * _half_to_float64(u2))
            k0, k1, k2 = _finite(u0), _finite(u1), _finite(u2)
            count += (k0 & _special(h0)) | (k1 & _special(h1)) | (k2 & _special(h2))
            r[i] = h0 if k0 else u0
            g[i] = h1 if k1 else u1
            b[i] = h2 if k2 else u2
        return count
    m00, m01, m02 = m[0, 0], m[0, 1], m[0, 2]
    m10, m11, m12 = m[1, 0], m[1, 1], m[1, 2]
    m20, m21, m22 = m[2, 0], m[2, 1], m[2, 2]
    for i in range(r.size):
        u0, u1, u2 = r[i], g[i], b[i]
        x0, x1, x2 = _half_to_float64(u0), _half_to_float64(u1), _half_to_float64(u2)
        h0 = _to_half((m00 * x0 + m01 * x1) + m02 * x2)
        h1 = _to_half((m10 * x0 + m11 * x1) + m12 * x2)
        h2 = _to_half((m20 * x0 + m21 * x1) + m22 * x2)
        keep = _finite(u0) & _finite(u1) & _finite(u2)  # a pixel with a non-finite channel: as it was
        count += keep & (_special(h0) | _special(h1) | _special(h2))
        r[i] = h0 if keep else u0
        g[i] = h1 if keep else u1
        b[i] = h2 if keep else u2
    return count


@numba.njit(parallel=True, cache=True)
def _relight_planes(r, g, b, m, diagonal):  # pragma: no cover - compiled
    n = r.size
    blocks = (n + BLOCK - 1) // BLOCK
    over = np.zeros(blocks, np.int64)
    for blk in numba.prange(blocks):
        lo, hi = blk * BLOCK, min(n, (blk + 1) * BLOCK)
        over[blk] = _relight_range(r[lo:hi], g[lo:hi], b[lo:hi], m, diagonal)
    return over.sum()


@numba.njit(parallel=True, cache=True)
def _relight_strided(r, g, b, m, diagonal):  # pragma: no cover - compiled
    """:func:`_relight_planes` for interleaved channels: each block copied into planes and back (strided
    loads do not vectorise: 2.8x slower in place)."""
    n = r.size
    blocks = (n + BLOCK - 1) // BLOCK
    over = np.zeros(blocks, np.int64)
    for blk in numba.prange(blocks):
        lo, hi = blk * BLOCK, min(n, (blk + 1) * BLOCK)
        pr, pg, pb = r[lo:hi].copy(), g[lo:hi].copy(), b[lo:hi].copy()
        over[blk] = _relight_range(pr, pg, pb, m, diagonal)
        r[lo:hi], g[lo:hi], b[lo:hi] = pr, pg, pb
    return over.sum()


@numba.njit(cache=True)
def round_to_half_bits(values, out):  # pragma: no cover - compiled
    """``out[i]``: the half bits nearest to the finite float64 ``values[i]`` (the policy's rounding alone)."""
    for i in range(values.size):
        out[i] = _to_half(values[i])


def relight_half(r: np.ndarray, g: np.ndarray, b: np.ndarray, m: np.ndarray, diagonal: bool) -> int:
    """The kernel on three 1-D uint16 views (any stride) of half channels, in place; the overflow count."""
    planar = all(c.flags.c_contiguous for c in (r, g, b))
    return int((_relight_planes if planar else _relight_strided)(r, g, b, m, diagonal))


def warm_up() -> None:
    """Load (or compile, once per cache) the kernel for planar channels, the OpenEXR bindings' (interleaved
    ones, a streamed band's, load on first use: each form costs its own load). RuntimeError where the CPU
    cannot run it (:func:`available`)."""
    if not available():
        raise RuntimeError("the compiled half kernel needs a CPU with F16C")
    relight_half(*(np.ones(4, np.uint16) for _ in range(3)), np.eye(3), True)
