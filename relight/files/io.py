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

Alpha is read as the file stores it: straight for PNG and unassociated TIFF (OpenImageIO would
premultiply it on reading), premultiplied for EXR; and written back so.

Writes are atomic (:mod:`relight.files.commit`: a temporary file in the target folder, fsync, then a rename; a
symbolic link is written through). OpenImageIO's messages name the output, never the hidden temporary
file. A single-part scanline EXR is relit band by band by :mod:`relight.files.stream`.

Errors are typed (:mod:`relight.errors`) and name the file: :class:`~relight.errors.InputError` for a file
that cannot be read, :class:`~relight.errors.UnsupportedInput`
for one that can but is not relit (deep data, no colour channels), :class:`~relight.errors.WriteError`
for a failed write (with the system's reason, e.g. "No space left on device") and
:class:`~relight.errors.OutputExists` for an output that is there already. OpenImageIO's messages and
the text a damaged file holds go through :func:`relight.errors.safe_text`: no function here raises a
``UnicodeDecodeError`` (OpenImageIO's Python binding decodes its strings as strict UTF-8).
"""

from __future__ import annotations

import contextlib
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import OpenImageIO as oiio

from relight.errors import InputError, OutputExists, UnsupportedInput, WriteError, safe_text
from relight.files.commit import commit, exists_error, file_size, hide_temporaries, same_file, through_links
from relight.files.metadata import INT32_TYPES as _INT32_TYPES
from relight.files.metadata import channel_formats as _channel_formats
from relight.files.metadata import colour_channel_groups, detected_space

__all__ = [
    "Image",
    "InputError",
    "OutputExists",
    "Part",
    "Subimage",
    "UnsupportedInput",
    "WriteError",
    "colour_channel_groups",
    "detected_space",
    "output_format",
    "read_header",
    "read_image",
    "read_layout",
    "same_file",
    "through_links",
    "write_image",
]

_EXACT_INT_LIMIT = 2**24  # largest integer a float32 round trip keeps exact

# Text attributes relight reads from a header; bytes in them that are not UTF-8 make the file unreadable.
_TEXT_ATTRIBUTES = ("colorInteropID", "oiio:ColorSpace")
# Read alpha as the file stores it (PNG, unassociated TIFF: straight), and write it back so; OpenImageIO
# would otherwise premultiply on reading, and a relight of premultiplied encoded values is not one of
# straight ones (README, Alpha). EXR colour is premultiplied by definition and is read as it is.
_READ_HINTS = {"oiio:UnassociatedAlpha": 1}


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
    message = hide_temporaries(safe_text(message))  # a write goes to a hidden temporary file (relight.files.commit)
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
        damaged = "damaged or truncated EXR: " if inp.format_name() == "openexr" else ""
        raise InputError(f"{path}: {damaged}cannot read pixels of subimage {subimage}: {_oiio_error(inp)}")
    if len(ints) != n:
        for i in ints:  # see the module docstring: exact only up to 2**24 beside float channels
            native = inp.read_image(subimage, miplevel, i, i + 1, formats[i])
            if native is None:
                raise InputError(f"{path}: cannot read channel {spec.channelnames[i]!r}: {_oiio_error(inp)}")
            if np.abs(native.astype(np.int64)).max(initial=0) > _EXACT_INT_LIMIT:
                raise UnsupportedInput(
                    f"{path}: 32-bit integer channel {spec.channelnames[i]!r} holds values above 2**24 "
                    "next to float channels; OpenImageIO cannot write it back exactly"
                )
    return Part(spec, pixels.reshape(spec.height, spec.width, n), subimage, miplevel)


def _open(path: Path) -> oiio.ImageInput:
    """An open ImageInput, or an InputError that names the file."""
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    config = oiio.ImageSpec()
    for name, value in _READ_HINTS.items():
        config.attribute(name, value)
    with _decoding(path):
        inp = oiio.ImageInput.open(str(path), config)
    if inp is None:
        message = _oiio_error()
        if _is_exr(path):  # OpenImageIO tried every reader: say what the file is and what is wrong with it
            why = _exr_header_error(path)
            if why is None and _subsampled(path):  # a valid header OpenImageIO does not take
                raise InputError(f"{path}: an EXR with sub-sampled channels, which OpenImageIO cannot read")
            if why is None:  # OpenImageIO's own reason, less its advice to raise its limits
                said = " ".join(message.split("If this is a valid file")[0].split())
                why = "OpenImageIO refuses its header, which the OpenEXR library reads" + (f" ({said})" if said else "")
            raise InputError(f"{path}: damaged or truncated EXR: {why}")
        raise InputError(f"{path}: not an image OpenImageIO can read ({message})")
    return inp


EXR_MAGIC = b"\x76\x2f\x31\x01"  # the first four bytes of every OpenEXR file


def _is_exr(path: Path) -> bool:
    try:
        with open(path, "rb") as f:
            return f.read(4) == EXR_MAGIC
    except OSError:
        return False


def _subsampled(path: Path) -> bool:
    """Whether an EXR has a channel sampled every 2 (or more) pixels (luminance/chroma files)."""
    import OpenEXR

    from relight.files.luminance_chroma import quiet_library

    try:
        with quiet_library():
            parts = OpenEXR.File(str(path), header_only=True).parts
        return any(c.xSampling > 1 or c.ySampling > 1 for part in parts for c in part.header["channels"])
    except Exception:  # the bindings' errors: the caller says the file is damaged
        return False


def _exr_header_error(path: Path) -> str | None:
    """Why the OpenEXR library cannot read an EXR's header, without the path it repeats; None when it can."""
    import re

    import OpenEXR

    from relight.files.luminance_chroma import quiet_library

    try:
        with quiet_library():
            OpenEXR.File(str(path), header_only=True)
    except UnicodeDecodeError:
        return "the OpenEXR library cannot read its header (text in it that is not UTF-8)"
    except Exception as exc:  # the bindings' RuntimeError: "Unable to open 'PATH' for read", ...
        quoted_path = r"\s*(when attempting to open|Unable to open)\s*'[^']*'( for read)?"
        reason = re.sub(quoted_path, "", safe_text(exc, limit=300))
        return "the OpenEXR library cannot read its header" + (f" ({reason.strip()})" if reason.strip() else "")
    return None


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
    InputError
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
        raise InputError(f"{path}: no image in the file ({_oiio_error(inp)})")
    if require_colour and not any(colour_channel_groups(p.spec) for p in image.parts):
        from relight.files.metadata import integer_colour_channels

        names = ", ".join(safe_text(n) for n in image.parts[0].channel_names)
        ints = [n for p in image.parts for n in integer_colour_channels(p.spec)]
        why = f" ({', '.join(map(safe_text, ints))}: 32-bit integers, IDs rather than colour)" if ints else ""
        raise UnsupportedInput(
            f"{path}: no colour channels (R, G, B or layer.R/G/B) to work on{why}; channels: {names}"
        )
    return image


def _output_spec(part: Part, color_interop_id: str | None, attributes: dict | None) -> oiio.ImageSpec:
    # the header policy (what a relight changes in a header, and what it keeps): relight/files/headers.py
    from relight.files.headers import output_spec

    return output_spec(part.spec, color_interop_id, attributes)


def _writer(path: Path) -> oiio.ImageOutput:
    """OpenImageIO's writer for ``path``'s file type, or a :class:`WriteError`."""
    out = oiio.ImageOutput.create(str(path))
    if out is None:
        oiio.geterror()  # taken, so that OpenImageIO does not print it again at exit
        suffix = path.suffix or "(none)"
        raise WriteError(
            f"{path}: no image format has the extension {suffix!r}; name the output .exr, .tif, .png, .jpg or "
            "another extension OpenImageIO writes"
        )
    return out


def output_format(path) -> str:
    """OpenImageIO's format name for an output path ("openexr", "png", ...), or a :class:`WriteError`."""
    return _writer(Path(path)).format_name()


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
            if not _write_pixels(out, spec, _check_pixels(part, path)):
                raise WriteError(f"{path}: cannot write subimage {part.subimage}: {_oiio_error(out)}")
        if not out.close():
            raise WriteError(f"{path}: cannot finish the file: {_oiio_error(out)}")
    finally:
        out.close()
        # OIIO's EXR writer finishes a MIP-mapped file only when the writer is destroyed,
        # not at close(): drop it now, before the file is synced and renamed.
        del out


def _write_pixels(out: oiio.ImageOutput, spec: oiio.ImageSpec, pixels: np.ndarray) -> bool:
    """``out.write_image(pixels)``, but a tiled image a few rows of tiles at a time: on a full disk
    OpenImageIO 3.2's ``write_image`` of a tiled file never returns (all its threads wait), while
    ``write_tiles`` fails at once."""
    if not spec.tile_width:
        return out.write_image(pixels)
    step = spec.tile_height * max(1, (8 << 20) // max(1, pixels[: spec.tile_height].nbytes))  # ~8 MiB
    for y in range(0, spec.height, step):
        end = min(y + step, spec.height)
        x0, y0, z0 = spec.x, spec.y, spec.z
        if not out.write_tiles(x0, x0 + spec.width, y0 + y, y0 + end, z0, z0 + max(1, spec.depth), pixels[y:end]):
            return False
    return True


def write_image(
    path: str | os.PathLike,
    image: Image,
    *,
    overwrite: bool = False,
    color_interop_id=None,
    attributes: dict | None = None,
    on_written=None,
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
        Replace an existing file; otherwise an existing ``path`` is refused. A symbolic link is
        written through: its target gets the new file, the link stays.
    color_interop_id : str or sequence of (str or None), optional
        The colour space of the new pixels (e.g. ``"lin_ap1_scene"``), for every part or one per
        part. When given, ``colorInteropID``, ``chromaticities`` and ``oiio:ColorSpace`` are removed
        and ``colorInteropID`` is written with this value. When None, the colour metadata is copied
        as it was (a part nothing was relit in, or one whose space is its own chromaticities).
    attributes : dict, optional
        Extra attributes for every part, e.g. ``{"relight:method": "bilinear"}``.
    on_written : callable, optional
        Called with the finished temporary file while it is synced (:func:`relight.files.commit.commit`).

    Raises
    ------
    OutputExists
        ``path`` exists and ``overwrite`` is False.
    WriteError
        No writer for the type, the format cannot hold the image, or writing failed (the message
        names ``path`` and says why, e.g. "No space left on device").
    """
    path = Path(path)
    if os.path.lexists(path) and not overwrite:
        raise exists_error(path, image.path)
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
    tags = (
        [color_interop_id] * len(image.parts) if isinstance(color_interop_id, (str, type(None))) else color_interop_id
    )
    if len(tags) != len(image.parts):
        raise WriteError(f"{path}: {len(tags)} colour tags for {len(image.parts)} parts")
    specs = [_output_spec(p, tag, attributes) for p, tag in zip(image.parts, tags, strict=True)]
    mipmapped = {p.subimage for p in image.parts if p.miplevel}
    for part, spec in zip(image.parts, specs, strict=True):
        if part.subimage in mipmapped and not spec.getattribute("textureformat"):
            spec.attribute("textureformat", "Plain Texture")  # OIIO's EXR writer adds MIP levels only then
    expected = max(0, file_size(Path(image.path)))  # the input's size: what the output is expected to take

    def write(tmp: Path) -> None:
        _write_file(tmp, path, image, specs)
        if kind == "openexr":
            from relight.files.headers import finish

            finish(tmp, image.path)  # the input's header where OpenImageIO's writer changed it; the preview

    commit(through_links(path), overwrite, write, expected=expected, on_written=on_written)


def read_header(path: str | os.PathLike) -> tuple[str, list]:
    """The format name and the spec of every subimage and MIP level, without reading pixels.

    Raises :class:`InputError` (naming the file) for a file that cannot be opened, or whose header holds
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
                raise InputError(f"{path}: no image in the file ({_oiio_error(inp)})")
            return inp.format_name(), specs
    finally:
        inp.close()


@dataclass
class Subimage:
    """One subimage (EXR part) as its header says: the spec of its top level and the size of each MIP level."""

    index: int
    spec: oiio.ImageSpec
    levels: list[tuple[int, int]]  # (width, height) of each MIP level, the full size first


def read_layout(path: str | os.PathLike) -> tuple[str, list[Subimage]]:
    """The format name and every subimage with its MIP levels, from the headers alone (no pixel is decoded).

    Raises what :func:`read_header` raises.
    """
    path = Path(path)
    inp = _open(path)
    try:
        with _decoding(path):
            subimages: list[Subimage] = []
            while inp.seek_subimage(len(subimages), 0):
                index = len(subimages)
                spec = _checked_spec(oiio.ImageSpec(inp.spec()), path)
                levels: list[tuple[int, int]] = []
                while inp.seek_subimage(index, len(levels)):
                    levels.append((inp.spec().width, inp.spec().height))
                subimages.append(Subimage(index, spec, levels))
            if not subimages:
                raise InputError(f"{path}: no image in the file ({_oiio_error(inp)})")
            return inp.format_name(), subimages
    finally:
        inp.close()
