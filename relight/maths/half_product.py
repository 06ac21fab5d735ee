"""One 3x3 matrix applied in place to three half-float channels, with one stated rounding.

Half frames are relit in their own type: the three colour channels (planes of an EXR read by the OpenEXR
bindings, or the interleaved channels of a band of scanlines) are decoded, multiplied and rounded back to
half in one pass, with no float32 copy of the frame. Two forms compute the same bits:
:mod:`relight.maths.half_kernels` (numba, on the CPU's F16C half conversions; one pass) once :func:`use_compiled`
has turned it on (a batch's workers and a batch run in process, which pay numba's start once for many
frames) and the CPU can run it, and numpy here otherwise (a one-file ``relight apply`` never imports numba).

**Rounding policy.** Each half input is exact in float64; the product is summed in float64, in the
order ``(m0 r + m1 g) + m2 b`` (a diagonal matrix: ``m0 r`` alone); the sum is rounded once to the nearest
half, ties to even (subnormal halves included; a magnitude of 65520 or more is Inf, as IEEE 754 rounds
it). For half inputs the float64 sum is within 2**-50 of the exact one relative to its largest term, so
the result is within half a half ulp of the float64 reference (plus that) and within one half ulp
everywhere. ``tests/test_half_product.py`` checks it against float64, and the two forms against each
other, bit for bit.

**Non-finite values**, as :mod:`relight.files.pipeline` says: with a diagonal matrix a NaN or Inf channel stays
as it was, bit for bit; with a full one a pixel with a non-finite colour channel keeps its whole colour. A
finite pixel relit to 65520 or more in a channel is an overflow: :func:`relight_half_channels` returns how
many pixels overflowed, for :class:`relight.files.outputs.Overflow`.
"""

from __future__ import annotations

import numpy as np

__all__ = ["compiled", "relight_half_channels", "use_compiled"]

_STATE = {"compiled": False, "loaded": False}
BAND = 1 << 18  # values per channel relit at a time by the numpy form: its float64 temporaries stay in L2


def use_compiled(on: bool = True, *, when_used: bool = False) -> None:
    """Relight half channels with the numba kernel from now on (``on``), loading it now, or (``when_used``)
    at the first half channels relit: a batch whose frames are all float never loads numba (0.6 s of CPU
    and 130 MiB resident a process), and where numba cannot load then, the numpy form, which computes the
    same bits, is kept. ``on=False``: numpy."""
    if on and not when_used:
        from . import half_kernels

        half_kernels.warm_up()
    _STATE["compiled"] = bool(on)
    _STATE["loaded"] = bool(on) and not when_used


def _kernel():
    """The compiled kernel, loaded (and warmed up) at its first use; None, and numpy from then on, where
    numba cannot load or compile it or the CPU has no F16C."""
    if not _STATE.get("loaded"):
        try:
            from . import half_kernels

            half_kernels.warm_up()
        except Exception:  # numba missing or broken here: the numpy form computes the same bits
            _STATE["compiled"] = False
            return None
        _STATE["loaded"] = True
    from .half_kernels import relight_half

    return relight_half


def compiled() -> bool:
    """Whether :func:`relight_half_channels` runs the numba kernel (or will, once it loads at first use)."""
    return _STATE["compiled"]


def _diagonal(m: np.ndarray) -> bool:
    return not np.any(m - np.diag(np.diagonal(m)))


def relight_half_channels(r: np.ndarray, g: np.ndarray, b: np.ndarray, m) -> int:
    """``(r, g, b) = m @ (r, g, b)`` in place on three float16 arrays of one shape (planes, or strided
    views of one interleaved array), by the module's rounding and non-finite rules; returns how many
    finite pixels overflowed to Inf."""
    m = np.ascontiguousarray(m, dtype=np.float64)
    channels = [np.asarray(c) for c in (r, g, b)]
    if len({c.shape for c in channels}) != 1 or any(c.dtype != np.float16 for c in channels):
        raise ValueError("relight_half_channels needs three float16 arrays of one shape")
    if channels[0].size == 0:
        return 0
    flat = [c.reshape(-1) for c in channels]  # a view for planes and for an interleaved array's channels
    if any(not np.shares_memory(f, c) for f, c in zip(flat, channels, strict=True)):
        raise ValueError("relight_half_channels needs arrays whose pixels can be viewed in one row")
    kernel = _kernel() if _STATE["compiled"] else None
    if kernel is not None:
        return kernel(*(f.view(np.uint16) for f in flat), m, _diagonal(m))
    return _relight_numpy(flat, m, _diagonal(m))


def _relight_numpy(flat: list[np.ndarray], m: np.ndarray, diagonal: bool) -> int:
    """The numpy form: float64 products in the kernel's order, numpy's float64-to-half rounding (nearest,
    ties to even), a band of :data:`BAND` values at a time. A band with no NaN or Inf (told from the
    halves' exponent bits) is rounded straight into the channels; only the others apply the rules."""
    over = 0
    with np.errstate(over="ignore", invalid="ignore"):
        for lo in range(0, flat[0].size, BAND):
            band = [c[lo : lo + BAND] for c in flat]
            special = [(b.view(np.uint16) & 0x7C00) == 0x7C00 for b in band]  # NaN or Inf
            x = [b.astype(np.float64) for b in band]
            if diagonal:  # each channel alone (0 x Inf in another channel would be NaN)
                y = [m[i, i] * x[i] for i in range(3)]
            else:
                y = [(m[i, 0] * x[0] + m[i, 1] * x[1]) + m[i, 2] * x[2] for i in range(3)]
            if not any(s.any() for s in special):
                if max(max(-float(v.min()), float(v.max())) for v in y) >= 65520.0:  # some pixel overflows
                    over += int(np.count_nonzero(np.logical_or.reduce([np.abs(v) >= 65520.0 for v in y])))
                for b, v in zip(band, y, strict=True):
                    np.copyto(b, v, casting="unsafe")  # rounded to the nearest half, ties to even
                continue
            finite = [~s for s in special]
            h = [v.astype(np.float16) for v in y]
            if diagonal:
                keep = special
                lost = np.zeros(x[0].shape, bool)
                for f, v in zip(finite, h, strict=True):
                    lost |= f & np.isinf(v)
            else:
                whole = finite[0] & finite[1] & finite[2]
                keep = [~whole] * 3
                lost = whole & (np.isinf(h[0]) | np.isinf(h[1]) | np.isinf(h[2]))
            over += int(np.count_nonzero(lost))
            for b, v, k in zip(band, h, keep, strict=True):
                np.copyto(v, b, where=k)
                b[:] = v
    return over
