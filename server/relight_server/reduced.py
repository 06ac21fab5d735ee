"""One layer of an image decoded at reduced resolution, for the page's proxies and previews.

A preview needs ``long_edge`` pixels, not the frame: reading a 16 MP frame whole to show 1024 pixels of it
decodes and holds 16 times what is shown. :func:`read_layer` instead

- reads the smallest MIP level of the part that is still at least ``long_edge`` on its long edge, when the
  file has MIP levels (a tiled, MIP-mapped EXR or TIFF: OpenImageIO reads that level alone);
- reads it a band of scanlines at a time (``read_scanlines``; a row of tiles, ``read_tiles``), keeps only the
  layer's channels and averages each band down by a whole factor (a box filter) before the next is read:
  only one band of the full resolution is ever held;
- looks at the job's cancel flag between bands (:func:`relight_server.jobs.cancel_point`).

What is left over the long edge (less than twice it) is resized by the caller with OpenImageIO's filter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from relight.errors import InputError, UnsupportedInput, UsageError

#: Full-resolution rows read at once (rounded to a whole number of the box's rows).
BAND_ROWS = 64


@dataclass
class Layer:
    rgb: np.ndarray  # (h, w, 3) float32, reduced
    spec: object  # the part's full-resolution spec (level 0)
    level: int  # the MIP level read
    factor: int  # the box filter's side on that level


def _level(inp, part: int, long_edge: int) -> tuple[int, object]:
    """The smallest MIP level of ``part`` whose long edge is still at least ``long_edge``, and its spec."""
    level, spec = 0, inp.spec()
    while inp.seek_subimage(part, level + 1):
        candidate = inp.spec()
        if max(candidate.width, candidate.height) < long_edge:
            break
        level, spec = level + 1, candidate
    if not inp.seek_subimage(part, level):
        raise UnsupportedInput(f"part {part}, MIP level {level} could not be read")
    return level, spec


def _box(band: np.ndarray, factor: int) -> np.ndarray:
    """``band`` (rows, W, C) averaged over ``factor`` x ``factor`` boxes (the last ones partial)."""
    if factor == 1:
        return band
    rows, cols = band.shape[:2]
    sums = np.add.reduceat(np.add.reduceat(band, np.arange(0, cols, factor), axis=1), np.arange(0, rows, factor), 0)
    counts_r = np.diff(np.append(np.arange(0, rows, factor), rows))
    counts_c = np.diff(np.append(np.arange(0, cols, factor), cols))
    return (sums / (counts_r[:, None, None] * counts_c[None, :, None])).astype(np.float32)


def read_layer(path: str, part: int, channels_of, long_edge: int, check=None) -> Layer:
    """The channels ``channels_of(spec)`` (three indices) of ``part``, reduced towards ``long_edge`` pixels
    on the long edge; ``check()`` between bands (it raises to stop). Typed errors only."""
    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(path)
    if inp is None:
        raise InputError(f"{path}: cannot read the image: {oiio.geterror() or 'unknown error'}")
    try:
        if not inp.seek_subimage(part, 0):
            parts = 0
            while inp.seek_subimage(parts, 0):
                parts += 1
            raise UsageError(f"part {part}: the file has {parts} part(s), 0 to {parts - 1}")
        full = inp.spec()
        idx = list(channels_of(full))
        level, spec = _level(inp, part, long_edge)
        factor = max(1, max(spec.width, spec.height) // long_edge)
        unit = math.lcm(factor, spec.tile_height or 1)  # whole boxes, and whole tiles of a tiled file
        step = unit * max(1, BAND_ROWS // unit)
        bands = []
        for y in range(spec.y, spec.y + spec.height, step):
            if check is not None:
                check()
            end = min(y + step, spec.y + spec.height)
            if spec.tile_width:
                x, z = spec.x, spec.z
                pixels = inp.read_tiles(
                    part, level, x, x + spec.width, y, end, z, z + max(1, spec.depth), 0, spec.nchannels, oiio.FLOAT
                )
            else:
                pixels = inp.read_scanlines(part, level, y, end, spec.z, 0, spec.nchannels, oiio.FLOAT)
            if pixels is None:
                raise InputError(f"{path}: cannot decode rows {y}-{end}: {inp.geterror() or oiio.geterror()}")
            band = np.asarray(pixels, dtype=np.float32).reshape(end - y, spec.width, spec.nchannels)[..., idx]
            bands.append(_box(np.ascontiguousarray(band), factor))
        return Layer(np.ascontiguousarray(np.concatenate(bands), dtype=np.float32), full, level, factor)
    finally:
        inp.close()
