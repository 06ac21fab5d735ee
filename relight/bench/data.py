"""Reflectance and light sets that colour-science ships, and their spectral ground truth.

Sets and their use (stated in every output):

- **training** of ``spectral-fit``: ColorChecker N Ohta, BabelColor Average, rawtoaces v1 190 patches
  (:func:`relight.methods.spectral.training_reflectances`); ``auto`` decides on the first two (48). Never evaluated.
- **evaluation**: CIE 1995 TCS01-14, CIE 2024 TCS, NIST CQS 9.0 VS1-15, NIST CQS 7.4 VS1-15, the PMC
  (skin, food) set: each spectrum kept only if it differs by at least :data:`MIN_DISTANCE` (max over
  wavelengths) from every training spectrum and every spectrum kept before it (the sets share samples).
"""

from __future__ import annotations

import functools

import numpy as np

SPACE = "lin_rec709"
CMFS = "CIE 1931 2 Degree Standard Observer"
MIN_DISTANCE = 0.01
TRAINING = ("ColorChecker N Ohta", "BabelColor Average", "rawtoaces v1 190 patches")
EVALUATION = ("CIE 1995 TCS", "CIE 2024 TCS", "NIST CQS 9.0 VS", "NIST CQS 7.4 VS", "PMC")
QUICK_EVALUATION = ("CIE 1995 TCS", "NIST CQS 9.0 VS")
#: Near-monochromatic lights: studied in stability, left out of the accuracy tasks.
NARROW = ("LPS",)
#: The relighting task's lights (every ordered pair); quick mode uses the first four.
RELIGHT_LIGHTS = (
    "A",
    "FL2",
    "FL11",
    "HPS",
    "D50",
    "FL7",
    "HP1",
    "LED-B3",
    "LED-RGB1",
    "Mercury",
    "3-LED-1 (457/540/605)",
    "4-LED Yellow",
)
QUICK_REFLECT_LIGHTS = ("A", "FL2", "FL11", "HPS", "LED-B3", "Mercury")


def grid() -> np.ndarray:
    from relight.methods import spectral

    return spectral.observer(CMFS)[0]


def _stack(sds) -> np.ndarray:
    from relight.methods import spectral

    g = grid()
    return np.stack([spectral.on_grid(sd.wavelengths, sd.values, g)[0] for sd in sds])


def _raw_set(name: str) -> np.ndarray:
    import colour
    from colour.quality.datasets import SDS_TCS, SDS_VS

    table = {
        "CIE 1995 TCS": lambda: SDS_TCS["CIE 1995"].values(),
        "CIE 2024 TCS": lambda: SDS_TCS["CIE 2024"].values(),
        "NIST CQS 9.0 VS": lambda: SDS_VS["NIST CQS 9.0"].values(),
        "NIST CQS 7.4 VS": lambda: SDS_VS["NIST CQS 7.4"].values(),
        "PMC": lambda: colour.SDS_COLOURCHECKERS["PMC"].values(),
    }
    return _stack(table[name]())


@functools.lru_cache(maxsize=2)
def evaluation_sets(quick: bool = False) -> dict[str, np.ndarray]:
    """name -> reflectances (N, n), deduplicated against training and earlier sets."""
    from relight.methods import spectral

    kept = [spectral.training_reflectances(CMFS)]
    out = {}
    for name in QUICK_EVALUATION if quick else EVALUATION:
        rows = []
        for r in _raw_set(name):
            if all(np.abs(k - r).max(-1).min() >= MIN_DISTANCE for k in kept + ([np.stack(rows)] if rows else [])):
                rows.append(r)
        if rows:
            out[name] = np.stack(rows)
            kept.append(out[name])
    return out


def evaluation_reflectances(quick: bool = False) -> np.ndarray:
    return np.concatenate(list(evaluation_sets(quick).values()))


def reflect_lights(quick: bool = False) -> list[str]:
    """Every named light colour-science ships (CIE illuminants, then light sources), except :data:`NARROW`
    and D65 (the reference white); quick mode: :data:`QUICK_REFLECT_LIGHTS`."""
    if quick:
        return list(QUICK_REFLECT_LIGHTS)
    from relight.illuminants import names

    return [n for n in names() if n not in NARROW and n != "D65"]


def relight_pairs(quick: bool = False) -> list[tuple[str, str]]:
    lights = RELIGHT_LIGHTS[:4] if quick else RELIGHT_LIGHTS
    return [(a, b) for a in lights for b in lights if a != b]


def gaussian(peak: float, fwhm: float, base=None, name: str | None = None):
    """A Gaussian SPD (peak, FWHM in nm) on 360-830 nm, times ``base`` (a SpectralDistribution) if given."""
    import colour

    wl = np.arange(360.0, 831.0)
    values = np.exp(-0.5 * ((wl - peak) / (fwhm / 2.3548)) ** 2)
    if base is not None:
        values = values * np.interp(wl, np.asarray(base.wavelengths, float), np.asarray(base.values, float))
    return colour.SpectralDistribution(dict(zip(wl, values, strict=True)), name=name or f"gauss {peak:g}/{fwhm:g}nm")


def narrow_lights() -> dict[str, object]:
    """Near-monochromatic lights: LPS, narrow-band LEDs (Gaussian, 10-20 nm FWHM), deep gels over tungsten (A)."""
    import colour

    a = colour.SDS_ILLUMINANTS["A"]
    lights = {"LPS (measured)": "LPS"}
    for peak, fwhm in ((450, 20), (530, 20), (590, 10), (630, 15)):
        lights[f"LED {peak} nm, {fwhm} nm FWHM"] = gaussian(peak, fwhm)
    for peak, label in ((460, "blue"), (530, "green"), (620, "red")):
        lights[f"deep {label} gel over A ({peak} nm, 40 nm)"] = gaussian(peak, 40, base=a, name=f"{label} gel")
    return lights


def truth(reflectances: np.ndarray, light, ws) -> np.ndarray:
    """F_L(ρ): the project's spectral colour (relight.methods.spectral.colours_under) of each reflectance under L."""
    from relight.methods import spectral

    return spectral.colours_under(reflectances, spectral.light_on_grid(light, CMFS), ws, CMFS)
