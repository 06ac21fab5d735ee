"""Progressive-refinement radiosity (Cohen, Chen, Wallace & Greenberg 1988) in any linear representation.

B_i = E_i + R_i (Σ_j F_ij B_j): B holds k coefficients per patch and R_i is patch i's reflection operator,
(P, k) when every operator is diagonal (the classical product, point samples, bands) or (P, k, k) (the
bilinear ⊗ Σ_e ρ_e K_e, a linear basis). Each step shoots the patch with the most unshot power; the solve
stops when the power still unshot, summed over all patches, falls below ``threshold`` times the emitted
power, so at most that share of the light is left out of the solution.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Solution:
    B: np.ndarray  # (P, k) radiosity
    unshot: np.ndarray  # (P, k) radiosity not yet shot at the stop
    shots: int


def operators(rho: np.ndarray, method: str, K=None) -> np.ndarray:
    """(P, m, m) reflection operators from (P, m) reflectances: diag(ρ), or bilinear Σ_e ρ_e K_e."""
    if method == "bilinear":
        return np.einsum("pe,ecd->pcd", rho, K.K)
    return rho[:, :, None] * np.eye(rho.shape[1])


def reflect(R: np.ndarray, x: np.ndarray) -> np.ndarray:
    """R x per patch: R (P, k) diagonal or (P, k, k); x (P, k)."""
    return R * x if R.ndim == 2 else np.einsum("pcd,pd->pc", R, x)


def progressive(
    F: np.ndarray,
    E: np.ndarray,
    R: np.ndarray,
    area: np.ndarray,
    threshold: float = 1e-4,
    max_shots: int = 500_000,
    progress=None,
) -> Solution:
    """Shoot until Σ_j |ΔB_j|₁ A_j <= threshold Σ_j |E_j|₁ A_j (the unshot power over the emitted power).

    ``R`` is (P, k) for diagonal operators or (P, k, k); a (P, k, k) that is diagonal is solved as (P, k).
    ``progress(fraction)`` is told, every 16 shots, how far the unshot power has come from the emitted
    power towards the threshold, on a log scale (0 at the start, 1 at convergence).
    """
    if R.ndim == 3 and np.array_equal(R, R * np.eye(R.shape[1])):
        R = np.einsum("pcc->pc", R)
    unshot = E.astype(float).copy()
    shot = np.zeros_like(unshot)  # what each patch has shot so far: B = shot + unshot, kept apart (one O(P k)
    # update a shot fewer than updating B too; the loop's cost for a few coefficients is its numpy calls)
    emitted = (np.abs(E).sum(axis=1) * area).sum()
    signed = bool((E >= 0).all() and (R >= 0).all() and (F >= 0).all())  # unshot stays >= 0: no abs needed
    columns = np.ascontiguousarray(F.T)  # F[:, j], read once a shot, as a contiguous row
    dB = np.empty_like(unshot)
    shots = 0
    while shots < max_shots:
        power = (unshot.sum(axis=1) if signed else np.abs(unshot).sum(axis=1)) * area
        left = power.sum()
        if left <= threshold * emitted:
            break
        if progress is not None and shots % 16 == 0 and 0 < threshold < 1:
            progress(float(np.log(max(left / emitted, threshold)) / np.log(threshold)))
        j = int(power.argmax())
        if R.ndim == 2:  # dB = R (F_j u_j): the irradiance each patch receives from j, reflected
            np.multiply(np.multiply.outer(columns[j], unshot[j]), R, out=dB)
        else:
            dB[:] = reflect(R, columns[j][:, None] * unshot[j])
        unshot += dB
        shot[j] += unshot[j]  # what j held, its own share of dB included, as B kept it
        unshot[j] = 0.0
        shots += 1
    if progress is not None:
        progress(1.0)
    return Solution(shot + unshot, unshot, shots)


@dataclass(frozen=True)
class Balance:
    """Where the emitted power went, in the units of ``weights`` (luminance for :func:`energy_balance`'s
    callers): absorbed by the patches from what was actually shot, still unshot, and lost by the form
    factors (rows summing to less than 1: light that leaves a patch and reaches none)."""

    emitted: float
    absorbed: float
    unshot: float

    @property
    def lost(self) -> float:
        return self.emitted - self.absorbed - self.unshot

    @property
    def error(self) -> float:
        """|emitted - absorbed - unshot| / emitted: the share of the light the form factors lose."""
        return abs(self.lost) / self.emitted


def energy_balance(F: np.ndarray, sol: Solution, E: np.ndarray, R: np.ndarray, area: np.ndarray, weights=None):
    """The :class:`Balance` of a solution, recomputed from the solution independently of the solver.

    The irradiance each patch received is H = F (B - unshot): the radiosity that was shot, not the part
    still waiting; absorbed power is Σ_i A_i (H_i - R_i H_i), unshot Σ_i A_i unshot_i. ``weights`` (k,)
    turns coefficients into one number (a representation's luminance per coefficient); without it each
    component is balanced on its own and the worst one returned.
    """
    H = F @ (sol.B - sol.unshot)
    per = [
        (E * area[:, None]).sum(axis=0),
        ((H - reflect(R, H)) * area[:, None]).sum(axis=0),
        (sol.unshot * area[:, None]).sum(axis=0),
    ]
    if weights is not None:
        return Balance(*(float(x @ weights) for x in per))
    balances = [Balance(*(float(x[c]) for x in per)) for c in range(E.shape[1])]
    return max(balances, key=lambda b: b.error)
