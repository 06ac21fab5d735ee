"""The header policy: an output's header is its input's, but for what the relight must change.

What a relit file's header changes, and why (each part, every writer: :mod:`relight.files.io`,
:mod:`relight.files.stream`, :mod:`relight.files.exr`):

- ``colorInteropID`` is written with the space the pixels are in (the input's, as the config names it).
  ``chromaticities`` are kept beside it when they describe that space (readers that ignore colorInteropID
  still read AP0 as AP0); they are removed only when they contradict it (``--input-space`` said the file
  was in another space than its chromaticities).
- ``relight:method``, ``relight:from``, ``relight:to``, ``relight:space`` are added: what was done.
- ``compression``: a lossy one (B44, B44A, DWAA, DWAB; PXR24 for 32-bit float channels) is replaced by
  :data:`LOSSLESS_DEFAULT` (ZIP: OpenEXR's and OpenImageIO's default, lossless for every pixel type and the
  fastest to decode), unless ``--compression`` names one; a lossy ``--compression`` is a loss of kind
  ``compression`` (:mod:`relight.files.outputs`), refused without ``--allow-loss compression``.
- the ``preview`` image is made again from the relit pixels (OpenEXR's ``exrmakepreview`` curve), at the
  input's preview size: a thumbnail of the old colours would contradict the file.
- MIP-mapped files written by OpenImageIO keep or gain ``textureformat`` ("Plain Texture"): OpenImageIO's
  EXR writer writes MIP levels only with it and writes it into the header (a known, documented change).

What OpenImageIO would add and this module keeps out: ``capDate`` (OpenImageIO stamps the time of
writing; kept only when the input had one), ``openexr:chunkCount`` (a copy of the required ``chunkCount``
that OpenImageIO reads into the spec; the library writes the real one) and ``ResolutionUnit`` (which
OpenImageIO makes up beside ``xDensity``). ``textureformat`` is not added to a file without MIP levels
(a cube-map environment keeps its ``envmap`` attribute and its display window).
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "LOSSLESS_DEFAULT",
    "LOSSY_COMPRESSIONS",
    "compression_choice",
    "finish",
    "output_spec",
]

LOSSLESS_DEFAULT = "zip"
LOSSY_COMPRESSIONS = ("b44", "b44a", "dwaa", "dwab")  # PXR24 too, for 32-bit float channels
EXR_COMPRESSIONS = ("none", "rle", "zips", "zip", "piz", "pxr24", "b44", "b44a", "dwaa", "dwab", "htj2k")
# Attributes that describe the colour space; the old declarations go when the colours are in another space.
_COLOUR_ATTRIBUTES = ("colorInteropID", "chromaticities", "oiio:ColorSpace")
_NOT_WRITTEN = ("openexr:chunkCount", "ResolutionUnit")  # OpenImageIO's, read from or made up for the header
_CHROMATICITY_MATCH = 2e-3  # the RGB->XYZ tolerance of relight.colorimetry.matching


def _base(name) -> str:
    return str(name or "none").partition(":")[0].lower()


def is_lossy(compression, formats=()) -> bool:
    """Whether an EXR compression loses data for channels of these pixel types."""
    base = _base(compression)
    return base in LOSSY_COMPRESSIONS or (base == "pxr24" and "float" in formats)


def compression_choice(spec, requested: str | None, out_format: str = "openexr") -> tuple[str | None, str | None]:
    """The compression to write a part with, and a note when it is not the input's.

    ``requested`` (``--compression``) wins; else an input compressed lossily is written with
    :data:`LOSSLESS_DEFAULT`; else the input's own (None: leave the spec as it is).
    """
    from relight.files.metadata import channel_formats

    if out_format != "openexr":
        return requested, None
    given = spec.getattribute("compression")
    if requested:
        return requested, None
    if is_lossy(given, channel_formats(spec)):
        return LOSSLESS_DEFAULT, (
            f"the input's {given} compression is lossy: written {LOSSLESS_DEFAULT} (lossless); "
            f"--compression {given} --allow-loss compression keeps it"
        )
    return None, None


def check_compression(requested: str | None) -> str | None:
    """``--compression`` as OpenImageIO names it (``zip``, ``dwaa:45``), or a UsageError."""
    from relight.errors import UsageError

    if requested is None:
        return None
    base, _, level = str(requested).strip().lower().partition(":")
    if base not in EXR_COMPRESSIONS:
        raise UsageError(f"--compression: unknown compression {requested!r}; EXR: {', '.join(EXR_COMPRESSIONS)}")
    if level and not level.replace(".", "", 1).isdigit():
        raise UsageError(f"--compression {requested!r}: the level after ':' must be a number (dwaa:45)")
    return f"{base}:{level}" if level else base


def compression_losses(specs, requested: str | None, out_format: str) -> list:
    """The ``compression`` loss of a lossy ``--compression`` for these parts, as :func:`relight.files.outputs.verdict`
    counts losses."""
    from relight.files.metadata import channel_formats

    if out_format != "openexr" or not requested:
        return []
    lossy = [k for k, spec in enumerate(specs) if is_lossy(requested, channel_formats(spec))]
    if not lossy:
        return []
    return [("compression", f"{_base(requested)} compression is lossy ({len(lossy)} of {len(specs)} parts)")]


def _matrix_from_chromaticities(c) -> np.ndarray | None:
    """RGB -> D65 XYZ of EXR chromaticities (the normalised primary matrix, then Bradford to D65)."""
    from relight.colorimetry.spaces import XYZ_D65, bradford

    c = np.asarray(c, dtype=np.float64)
    if c.shape != (8,) or not np.isfinite(c).all() or np.any(c[1::2] == 0):
        return None
    xy = c.reshape(4, 2)
    with np.errstate(all="ignore"):
        xyz = np.stack([xy[:, 0] / xy[:, 1], np.ones(4), (1 - xy[:, 0] - xy[:, 1]) / xy[:, 1]], axis=1)
        primaries, white = xyz[:3].T, xyz[3]
        if not np.isfinite(xyz).all() or abs(np.linalg.det(primaries)) < 1e-12:
            return None
        npm = primaries * np.linalg.solve(primaries, white)
    return bradford(white, XYZ_D65) @ npm


def chromaticities_agree(chroma, interop: str) -> bool:
    """Whether EXR chromaticities describe the space named by ``interop`` (an ID OCIO's studio config knows)."""
    from relight.colorimetry.matching import reference_matrix

    own = _matrix_from_chromaticities(chroma)
    ref = reference_matrix(interop)
    return own is not None and ref is not None and float(np.max(np.abs(own - ref))) <= _CHROMATICITY_MATCH


def output_spec(spec, color_interop_id: str | None, attributes: dict | None):
    """The output spec of a part whose input spec is ``spec`` (module docstring: what changes and why).

    ``attributes`` are added to the part; its ``compression`` (``--compression``) replaces the input's.
    """
    import OpenImageIO as oiio

    out = oiio.ImageSpec(spec)
    attributes = dict(attributes or {})
    requested = attributes.pop("compression", None)
    if color_interop_id is not None:
        chroma = spec.getattribute("chromaticities")
        keep = chroma is not None and chromaticities_agree(chroma, color_interop_id)
        for name in _COLOUR_ATTRIBUTES:
            if not (keep and name == "chromaticities"):
                out.erase_attribute(name)
        out.attribute("colorInteropID", color_interop_id)
        # Non-EXR writers (PNG sRGB chunk, ...) read the space from here; the EXR writer
        # writes it as colorInteropID, the same value.
        out.attribute("oiio:ColorSpace", color_interop_id)
    for name, value in attributes.items():
        out.attribute(name, value)
    chosen, _ = compression_choice(spec, requested)
    if chosen:
        out.attribute("compression", chosen)
    for name in _NOT_WRITTEN:
        out.erase_attribute(name)
    if not spec.getattribute("DateTime"):
        out.attribute("DateTime", "")  # OpenImageIO's EXR writer stamps capDate unless it is set, even empty
    return out


# --- the preview image --------------------------------------------------------------------------------


def preview_pixels(rgba: np.ndarray) -> np.ndarray:
    """(h, w, 4) linear float RGBA -> (h, w, 4) uint8, as OpenEXR's ``exrmakepreview`` encodes a preview
    (exposure 0: ``clamp((v * 2**2.47393) ** 0.4545 * 84.66, 0, 255)`` on colour, alpha times 255)."""
    rgba = np.nan_to_num(np.asarray(rgba, dtype=np.float64), nan=0.0, posinf=65504.0, neginf=0.0)
    out = np.empty(rgba.shape, dtype=np.uint8)
    m = 2.0**2.47393
    colour = np.clip(np.power(np.maximum(rgba[..., :3] * m, 0.0), 0.4545) * 84.66, 0, 255)
    out[..., :3] = np.round(colour)
    out[..., 3] = np.round(np.clip(rgba[..., 3], 0, 1) * 255)
    return out


# Keys a relit part may have that its input had not (the module docstring says why), beside relight:*.
ADDED_KEYS = frozenset({"colorInteropID", "chunkCount"})


def _headers(path):
    """Each part's header as the OpenEXR bindings read it, or None (not an EXR they read)."""
    import OpenEXR

    from relight.files.luminance_chroma import quiet_library

    try:
        with quiet_library():
            return [dict(part.header) for part in OpenEXR.File(str(path), header_only=True).parts]
    except Exception:  # the bindings' errors (RuntimeError, ...): OpenImageIO read it; nothing to restore
        return None


def _windows_differ(a, b) -> bool:
    if a is None or b is None:
        return False
    return any(np.any(np.asarray(x) != np.asarray(y)) for x, y in zip(a, b, strict=True))


def _mipmapped(header) -> bool:
    tiles = header.get("tiles")
    return tiles is not None and "ONE_LEVEL" not in str(getattr(tiles, "mode", tiles))


def finish(tmp, source) -> None:
    """Make the finished EXR ``tmp`` keep its input's header where OpenImageIO's writer changed it: drop the
    keys it added (``textureformat`` of a cube map, ...), put back the display window, and make the
    ``preview`` again from the relit pixels. Rewritten through the OpenEXR bindings only when there is
    something to do and the file has no MIP levels (which the bindings cannot write)."""
    src, out = _headers(source), _headers(tmp)
    if not src or not out or len(src) != len(out) or any(_mipmapped(h) for h in out):
        return
    todo = []
    for k, (a, b) in enumerate(zip(src, out, strict=True)):
        stray = {key for key in set(b) - set(a) - ADDED_KEYS if not key.startswith("relight:")}
        window = _windows_differ(a.get("displayWindow"), b.get("displayWindow"))
        if stray or window or "preview" in a:
            todo.append((k, stray, a))
    if not todo:
        return
    import OpenEXR

    f = OpenEXR.File(str(tmp), separate_channels=True)
    for k, stray, a in todo:
        header = f.parts[k].header
        for key in stray:
            header.pop(key, None)
        header["displayWindow"] = a["displayWindow"]
        if "preview" in a:
            h, w = a["preview"].pixels.shape[:2]
            header["preview"] = OpenEXR.PreviewImage(_preview_of(f.parts[k].channels, w, h))
    f.write(str(tmp))


def _preview_of(channels: dict, w: int, h: int) -> np.ndarray:
    """A (h, w) PreviewRgba preview of a part's R, G, B (and A) channels, sampled at pixel centres."""
    rgb = [channels[c].pixels for c in "RGB" if c in channels]
    if len(rgb) != 3 or any(p.ndim != 2 or p.dtype.kind != "f" for p in rgb):
        return np.zeros((h, w), dtype=[("r", "u1"), ("g", "u1"), ("b", "u1"), ("a", "u1")])
    full_h, full_w = rgb[0].shape
    ys = np.minimum(((np.arange(h) + 0.5) * full_h / h).astype(int), full_h - 1)
    xs = np.minimum(((np.arange(w) + 0.5) * full_w / w).astype(int), full_w - 1)
    alpha = channels["A"].pixels if "A" in channels and channels["A"].pixels.ndim == 2 else None
    planes = [p[np.ix_(ys, xs)] for p in rgb]
    planes.append(alpha[np.ix_(ys, xs)] if alpha is not None else np.ones((h, w), np.float32))
    encoded = preview_pixels(np.stack(planes, axis=-1))
    rgba = np.empty((h, w), dtype=[("r", "u1"), ("g", "u1"), ("b", "u1"), ("a", "u1")])  # OpenEXR's PreviewRgba
    for i, name in enumerate("rgba"):
        rgba[name] = encoded[..., i]
    return rgba
