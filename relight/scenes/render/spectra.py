"""Spectra on the measured grid (400-700 nm every 4 nm), n-band integration and colour differences.

RGB here is the working space's (lin_rec709 by default) with the D65 white at (1, 1, 1), the same
convention as :func:`relight.maths.coefficients.compute_coefficients`: a reflectance's RGB is its colour under
D65, a light's RGB is relative to D65. The n-band spectral reference averages each spectrum over n
contiguous bands of the grid and weights each band by its integral of the CIE 1931 2° CMFs, so that
n = 76 is the fine (per-sample) reference and smaller n is the approximation whose error is bounded.
"""

from __future__ import annotations

import functools
import itertools
from dataclasses import dataclass

import numpy as np

from relight.scenes.render.scene import cornell_data

#: Wavelengths (nm) of the measured Cornell reflectances; every spectrum is resampled onto them.
GRID = np.arange(400.0, 701.0, 4.0)
STEP = 4.0

#: Lights: white is D65; cyan is D65 through a smooth filter cutting long wavelengths (half at 590 nm,
#: RGB about (0.04, 1, 1.1), the paper's (0, 1, 1) inside the gamut);
#: cornell is the measured luminaire emission.
LIGHTS = ("white", "cyan", "cornell")


def _resample(wavelengths, values) -> np.ndarray:
    """Linear interpolation onto GRID, held constant beyond the data (as the Cornell sources do)."""
    return np.interp(GRID, np.asarray(wavelengths, float), np.asarray(values, float))


@functools.cache
def _colour_sd(kind: str, name: str) -> tuple:
    import colour

    if kind == "cc":
        sd = colour.SDS_COLOURCHECKERS["ColorChecker N Ohta"][name]
    else:
        sd = colour.SDS_ILLUMINANTS[name]
    return tuple(sd.wavelengths), tuple(sd.values)


def reflectance(name: str) -> np.ndarray:
    """A diffuse reflectance on GRID: Cornell ``white``/``red``/``green``/``light_surface``, ``black``,
    or ``cc:<patch>`` from the ColorChecker N Ohta data in colour-science."""
    data = cornell_data()
    if name == "black":
        return np.zeros_like(GRID)
    if name in data["reflectance"] and name != "light_surface":
        return _resample(data["wavelengths_nm"], data["reflectance"][name])
    if name == "light_surface":
        ls = data["reflectance"]["light_surface"]
        return _resample(ls["wavelengths_nm"], ls["values"])
    if name.startswith("cc:"):
        return _resample(*_colour_sd("cc", name[3:]))
    raise ValueError(f"unknown material {name!r}")


def light_spd(name: str) -> np.ndarray:
    """A light's relative SPD on GRID, scaled so that its luminance equals D65's (Y = 1 relative)."""
    d65 = _resample(*_colour_sd("illuminant", "D65"))
    if name == "white":
        spd = d65
    elif name == "cyan":
        spd = d65 / (1.0 + np.exp((GRID - 590.0) / 15.0))
    elif name == "cornell":
        e = cornell_data()["light_emission"]
        spd = _resample(e["wavelengths_nm"], e["values"])
    else:
        raise ValueError(f"unknown light {name!r}; choose one of: {', '.join(LIGHTS)}")
    ybar = _cmfs()[:, 1]
    return spd * (ybar @ d65) / (ybar @ spd)


def cmfs() -> np.ndarray:
    """(N, 3) CIE 1931 2° x̄ȳz̄ on GRID."""
    return _cmfs()


@functools.lru_cache(maxsize=1)
def _cmfs() -> np.ndarray:
    import colour

    cmfs = colour.MSDS_CMFS["CIE 1931 2 Degree Standard Observer"]
    return np.stack([np.interp(GRID, cmfs.wavelengths, cmfs.values[:, i]) for i in range(3)], axis=1)


@dataclass(frozen=True, eq=False)
class Colorimetry:
    """Spectrum -> RGB for a working space, D65 -> (1, 1, 1); and RGB -> XYZ -> CIELAB for ΔE00."""

    rgb_to_xyz: np.ndarray
    space: str

    @functools.cached_property
    def sample_weights(self) -> np.ndarray:
        """(N, 3): RGB of a unit spectral sample, so that rgb(S) = S @ sample_weights."""
        return self._raw / self._white_raw

    @functools.cached_property
    def _raw(self) -> np.ndarray:
        return _cmfs() * STEP @ np.linalg.inv(self.rgb_to_xyz).T

    @functools.cached_property
    def _white_raw(self) -> np.ndarray:
        return light_spd("white") @ self._raw

    @functools.cached_property
    def xyz_matrix(self) -> np.ndarray:
        """(3, 3): RGB -> XYZ, the exact inverse of :meth:`rgb` on spectra (D65's Y = 1): the D65 -> (1, 1, 1)
        normalisation undone, so that every working space gives a spectrum the same XYZ."""
        y_white = float(light_spd("white") @ _cmfs()[:, 1] * STEP)
        return self.rgb_to_xyz * (self._white_raw / y_white)[None, :]

    def rgb(self, spd) -> np.ndarray:
        return np.asarray(spd) @ self.sample_weights

    def xyz(self, rgb) -> np.ndarray:
        return np.asarray(rgb) @ self.xyz_matrix.T

    def to_space(self, rgb, other: Colorimetry) -> np.ndarray:
        """RGB of this space as RGB of ``other`` (through XYZ)."""
        return self.xyz(rgb) @ np.linalg.inv(other.xyz_matrix).T

    def delta_e00(self, rgb, ref, white_y: float) -> np.ndarray:
        """CIE ΔE00 between RGB images, in CIELAB relative to D65 scaled to luminance ``white_y``."""
        import colour

        white = self.xyz(np.ones(3))
        xy = white[:2] / white.sum()
        lab = [colour.XYZ_to_Lab(self.xyz(x) / white_y, xy) for x in (rgb, ref)]
        return colour.difference.delta_E_CIE2000(lab[0], lab[1])  # delta_E(method=) without its dispatch


@functools.lru_cache(maxsize=4)
def colorimetry(space: str = "lin_rec709") -> Colorimetry:
    from relight.colorimetry.spaces import working_space

    return Colorimetry(working_space(space).rgb_to_xyz, space)


@dataclass(frozen=True, eq=False)
class Bands:
    """n contiguous bands of GRID: ``average`` (n, N) turns a spectrum into band means,
    ``weights`` (n, 3) is each band's RGB, so rgb(ρ·L) ≈ (Aρ · AL) @ weights."""

    edges: tuple[int, ...]  # sample indices: band b is GRID[edges[b]:edges[b+1]]
    average: np.ndarray
    weights: np.ndarray

    @property
    def n(self) -> int:
        return len(self.edges) - 1

    def centres(self) -> np.ndarray:
        return np.array([GRID[a:b].mean() for a, b in zip(self.edges[:-1], self.edges[1:], strict=True)])


def bands(n_or_edges, colour_space: Colorimetry) -> Bands:
    """Equal bands (``n`` an int, 1 <= n <= 76) or bands with the given sample-index ``edges``."""
    N = len(GRID)
    if np.isscalar(n_or_edges):
        n = int(n_or_edges)
        if not 1 <= n <= N:
            raise ValueError(f"band count must be in 1..{N}, got {n}")
        edges = tuple(int(e) for e in np.linspace(0, N, n + 1).round())
    else:
        edges = tuple(int(e) for e in n_or_edges)
        if edges[0] != 0 or edges[-1] != N or any(b <= a for a, b in itertools.pairwise(edges)):
            raise ValueError(f"band edges must rise strictly from 0 to {N}, got {edges}")
    n = len(edges) - 1
    average = np.zeros((n, N))
    for b in range(n):
        average[b, edges[b] : edges[b + 1]] = 1.0 / (edges[b + 1] - edges[b])
    weights = (average > 0).astype(float) @ colour_space.sample_weights
    return Bands(edges, average, weights)
