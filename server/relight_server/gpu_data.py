"""What the page's WebGL2 renderer is sent: half-float grids in one small binary format, and the jobs that make them.

The format (little-endian; ``static/gpu.js`` reads it): a 48-byte header, then the values row by row,
channels interleaved, bottom row last (as an image: the first row is the top)::

    b"RLGD"  u16 version (1)  u16 bytes per value (2: IEEE half, 4: float)
    u32 width  u32 height  u32 depth (1 for an image)  u32 channels
    6 × f32 parameters (a view LUT: its shaper's lowest and highest stop, then 0)

- :func:`proxy_job`: a stored image's layer fitted into the page's panel (width × height device pixels),
  in scene-linear Rec.709 (what the page's exposure and display work in), half floats; relit on the
  server first when a relight is given (the per-pixel methods, whose relight is no matrix);
- :func:`view_lut_job`: one of the config's views baked to a 3D LUT on a log2 shaper of scene-linear
  Rec.709, with the LUT's error against OCIO measured on samples off the grid.

Half floats are what the page keeps: 3 channels × 2 bytes a pixel (a 640×400 panel is 1.5 MB), read
straight into an RGB16F texture.
"""

from __future__ import annotations

import struct

import numpy as np

from relight.errors import UnsupportedInput
from relight.request import RelightRequest

from . import jobs, preview_jobs

MAGIC = b"RLGD"
HEADER = struct.Struct("<4sHHIIII6f")  # 48 bytes
HALF_MAX = 65504.0
#: The view LUT's shaper: x -> (log2(x + 2^LO) - LO) / (HI - LO), scene-linear 0 to about 2^HI.
LUT_LO, LUT_HI = -12.0, 10.0
LUT_SIZES = (17, 33, 65)


def encode(values: np.ndarray, params=(), *, half: bool = True) -> bytes:
    """An (H, W, C) image or a (D, H, W, C) grid as the format's bytes."""
    v = np.asarray(values)
    if v.ndim == 3:
        v = v[None]
    depth, height, width, channels = v.shape
    v = np.nan_to_num(v.astype(np.float32), nan=0.0, posinf=HALF_MAX, neginf=-HALF_MAX)
    data = np.clip(v, -HALF_MAX, HALF_MAX).astype("<f2") if half else v.astype("<f4")
    p = [float(x) for x in params][:6]
    head = HEADER.pack(MAGIC, 1, data.itemsize, width, height, depth, channels, *(p + [0.0] * (6 - len(p))))
    return head + np.ascontiguousarray(data).tobytes()


def decode(data: bytes) -> tuple[np.ndarray, tuple]:
    """The float32 (D, H, W, C) grid (D dropped when 1) and the parameters of the format's bytes."""
    magic, version, size, width, height, depth, channels, *params = HEADER.unpack_from(data)
    if magic != MAGIC or version != 1 or size not in (2, 4):
        raise ValueError(f"not relight grid data (magic {magic!r}, version {version}, {size} bytes a value)")
    dtype = "<f2" if size == 2 else "<f4"
    values = np.frombuffer(data, dtype, offset=HEADER.size).astype(np.float32)
    values = values.reshape(depth, height, width, channels)
    return (values[0] if depth == 1 else values), tuple(params)


def _fitted_edge(src: str, part: int, width: int, height: int) -> int:
    """The long edge of the part fitted into width × height (never enlarged), from its header."""
    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(src)
    if inp is None:  # the header check that follows names what is wrong with the file
        return max(width, height)
    try:
        spec = inp.spec_dimensions(part)
    finally:
        inp.close()
    w, h = max(1, spec.width), max(1, spec.height)
    return max(1, round(max(w, h) * min(1.0, width / w, height / h)))


@jobs._typed
def proxy_job(
    src: str,
    expected_format: str,
    dst: str,
    part: int,
    layer: str,
    width: int,
    height: int,
    request: RelightRequest | None,
    input_space: str | None,
) -> dict:
    """The layer fitted into width × height, relit by ``request`` when given (on the server: the per-pixel
    methods), in scene-linear Rec.709, as half floats in the format above."""
    # decoded at reduced resolution (a MIP level, or bands averaged while read) to the long edge that fits
    edge = _fitted_edge(src, part, width, height)
    rgb, spec, format_name = preview_jobs._reduced(src, expected_format, part, layer, edge)
    space, reason = preview_jobs._space(spec, format_name, input_space)
    if request is not None:
        rgb = preview_jobs._relit(rgb, request, space, reason)
    linear = preview_jobs._to_display_linear(rgb, space, preview_jobs._config()).reshape(rgb.shape)
    with open(dst, "wb") as f:
        f.write(encode(linear))
    return {
        "width": rgb.shape[1],
        "height": rgb.shape[0],
        "source_width": spec.width,
        "source_height": spec.height,
        "colour_space": str(space),
    }


def shaper(x: np.ndarray) -> np.ndarray:
    """Scene-linear -> the LUT's coordinate in [0, 1] (negative values as 0)."""
    x = np.maximum(np.asarray(x, np.float64), 0.0)
    return np.clip((np.log2(x + 2.0**LUT_LO) - LUT_LO) / (LUT_HI - LUT_LO), 0.0, 1.0)


def _unshaped(s: np.ndarray) -> np.ndarray:
    return 2.0 ** (LUT_LO + s * (LUT_HI - LUT_LO)) - 2.0**LUT_LO


def _view(flat: np.ndarray, view: str) -> np.ndarray:
    """(N, 3) scene-linear Rec.709 through the config's ``view`` of its default display (OCIO, on the CPU)."""
    import PyOpenColorIO as ocio

    config = preview_jobs._config()
    display, names = preview_jobs.views()
    if view not in names:
        raise UnsupportedInput(f"view {view!r}: not a view of {display!r} ({', '.join(names)})")
    out = np.ascontiguousarray(flat, dtype=np.float32).copy()
    transform = ocio.DisplayViewTransform(src=preview_jobs.DISPLAY_LINEAR, display=display, view=view)
    preview_jobs._apply(config.getProcessor(transform), out)
    return np.clip(np.nan_to_num(out, nan=0.0), 0.0, 1.0)


def _trilinear(lut: np.ndarray, coords: np.ndarray) -> np.ndarray:
    """The (N, 3) values of an (n, n, n, 3) LUT indexed [b, g, r] at (N, 3) coordinates in [0, 1],
    interpolated as a GPU's LINEAR filter does between texel centres."""
    n = lut.shape[0]
    p = np.clip(coords, 0, 1) * (n - 1)
    i0 = np.minimum(np.floor(p).astype(int), n - 2)
    f = p - i0
    out = np.zeros((coords.shape[0], 3))
    for corner in range(8):
        d = np.array([(corner >> k) & 1 for k in range(3)])
        idx = i0 + d
        w = np.prod(np.where(d, f, 1 - f), axis=1)
        out += w[:, None] * lut[idx[:, 2], idx[:, 1], idx[:, 0]]
    return out


@jobs._typed
def view_lut_job(dst: str, view: str, size: int) -> dict:
    """``view`` baked to a size³ LUT on the shaper (red fastest, as a WebGL 3D texture), as half floats;
    its error against OCIO on 20000 samples between the grid's points, in display code values of 255."""
    s = np.linspace(0.0, 1.0, size)
    b, g, r = np.meshgrid(s, s, s, indexing="ij")
    grid = _unshaped(np.stack([r, g, b], axis=-1).reshape(-1, 3))
    lut = _view(grid, view).reshape(size, size, size, 3)
    with open(dst, "wb") as f:
        f.write(encode(lut, (LUT_LO, LUT_HI)))
    rng = np.random.default_rng(0)  # the same samples every time: the error shown is reproducible
    samples = _unshaped(rng.random((20000, 3)))
    stored = lut.astype(np.float16).astype(np.float64)
    err = np.abs(_trilinear(stored, shaper(samples)) - _view(samples, view)) * 255.0
    return {"max": float(err.max()), "p99": float(np.percentile(err.max(axis=1), 99)), "size": size}
