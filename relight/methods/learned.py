"""``cat:learned``: a von Kries relight in sensors learned for relighting, from the lights' RGB only.

Bradford, CAT02 and CAT16 are von Kries transforms in a cone-like space T fitted to corresponding-colour
data: ``M = T⁻¹ diag(T t / T s) T`` (XYZ; s, t the two lights). ``cat:learned`` keeps that form with
:data:`SENSORS` learned sensors instead of three, ``M = T⁺ diag(T t / T s) T`` (T⁺ the pseudo-inverse of
the 4x3 T, T⁺ T = I), which still maps white to white exactly (M s = t), a light to itself to the
identity, and scales with the lights (M(k s, t) = M(s, t) / k); the fourth sensor gives the diagonal one
more degree of freedom than a cone space has. One property of a von Kries transform it does not keep:
**invertibility**. M(t, s) M(s, t) = T⁺ diag(g)⁻¹ (T T⁺) diag(g) T, and T T⁺ is a projection onto a
3-dimensional subspace of the four sensors, so the round trip is the identity only when the gains
g = T t / T s are all equal (two lights of one chromaticity) or, for three sensors, always: D65 -> A -> D65
keeps a grey (D65's own white) but its matrix is off the identity by 0.013, 3200 K -> 10000 K -> 3200 K by
0.12 (``tests/test_guard.py``; docs/stability.md counts it in the round-trip column). T is learned for
relighting itself (spectral sharpening, Finlayson, Drew & Funt 1994, fitted by optimisation rather than
derived): it minimises the mean CIEDE2000
of relights between pairs of training lights (:func:`relight.methods.training.training_lights`: CIE A, the
D series, FL1-FL12, Planckian, daylight, filtered, narrow-band and phosphor-LED lights) over the 238
measured training reflectances, the truth being each reflectance's spectral colour under the new light.
Nothing of the evaluation data is used (docs/methods.md, the protocol).

T is fitted once by ``python scripts/make_learned.py cat`` (several minutes) and shipped in
``relight/data/learned_cat.json`` with the objective it reached; ``tests/test_learned.py`` recomputes the
objective at the shipped T and checks it is a minimum along random directions. Planning is a few 3x3
products: the method needs only the lights' RGB and works in any working space (through XYZ).
"""

from __future__ import annotations

import functools
import json
from pathlib import Path

import numpy as np

from relight.colorimetry import guard

from .base import Context, Method, Plan, fmt, global_only

DATA = Path(__file__).resolve().parents[1] / "data" / "learned_cat.json"
#: How many sensors: 4 validated better than 3 and 5 on training lights held out from the fit
#: (docs/methods.md, ``python benchmarks/study_training.py``).
SENSORS = 4
#: The training pairs: this many ordered pairs of distinct training lights, drawn from this seed.
PAIRS, PAIR_SEED = 1200, 2004
#: The subsample a further sensor is first fitted on: this many pairs, drawn from this seed.
WARM_PAIRS, WARM_SEED = 400, 1
#: scipy's soft-L1 loss scale (ΔE00): quadratic below, linear above, so the fit approaches the mean ΔE00.
LOSS_SCALE = 2.0
#: The space the training colours are computed in (the result, T on XYZ, does not depend on it).
FIT_SPACE = "lin_rec709"
CMFS = "CIE 1931 2 Degree Standard Observer"


@functools.lru_cache(maxsize=4)
def read_fit(path: Path) -> dict:
    """A shipped fit (``relight/data/learned_*.json``): its parameters and the objective it reached."""
    with open(path, encoding="utf-8") as f:
        return json.load(f)


def fitted_array(path: Path, key: str) -> np.ndarray:
    """The parameters ``key`` of the shipped fit at ``path``, as a read-only float64 array."""
    a = np.array(read_fit(path)[key], dtype=np.float64)
    a.flags.writeable = False
    return a


def shipped() -> dict:
    """The shipped fit: {"matrix_xyz": T (k x 3 list), "objective": ..., ...}."""
    return read_fit(DATA)


def sensors() -> np.ndarray:
    """T (k, 3): XYZ -> the k learned sensors (read-only)."""
    return fitted_array(DATA, "matrix_xyz")


def von_kries(t: np.ndarray, xyz_s: np.ndarray, xyz_t: np.ndarray) -> np.ndarray:
    """(..., 3, 3) ``T⁺ diag(T xyz_t / T xyz_s) T`` for lights (..., 3) in XYZ and sensors T (k, 3), k >= 3.

    T⁺ is the pseudo-inverse (T⁻¹ for three sensors); T⁺ T = I, so white maps to white (M s = t) and a
    light to itself is the identity, with any number of sensors.
    """
    gains = (xyz_t @ t.T) / (xyz_s @ t.T)
    return np.einsum("cd,...d,de->...ce", np.linalg.pinv(t), gains, t)


def _check(source, target, ctx: Context) -> tuple[str, ...]:
    """The sensors' responses to both lights: refused where one changes sign between them or its gain is
    past the CATs' limit (:func:`relight.colorimetry.guard.check_cone_gains`), or a light is outside the locus."""
    global_only("cat:learned", source, target)
    guard.check_in_locus("cat:learned", source, target, ctx.space, ctx.cmfs)
    xyz_s, xyz_t = ctx.space.rgb_to_xyz @ source.rgb, ctx.space.rgb_to_xyz @ target.rgb
    if xyz_s[1] <= 0 or xyz_t[1] <= 0:
        raise guard.UnstableRelight("cat:learned: a chromatic adaptation needs illuminants with positive luminance")
    t = sensors()
    guard.check_cone_gains("cat:learned", t @ xyz_s, t @ xyz_t, xyz_s[1], xyz_t[1], source, target, signed=True)
    return ()


def _learned(source, target, ctx: Context) -> Plan:
    _check(source, target, ctx)
    xyz_s, xyz_t = ctx.space.rgb_to_xyz @ source.rgb, ctx.space.rgb_to_xyz @ target.rgb
    t = sensors()
    m = ctx.space.xyz_to_rgb @ von_kries(t, xyz_s, xyz_t) @ ctx.space.rgb_to_xyz
    what = f"von Kries in {len(t)} sensors learned for relighting"
    return Plan(f"{what} from {fmt(source.rgb)} to {fmt(target.rgb)}", m)


LEARNED = Method(
    "cat:learned",
    "RGB",
    "von Kries in sensors learned for relighting over the training lights (RGB of the lights only), via CIE XYZ",
    _learned,
    _check,
)
METHODS = (LEARNED,)


# --- the fit (scripts/make_learned.py; tests/test_learned.py) ----------------------------------------


class TrainingData:
    """Colours of the measured training reflectances under the training pairs' lights, in XYZ, and the
    targets' CIELAB (relative to the new light): what the objective compares relights against."""

    def __init__(self, pairs: int = PAIRS, seed: int = PAIR_SEED, cmfs: str = CMFS):
        import colour

        from relight.colorimetry.spaces import working_space

        from . import spectral, training

        ws = working_space(FIT_SPACE)
        lights = training.training_lights(cmfs)
        refl = training.measured_reflectances(cmfs)
        self.pairs = self.pair_names(pairs, seed, cmfs)
        self.cmfs = cmfs
        xyz = {}
        for name in {x for p in self.pairs for x in p}:
            spd = lights[name][1]
            rgb = spectral.colours_under(np.vstack([np.ones(spd.size), refl]), spd, ws, cmfs)
            xyz[name] = rgb @ ws.rgb_to_xyz.T  # row 0: the light itself (a white reflector)
        self.white_s = np.stack([xyz[s][0] for s, _ in self.pairs])
        self.white_t = np.stack([xyz[t][0] for _, t in self.pairs])
        self.xyz_s = np.stack([xyz[s][1:] for s, _ in self.pairs])  # (P, N, 3)
        xyz_t = np.stack([xyz[t][1:] for _, t in self.pairs])
        self.white_xy = np.repeat(colour.XYZ_to_xy(self.white_t)[:, None, :], xyz_t.shape[1], axis=1)
        self.lab_t = colour.XYZ_to_Lab(xyz_t, self.white_xy)

    @staticmethod
    def pair_names(pairs: int = PAIRS, seed: int = PAIR_SEED, cmfs: str = CMFS) -> list[tuple[str, str]]:
        """The training pairs: ``pairs`` ordered pairs of distinct training lights drawn from ``seed``."""
        from . import training

        names = list(training.training_lights(cmfs))
        n = len(names)
        drawn = np.random.default_rng(seed).choice(n * (n - 1), pairs, replace=False)
        src, dst = drawn // (n - 1), drawn % (n - 1)
        dst = dst + (dst >= src)  # the (n - 1) others of each source
        return [(names[a], names[b]) for a, b in zip(src, dst, strict=True)]

    def delta_e(self, t: np.ndarray) -> np.ndarray:
        """ΔE00 (P * N,) of every training relight with sensors ``t`` (k, 3); non-finite -> 100."""
        return self.delta_e_of(von_kries(np.asarray(t, float).reshape(-1, 3), self.white_s, self.white_t))

    def delta_e_of(self, m: np.ndarray) -> np.ndarray:
        """ΔE00 (P * N,) of every training relight by the XYZ matrices ``m`` (P, 3, 3); non-finite -> 100."""
        import colour

        pred = np.einsum("pcd,pnd->pnc", m, self.xyz_s)
        with np.errstate(all="ignore"):
            de = colour.delta_E(colour.XYZ_to_Lab(pred, self.white_xy), self.lab_t, method="CIE 2000")
        return np.where(np.isfinite(de), de, 100.0).ravel()


def objective(t: np.ndarray, data: TrainingData) -> float:
    """The mean ΔE00 over the training relights (what the fit lowers, reported in the JSON)."""
    return float(data.delta_e(t).mean())


def _least_squares(data: TrainingData, start: np.ndarray, max_nfev: int) -> np.ndarray:
    from scipy.optimize import least_squares

    k = len(start)
    res = least_squares(
        lambda p: data.delta_e(p.reshape(k, 3)),
        start.ravel(),
        loss="soft_l1",
        f_scale=LOSS_SCALE,
        max_nfev=max_nfev,
        x_scale="jac",
    )
    t = res.x.reshape(k, 3)
    # three sensors: each row's scale cancels in T⁻¹ diag(...) T, so rows are scaled to sum 1 as Bradford's;
    # more: a row's scale is its weight in the pseudo-inverse, and only the overall scale cancels
    return t / t.sum(axis=1, keepdims=True) if k == 3 else t / np.abs(t).max()


def fit(data: TrainingData, sensors: int = SENSORS) -> np.ndarray:
    """T (sensors, 3) minimising Σ soft-L1(ΔE00) over ``data``. Three sensors from Bradford's over all of
    ``data`` (rows scaled to sum 1: with three, a row's scale cancels); then each further sensor
    (a seeded start near luminance) fitted with the others on a :data:`WARM_PAIRS`-pair subsample first
    (cheaper steps out of a poor start, where a fit over all pairs stalls), then over all of ``data``."""
    import colour

    t = _least_squares(data, np.asarray(colour.adaptation.CAT_BRADFORD, float), 80)
    rng = np.random.default_rng(0)
    for _ in range(sensors - 3):
        t = np.vstack([t, rng.normal(size=3) * 0.3 + (0.0, 1.0, 0.0)])
        t = _least_squares(TrainingData(pairs=WARM_PAIRS, seed=WARM_SEED, cmfs=data.cmfs), t, 60)
        t = _least_squares(data, t, 150)
    return t


__all__ = ["LEARNED", "TrainingData", "fit", "fitted_array", "objective", "read_fit", "sensors", "von_kries"]
