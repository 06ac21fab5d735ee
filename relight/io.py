"""Image files through OpenImageIO, without loss.

Every subimage (EXR part) and MIP level of a file is read into memory as a
float array plus its :class:`OpenImageIO.ImageSpec`; writing puts back the same
channels, per-channel pixel types, windows, tiling, compression and metadata.
Only colour channels (see :func:`colour_channel_groups`) are meant to change;
every other channel is written back bit for bit.

Why the pixels are float and still lossless: half and float values are exact in
float32, and 8/16-bit integers survive OpenImageIO's normalisation to [0, 1] and
back. OpenImageIO converts through float32 when it writes a 32-bit integer
channel next to float channels (even ``oiiotool`` does), so such a channel is
exact only up to 2**24; a larger value is refused when the file is read rather
than silently changed. A part whose channels are all 32-bit integers keeps its
native integer array.

Known loss: OpenImageIO's EXR writer cannot write a ``preview`` (thumbnail)
image, so one in the input is dropped (its ``thumbnail_*`` attributes with it).

Writes are atomic: a temporary file in the target folder, fsync, then a rename.

Errors are typed (:mod:`relight.errors`) and name the file: :class:`ImageError` (the same class as
:class:`~relight.errors.InputError`) for a file that cannot be read, :class:`~relight.errors.UnsupportedInput`
for one that can but is not relit (deep data, no colour channels), :class:`~relight.errors.WriteError`
for a failed write (with the system's reason, e.g. "No space left on device") and
:class:`~relight.errors.OutputExists` for an output that is there already. OpenImageIO's messages and
the text a damaged file holds go through :func:`relight.errors.safe_text`: no function here raises a
``UnicodeDecodeError`` (OpenImageIO's Python binding decodes its strings as strict UTF-8).
"""

from __future__ import annotations

import contextlib
import os
import secrets
import stat
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import OpenImageIO as oiio

from .errors import InputError, OutputExists, RelightError, UnsupportedInput, WriteError, safe_text
from .metadata import INT32_TYPES as _INT32_TYPES
from .metadata import channel_formats as _channel_formats
from .metadata import colour_channel_groups, detected_space

__all__ = [
    "Image",
    "ImageError",
    "InputError",
    "OutputExists",
    "Part",
    "UnsupportedInput",
    "WriteError",
    "colour_channel_groups",
    "detected_space",
    "read_header",
    "read_image",
    "stream_image",
    "streamable",
    "write_image",
]

# Attributes that describe the colour space; stale once the colours are changed.
_COLOUR_ATTRIBUTES = ("colorInteropID", "chromaticities", "oiio:ColorSpace")
_EXACT_INT_LIMIT = 2**24  # largest integer a float32 round trip keeps exact

ImageError = InputError  # the name relight.io has always had for an unreadable file
# Text attributes relight reads from a header; bytes in them that are not UTF-8 make the file unreadable.
_TEXT_ATTRIBUTES = ("colorInteropID", "oiio:ColorSpace")


@dataclass
class Part:
    """One subimage (EXR part) at one MIP level.

    Attributes
    ----------
    spec : OpenImageIO.ImageSpec
        The spec as read: channel names, data and display windows, tile size,
        per-channel formats and every attribute.
    pixels : numpy.ndarray
        (height, width, channels) over the data window. float32 (float64 if a
        channel is double); 8/16-bit integers are normalised to [0, 1]. A part made
        only of 32-bit integer channels keeps its native integer dtype.
    subimage, miplevel : int
        Where the part was in the file.
    """

    spec: oiio.ImageSpec
    pixels: np.ndarray
    subimage: int = 0
    miplevel: int = 0

    @property
    def channel_names(self) -> tuple[str, ...]:
        """Channel names, in file order."""
        return tuple(self.spec.channelnames)

    @property
    def formats(self) -> tuple[str, ...]:
        """Each channel's original pixel type, e.g. ``("half", "half", "half", "float")``."""
        return _channel_formats(self.spec)


@dataclass
class Image:
    """Every part of one image file, in file order.

    Attributes
    ----------
    path : pathlib.Path
        The file it was read from.
    format_name : str
        OpenImageIO's name for the file format ("openexr", "png", "hdr", ...).
    parts : list of Part
    """

    path: Path
    format_name: str
    parts: list[Part] = field(default_factory=list)


def _oiio_error(source=None) -> str:
    """OpenImageIO's last error (of ``source``, else the global one), as one printable line."""
    try:
        message = source.geterror() if source is not None else oiio.geterror()
    except UnicodeDecodeError as exc:  # the binding decodes strictly; the bytes are in the exception
        message = exc.object
    except Exception as exc:  # never let the error report itself fail
        message = f"(OpenImageIO's message cannot be read: {type(exc).__name__})"
    return safe_text(message, limit=500) or "unknown OpenImageIO error"


@contextlib.contextmanager
def _decoding(path):
    """Turn a ``UnicodeDecodeError`` of the binding (a channel name, a text attribute of a damaged file)
    into an :class:`InputError` that names the file."""
    try:
        yield
    except UnicodeDecodeError as exc:
        sample = safe_text(exc.object[max(0, exc.start - 20) : exc.end + 20], limit=80)
        raise InputError(f"{path}: damaged header: text that is not UTF-8 ({sample!r})") from None


def _checked_spec(spec: oiio.ImageSpec, path) -> oiio.ImageSpec:
    """``spec``, once the text relight reads from it (channel names, colour attributes) decodes."""
    with _decoding(path):
        spec.channelnames  # noqa: B018  (decoded by the binding: a damaged name fails here)
        for name in _TEXT_ATTRIBUTES:
            spec.getattribute(name)
    return spec


def _read_part(inp: oiio.ImageInput, path: Path, subimage: int, miplevel: int) -> Part:
    spec = _checked_spec(oiio.ImageSpec(inp.spec()), path)  # a copy: the input's spec dies with it
    if spec.deep:
        raise UnsupportedInput(f"{path}: deep images are not supported (subimage {subimage})")
    formats = _channel_formats(spec)
    n = spec.nchannels
    ints = [i for i, f in enumerate(formats) if f in _INT32_TYPES]
    if len(ints) == n:
        read_as = formats[0] if len(set(formats)) == 1 else "double"
    else:
        read_as = "double" if "double" in formats else "float"
    pixels = inp.read_image(subimage, miplevel, 0, n, read_as)
    if pixels is None:
        raise ImageError(f"{path}: cannot read pixels of subimage {subimage}: {_oiio_error(inp)}")
    if len(ints) != n:
        for i in ints:  # see the module docstring: exact only up to 2**24 beside float channels
            native = inp.read_image(subimage, miplevel, i, i + 1, formats[i])
            if native is None:
                raise ImageError(f"{path}: cannot read channel {spec.channelnames[i]!r}: {_oiio_error(inp)}")
            if np.abs(native.astype(np.int64)).max(initial=0) > _EXACT_INT_LIMIT:
                raise UnsupportedInput(
                    f"{path}: 32-bit integer channel {spec.channelnames[i]!r} holds values above 2**24 "
                    "next to float channels; OpenImageIO cannot write it back exactly"
                )
    return Part(spec, pixels.reshape(spec.height, spec.width, n), subimage, miplevel)


def _open(path: Path) -> oiio.ImageInput:
    """An open ImageInput, or an ImageError that names the file."""
    if not path.is_file():
        raise ImageError(f"{path}: no such file")
    with _decoding(path):
        inp = oiio.ImageInput.open(str(path))
    if inp is None:
        raise ImageError(f"{path}: not an image OpenImageIO can read ({_oiio_error()})")
    return inp


def read_image(path: str | os.PathLike, *, require_colour: bool = True) -> Image:
    """Read every subimage and MIP level of an image file.

    Parameters
    ----------
    path : path-like
    require_colour : bool
        Refuse a file in which no part has an R, G, B triple.

    Returns
    -------
    Image

    Raises
    ------
    ImageError
        Missing file, not an image, truncated or corrupt data.
    UnsupportedInput
        Deep data, no colour channels, 32-bit integers OpenImageIO cannot write back.
    """
    path = Path(path)
    inp = _open(path)
    try:
        with _decoding(path):
            image = Image(path, inp.format_name())
            subimage = 0
            while inp.seek_subimage(subimage, 0):
                miplevel = 0
                while inp.seek_subimage(subimage, miplevel):
                    image.parts.append(_read_part(inp, path, subimage, miplevel))
                    miplevel += 1
                subimage += 1
    finally:
        inp.close()
    if not image.parts:
        raise ImageError(f"{path}: no image in the file ({_oiio_error(inp)})")
    if require_colour and not any(colour_channel_groups(p.spec) for p in image.parts):
        names = ", ".join(safe_text(n) for n in image.parts[0].channel_names)
        raise UnsupportedInput(f"{path}: no colour channels (R, G, B or layer.R/G/B) to work on; channels: {names}")
    return image


def _output_spec(part: Part, color_interop_id: str | None, attributes: dict | None) -> oiio.ImageSpec:
    spec = oiio.ImageSpec(part.spec)
    if color_interop_id is not None:
        # ASWF Color Interop recommendation for OpenEXR: the colours changed, so the old
        # declarations are stale; colorInteropID is the one that says the new space.
        for name in _COLOUR_ATTRIBUTES:
            spec.erase_attribute(name)
        spec.attribute("colorInteropID", color_interop_id)
        # Non-EXR writers (PNG sRGB chunk, ...) read the space from here; the EXR writer
        # writes it as colorInteropID, the same value.
        spec.attribute("oiio:ColorSpace", color_interop_id)
    for name, value in (attributes or {}).items():
        spec.attribute(name, value)
    return spec


def _exists(path: Path) -> OutputExists:
    return OutputExists(f"{path}: already exists; pass overwrite=True (--overwrite) to replace it")


def _writer(path: Path) -> oiio.ImageOutput:
    """OpenImageIO's writer for ``path``'s file type, or a :class:`WriteError`."""
    out = oiio.ImageOutput.create(str(path))
    if out is None:
        raise WriteError(f"{path}: no OpenImageIO writer for this file type ({_oiio_error()})")
    return out


def _check_pixels(part: Part, path: Path) -> np.ndarray:
    spec = part.spec
    shape = (spec.height, spec.width, spec.nchannels)
    if part.pixels.shape != shape:
        raise WriteError(f"{path}: pixels of shape {part.pixels.shape} do not match the spec's {shape}")
    return np.ascontiguousarray(part.pixels)


def _write_file(tmp: Path, path: Path, image: Image, specs: list) -> None:
    """Write all parts to ``tmp`` with the writer for ``path``'s type."""
    out = _writer(path)
    try:
        # A multi-part EXR needs every part's header up front; then each part is appended.
        firsts = tuple(spec for part, spec in zip(image.parts, specs, strict=True) if part.miplevel == 0)
        if not (out.open(str(tmp), firsts) if len(firsts) > 1 else out.open(str(tmp), firsts[0], "Create")):
            raise WriteError(f"{path}: cannot create: {_oiio_error(out)}")
        for k, (part, spec) in enumerate(zip(image.parts, specs, strict=True)):
            mode = "AppendMIPLevel" if part.miplevel else "AppendSubimage"
            if k and not out.open(str(tmp), spec, mode):
                raise WriteError(f"{path}: cannot open subimage {part.subimage} for writing: {_oiio_error(out)}")
            if not out.write_image(_check_pixels(part, path)):
                raise WriteError(f"{path}: cannot write subimage {part.subimage}: {_oiio_error(out)}")
        if not out.close():
            raise WriteError(f"{path}: cannot finish the file: {_oiio_error(out)}")
    finally:
        out.close()
        # OIIO's EXR writer finishes a MIP-mapped file only when the writer is destroyed,
        # not at close(): drop it now, before the file is synced and renamed.
        del out


def _fsync(path: Path, *, directory: bool = False) -> None:
    fd = os.open(path, os.O_RDONLY | (getattr(os, "O_DIRECTORY", 0) if directory else 0))
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _link_new(tmp: Path, path: Path) -> None:
    """Rename ``tmp`` to ``path`` unless ``path`` exists, even if it appeared meanwhile."""
    try:
        os.link(tmp, path)  # atomic, and refuses an existing path
    except FileExistsError:
        raise _exists(path) from None
    except OSError:  # no hard links on this file system: check, then rename
        if path.exists():
            raise _exists(path) from None
        os.replace(tmp, path)
    else:
        tmp.unlink()


def write_image(
    path: str | os.PathLike,
    image: Image,
    *,
    overwrite: bool = False,
    color_interop_id: str | None = None,
    attributes: dict | None = None,
) -> None:
    """Write every part of ``image`` to ``path``, atomically.

    The file gets the parts' channel names and order, per-channel pixel types,
    windows, tiling, compression and metadata. It is written to a temporary file
    in the target folder, synced, then renamed over ``path``: ``path`` (which may
    be the file ``image`` was read from) is untouched until the new file is
    complete, and an error leaves neither a partial file nor the temporary one.

    Parameters
    ----------
    path : path-like
        The format follows the extension.
    image : Image
    overwrite : bool
        Replace an existing file; otherwise an existing ``path`` is refused.
    color_interop_id : str, optional
        The colour space of the new pixels (e.g. ``"lin_ap1_scene"``). When given,
        ``colorInteropID``, ``chromaticities`` and ``oiio:ColorSpace`` are removed
        and ``colorInteropID`` is written with this value. When None, the colour
        metadata is copied as it was.
    attributes : dict, optional
        Extra attributes for every part, e.g. ``{"relight:method": "bilinear"}``.

    Raises
    ------
    OutputExists
        ``path`` exists and ``overwrite`` is False.
    WriteError
        No writer for the type, the format cannot hold the image, or writing failed (the message
        names ``path`` and says why, e.g. "No space left on device").
    """
    path = Path(path)
    if path.exists() and not overwrite:
        raise _exists(path)
    if not image.parts:
        raise WriteError(f"{path}: nothing to write (no parts)")
    probe = _writer(path)
    kind = probe.format_name()
    subimages = {p.subimage for p in image.parts}
    if len(subimages) > 1 and not probe.supports("multiimage"):
        raise WriteError(f"{path}: {kind} files hold one image; this one has several parts")
    if any(p.miplevel for p in image.parts) and not probe.supports("mipmap"):
        raise WriteError(f"{path}: {kind} files hold no MIP levels; this image has them")
    if len(subimages) > 1 and len({p.spec.tile_width > 0 for p in image.parts}) > 1:
        # OIIO 3.2 fails on (scanline first) or crashes writing (tiled first) such a file.
        raise WriteError(f"{path}: OpenImageIO cannot write a multi-part file mixing tiled and scanline parts")
    specs = [_output_spec(p, color_interop_id, attributes) for p in image.parts]
    mipmapped = {p.subimage for p in image.parts if p.miplevel}
    for part, spec in zip(image.parts, specs, strict=True):
        if part.subimage in mipmapped and not spec.getattribute("textureformat"):
            spec.attribute("textureformat", "Plain Texture")  # OIIO's EXR writer adds MIP levels only then
    _commit(path, overwrite, lambda tmp: _write_file(tmp, path, image, specs))


def _commit(path: Path, overwrite: bool, write) -> None:
    """Call ``write(tmp)`` for a temporary file beside ``path``, sync it, then rename it to ``path``.

    Same folder, so the rename is atomic; same extension, for tools that look at it. Any error, the
    caller's included, removes the temporary file and leaves ``path`` as it was.
    """
    tmp = path.with_name(f".{path.stem}.{secrets.token_hex(4)}.tmp{path.suffix}")
    try:
        _commit_steps(path, tmp, overwrite, write)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _commit_steps(path: Path, tmp: Path, overwrite: bool, write) -> None:
    try:
        write(tmp)
        if path.exists():  # keep the replaced file's permissions
            os.chmod(tmp, stat.S_IMODE(path.stat().st_mode))
        _fsync(tmp)
        if overwrite:
            os.replace(tmp, path)
        else:
            _link_new(tmp, path)
    except RelightError:
        raise
    except OSError as exc:  # no space left, no permission, a vanished folder: the system's reason
        raise WriteError(f"{path}: {exc.strerror or safe_text(exc)}") from exc
    try:
        _fsync(path.parent, directory=True)
    except OSError:  # some file systems cannot sync a folder; the data itself is synced
        pass


# --- streaming: one scanline part, band by band ----------------------------------------------------


def read_header(path: str | os.PathLike) -> tuple[str, list]:
    """The format name and the spec of every subimage and MIP level, without reading pixels.

    Raises :class:`ImageError` (naming the file) for a file that cannot be opened, or whose header holds
    channel names or colour attributes that are not text.
    """
    path = Path(path)
    inp = _open(path)
    try:
        with _decoding(path):
            specs, subimage = [], 0
            while inp.seek_subimage(subimage, 0):
                miplevel = 0
                while inp.seek_subimage(subimage, miplevel):
                    specs.append(_checked_spec(oiio.ImageSpec(inp.spec()), path))
                    miplevel += 1
                subimage += 1
            if not specs:
                raise ImageError(f"{path}: no image in the file ({_oiio_error(inp)})")
            return inp.format_name(), specs
    finally:
        inp.close()


def streamable(format_name: str, specs: list) -> bool:
    """Whether :func:`stream_image` can copy this file exactly: one scanline EXR part of half/float channels."""
    if format_name != "openexr" or len(specs) != 1:
        return False
    spec = specs[0]
    return not spec.deep and spec.tile_width == 0 and set(_channel_formats(spec)) <= {"half", "float"}


def stream_image(
    src: str | os.PathLike,
    dst: str | os.PathLike,
    band_fn,
    *,
    overwrite: bool = False,
    color_interop_id: str | None = None,
    attributes: dict | None = None,
    rows: int = 64,
) -> None:
    """Read ``src`` ``rows`` scanlines at a time, call ``band_fn(pixels)`` on each (rows, W, C) float32
    band to change it in place, and write it to ``dst`` with :func:`write_image`'s metadata rules and
    atomic commit. Only for :func:`streamable` files.

    Half and float survive float32 exactly, so untouched channels are copied bit for bit. Holding one
    band instead of the image, the file is decoded, relit and encoded in cache-sized pieces: 1.5x
    faster than reading the whole image, then writing it (benchmarks/bench_files.py).

    Raises what :func:`read_image` (for ``src``) and :func:`write_image` (for ``dst``) raise.
    """
    src, path = Path(src), Path(dst)
    if path.exists() and not overwrite:
        raise _exists(path)
    inp = _open(src)
    try:
        spec = _checked_spec(oiio.ImageSpec(inp.spec()), src)
        out_spec = _output_spec(Part(spec, None), color_interop_id, attributes)

        def write(tmp: Path) -> None:
            out = _writer(path)
            try:
                if not out.open(str(tmp), out_spec, "Create"):
                    raise WriteError(f"{path}: cannot create: {_oiio_error(out)}")
                for y in range(spec.y, spec.y + spec.height, rows):
                    end = min(y + rows, spec.y + spec.height)
                    band = inp.read_scanlines(0, 0, y, end, 0, 0, spec.nchannels, "float")
                    if band is None:
                        raise ImageError(f"{src}: cannot read scanlines {y}-{end}: {_oiio_error(inp)}")
                    band = band.reshape(end - y, spec.width, spec.nchannels)
                    band_fn(band)
                    if not out.write_scanlines(y, end, 0, band):
                        raise WriteError(f"{path}: cannot write scanlines {y}-{end}: {_oiio_error(out)}")
                if not out.close():
                    raise WriteError(f"{path}: cannot finish the file: {_oiio_error(out)}")
            finally:
                out.close()

        with _decoding(src):
            _commit(path, overwrite, write)
    finally:
        inp.close()
