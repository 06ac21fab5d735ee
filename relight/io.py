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
"""

from __future__ import annotations

import os
import secrets
import stat
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import OpenImageIO as oiio

__all__ = [
    "Image",
    "ImageError",
    "Part",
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
_INT32_TYPES = ("uint", "int")  # OIIO's names for UINT32 and INT32
_EXACT_INT_LIMIT = 2**24  # largest integer a float32 round trip keeps exact

# CIE xy of the red, green, blue primaries and the white point, as in EXR `chromaticities`.
_D65 = (0.3127, 0.3290)
_ACES_WHITE = (0.32168, 0.33767)
_CHROMATICITIES = {
    "lin_rec709": (0.64, 0.33, 0.30, 0.60, 0.15, 0.06, *_D65),
    "ACES2065-1": (0.7347, 0.2653, 0.0, 1.0, 0.0001, -0.077, *_ACES_WHITE),
    "ACEScg": (0.713, 0.293, 0.165, 0.830, 0.128, 0.044, *_ACES_WHITE),
    "lin_rec2020": (0.708, 0.292, 0.170, 0.797, 0.131, 0.046, *_D65),
    "lin_p3d65": (0.680, 0.320, 0.265, 0.690, 0.150, 0.060, *_D65),
}
_CHROMATICITY_TOLERANCE = 1e-3


class ImageError(ValueError):
    """A file that cannot be read or written; the message is one line naming the file."""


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


def _channel_formats(spec: oiio.ImageSpec) -> tuple[str, ...]:
    if spec.channelformats:
        return tuple(str(t) for t in spec.channelformats)
    return (str(spec.format),) * spec.nchannels


def _oiio_error(source) -> str:
    """OpenImageIO's last error, as one line."""
    message = source.geterror() if source is not None else oiio.geterror()
    return " ".join(message.split()) or "unknown OpenImageIO error"


def colour_channel_groups(spec: oiio.ImageSpec) -> list[tuple[str, list[int]]]:
    """Find the channel triples that hold colour.

    A triple is ``R``, ``G``, ``B`` or ``<layer>.R``, ``<layer>.G``, ``<layer>.B``
    (OpenEXR's naming; lower-case ``r``/``g``/``b`` are accepted too, one case per
    triple). 32-bit integer channels are IDs, never colour. Every other channel
    (A, Z, N.x, P, motion, cryptomatte, ...) is data.

    Parameters
    ----------
    spec : OpenImageIO.ImageSpec

    Returns
    -------
    list of (str, list of int)
        The layer prefix (``""`` or ``"diffuse."``) and the indices of its R, G and
        B channels, in the order the layers first appear.

    Examples
    --------
    >>> spec = oiio.ImageSpec(4, 4, 7, "half")
    >>> spec.channelnames = ("R", "G", "B", "A", "diffuse.B", "diffuse.G", "diffuse.R")
    >>> colour_channel_groups(spec)
    [('', [0, 1, 2]), ('diffuse.', [6, 5, 4])]
    """
    formats = _channel_formats(spec)
    index = {name: i for i, name in enumerate(spec.channelnames) if formats[i] not in _INT32_TYPES}
    groups, seen = [], set()
    for name in spec.channelnames:
        prefix, _, last = name.rpartition(".")
        prefix = prefix + "." if prefix else ""
        for rgb in ("RGB", "rgb"):
            if last in rgb and (prefix, rgb) not in seen:
                names = [prefix + c for c in rgb]
                if all(n in index for n in names):
                    seen.add((prefix, rgb))
                    groups.append((prefix, [index[n] for n in names]))
    return groups


def detected_space(spec: oiio.ImageSpec, file_format: str | None = None) -> tuple[str | None, str]:
    """Say which colour space the file's metadata declares, and why.

    Looks at ``colorInteropID``, then ``oiio:ColorSpace``, then the EXR
    ``chromaticities`` (matched to Rec.709, AP0, AP1, Rec.2020 or P3-D65 within
    1e-3). Names from the first two are returned as written: OCIO's studio config
    knows the interop IDs as aliases. Chromaticities map to the studio config's
    names.

    Parameters
    ----------
    spec : OpenImageIO.ImageSpec
    file_format : str, optional
        OpenImageIO's format name. For ``"openexr"`` with no colour metadata at all,
        OpenEXR's documented default (Rec.709 primaries, D65) is returned.

    Returns
    -------
    (str or None, str)
        The space's name, or None when nothing says; and a one-line reason.

    Examples
    --------
    >>> spec = oiio.ImageSpec(1, 1, 3, "half")
    >>> ap1 = (0.713, 0.293, 0.165, 0.83, 0.128, 0.044, 0.32168, 0.33767)
    >>> spec.attribute("chromaticities", oiio.TypeDesc("float[8]"), ap1)
    >>> detected_space(spec)
    ('ACEScg', 'EXR chromaticities match ACEScg within 0.001')
    """
    interop = spec.getattribute("colorInteropID")
    if interop:
        return str(interop), f"colorInteropID attribute {interop!r}"
    named = spec.getattribute("oiio:ColorSpace")
    if named:
        return str(named), f"oiio:ColorSpace attribute {named!r}"
    chroma = spec.getattribute("chromaticities")
    if chroma is not None:
        chroma = np.asarray(chroma, dtype=np.float64)
        for name, ref in _CHROMATICITIES.items():
            if chroma.shape == (8,) and np.max(np.abs(chroma - ref)) <= _CHROMATICITY_TOLERANCE:
                return name, f"EXR chromaticities match {name} within {_CHROMATICITY_TOLERANCE:g}"
        values = ", ".join(f"{v:g}" for v in chroma.ravel())
        return None, f"EXR chromaticities ({values}) match no known space"
    if file_format == "openexr":
        return "lin_rec709", "no colour metadata; OpenEXR's default chromaticities are Rec.709 primaries, D65"
    return None, "no colorInteropID, oiio:ColorSpace or chromaticities in the file"


def _read_part(inp: oiio.ImageInput, path: Path, subimage: int, miplevel: int) -> Part:
    spec = oiio.ImageSpec(inp.spec())  # a copy: the input's spec dies with it
    if spec.deep:
        raise ImageError(f"{path}: deep images are not supported (subimage {subimage})")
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
            if native is None or np.abs(native.astype(np.int64)).max(initial=0) > _EXACT_INT_LIMIT:
                raise ImageError(
                    f"{path}: 32-bit integer channel {spec.channelnames[i]!r} holds values above 2**24 "
                    "next to float channels; OpenImageIO cannot write it back exactly"
                )
    return Part(spec, pixels.reshape(spec.height, spec.width, n), subimage, miplevel)


def _open(path: Path) -> oiio.ImageInput:
    """An open ImageInput, or an ImageError that names the file."""
    if not path.is_file():
        raise ImageError(f"{path}: no such file")
    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        raise ImageError(f"{path}: not an image OpenImageIO can read ({_oiio_error(None)})")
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
        Missing file, not an image, truncated or corrupt data, deep data, no
        colour channels.
    """
    path = Path(path)
    inp = _open(path)
    try:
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
    if require_colour and not any(colour_channel_groups(p.spec) for p in image.parts):
        names = ", ".join(image.parts[0].channel_names) if image.parts else "none"
        raise ImageError(f"{path}: no colour channels (R, G, B or layer.R/G/B) to work on; channels: {names}")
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


def _check_pixels(part: Part, path: Path) -> np.ndarray:
    spec = part.spec
    shape = (spec.height, spec.width, spec.nchannels)
    if part.pixels.shape != shape:
        raise ImageError(f"{path}: pixels of shape {part.pixels.shape} do not match the spec's {shape}")
    return np.ascontiguousarray(part.pixels)


def _write_file(tmp: Path, path: Path, image: Image, specs: list) -> None:
    """Write all parts to ``tmp`` with the writer for ``path``'s type."""
    out = oiio.ImageOutput.create(str(path))
    try:
        # A multi-part EXR needs every part's header up front; then each part is appended.
        firsts = tuple(spec for part, spec in zip(image.parts, specs, strict=True) if part.miplevel == 0)
        if not (out.open(str(tmp), firsts) if len(firsts) > 1 else out.open(str(tmp), firsts[0], "Create")):
            raise ImageError(f"{path}: cannot create: {_oiio_error(out)}")
        for k, (part, spec) in enumerate(zip(image.parts, specs, strict=True)):
            mode = "AppendMIPLevel" if part.miplevel else "AppendSubimage"
            if k and not out.open(str(tmp), spec, mode):
                raise ImageError(f"{path}: cannot open subimage {part.subimage} for writing: {_oiio_error(out)}")
            if not out.write_image(_check_pixels(part, path)):
                raise ImageError(f"{path}: cannot write subimage {part.subimage}: {_oiio_error(out)}")
        if not out.close():
            raise ImageError(f"{path}: cannot finish the file: {_oiio_error(out)}")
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
        raise FileExistsError(f"{path}: already exists; pass overwrite=True (--overwrite) to replace it") from None
    except OSError:  # no hard links on this file system: check, then rename
        if path.exists():
            raise FileExistsError(f"{path}: already exists; pass overwrite=True (--overwrite) to replace it") from None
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
    FileExistsError
        ``path`` exists and ``overwrite`` is False.
    ImageError
        The format cannot hold the image, or writing failed.
    """
    path = Path(path)
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path}: already exists; pass overwrite=True (--overwrite) to replace it")
    if not image.parts:
        raise ImageError(f"{path}: nothing to write (no parts)")
    probe = oiio.ImageOutput.create(str(path))
    if probe is None:
        raise ImageError(f"{path}: no OpenImageIO writer for this file type ({_oiio_error(None)})")
    kind = probe.format_name()
    subimages = {p.subimage for p in image.parts}
    if len(subimages) > 1 and not probe.supports("multiimage"):
        raise ImageError(f"{path}: {kind} files hold one image; this one has several parts")
    if any(p.miplevel for p in image.parts) and not probe.supports("mipmap"):
        raise ImageError(f"{path}: {kind} files hold no MIP levels; this image has them")
    if len(subimages) > 1 and len({p.spec.tile_width > 0 for p in image.parts}) > 1:
        # OIIO 3.2 fails on (scanline first) or crashes writing (tiled first) such a file.
        raise ImageError(f"{path}: OpenImageIO cannot write a multi-part file mixing tiled and scanline parts")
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
        write(tmp)
        if path.exists():  # keep the replaced file's permissions
            os.chmod(tmp, stat.S_IMODE(path.stat().st_mode))
        _fsync(tmp)
        if overwrite:
            os.replace(tmp, path)
        else:
            _link_new(tmp, path)
        try:
            _fsync(path.parent, directory=True)
        except OSError:  # some file systems cannot sync a folder; the data itself is synced
            pass
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


# --- streaming: one scanline part, band by band ----------------------------------------------------


def read_header(path: str | os.PathLike) -> tuple[str, list]:
    """The format name and the spec of every subimage and MIP level, without reading pixels."""
    inp = _open(Path(path))
    try:
        specs, subimage = [], 0
        while inp.seek_subimage(subimage, 0):
            miplevel = 0
            while inp.seek_subimage(subimage, miplevel):
                specs.append(oiio.ImageSpec(inp.spec()))
                miplevel += 1
            subimage += 1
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
    """
    src, path = Path(src), Path(dst)
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path}: already exists; pass overwrite=True (--overwrite) to replace it")
    inp = _open(src)
    try:
        spec = oiio.ImageSpec(inp.spec())
        out_spec = _output_spec(Part(spec, None), color_interop_id, attributes)

        def write(tmp: Path) -> None:
            out = oiio.ImageOutput.create(str(path))
            try:
                if not out.open(str(tmp), out_spec, "Create"):
                    raise ImageError(f"{path}: cannot create: {_oiio_error(out)}")
                for y in range(spec.y, spec.y + spec.height, rows):
                    end = min(y + rows, spec.y + spec.height)
                    band = inp.read_scanlines(0, 0, y, end, 0, 0, spec.nchannels, "float")
                    if band is None:
                        raise ImageError(f"{src}: cannot read scanlines {y}-{end}: {_oiio_error(inp)}")
                    band = band.reshape(end - y, spec.width, spec.nchannels)
                    band_fn(band)
                    if not out.write_scanlines(y, end, 0, band):
                        raise ImageError(f"{path}: cannot write scanlines {y}-{end}: {_oiio_error(out)}")
                if not out.close():
                    raise ImageError(f"{path}: cannot finish the file: {_oiio_error(out)}")
            finally:
                out.close()

        _commit(path, overwrite, write)
    finally:
        inp.close()
