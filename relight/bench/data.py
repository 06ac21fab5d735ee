"""The evaluation side of the accuracy protocol: reflectance and light sets, families, spectral ground truth.

Training data (:mod:`relight.methods.training`: ColorChecker N Ohta, BabelColor Average, rawtoaces v1
190 patches and synthetic reflectances; CIE A, the D series, FL1-FL12, Planckian, daylight and synthetic
lights) is never evaluated. Evaluation is everything else colour-science ships:

- **reflectances**: CIE 1995 and 2024 TCS, NIST CQS 9.0 and 7.4 VS, PMC (skin, food), ISO 17321-1: each
  spectrum kept only if it differs by at least :data:`MIN_DISTANCE` (max over wavelengths) from every
  training spectrum and every spectrum kept before it (the sets share samples; ISO 17321-1 is a
  ColorChecker and none of its patches is kept);
- **lights**: every CIE illuminant that is not a training light (B, C, E, FL3.1-15, HP1-5, LED-*, ID50,
  ID65, ISO 7589) and every light source of ``colour.SDS_LIGHT_SOURCES``, each kept only if its SPD (on
  380-780 nm, scaled to the same luminance) differs by at least :data:`MIN_LIGHT_DISTANCE` of its peak
  from every training light, from the Planckian and daylight spectra at its own CCT, and from every
  evaluation light kept before it (SA is CIE A; Incandescent and 60 A/W are within 2.3% of A; SC is C);
  LPS, nearly monochromatic, is in the stability study.

Each evaluation light has a family (:func:`family`) for the per-family tables.
"""

from __future__ import annotations

import functools

import numpy as np

SPACE = "lin_rec709"
CMFS = "CIE 1931 2 Degree Standard Observer"
MIN_DISTANCE = 0.01
MIN_LIGHT_DISTANCE = 0.03
VISIBLE = (380.0, 780.0)
TRAINING = ("ColorChecker N Ohta", "BabelColor Average", "rawtoaces v1 190 patches", "synthetic (Jakob 2019 form)")
EVALUATION = ("CIE 1995 TCS", "CIE 2024 TCS", "NIST CQS 9.0 VS", "NIST CQS 7.4 VS", "PMC", "ISO 17321-1")
QUICK_EVALUATION = ("CIE 1995 TCS", "NIST CQS 9.0 VS")
#: Near-monochromatic lights: studied in stability, left out of the accuracy tasks.
NARROW = ("LPS",)
#: Light families, first match wins: (family, name prefixes or names).
FAMILIES = (
    ("multi-chip LED", ("LED-RGB", "3-LED", "4-LED")),
    ("phosphor LED", ("LED-", "PHOS-", "Phosphor LED", "Luxeon")),
    (
        "high-intensity discharge",
        ("HP", "Super HPS", "Mercury", "Metal Halide", "C100S54", "H38", "MHC100", "SDW-T", "Kinoton"),
    ),
    ("incandescent", ("ISO 7589 Studio", "ISO 7589 Sensitometric Studio", "ISO 7589 Photoflood",
                      "ISO 7589 Sensitometric Photoflood", "ISO 7589 Sensitometric Printer", "Neodimium")),
    ("daylight and CIE broadband", ("B", "C", "E", "ID50", "ID65", "ISO 7589", "SC")),
    ("fluorescent", ("FL3.", "Philips", "T8 ", "Thorn", "Cool White", "Daylight FL", "Triphosphor", "F32", "F34",
                     "F40", "Natural")),
)  # fmt: skip
#: The quick run's lights (every ordered pair): one or two per family.
QUICK_LIGHTS = ("HPS", "LED-B3", "FL3.8", "3-LED-1 (457/540/605)", "ID50")
#: The full run's relighting pairs: this many ordered pairs of evaluation lights, drawn from this seed.
RELIGHT_PAIRS, PAIR_SEED = 1000, 2004


def family(name: str) -> str:
    """The family of an evaluation light (:data:`FAMILIES`)."""
    for fam, names in FAMILIES:
        if any(name == n or (len(n) > 1 and name.startswith(n)) for n in names):  # "B", "C", "E": exact
            return fam
    raise KeyError(f"no family for the light {name!r}")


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
        "ISO 17321-1": lambda: colour.SDS_COLOURCHECKERS["ISO 17321-1"].values(),
    }
    return _stack(table[name]())


def nearest_distance(rows: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """For each row (N, n), the smallest max-over-wavelengths difference to any reference row (M, n)."""
    out = np.full(len(rows), np.inf)
    for i in range(0, len(reference), 256):  # bounded temporaries against the large training set
        out = np.minimum(out, np.abs(rows[:, None] - reference[None, i : i + 256]).max(-1).min(-1))
    return out


@functools.lru_cache(maxsize=2)
def evaluation_sets(quick: bool = False) -> dict[str, np.ndarray]:
    """name -> reflectances (N, n), deduplicated against every training set and earlier sets (an empty set
    is left out)."""
    from relight.methods import training

    kept = [training.training_reflectances(CMFS)]
    out = {}
    for name in QUICK_EVALUATION if quick else EVALUATION:
        rows = []
        for r in _raw_set(name):
            if all(nearest_distance(r[None], k)[0] >= MIN_DISTANCE for k in kept + ([np.stack(rows)] if rows else [])):
                rows.append(r)
        if rows:
            out[name] = np.stack(rows)
            kept.append(out[name])
    return out


def evaluation_reflectances(quick: bool = False) -> np.ndarray:
    return np.concatenate(list(evaluation_sets(quick).values()))


def light_shape(spd: np.ndarray) -> np.ndarray:
    """An SPD on the observer's grid restricted to 380-780 nm and scaled to luminance 1: the form two lights
    are compared in (:func:`light_distance`)."""
    from relight.methods import spectral

    g, xyz = spectral.observer(CMFS)
    visible = (g >= VISIBLE[0]) & (g <= VISIBLE[1])
    return (spd / (xyz[:, 1] @ spd))[..., visible]


def light_distance(spd: np.ndarray, others: np.ndarray) -> np.ndarray:
    """max |a - b| / max a over 380-780 nm, the SPDs scaled to the same luminance: (M,) for others (M, n)."""
    a, b = light_shape(spd), np.stack([light_shape(o) for o in np.atleast_2d(others)])
    return np.abs(b - a).max(-1) / a.max()


def _named_spd(name: str) -> np.ndarray:
    import colour

    from relight.methods import spectral

    sd = colour.SDS_ILLUMINANTS.get(name) or colour.SDS_LIGHT_SOURCES[name]
    return spectral.on_grid(sd.wavelengths, sd.values, grid())[0]


def _cct_twins(spd: np.ndarray) -> np.ndarray:
    """The Planckian and (from 4000 K) daylight SPDs at a light's own CCT (Ohno 2013): training lights of
    any CCT count as training."""
    import colour

    from relight.methods import spectral

    _, xyz = spectral.observer(CMFS)
    cct, _ = colour.uv_to_CCT(colour.xy_to_UCS_uv(colour.XYZ_to_xy(xyz.T @ spd)), method="Ohno 2013")
    cct = float(np.clip(cct, 1000.0, 25000.0))
    twins = [colour.sd_blackbody(cct)]
    if cct >= 4000:
        twins.append(colour.sd_CIE_illuminant_D_series(colour.temperature.CCT_to_xy_CIE_D(cct)))
    return np.stack([spectral.on_grid(sd.wavelengths, sd.values, grid())[0] for sd in twins])


@functools.lru_cache(maxsize=1)
def light_screening() -> dict[str, tuple[float, str]]:
    """Every candidate evaluation light -> (distance to the nearest training light, which one)."""
    import colour

    from relight.methods import training

    bank = training.training_lights(CMFS)
    names, spds = list(bank), np.stack([s for _, s in bank.values()])
    out = {}
    candidates = [n for n in colour.SDS_ILLUMINANTS if n not in training.NAMED_LIGHTS]
    candidates += [n for n in colour.SDS_LIGHT_SOURCES if n not in NARROW]
    for name in candidates:
        spd = _named_spd(name)
        d = light_distance(spd, spds)
        twins = light_distance(spd, _cct_twins(spd))
        if twins.min() < d.min():
            out[name] = (float(twins.min()), "Planckian or daylight at its CCT")
        else:
            out[name] = (float(d.min()), names[int(d.argmin())])
    return out


@functools.lru_cache(maxsize=2)
def evaluation_lights(quick: bool = False) -> tuple[str, ...]:
    """The evaluation lights (names), screened against the training lights; quick: :data:`QUICK_LIGHTS`."""
    if quick:
        return QUICK_LIGHTS
    kept, spds = [], []
    for name, (d, _) in light_screening().items():
        spd = _named_spd(name)
        if d >= MIN_LIGHT_DISTANCE and (not spds or light_distance(spd, np.stack(spds)).min() >= MIN_LIGHT_DISTANCE):
            kept.append(name)  # not a training light, nor a copy of an evaluation light kept before (SC is C)
            spds.append(spd)
    return tuple(kept)


def reflect_lights(quick: bool = False) -> list[str]:
    """The reflection task's lights (D65 -> each): the evaluation lights."""
    return list(evaluation_lights(quick))


def relight_pairs(quick: bool = False) -> list[tuple[str, str]]:
    """The relighting task's ordered pairs of evaluation lights: all of them in quick mode, else
    :data:`RELIGHT_PAIRS` drawn from :data:`PAIR_SEED` (of 93 x 92)."""
    lights = evaluation_lights(quick)
    pairs = [(a, b) for a in lights for b in lights if a != b]
    if quick or len(pairs) <= RELIGHT_PAIRS:
        return pairs
    drawn = np.random.default_rng(PAIR_SEED).choice(len(pairs), RELIGHT_PAIRS, replace=False)
    return [pairs[i] for i in sorted(drawn)]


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
