"""The reference ColorChecker Classic: its reflectances, its layout, and surface colours under a light.

A chart is read against the same measured spectra the validation plates are rendered from
(:data:`CHART_SPECTRA`, colour-science's ``BabelColor Average``, the mean of 30 charts measured by
BabelColor), so that a chart's reference values can be had under any light, as the chart-fit method
needs. Surface colours are integrated on the CIE 1931 observer's 1 nm grid, each spectrum interpolated
linearly and held constant beyond its ends, as :mod:`relight.illuminants` turns lights into colours.
"""

from __future__ import annotations

import functools

import numpy as np

#: The chart's reflectances: what the plates are rendered with and what a chart is read against.
CHART_SPECTRA = "BabelColor Average"
#: The patches of the neutral row (white 9.5 to black 2), 0-based, in the chart's reading order.
NEUTRALS = tuple(range(18, 24))
#: The chart's flat layout in millimetres (ColorChecker Classic: 279.4 x 215.9 mm, 6 x 4 patches); the
#: pitch and gap are those of OpenCV's mcc chart model (patch 2.5, gap 0.25 units).
CHART_MM = (279.4, 215.9)
PATCH_MM, GAP_MM = 40.0, 4.0


@functools.lru_cache(maxsize=1)
def _observer():
    import colour

    cmfs = colour.MSDS_CMFS["CIE 1931 2 Degree Standard Observer"]
    return np.asarray(cmfs.wavelengths, float), np.asarray(cmfs.values, float)


def observer_wavelengths() -> np.ndarray:
    return _observer()[0]


def on_grid(sd) -> np.ndarray:
    """A spectral distribution on the observer's wavelengths, held constant beyond its ends."""
    wl, _ = _observer()
    return np.interp(wl, np.asarray(sd.wavelengths, float), np.asarray(sd.values, float))


def light_sd(light):
    """A colour-science spectral distribution for a light: a name (CIE illuminant or light source), a CCT
    such as ``"3200K"`` (:func:`relight.illuminants.sd_from_cct`) or an SD, returned as it is."""
    import colour

    if not isinstance(light, str):
        return light
    if light.upper().endswith("K") and light[:-1].replace(".", "", 1).isdigit():
        from ..illuminants import sd_from_cct

        return sd_from_cct(float(light[:-1]))
    return (colour.SDS_ILLUMINANTS.get(light) or colour.SDS_LIGHT_SOURCES[light]).copy()


def surface_rgb(reflectances: np.ndarray, light, space) -> np.ndarray:
    """(N, 3) linear RGB in ``space`` (a :class:`relight.spaces.WorkingSpace`) of N surfaces (reflectances
    (N, observer wavelengths)) under ``light``, scaled so that a perfect white has Y = 1."""
    _, cmfs = _observer()
    power = on_grid(light_sd(light))
    xyz = (np.asarray(reflectances) * power) @ cmfs / (power @ cmfs[:, 1])
    return xyz @ space.xyz_to_rgb.T


@functools.lru_cache(maxsize=4)
def reflectances(name: str = CHART_SPECTRA) -> np.ndarray:
    """(24, wavelengths) reflectances of a colour-science ColorChecker dataset, on the observer's grid."""
    import colour

    spectra = np.stack([on_grid(sd) for sd in colour.SDS_COLOURCHECKERS[name].values()])
    spectra.flags.writeable = False  # cached and shared
    return spectra


def reference_rgb(space, light="D65") -> np.ndarray:
    """(24, 3) the reference chart's patches in ``space`` under ``light`` (a perfect white has Y = 1)."""
    return surface_rgb(reflectances(CHART_SPECTRA), light, space)


def patch_centres_mm() -> np.ndarray:
    """(24, 2) centres of the patches on the flat chart (x right, y down, mm), row by row from dark skin."""
    w, h = CHART_MM
    pitch = PATCH_MM + GAP_MM
    x0 = (w - (6 * PATCH_MM + 5 * GAP_MM)) / 2 + PATCH_MM / 2
    y0 = (h - (4 * PATCH_MM + 3 * GAP_MM)) / 2 + PATCH_MM / 2
    return np.array([(x0 + c * pitch, y0 + r * pitch) for r in range(4) for c in range(6)])


def outline_mm() -> np.ndarray:
    """(4, 2) the chart's outer corners on the flat chart: top-left, top-right, bottom-right, bottom-left."""
    w, h = CHART_MM
    return np.array([[0.0, 0.0], [w, 0.0], [w, h], [0.0, h]])
