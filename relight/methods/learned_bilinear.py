"""``bilinear:learned``: the paper's relight, (c ⊘ old) ⊗ new, with coefficients learned for relighting.

The ``bilinear`` method derives its 27 coefficients from colour matching functions (eqs. 10-12) and
projects them onto symmetry and coherence (eqs. 5, 9). ``bilinear:learned`` keeps the operator and learns
the coefficients from data: K minimises the mean CIEDE2000 of relights ``(c ⊘ s) ⊗ t`` between pairs of
training lights over the measured training reflectances (:class:`relight.methods.learned.TrainingData`,
the same data as ``cat:learned``). K stays *coherent* (eq. 9: (1, 1, 1) ⊗ a = a, i.e. K_e (1, 1, 1) is the
e-th unit vector), so white maps to white exactly: s ⊘ s = (1, 1, 1) and (1, 1, 1) ⊗ t = t. It starts from
the CMF-derived coefficients and moves only within that constraint (18 free numbers); symmetry (eq. 5)
is not kept, since a relight never multiplies two colours the other way round.

The coefficients are learned for linear Rec.709 (the project's default working space) and used from any
working space through it: ``M = C⁻¹ M_709(C s, C t) C``, C the working space's RGB -> linear Rec.709.
``python scripts/make_learned.py bilinear`` fits them (minutes) into ``relight/data/learned_bilinear.json``;
``tests/test_learned.py`` recomputes the objective there. Light maps are refused (the learned operator is
checked for global lights only).
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from relight.maths import operators

from .base import Context, Method, Plan, fmt, global_only
from .learned import FIT_SPACE, LOSS_SCALE, WARM_PAIRS, WARM_SEED, TrainingData, fitted_array, read_fit

DATA = Path(__file__).resolve().parents[1] / "data" / "learned_bilinear.json"
#: Rows orthogonal to (1, 1, 1): the directions a coherent K_e's rows may move in.
_NULL = np.array([[1.0, -1.0, 0.0], [1.0, 1.0, -2.0]]) / np.array([[np.sqrt(2)], [np.sqrt(6)]])


def shipped() -> dict:
    """The shipped fit: {"K": (3, 3, 3) list, "objective": ..., ...}."""
    return read_fit(DATA)


def coefficients() -> np.ndarray:
    """The learned K (3, 3, 3), K[e] the paper's K_e for linear Rec.709 (read-only)."""
    return fitted_array(DATA, "K")


def coherent(params: np.ndarray, start: np.ndarray) -> np.ndarray:
    """K = start + moves (18 numbers, (3, 3, 2)) of each K_e's rows along the directions orthogonal to (1, 1, 1)."""
    return start + np.einsum("ecj,jd->ecd", np.asarray(params, float).reshape(3, 3, 2), _NULL)


def _fit_space():
    from relight.colorimetry.spaces import working_space

    return working_space(FIT_SPACE)


def xyz_matrices(k: np.ndarray, white_s: np.ndarray, white_t: np.ndarray) -> np.ndarray:
    """(P, 3, 3) XYZ matrices of ``A(t) A(s)⁻¹`` in linear Rec.709 for lights (P, 3) in XYZ."""
    ws = _fit_space()
    to_rgb, to_xyz = ws.xyz_to_rgb, ws.rgb_to_xyz
    a_s = np.einsum("pe,ecd->pcd", white_s @ to_rgb.T, k)
    a_t = np.einsum("pe,ecd->pcd", white_t @ to_rgb.T, k)
    return to_xyz @ a_t @ np.linalg.inv(a_s) @ to_rgb


def objective(k: np.ndarray, data: TrainingData) -> float:
    """The mean ΔE00 of the training relights by the bilinear operators with coefficients ``k``."""
    return float(data.delta_e_of(xyz_matrices(k, data.white_s, data.white_t)).mean())


def fit(data: TrainingData) -> np.ndarray:
    """K minimising Σ soft-L1(ΔE00) over ``data`` from the CMF-derived coefficients, kept coherent: first on
    the :data:`~relight.methods.learned.WARM_PAIRS`-pair subsample (cheaper steps), then over all of it."""
    from scipy.optimize import least_squares

    from .bilinear import coefficients_for

    start = np.asarray(coefficients_for(Context(_fit_space(), cmfs=data.cmfs)).K, float)
    params = np.zeros(18)
    for d, nfev in ((TrainingData(pairs=WARM_PAIRS, seed=WARM_SEED, cmfs=data.cmfs), 60), (data, 80)):
        res = least_squares(
            lambda p, d=d: d.delta_e_of(xyz_matrices(coherent(p, start), d.white_s, d.white_t)),
            params,
            loss="soft_l1",
            f_scale=LOSS_SCALE,
            max_nfev=nfev,
            x_scale="jac",
        )
        params = res.x
    return coherent(params, start)


def _learned_bilinear(source, target, ctx: Context) -> Plan:
    global_only("bilinear:learned", source, target)
    k = coefficients()
    c = _fit_space().xyz_to_rgb @ ctx.space.rgb_to_xyz  # working space -> linear Rec.709
    s, t = c @ source.rgb, c @ target.rgb
    with warnings.catch_warnings(record=True) as caught:  # an ill-conditioned old light: kept as a note
        warnings.simplefilter("always", operators.IllConditionedWarning)
        div = operators.division_matrix(s, k, threshold=ctx.threshold)
    m = np.linalg.inv(c) @ operators.multiplication_matrix(t, k) @ div @ c
    return Plan(
        f"bilinear:learned: (c ⊘ {fmt(source.rgb)}) ⊗ {fmt(target.rgb)} with coefficients learned for relighting",
        matrix=m,
        warnings=tuple(str(w.message) for w in caught),
    )


LEARNED_BILINEAR = Method(
    "bilinear:learned",
    "RGB",
    "the paper's (c ⊘ old) ⊗ new with 27 coefficients learned for relighting on the training lights (coherent)",
    _learned_bilinear,
)
METHODS = (LEARNED_BILINEAR,)

__all__ = ["LEARNED_BILINEAR", "coefficients", "coherent", "fit", "objective", "xyz_matrices"]
