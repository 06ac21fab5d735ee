"""What an image's header says: each channel's pixel type, which channels hold colour, and which colour
space the metadata declares (``colorInteropID``, ``oiio:ColorSpace``, EXR ``chromaticities``); for
chromaticities that match no known space, the RGB they define (:class:`FileSpace`).

Pure functions of an :class:`OpenImageIO.ImageSpec`; :mod:`relight.files.io` reads the files.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import OpenImageIO as oiio

__all__ = [
    "DATA_ID",
    "DEFAULT_CHROMATICITIES",
    "INT32_TYPES",
    "FileSpace",
    "channel_formats",
    "colour_channel_groups",
    "declares_by_name",
    "detected_space",
    "file_space",
    "integer_colour_channels",
]

INT32_TYPES = ("uint", "int")  # OIIO's names for UINT32 and INT32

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
DEFAULT_CHROMATICITIES = _CHROMATICITIES["lin_rec709"]  # OpenEXR's, for a file that declares none
_CHROMATICITY_TOLERANCE = 1e-3
_XYZ_PRIMARIES = (1.0, 0.0, 0.0, 1.0, 0.0, 0.0)  # OpenEXR's chromaticities of XYZ files: R=X, G=Y, B=Z
DATA_ID = "data"  # the Color Interop Forum's colorInteropID of non-colour data


def channel_formats(spec: oiio.ImageSpec) -> tuple[str, ...]:
    """Each channel's pixel type, e.g. ``("half", "half", "half", "float")``."""
    if spec.channelformats:
        return tuple(str(t) for t in spec.channelformats)
    return (str(spec.format),) * spec.nchannels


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
    formats = channel_formats(spec)
    index = {name: i for i, name in enumerate(spec.channelnames) if formats[i] not in INT32_TYPES}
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


def integer_colour_channels(spec: oiio.ImageSpec) -> list[str]:
    """The channels named as colour (R, G, B, layer.R, ...) that are 32-bit integers, e.g. ``["B (uint)"]``:
    :func:`colour_channel_groups` leaves their triple out, and an error should say why."""
    formats = channel_formats(spec)
    return [
        f"{name} ({formats[i]})"
        for i, name in enumerate(spec.channelnames)
        if formats[i] in INT32_TYPES and name.rpartition(".")[2] in ("R", "G", "B", "r", "g", "b")
    ]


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
    try:
        interop = spec.getattribute("colorInteropID")
        named = spec.getattribute("oiio:ColorSpace")
    except UnicodeDecodeError:
        return None, "colorInteropID or oiio:ColorSpace attribute is not valid UTF-8 text"
    if interop == DATA_ID:
        return None, "colorInteropID 'data': non-colour data"
    if interop:
        return str(interop), f"colorInteropID attribute {interop!r}"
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


def declares_by_name(spec: oiio.ImageSpec) -> bool:
    """Whether the header names its colour space (``colorInteropID`` or ``oiio:ColorSpace``) rather than
    giving chromaticities or nothing."""
    try:
        return bool(spec.getattribute("colorInteropID") or spec.getattribute("oiio:ColorSpace"))
    except UnicodeDecodeError:
        return True


@dataclass(frozen=True)
class FileSpace:
    """The RGB that a file's own EXR ``chromaticities`` define, when they match no space relight knows.

    ``chromaticities``: red, green, blue and white x, y as in the file. :meth:`rgb_to_xyz` is the matrix
    to D65 CIE XYZ, as :class:`relight.colorimetry.spaces.WorkingSpace` has it: colour-science's normalised primary
    matrix, then Bradford from the file's white to D65 (as the OCIO configs take ACES to D65). XYZ files
    (primaries (1, 0), (0, 1), (0, 0)) hold tristimulus values: their matrix is diag(white), no
    adaptation, so the usual white (1/3, 1/3) gives the identity.
    """

    chromaticities: tuple[float, ...]

    @property
    def is_xyz(self) -> bool:
        return bool(np.max(np.abs(np.subtract(self.chromaticities[:6], _XYZ_PRIMARIES))) <= _CHROMATICITY_TOLERANCE)

    def __str__(self) -> str:
        what = "XYZ" if self.is_xyz else "RGB"
        return f"the file's own {what} (chromaticities {', '.join(f'{v:g}' for v in self.chromaticities)})"

    def rgb_to_xyz(self) -> np.ndarray:
        """RGB -> D65 XYZ in float64; a ValueError when the chromaticities define no RGB space."""
        from relight.colorimetry.spaces import XYZ_D65, bradford

        c = np.asarray(self.chromaticities, dtype=np.float64)
        primaries, white = c[:6].reshape(3, 2), c[6:]
        if not np.isfinite(c).all() or white[1] <= 0:
            raise ValueError("the white point's y must be a positive number")
        white_xyz = np.array([white[0] / white[1], 1.0, (1.0 - white[0] - white[1]) / white[1]])
        if self.is_xyz:
            return np.diag(white_xyz)
        import colour

        with np.errstate(all="ignore"):
            npm = np.asarray(colour.normalised_primary_matrix(primaries, white), dtype=np.float64)
        if not np.isfinite(npm).all() or abs(np.linalg.det(npm)) < 1e-9:
            raise ValueError("the primaries do not span an RGB space")
        return bradford(white_xyz, XYZ_D65) @ npm


def file_space(spec: oiio.ImageSpec) -> FileSpace | None:
    """The :class:`FileSpace` of a header whose colour space is declared only by chromaticities that
    :func:`detected_space` cannot name; None when the header names its space or has no chromaticities."""
    if detected_space(spec)[0] is not None or spec.getattribute("colorInteropID") == DATA_ID:
        return None
    chroma = spec.getattribute("chromaticities")
    if chroma is None or np.asarray(chroma).shape != (8,):
        return None
    return FileSpace(tuple(float(v) for v in chroma))
