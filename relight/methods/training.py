"""The training side of the accuracy protocol (docs/methods.md, "Training and evaluation protocol").

Every learned or fitted method of relight is fitted, tuned and given its thresholds on these spectra
only; the benchmark (:mod:`relight.bench.data`) evaluates on everything else colour-science ships, and
``tests/test_protocol.py`` checks by value that no evaluation spectrum is in any set here.

- **Reflectances**: the measured sets ColorChecker N Ohta (24), BabelColor Average (24) and the 190
  rawtoaces training patches (:data:`MEASURED`, as :func:`relight.methods.spectral.training_reflectances`
  loads them), plus :func:`synthetic_reflectances`: smooth spectra of the sigmoid-polynomial form of
  Jakob & Hanika 2019 (``colour.recovery.sd_Jakob2019``) with random band-pass, band-stop and edge shapes.
- **Lights** (:func:`training_lights`): CIE A, the D series (D50, D55, D60, D65, D75), FL1-FL12, Planckian
  radiators and CIE daylight over a range of CCTs, and synthetic lights: Planckian and daylight through
  smooth filters (gels), narrow-band multi-LED mixtures, and phosphor-converted white LEDs.

The synthetic spectra are drawn from a fixed seed: the same call gives the same spectra everywhere.
colour-science is imported inside the functions (``import relight`` stays light).
"""

from __future__ import annotations

import functools

import numpy as np

from . import spectral

#: The measured training reflectance sets (colour-science names; rawtoaces: its 190 training patches).
MEASURED = ("ColorChecker N Ohta", "BabelColor Average", "rawtoaces v1 190 patches")
#: The named CIE illuminants that are training lights.
NAMED_LIGHTS = ("A", "D50", "D55", "D60", "D65", "D75", *(f"FL{i}" for i in range(1, 13)))
#: CCTs (K) of the Planckian and CIE daylight training lights.
PLANCKIAN_K = tuple(range(1500, 10001, 250))
DAYLIGHT_K = tuple(range(4000, 25001, 500))
#: How many synthetic spectra of each kind, and the seed they are drawn from.
SYNTHETIC_REFLECTANCES = 1200
SYNTHETIC_LIGHTS = {"filtered": 60, "narrow-band": 60, "phosphor LED": 60}
SEED = 2004


def _grid(cmfs: str) -> np.ndarray:
    return spectral.observer(cmfs)[0]


def _readonly(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


def measured_reflectances(cmfs: str) -> np.ndarray:
    """The 238 measured training reflectances (N, n) on the observer's grid."""
    return spectral.training_reflectances(cmfs)


@functools.lru_cache(maxsize=4)
def synthetic_reflectances(cmfs: str, count: int = SYNTHETIC_REFLECTANCES, seed: int = SEED) -> np.ndarray:
    """Smooth synthetic reflectances (count, n) on the observer's grid, from a fixed seed.

    Each is ``lo + (hi - lo) * S(p(λ))`` with S the sigmoid of Jakob & Hanika 2019
    (``colour.recovery.sd_Jakob2019``, coefficients of a quadratic in λ), a random shape per third:
    a band-pass (a peak at μ, half-width w), a band-stop (a trough), or an edge (a long- or short-pass
    at μ); ``lo`` and ``hi`` bound it inside the range of measured surfaces (0.02-0.95).
    """
    import colour

    rng = np.random.default_rng(seed)
    grid = _grid(cmfs)
    shape = colour.SpectralShape(grid[0], grid[-1], grid[1] - grid[0])
    rows = []
    for i in range(count):
        mu = rng.uniform(380.0, 780.0)
        kind = i % 3
        if kind < 2:  # band-pass (kind 0) or band-stop (kind 1): sharpness * (1 - ((λ - μ) / w)²)
            w = rng.uniform(25.0, 220.0)
            k = rng.uniform(1.0, 12.0) * (1 if kind == 0 else -1)
            c = (-k / w**2, 2 * k * mu / w**2, k * (1 - mu**2 / w**2))
        else:  # an edge: slope * (λ - μ), rising or falling
            slope = rng.uniform(0.01, 0.25) * rng.choice((-1.0, 1.0))
            c = (0.0, slope, -slope * mu)
        s = np.asarray(colour.recovery.sd_Jakob2019(c, shape).values, float)
        lo = rng.uniform(0.02, 0.3)
        hi = rng.uniform(lo + 0.1, 0.95)
        rows.append(lo + (hi - lo) * s)
    return _readonly(np.stack(rows))


@functools.lru_cache(maxsize=4)
def training_reflectances(cmfs: str) -> np.ndarray:
    """Measured and synthetic training reflectances (N, n): what the learned methods are fitted on."""
    return _readonly(np.concatenate([measured_reflectances(cmfs), synthetic_reflectances(cmfs)]))


def _gauss(grid: np.ndarray, peak: float, fwhm: float) -> np.ndarray:
    return np.exp(-0.5 * ((grid - peak) / (fwhm / 2.3548)) ** 2)


def _synthetic_lights(grid: np.ndarray, seed: int) -> dict[str, tuple[str, np.ndarray]]:
    """name -> (family, SPD on ``grid``) of the synthetic training lights."""
    import colour

    rng = np.random.default_rng(seed + 1)
    out = {}
    bases = {
        "3200K": colour.sd_blackbody(3200.0),
        "5600K": colour.sd_CIE_illuminant_D_series(colour.temperature.CCT_to_xy_CIE_D(5600.0)),
        "D65": colour.SDS_ILLUMINANTS["D65"],
    }
    base_spd = {k: spectral.on_grid(sd.wavelengths, sd.values, grid)[0] for k, sd in bases.items()}
    for i in range(SYNTHETIC_LIGHTS["filtered"]):  # a gel: a smooth band-pass or edge, never fully opaque
        base = list(base_spd)[i % len(base_spd)]
        mu = rng.uniform(420.0, 680.0)
        if i % 2:
            f = _gauss(grid, mu, rng.uniform(60.0, 220.0))
        else:
            f = 1 / (1 + np.exp(-(grid - mu) / rng.uniform(10.0, 50.0) * rng.choice((-1.0, 1.0))))
        floor = rng.uniform(0.03, 0.4)
        out[f"gel {i} over {base}"] = ("filtered", base_spd[base] * (floor + (1 - floor) * f))
    for i in range(SYNTHETIC_LIGHTS["narrow-band"]):  # 3 or 4 LED dies: blue, green, (amber), red
        bands = [(440, 480), (505, 560), (570, 600), (605, 650)]
        if i % 2 == 0:
            bands.pop(2)
        spd = sum(
            rng.uniform(0.2, 1.0) * _gauss(grid, rng.uniform(lo, hi), rng.uniform(12.0, 40.0)) for lo, hi in bands
        )
        out[f"multi-LED {i}"] = ("narrow-band", spd + 1e-4)
    for i in range(SYNTHETIC_LIGHTS["phosphor LED"]):  # a blue die and one or two broad phosphors
        spd = _gauss(grid, rng.uniform(435.0, 470.0), rng.uniform(15.0, 30.0)) * rng.uniform(0.3, 1.5)
        spd = spd + _gauss(grid, rng.uniform(530.0, 600.0), rng.uniform(90.0, 160.0))
        if i % 2:
            spd = spd + rng.uniform(0.1, 0.6) * _gauss(grid, rng.uniform(610.0, 660.0), rng.uniform(40.0, 100.0))
        out[f"phosphor LED {i}"] = ("phosphor LED", spd + 1e-4)
    return out


@functools.lru_cache(maxsize=4)
def training_lights(cmfs: str, seed: int = SEED) -> dict[str, tuple[str, np.ndarray]]:
    """Every training light: name -> (family, SPD on the observer's grid, read-only).

    Families: "CIE" (A, D series, FL1-FL12), "Planckian", "daylight", "filtered", "narrow-band",
    "phosphor LED".
    """
    import colour

    grid = _grid(cmfs)
    out = {}
    for name in NAMED_LIGHTS:
        sd = colour.SDS_ILLUMINANTS[name]
        out[name] = ("CIE", spectral.on_grid(sd.wavelengths, sd.values, grid)[0])
    for k in PLANCKIAN_K:
        sd = colour.sd_blackbody(float(k))
        out[f"Planckian {k}K"] = ("Planckian", spectral.on_grid(sd.wavelengths, sd.values, grid)[0])
    for k in DAYLIGHT_K:
        sd = colour.sd_CIE_illuminant_D_series(colour.temperature.CCT_to_xy_CIE_D(float(k)))
        out[f"daylight {k}K"] = ("daylight", spectral.on_grid(sd.wavelengths, sd.values, grid)[0])
    out.update(_synthetic_lights(grid, seed))
    for _, spd in out.values():
        _readonly(spd)
    return out


__all__ = [
    "MEASURED",
    "NAMED_LIGHTS",
    "measured_reflectances",
    "synthetic_reflectances",
    "training_lights",
    "training_reflectances",
]
