"""The output policy: what an output file format holds, the conversion into it, and every loss named.

An output in the input's own format is written as the input was (same channels, types, parts). Another
format is a conversion, done here and nowhere else:

- **EXR** and **TIFF** hold every channel and pixel type relight reads (EXR stores 8- and 16-bit integers
  as float, exactly); colour is written as it is, in its own space.
- **PNG** and **JPEG** are display-referred integer files: the colour is encoded through OCIO into
  :data:`ENCODED_SPACE` (sRGB over Rec.709 primaries, no tone mapping), premultiplied alpha is made
  straight first (PNG's alpha is straight); PNG gets 16 bits when the input had more than 8, JPEG 8.
- anything else only from a file of its own format.

What a conversion (or a relit integer file) cannot keep is a *loss*, of one of :data:`relight.request.LOSS_KINDS`:
``alpha`` (dropped), ``channels`` (other channels dropped), ``clip`` (values outside what the type
holds: HDR values above 1 in an integer file, negatives, NaN), ``overflow`` (finite values beyond half's
largest, 65504, which a half channel stores as Inf; values that were Inf or NaN already are no loss),
``quantise`` (more precision than the type holds), ``compression`` (a lossy EXR compression named by
``--compression``: B44, B44A, DWAA, DWAB, PXR24 of float channels; :mod:`relight.files.headers`).
A loss is refused (:class:`relight.errors.LossRefused`,
before anything is committed) unless ``allow_loss`` names its kind, and is then reported on one line with
the share of pixels it touched.
Files relit without :func:`convert` (streamed band by band, or through :mod:`relight.files.exr`) count their
half overflow with an :class:`Overflow` as they go and ask :func:`verdict` before they are committed.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from relight.errors import LossRefused, UsageError
from relight.request import LOSS_KINDS

__all__ = ["ENCODED_SPACE", "Conversion", "Overflow", "convert", "verdict"]

HALF_INF = 65520.0  # the smallest float32 a half rounds to Inf (half's largest finite value is 65504)
ENCODED_SPACE = "srgb_tx"  # the studio config's sRGB - Texture: the sRGB curve over Rec.709 primaries
_LOSSLESS = ("openexr", "tiff")
_ENCODED = {"png": (4, ("uint8", "uint16")), "jpeg": (3, ("uint8",))}  # channels held, integer types
_INTEGER_RANGE = {"uint8": 255, "uint16": 65535, "int8": 127, "int16": 32767}  # OIIO's normalisation
_WIDE_TO_EXR = {"uint8": "float", "uint16": "float", "int8": "float", "int16": "float", "double": "float"}


@dataclass
class Conversion:
    """What :func:`convert` made: the image to write, each part's colour tag, and the losses allowed."""

    image: object  # relight.files.io.Image
    tags: list  # per part: the colorInteropID to write, or None to keep the part's colour metadata
    note: str | None = None  # "alpha dropped (...); ..." when losses were allowed


def _share(mask) -> str:
    return f"{100.0 * float(np.mean(mask)):.3g}%" if np.size(mask) else "0%"


def _out_of_range(values: np.ndarray, low: float) -> np.ndarray:
    """Pixels (H, W) with a value outside [low, 1] or not finite: what an integer type clips."""
    with np.errstate(invalid="ignore"):
        return ~((values >= low) & (values <= 1.0)).all(axis=-1)


def _quantised(values: np.ndarray, scale: int) -> np.ndarray:
    """Pixels (H, W) whose values are not exact in an integer type of ``scale`` steps."""
    with np.errstate(invalid="ignore"):
        steps = np.clip(np.nan_to_num(values), 0.0, 1.0) * scale
        return (np.abs(steps - np.round(steps)) > 1e-3).any(axis=-1)


class Overflow:
    """Counts relit pixels (..., 3) that a half channel cannot hold: a finite value of magnitude
    :data:`HALF_INF` or more, which becomes Inf. Called on each relit band; :meth:`losses` says it."""

    def __init__(self):
        self.pixels = 0
        self.total = 0

    def __call__(self, rgb: np.ndarray) -> None:
        self.total += rgb.size // max(1, rgb.shape[-1])
        # two reductions rule out almost every band; NaN fails both comparisons and looks closer
        if -HALF_INF < float(rgb.min()) and float(rgb.max()) < HALF_INF:
            return
        self.pixels += int(np.count_nonzero(_overflowing(rgb)))

    def losses(self) -> list:
        if not self.pixels:
            return []
        share = f"{100.0 * self.pixels / self.total:.3g}%"
        return [("overflow", f"{share} of pixels above half's largest value 65504, written as Inf")]


def _overflowing(values: np.ndarray) -> np.ndarray:
    """Pixels (...) with a finite value a half cannot hold (Inf and NaN as they were are no loss)."""
    with np.errstate(invalid="ignore"):
        return ((np.abs(values) >= HALF_INF) & np.isfinite(values)).any(axis=-1)


def _half_overflow(pixels: np.ndarray, formats) -> list:
    """The overflow of a whole part whose channels of type ``formats`` are written from ``pixels``."""
    idx = [i for i, f in enumerate(formats) if f == "half"]
    if not idx or pixels.dtype.kind != "f":
        return []
    watch = Overflow()
    for i in idx:  # one channel at a time: a view, no copy of the part
        watch(pixels[..., i : i + 1])
    watch.total = pixels.shape[0] * pixels.shape[1]
    if watch.pixels:  # a pixel counts once, however many of its channels overflow
        watch.pixels = int(np.count_nonzero(_overflowing(pixels[..., idx])))
    return watch.losses()


def convert(image, fmt: str, *, tags, spaces, path, allow=(), config=None) -> Conversion:
    """``image`` (relit, in its input spaces) made ready for a ``fmt`` file (OpenImageIO's format name).

    ``tags``: each part's colour tag as relit; ``spaces``: each part's colour space (a config name or a
    :class:`relight.files.metadata.FileSpace`; None for parts nothing was relit in); ``path``: the output, for
    messages; ``allow``: the loss kinds accepted; ``config``: the OCIO config (for encoding).
    Raises :class:`LossRefused` for a loss not allowed, :class:`UsageError` for a conversion relight does
    not make.
    """
    losses: list[tuple[str, str]] = []
    if fmt == image.format_name:
        for part in image.parts:
            losses += _integer_clipping(part, part.formats) + _half_overflow(part.pixels, part.formats)
            if fmt == "hdr":  # RGBE holds no negative or non-finite values
                mask = _out_of_range(np.minimum(part.pixels, 1.0), 0.0)
                losses += [("clip", f"{_share(mask)} of pixels clipped at 0 (RGBE)")] if mask.any() else []
        return _verdict(Conversion(image, list(tags)), losses, allow, path)
    if fmt in _LOSSLESS:
        parts = [_to_lossless(part, fmt, path, losses) for part in image.parts]
        return _verdict(Conversion(dataclasses.replace(image, parts=parts), list(tags)), losses, allow, path)
    if fmt in _ENCODED:
        return _verdict(_to_encoded(image, fmt, spaces, path, config, losses), losses, allow, path)
    raise UsageError(
        f"{path}: relight writes {fmt} files only from {fmt} files; from {image.format_name}, write "
        "EXR, TIFF, PNG or JPEG"
    )


def verdict(losses, allow, path) -> str | None:
    """None when nothing is lost; the note naming the losses when ``allow`` has each kind; else a
    :class:`LossRefused` naming them and the ``--allow-loss`` that would accept them."""
    if not losses:
        return None
    text = "; ".join(what for _, what in losses)
    missing = [k for k in LOSS_KINDS if k in {kind for kind, _ in losses} and k not in allow]
    if missing:
        # EXR's half is the input's own type; a lossy compression is --compression's own choice
        other = "" if set(missing) <= {"overflow", "compression"} else ", or write EXR"
        raise LossRefused(
            f"{path}: the output would lose data: {text}; pass --allow-loss {','.join(missing)} to accept it{other}"
        )
    return f"{path}: lossy output (--allow-loss): {text}"


def _verdict(conversion: Conversion, losses, allow, path) -> Conversion:
    conversion.note = verdict(losses, allow, path)
    return conversion


def _integer_clipping(part, formats) -> list:
    """Relit values an integer part of the same format cannot hold (above 1, below 0, NaN)."""
    idx = [i for i, f in enumerate(formats) if f in _INTEGER_RANGE]
    if not idx or part.pixels.dtype.kind != "f":
        return []
    low = -1.0 if all(formats[i].startswith("int") for i in idx) else 0.0
    mask = _out_of_range(part.pixels[..., idx], low)
    return [("clip", f"{_share(mask)} of pixels clipped to [{low:g}, 1]")] if mask.any() else []


def _to_lossless(part, fmt: str, path, losses: list):
    """A part for an EXR or TIFF file: every channel; EXR's types widened where it has no integer type."""
    from relight.files.io import Part

    spec = _spec_copy(part.spec)
    formats = list(part.formats)
    pixels = part.pixels
    if fmt == "openexr":
        if "double" in formats:
            losses.append(("quantise", "double channels stored as float (100% of pixels)"))
        formats = [_WIDE_TO_EXR.get(f, f) for f in formats]
        if "int" in formats:
            raise UsageError(f"{path}: EXR has no signed 32-bit integer channels; write TIFF")
        if spec.alpha_channel >= 0 and _straight(part.spec) and pixels.dtype.kind == "f":
            pixels = pixels.copy()  # EXR colour is premultiplied by alpha (OpenEXR's convention)
            pixels[..., _base_rgb(spec)] *= pixels[..., spec.alpha_channel : spec.alpha_channel + 1]
            spec.erase_attribute("oiio:UnassociatedAlpha")
    if fmt == "tiff" and len(set(formats)) > 1:  # one pixel type per TIFF file: the widest, if it is exact
        widest = "double" if "double" in formats else "float"
        if any(f in ("uint", "int") for f in formats):
            raise UsageError(
                f"{path}: a TIFF file holds one pixel type; 32-bit integers beside float channels need EXR"
            )
        formats = [widest] * len(formats)
    if fmt == "tiff" and tuple(spec.channelnames) != ("R", "G", "B", "A")[: spec.nchannels]:
        lost = [n for i, n in enumerate(spec.channelnames) if i >= 4 or n != "RGBA"[i]]
        losses.append(("channels", f"names of channels {', '.join(lost)} lost (TIFF names only R, G, B, A)"))
    losses += _half_overflow(pixels, formats)
    spec.channelformats = tuple(formats)
    if len(set(formats)) == 1:
        spec.channelformats = ()
        spec.set_format(formats[0])
    return Part(spec, pixels, part.subimage, part.miplevel)


def _straight(spec) -> bool:
    return bool(spec.get_int_attribute("oiio:UnassociatedAlpha", 0))


def _base_rgb(spec) -> list[int]:
    names = list(spec.channelnames)
    for rgb in ("RGB", "rgb"):
        if all(c in names for c in rgb):
            return [names.index(c) for c in rgb]
    return []


def _spec_copy(spec):
    import OpenImageIO as oiio

    return oiio.ImageSpec(spec)


def _to_encoded(image, fmt: str, spaces, path, config, losses: list) -> Conversion:
    """One RGB(A) part, its colour encoded into ENCODED_SPACE, quantised to the format's integers."""
    from relight.files.io import Part

    max_channels, types = _ENCODED[fmt]
    part = image.parts[0]
    if len(image.parts) > 1:  # io.write_image would refuse too; say it the same way
        return Conversion(image, [None] * len(image.parts))
    spec, pixels = part.spec, part.pixels
    rgb = _base_rgb(spec)
    if not rgb:
        raise UsageError(f"{path}: a {fmt} file holds one R, G, B image; this one has no unprefixed R, G, B")
    alpha = spec.alpha_channel if spec.alpha_channel >= 0 else None
    keep_alpha = alpha is not None and max_channels >= 4
    if alpha is not None and not keep_alpha:
        opaque = pixels[..., alpha] == 1.0
        if not opaque.all():  # an alpha of 1 everywhere says nothing the output loses
            losses.append(("alpha", f"alpha dropped ({_share(~opaque)} of pixels not opaque)"))
    dropped = [n for i, n in enumerate(spec.channelnames) if i not in rgb and i != alpha]
    if dropped:
        losses.append(("channels", f"channels {', '.join(dropped)} dropped"))

    colour = np.array(pixels[..., rgb], dtype=np.float32)
    a = pixels[..., alpha].astype(np.float32) if alpha is not None else None
    if a is not None and keep_alpha and not _straight(spec):
        with np.errstate(divide="ignore", invalid="ignore"):  # straight colour: c / alpha where alpha > 0
            colour = np.where(a[..., None] > 0, colour / a[..., None], 0.0).astype(np.float32)
    colour = _encode(colour, spaces[0], config, path)

    bits = "uint8" if len(types) == 1 or all(f in ("uint8", "int8") for f in part.formats) else types[-1]
    channels = [colour] + ([a[..., None]] if keep_alpha else [])
    values = np.ascontiguousarray(np.concatenate(channels, axis=-1))
    clipped = _out_of_range(values, 0.0)
    if clipped.any():
        losses.append(("clip", f"{_share(clipped)} of pixels clipped to [0, 1]"))
    # Rounding to the output's integers is a loss only where the input held more precision than they do.
    if any(_INTEGER_RANGE.get(f, 1 << 30) > _INTEGER_RANGE[bits] for f in part.formats):
        changed = _quantised(values, _INTEGER_RANGE[bits])
        if changed.any():
            losses.append(("quantise", f"quantised to {bits[4:]} bits ({_share(changed)} of pixels)"))

    out = _spec_copy(spec)
    out.nchannels = values.shape[-1]
    out.channelnames = ("R", "G", "B", "A")[: values.shape[-1]]
    out.channelformats = ()
    out.set_format(bits)
    out.alpha_channel = 3 if keep_alpha else -1
    for name in ("chromaticities", "colorInteropID", "oiio:ColorSpace"):
        out.erase_attribute(name)
    if keep_alpha:
        out.attribute("oiio:UnassociatedAlpha", 1)  # the colour is straight already: do not divide again
    interop = config.getColorSpace(ENCODED_SPACE).getInteropID() if config is not None else None
    return Conversion(dataclasses.replace(image, parts=[Part(out, values, part.subimage, 0)]), [interop or None])


def _encode(colour: np.ndarray, space, config, path) -> np.ndarray:
    """Linear or encoded colour in ``space`` -> ENCODED_SPACE, through OCIO (a FileSpace by its matrix
    to Rec.709 first)."""
    import PyOpenColorIO as ocio

    from relight.colorimetry.spaces import load_config, working_space
    from relight.files.metadata import FileSpace

    config = load_config(config)
    target = config.getColorSpace(ENCODED_SPACE)
    if target is None:
        raise UsageError(f"{path}: the OCIO config has no {ENCODED_SPACE!r} colour space to encode the file in")
    if isinstance(space, FileSpace):
        rec709 = working_space("lin_rec709", config=config)
        m = (rec709.xyz_to_rgb @ space.rgb_to_xyz()).astype(np.float32)
        with np.errstate(all="ignore"):
            colour = np.ascontiguousarray(colour @ m.T)
        space = rec709.name
    source = config.getColorSpace(str(space))
    if source is None or source.getName() == target.getName():
        return colour
    flat = np.ascontiguousarray(colour, dtype=np.float32).reshape(-1, 3)
    config.getProcessor(source.getName(), target.getName()).getDefaultCPUProcessor().apply(
        ocio.PackedImageDesc(flat, flat.shape[0], 1, 3)
    )
    return flat.reshape(colour.shape)
