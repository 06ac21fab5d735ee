"""One 3x3 matrix applied in place to three float channels, a band of rows at a time.

The float counterpart of :mod:`relight.maths.half_product`: the channels are three arrays of one shape,
planes (the OpenEXR bindings' channels) or strided views of one interleaved image (OpenImageIO's). Each
output channel is summed into a scratch row of its own, in the channels' type (float32 for a file's
pixels), in the order ``(m0 r + m1 g) + m2 b`` with the matrix rounded to that type; then the three are
copied back. Planes need no copy of the colour into an interleaved band first, as a ``matmul`` would
(``benchmarks/bench_files.py --io`` times both layouts).

**Non-finite values**, as :mod:`relight.files.pipeline` says. A NaN or Inf input makes every output it
enters non-finite (0 x Inf is NaN), so a band whose relit sums are finite held none and is done; only
the others are looked at: with a diagonal matrix a NaN or Inf channel stays as it was, bit for bit; with a
full one a pixel with a non-finite colour channel keeps its whole colour.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["BAND_VALUES", "relight_float_channels"]

BAND_VALUES = 1 << 16  # values per channel relit at a time: four scratch rows of float32 stay in L2


def relight_float_channels(channels, m, *, watch=None) -> None:
    """``channels = m @ channels`` in place, for three float arrays of one 2-D shape (H, W) (any strides);
    ``watch(rgb)``, when given, sees each band's relit colour as an (rows, W, 3) array."""
    m = np.asarray(m, dtype=np.float64)
    if len(channels) != 3 or len({c.shape for c in channels}) != 1 or channels[0].ndim != 2:
        raise ValueError("relight_float_channels needs three 2-D arrays of one shape")
    dtype = channels[0].dtype
    height, width = channels[0].shape
    if not height or not width:
        return
    diagonal = not np.any(m - np.diag(np.diagonal(m)))
    mt = m.astype(dtype)
    rows = max(1, BAND_VALUES // width)
    sums = [np.empty((rows, width), dtype) for _ in range(3)]
    term = np.empty((rows, width), dtype)
    with np.errstate(all="ignore"):  # a finite value taken past the type's range is Inf, without a warning
        for y in range(0, height, rows):
            x = [c[y : y + rows] for c in channels]
            n = x[0].shape[0]
            out, t = [s[:n] for s in sums], term[:n]
            for i in range(3):
                if diagonal:  # each channel alone (0 x Inf in another channel would be NaN)
                    np.multiply(x[i], mt[i, i], out=out[i])
                    continue
                np.multiply(x[0], mt[i, 0], out=out[i])
                np.multiply(x[1], mt[i, 1], out=t)
                np.add(out[i], t, out=out[i])
                np.multiply(x[2], mt[i, 2], out=t)
                np.add(out[i], t, out=out[i])
            if not math.isfinite(sum(float(o.sum()) for o in out)):  # NaN or Inf in (or out of) the band
                _keep_non_finite(x, out, diagonal)
            if watch is not None:
                watch(np.stack(out, axis=-1))
            for c, o in zip(x, out, strict=True):
                c[...] = o


def _keep_non_finite(x: list, out: list, diagonal: bool) -> None:
    """Where an input is NaN or Inf, its value (diagonal) or its pixel's colour (a full matrix) as it was."""
    bad = [~np.isfinite(c) for c in x]
    if not diagonal:
        bad = [bad[0] | bad[1] | bad[2]] * 3
    for c, o, keep in zip(x, out, bad, strict=True):
        np.copyto(o, c, where=keep)
