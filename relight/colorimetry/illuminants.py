"""Illuminants: every accepted form of a light, resolved to an RGB colour in a working space.

A light may be given as

- an RGB triple in the working space, used as given: ``(0.4, 0.9, 1.0)`` or ``"0.4,0.9,1.0"``;
- a name: the CIE illuminants (``colour.SDS_ILLUMINANTS``: A, D50, D65, FL1-FL12 also spelt F1-F12,
  FL3.x, HP1-5, LED-B1...) and the measured light sources colour-science ships
  (``colour.SDS_LIGHT_SOURCES``), matched ignoring case and punctuation (``"d-65"``, ``"Illuminant A"``);
- a correlated colour temperature such as ``"3200K"`` or ``"6500 K"`` (see :func:`sd_from_cct`);
- a ``colour.SpectralDistribution``;
- a path to a two-column text file (wavelength in nm, value) as a spectrometer exports it;
- a path to an image map (EXR, HDR, TIFF...) or an (H, W, 3) array: a per-pixel light, already in the
  working space.

A light with a spectrum gets the RGB of that spectrum under the working space's observer, scaled to a
luminance Y = 1: only its colour matters to a relight, and a common scale keeps names comparable.
colour-science is imported inside the functions that need it (it takes about 1.5 s).
"""

from __future__ import annotations

import functools
import os
import re
from dataclasses import dataclass

import numpy as np

from relight.maths.coefficients import DEFAULT_CMFS, canonical_key, resolve_cmfs

#: The CCT range accepted, in kelvin; Planckian below DAYLIGHT_FROM_K, CIE daylight from it.
CCT_RANGE_K = (1000.0, 25000.0)
DAYLIGHT_FROM_K = 4000.0
#: Suffixes read as spectra; any other existing file is read as an image map.
SPD_SUFFIXES = (".csv", ".tsv", ".txt", ".dat", ".spd")
#: The visible range an SPD file must mostly cover, and how much of it.
VISIBLE_NM = (380.0, 780.0)
MIN_COVERAGE = 0.8
MIN_SAMPLES = 5

FORMS = (
    "give r,g,b, a CIE illuminant or light source name (see `relight illuminants`), "
    "a CCT like 3200K, an SPD CSV file (wavelength nm, value), or an image map"
)

_CCT = re.compile(r"^\s*(-?[0-9]+(?:\.[0-9]*)?)\s*k\s*$", re.IGNORECASE)
#: Words people put in front of a name ("CIE Illuminant D65", "Standard illuminant A").
_PREFIXES = ("cieilluminant", "ciestandardilluminant", "standardilluminant", "illuminant", "cie")


@dataclass(frozen=True, eq=False)
class Illuminant:
    """A resolved light.

    Attributes
    ----------
    name : str
        What the light was called (the canonical name for a named light).
    rgb : numpy.ndarray
        Shape (3,), float64, in the working space; the mean of ``map`` for an image map.
    sd : colour.SpectralDistribution or None
        The spectrum when one is known (names, CCTs, SPD files and objects); methods that need spectra
        use it.
    map : numpy.ndarray or None
        A per-pixel light (H, W, 3) float32 in the working space, for image maps.
    kind : str
        Which form it came from: "rgb", "cie", "light source", "cct", "spd file", "sd" or "map".
    """

    name: str
    rgb: np.ndarray
    sd: object | None = None
    map: np.ndarray | None = None
    kind: str = "rgb"

    def __repr__(self) -> str:
        shape = "" if self.map is None else f", map {self.map.shape[1]}x{self.map.shape[0]}"
        return f"Illuminant({self.name!r}, {self.kind}, rgb={np.round(self.rgb, 6).tolist()}{shape})"


def _bad(spec, reason: str | None = None) -> ValueError:
    what = reason or f"unknown illuminant {spec!r}"
    return ValueError(f"{what}: {FORMS}")


def _readonly(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False  # shared by callers and caches: nobody may change a resolved light
    return a


# --- names ---------------------------------------------------------------------------------------


@functools.lru_cache(maxsize=1)
def _catalogue() -> dict[str, tuple[str, str]]:
    """canonical key -> (colour-science name, kind) for every named light."""
    import colour

    table = {canonical_key(n): (n, "cie") for n in colour.SDS_ILLUMINANTS}
    for n in colour.SDS_LIGHT_SOURCES:
        table.setdefault(canonical_key(n), (n, "light source"))  # the CIE table wins a clash
    return table


def _lookup(name: str) -> tuple[str, str] | None:
    table = _catalogue()
    key = canonical_key(name)
    candidates = [key] + [key[len(p) :] for p in _PREFIXES if key.startswith(p) and len(key) > len(p)]
    for k in candidates:
        if k in table:
            return table[k]
        if re.fullmatch(r"f[0-9]+", k) and "fl" + k[1:] in table:  # "F2" is the older name of FL2
            return table["fl" + k[1:]]
    return None


def names() -> list[str]:
    """Every illuminant name accepted: the CIE illuminants, then the light sources colour-science ships."""
    return [name for name, _ in _catalogue().values()]


def _named_sd(name: str):
    import colour

    return (colour.SDS_ILLUMINANTS.get(name) or colour.SDS_LIGHT_SOURCES[name]).copy()


def describe(cmfs: str = DEFAULT_CMFS) -> list[tuple[str, str, str]]:
    """Rows (name, kind, note) for listing: the note gives the CCT (Ohno 2013) and Duv of each light."""
    import colour

    rows = []
    for name, kind in _catalogue().values():
        xyz = _named_xyz(name, resolve_cmfs(cmfs))
        cct, duv = colour.uv_to_CCT(colour.xy_to_UCS_uv(colour.XYZ_to_xy(xyz)), method="Ohno 2013")
        rows.append((name, kind, f"CCT {cct:.0f} K, Duv {duv:+.4f}"))
    return rows


# --- spectra -> RGB ------------------------------------------------------------------------------


def _sd_xyz(wavelengths, values, cmfs_name: str) -> np.ndarray:
    """XYZ of a spectrum, normalised to Y = 1.

    The spectrum is interpolated linearly onto the observer's 1 nm grid and held constant beyond its
    ends (as colour-science extrapolates, and as :mod:`relight.maths.coefficients` weights by the white):
    linear interpolation never rings on a sparse or spiky measurement, as a Sprague fit can.
    """
    import colour

    observer = colour.MSDS_CMFS[cmfs_name]
    spectrum = np.interp(observer.wavelengths, np.asarray(wavelengths, float), np.asarray(values, float))
    xyz = observer.values.T @ spectrum
    if not xyz[1] > 0:
        raise ValueError("the spectrum has no luminance under the observer (all zero in the visible range)")
    return xyz / xyz[1]


@functools.lru_cache(maxsize=512)
def _named_xyz(name: str, cmfs_name: str) -> np.ndarray:
    sd = _named_sd(name)
    return _readonly(_sd_xyz(sd.wavelengths, sd.values, cmfs_name))


def _xyz_to_rgb(xyz: np.ndarray, space, cmfs_name: str) -> np.ndarray:
    """Working-space RGB of a light's XYZ, with D65 exactly (1, 1, 1) and luminance Y = 1.

    ``space.xyz_to_rgb @ xyz`` alone puts D65 at (1, 1, 1) only to the rounding of the space's white
    (about 1e-4 for the CIE 1931 observer) and visibly off for another observer. Each channel is
    therefore divided by D65's, as :func:`relight.maths.coefficients.compute_coefficients` normalises its
    colour matching functions, so that D65 stays the neutral element of the operators; the result is
    then scaled to the space's Y = 1.
    """
    white = space.xyz_to_rgb @ _named_xyz("D65", cmfs_name)
    rgb = (space.xyz_to_rgb @ xyz) / white
    return rgb / (space.rgb_to_xyz @ rgb)[1]


def sd_from_cct(cct: float):
    """The spectrum of a correlated colour temperature in kelvin.

    Below 4000 K it is Planck's black body (``colour.sd_blackbody``); from 4000 K to 25000 K it is CIE
    daylight (``colour.sd_CIE_illuminant_D_series``) at the daylight-locus chromaticity of that CCT
    (``colour.temperature.CCT_to_xy_CIE_D``), the convention of D50, D65 and of camera white balance.
    The two meet at 4000 K with a small green step (daylight lies above the Planckian locus there).

    Raises
    ------
    ValueError
        Outside 1000-25000 K.
    """
    import colour

    lo, hi = CCT_RANGE_K
    if not (np.isfinite(cct) and lo <= cct <= hi):
        raise ValueError(f"CCT {cct:g} K is out of range: give {lo:.0f}-{hi:.0f} K")
    if cct < DAYLIGHT_FROM_K:
        sd = colour.sd_blackbody(cct)
    else:
        sd = colour.sd_CIE_illuminant_D_series(colour.temperature.CCT_to_xy_CIE_D(cct))
    sd.name = f"{cct:g}K"
    return sd


@functools.lru_cache(maxsize=256)
def _cct_xyz(cct: float, cmfs_name: str) -> np.ndarray:
    sd = sd_from_cct(cct)
    return _readonly(_sd_xyz(sd.wavelengths, sd.values, cmfs_name))


def read_spd(path) -> tuple[np.ndarray, np.ndarray]:
    """Read a two-column spectrum file: wavelength (nm), value; one header line allowed.

    Columns may be separated by commas, semicolons, tabs or spaces; blank lines and ``#`` comments are
    skipped. The wavelengths must increase, the values be finite and non-negative, and the samples
    (at least 5) cover most of 380-780 nm.
    """
    path = os.fspath(path)
    rows, header_seen = [], False
    with open(path, encoding="utf-8-sig", errors="replace") as f:  # -sig: spreadsheets write a BOM
        for number, line in enumerate(f, 1):
            line = line.split("#", 1)[0].strip()
            if not line:
                continue
            fields = [x for x in re.split(r"[,;\s]+", line) if x]
            try:
                values = [float(x) for x in fields]
            except ValueError:
                if rows or header_seen:
                    raise ValueError(f"SPD file {path}, line {number}: not two numbers: {line[:40]!r}") from None
                header_seen = True  # the one header line a spectrometer writes
                continue
            if len(values) != 2:
                raise ValueError(f"SPD file {path}, line {number}: expected 2 columns (wavelength nm, value)")
            rows.append(values)
    if len(rows) < MIN_SAMPLES:
        raise ValueError(f"SPD file {path}: {len(rows)} samples; need at least {MIN_SAMPLES} (wavelength nm, value)")
    wl, val = np.array(rows).T
    if not np.all(np.isfinite(wl)) or not np.all(np.diff(wl) > 0):
        raise ValueError(f"SPD file {path}: wavelengths must be finite and strictly increasing")
    if not np.all(np.isfinite(val)) or np.any(val < 0):
        raise ValueError(f"SPD file {path}: values must be finite and non-negative")
    lo, hi = VISIBLE_NM
    covered = max(0.0, min(wl[-1], hi) - max(wl[0], lo)) / (hi - lo)
    if covered < MIN_COVERAGE:
        raise ValueError(
            f"SPD file {path}: covers {wl[0]:g}-{wl[-1]:g} nm, under {MIN_COVERAGE:.0%} of {lo:g}-{hi:g} nm "
            "(are the wavelengths in nm?)"
        )
    if not np.any(val > 0):
        raise ValueError(f"SPD file {path}: all values are zero")
    return wl, val


# --- image maps ----------------------------------------------------------------------------------


def read_map(path) -> np.ndarray:
    """An image map as (H, W, 3) float32: R, G, B by name (of any layer), else the first three, else grey.

    The pixels are taken as they are, in the working space (no colour conversion); only the first
    subimage is read.
    """
    import OpenImageIO as oiio

    path = os.fspath(path)
    buf = oiio.ImageBuf(path)
    if buf.has_error:
        raise ValueError(f"cannot read image map {path}: {buf.geterror().splitlines()[0]}")
    names = [n.rsplit(".", 1)[-1].upper() for n in buf.spec().channelnames]
    pixels = buf.get_pixels(oiio.FLOAT)
    if pixels is None or buf.has_error:
        raise ValueError(f"cannot read image map {path}: {buf.geterror().splitlines()[0]}")
    pixels = pixels.reshape(buf.spec().height, buf.spec().width, -1)
    if all(c in names for c in "RGB"):
        pixels = pixels[..., [names.index(c) for c in "RGB"]]
    elif pixels.shape[-1] >= 3:
        pixels = pixels[..., :3]
    else:
        pixels = np.repeat(pixels[..., :1], 3, axis=-1)  # a one-channel mask: a grey light
    return np.ascontiguousarray(pixels, dtype=np.float32)


def resample_map(light_map: np.ndarray, height: int, width: int) -> np.ndarray:
    """A map resized to (height, width, 3) with bilinear interpolation (the map itself if already so)."""
    if light_map.shape[:2] == (height, width):
        return light_map
    import cv2

    out = cv2.resize(np.ascontiguousarray(light_map, np.float32), (width, height), interpolation=cv2.INTER_LINEAR)
    return out.reshape(height, width, 3)


def _from_map(light_map: np.ndarray, name: str) -> Illuminant:
    if light_map.ndim != 3 or light_map.shape[-1] != 3 or light_map.size == 0:
        raise ValueError(f"illuminant map {name}: expected an (H, W, 3) image, got shape {light_map.shape}")
    if not np.all(np.isfinite(light_map)):
        raise ValueError(f"illuminant map {name}: it holds NaN or infinite pixels")
    rgb = light_map.mean(axis=(0, 1), dtype=np.float64)
    if not np.any(rgb):
        raise ValueError(f"illuminant map {name}: it is black (a light of zero cannot be divided by)")
    return Illuminant(name, _readonly(rgb), None, _readonly(light_map), "map")


# --- resolve -------------------------------------------------------------------------------------


def _from_triple(values, spec) -> Illuminant:
    rgb = np.array(values, dtype=np.float64)
    if not np.all(np.isfinite(rgb)):
        raise _bad(spec, f"illuminant {spec!r} is not finite")
    if not np.any(rgb):
        raise _bad(spec, f"illuminant {spec!r} is black (a light of zero cannot be divided by)")
    return Illuminant(",".join(f"{v:g}" for v in rgb), _readonly(rgb), None, None, "rgb")


_SEPARATORS = re.compile(r"[,;\s]+")
_NUMBERS = re.compile(r"[0-9.,;\s()\[\]+-]*[0-9][0-9.,;\s()\[\]+-]*")  # numbers, but not three


def parse_rgb(text: str, what: str = "r,g,b") -> tuple[float, float, float]:
    """Three finite numbers from ``"r,g,b"`` (commas, semicolons or spaces; brackets allowed): the one
    parser of r,g,b text, for lights, ``--alpha`` and the service's parameters alike.

    >>> parse_rgb("0.4, 0.9,1")
    (0.4, 0.9, 1.0)
    >>> parse_rgb("(1 0.5 0)")
    (1.0, 0.5, 0.0)
    """
    from relight.errors import UsageError

    fields = [x for x in _SEPARATORS.split(str(text).strip().strip("()[]")) if x]
    try:
        values = tuple(float(x) for x in fields)
    except ValueError:
        values = ()
    if len(values) != 3 or not all(np.isfinite(values)):
        raise UsageError(f"{what} must be three finite numbers r,g,b, got {text!r}")
    return values


def _parse_triple(text: str):
    """Three numbers from ``text``, or None when it is not a triple (then it may be a name or a file)."""
    from relight.errors import UsageError

    try:
        return list(parse_rgb(text))
    except UsageError:
        return None


def _non_finite_triple(text: str) -> bool:
    """Whether ``text`` is three numbers of which one is not finite (``inf,1,1``): no name, CCT or file."""
    fields = [x for x in _SEPARATORS.split(str(text).strip().strip("()[]")) if x]
    try:
        values = [float(x) for x in fields]
    except ValueError:
        return False
    return len(values) == 3 and not all(np.isfinite(values))


def check_form(spec, *, files: bool = True, what: str = "illuminant") -> str:
    """The form of a light without resolving it: "rgb", "cct", "name", "file", "spectrum" or "map".

    Raises :class:`relight.errors.UnknownName` for text that is none of them, and
    :class:`relight.errors.UsageError` for a file when ``files`` is False (a service opens no files) or
    for a bad triple or CCT.
    """
    from relight.errors import UnknownName, UsageError

    if isinstance(spec, Illuminant):
        return spec.kind
    if isinstance(spec, (tuple, list)) or (isinstance(spec, np.ndarray) and spec.ndim <= 1):
        try:
            _from_triple(np.array(spec, dtype=np.float64).reshape(3), spec)
        except (TypeError, ValueError) as exc:
            raise UsageError(f"{what}: {exc}") from None
        return "rgb"
    if isinstance(spec, np.ndarray):
        return "map"
    if not isinstance(spec, (str, os.PathLike)):
        return "spectrum"
    text = os.fspath(spec).strip()
    if (values := _parse_triple(text)) is not None:
        try:
            _from_triple(values, spec)
        except ValueError as exc:
            raise UsageError(f"{what}: {exc}") from None
        return "rgb"
    if _non_finite_triple(text):
        raise UsageError(f"{what}: illuminant {text!r} is not finite: a light is three finite numbers r,g,b")
    if _NUMBERS.fullmatch(text):
        raise UsageError(f"{what}: illuminant {text!r} is not 3 numbers")
    if match := _CCT.match(text):
        lo, hi = CCT_RANGE_K
        if not lo <= float(match.group(1)) <= hi:
            raise UsageError(f"{what}: CCT {text!r} is out of range {lo:.0f}-{hi:.0f} K")
        return "cct"
    if not isinstance(spec, os.PathLike) and _lookup(text):
        return "name"
    is_file = isinstance(spec, os.PathLike) or os.path.exists(text) or os.sep in text
    if is_file or re.search(r"\.[a-z][a-z0-9]*$", text, re.IGNORECASE):
        if not files:
            raise UsageError(f"{what}: {text!r}: lights from files (SPDs, image maps) are not accepted here")
        if not os.path.isfile(text):
            raise UnknownName(f"{what}: illuminant file not found: {text}")
        return "file"
    import difflib  # only for an unknown name's suggestion

    close = difflib.get_close_matches(canonical_key(text), list(_catalogue()), n=1, cutoff=0.6)
    hint = f" (did you mean {_catalogue()[close[0]][0]}?)" if close else ""
    raise UnknownName(f"{what}: unknown illuminant {text!r}{hint}; {FORMS}")


def _from_sd(sd, name: str, kind: str, space, cmfs_name: str, xyz=None) -> Illuminant:
    if xyz is None:
        values = np.asarray(sd.values, dtype=np.float64)
        if values.size < 2 or not np.all(np.isfinite(values)) or np.any(values < 0):
            raise ValueError(f"spectrum {name!r}: values must be finite and non-negative")
        xyz = _sd_xyz(sd.wavelengths, values, cmfs_name)
    return Illuminant(name, _readonly(_xyz_to_rgb(xyz, space, cmfs_name)), sd, None, kind)


def resolve(spec, space, *, cmfs: str = DEFAULT_CMFS) -> Illuminant:
    """Resolve any accepted form of a light to an :class:`Illuminant` in a working space.

    Parameters
    ----------
    spec : tuple, list, numpy.ndarray, str, os.PathLike, colour.SpectralDistribution or Illuminant
        An RGB triple in the working space (used as given); a string ``"r,g,b"``; a CIE illuminant or
        light source name (see :func:`names`); a CCT such as ``"3200K"`` (see :func:`sd_from_cct`); a
        spectrum; a path to an SPD text file (see :func:`read_spd`) or to an image map (see
        :func:`read_map`); an (H, W, 3) array as a map. A name is tried before a file: write ``./A`` for
        a file called ``A``.
    space : relight.colorimetry.spaces.WorkingSpace or str
        The working space, or its name in the built-in config.
    cmfs : str
        The observer that turns spectra into colours.

    Returns
    -------
    Illuminant
        Spectral lights are scaled to luminance Y = 1 in the space, with D65 at (1, 1, 1).

    Raises
    ------
    ValueError
        One line saying what is wrong and which forms are accepted.
    """
    if isinstance(spec, Illuminant):
        return spec
    if isinstance(space, str):
        from relight.colorimetry.spaces import (
            working_space,  # not `from . import spaces`: relight.colorimetry.spaces is a function
        )

        space = working_space(space)
    cmfs_name = resolve_cmfs(cmfs)

    if isinstance(spec, (tuple, list)) or (isinstance(spec, np.ndarray) and spec.ndim <= 1):
        try:
            values = np.array(spec, dtype=np.float64).reshape(3)
        except (TypeError, ValueError):
            raise _bad(spec, f"illuminant {spec!r} is not 3 numbers") from None
        return _from_triple(values, spec)
    if isinstance(spec, np.ndarray):
        return _from_map(np.ascontiguousarray(spec, dtype=np.float32), "array")
    if isinstance(spec, os.PathLike):
        return _from_file(os.fspath(spec), space, cmfs_name)
    if not isinstance(spec, str):
        if type(spec).__module__.split(".")[0] == "colour":
            import colour

            if isinstance(spec, colour.SpectralDistribution):
                return _from_sd(spec, spec.name or "spectrum", "sd", space, cmfs_name)
        raise _bad(spec, f"cannot use a {type(spec).__name__} as an illuminant")

    text = spec.strip()
    if (values := _parse_triple(text)) is not None:
        return _from_triple(values, spec)
    if _non_finite_triple(text):
        raise _bad(spec, f"illuminant {spec!r} is not finite")
    if _NUMBERS.fullmatch(text):
        raise _bad(spec, f"illuminant {spec!r} is not 3 numbers")
    if match := _CCT.match(text):
        cct = float(match.group(1))
        lo, hi = CCT_RANGE_K
        if not lo <= cct <= hi:
            raise _bad(spec, f"CCT {text!r} is out of range {lo:.0f}-{hi:.0f} K")
        return _from_sd(sd_from_cct(cct), f"{cct:g}K", "cct", space, cmfs_name, _cct_xyz(cct, cmfs_name))
    if found := _lookup(text):
        name, kind = found
        return _from_sd(_named_sd(name), name, kind, space, cmfs_name, _named_xyz(name, cmfs_name))
    if os.path.exists(text) or os.sep in text or re.search(r"\.[a-z][a-z0-9]*$", text, re.IGNORECASE):
        return _from_file(text, space, cmfs_name)
    import difflib  # only for an unknown name's suggestion

    close = difflib.get_close_matches(canonical_key(text), list(_catalogue()), n=1, cutoff=0.6)
    hint = f" (did you mean {_catalogue()[close[0]][0]}?)" if close else ""
    raise _bad(spec, f"unknown illuminant {spec!r}{hint}")


def _from_file(path: str, space, cmfs_name: str) -> Illuminant:
    if not os.path.isfile(path):
        raise _bad(path, f"illuminant file not found: {path}")
    stem = os.path.basename(path)
    if path.lower().endswith(SPD_SUFFIXES):
        import colour

        wl, val = read_spd(path)
        sd = colour.SpectralDistribution(val, wl, name=stem)
        return _from_sd(sd, stem, "spd file", space, cmfs_name, _sd_xyz(wl, val, cmfs_name))
    return _from_map(read_map(path), stem)
