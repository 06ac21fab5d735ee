"""A single-part scanline EXR relit band by band: never held whole, committed as :mod:`relight.files.io` writes.

:func:`stream_image` decodes a band of scanlines, lets the caller change it in place and encodes it while
the next band is decoded; the output gets :func:`relight.files.io.write_image`'s metadata rules and is written
through :func:`relight.files.commit.commit` (atomic, durable, bounded in time). :func:`streamable` says which
files it copies exactly: one scanline part of half and float channels (both exact in float32).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import OpenImageIO as oiio

from relight.errors import InputError, WriteError
from relight.files.commit import commit, exists_error
from relight.files.io import Part, _checked_spec, _decoding, _oiio_error, _open, _output_spec, _writer
from relight.files.metadata import channel_formats

__all__ = ["STREAM_ROWS", "stream_image", "streamable"]


def streamable(format_name: str, specs: list) -> bool:
    """Whether :func:`stream_image` can copy this file exactly: one scanline EXR part of half/float channels."""
    if format_name != "openexr" or len(specs) != 1:
        return False
    spec = specs[0]
    return not spec.deep and spec.tile_width == 0 and set(channel_formats(spec)) <= {"half", "float"}


STREAM_ROWS = 64  # scanlines per streamed band (benchmarks/bench_files.py --streaming compares 256)


def _band_rows(spec: oiio.ImageSpec) -> int:
    """Rows of one band: :data:`STREAM_ROWS`, rounded up to whole chunks of the file (16 rows for ZIP, 32
    for PIZ, 256 for DWAB: a chunk split between two bands would be decoded twice)."""
    chunk = max(1, spec.getattribute("oiio:RowsPerChunk") or 1)
    return -(-STREAM_ROWS // chunk) * chunk


def stream_image(
    src: str | os.PathLike,
    dst: str | os.PathLike,
    band_fn,
    *,
    overwrite: bool = False,
    color_interop_id: str | None = None,
    attributes: dict | None = None,
    rows: int | None = None,
    finish=None,
    pixel_type: str = "float",
    on_written=None,
) -> None:
    """Read ``src`` a band of scanlines at a time, call ``band_fn(pixels)`` on each (rows, W, C) float32
    band (``pixel_type="half"``: float16, for a file of half channels only) to change it in place, and
    write it to ``dst`` with :func:`write_image`'s metadata rules and atomic commit. Only for
    :func:`streamable` files.

    Half and float survive float32 exactly, so untouched channels are copied bit for bit. One band is
    decoded and relit while the one before is encoded and written (OpenImageIO lets go of the GIL), and
    only two bands are held, never the image. ``rows`` defaults to :func:`_band_rows`. ``finish()``, when
    given, is called once every band is written and before the file is committed: what it raises leaves
    nothing behind (the output policy's verdict on what the bands lost). ``on_written`` goes to
    :func:`relight.files.commit.commit`.

    Raises what :func:`read_image` (for ``src``) and :func:`write_image` (for ``dst``) raise.
    """
    src, path = Path(src), Path(dst)
    if os.path.lexists(path) and not overwrite:
        raise exists_error(path, src)
    inp = _open(src)
    try:
        spec = _checked_spec(oiio.ImageSpec(inp.spec()), src)
        out_spec = _output_spec(Part(spec, None), color_interop_id, attributes)
        step = rows or _band_rows(spec)

        def write(tmp: Path) -> None:
            out = _writer(path)
            try:
                if not out.open(str(tmp), out_spec, "Create"):
                    raise WriteError(f"{path}: cannot create: {_oiio_error(out)}")
                _stream_bands(inp, out, spec, step, band_fn, src, path, pixel_type)
                if not out.close():
                    raise WriteError(f"{path}: cannot finish the file: {_oiio_error(out)}")
            finally:
                out.close()
                del out  # OpenImageIO's EXR writer finishes the file when it is destroyed
            from relight.files.headers import finish as keep_header

            keep_header(tmp, src)  # the input's header where OpenImageIO's writer changed it; the preview
            if finish is not None:
                finish()

        with _decoding(src):
            commit(path, overwrite, write, expected=src.stat().st_size, on_written=on_written)
    except WriteError as exc:
        if getattr(exc, "writer_alive", False):  # a writer given up may still read: leave its input open
            inp = None
        raise
    finally:
        if inp is not None:
            inp.close()


def _stream_bands(inp, out, spec, rows: int, band_fn, src: Path, path: Path, pixel_type: str = "float") -> None:
    """Decode and relight band k + 1 here while a thread of its own encodes and writes band k."""
    from concurrent.futures import ThreadPoolExecutor

    def put(y: int, end: int, band: np.ndarray) -> None:
        if not out.write_scanlines(y, end, 0, band):
            raise WriteError(f"{path}: cannot write scanlines {y}-{end}: {_oiio_error(out)}")

    with ThreadPoolExecutor(1, thread_name_prefix="relight-encode") as encoder:
        pending = None
        for y in range(spec.y, spec.y + spec.height, rows):
            end = min(y + rows, spec.y + spec.height)
            band = inp.read_scanlines(0, 0, y, end, 0, 0, spec.nchannels, pixel_type)
            if band is None:
                why = _oiio_error(inp)
                raise InputError(f"{src}: damaged or truncated EXR: cannot read scanlines {y}-{end}: {why}")
            band = band.reshape(end - y, spec.width, spec.nchannels)
            band_fn(band)
            if pending is not None:
                pending.result()  # the write before: its error, and a bound of two bands in memory
            try:
                pending = encoder.submit(put, y, end, band)
            except RuntimeError:  # no thread to spare (a worker's address-space limit): write it here
                pending = put(y, end, band)
        if pending is not None:
            pending.result()
