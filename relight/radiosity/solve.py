"""Progressive-refinement radiosity (Cohen, Chen, Wallace & Greenberg 1988) with a chosen colour transfer.

B_i = E_i + R_i (Σ_j F_ij B_j): R_i is patch i's reflection operator on the incident colour, a (m, m)
matrix: diag(ρ) for the classical product (and for each band of the spectral solution), or
Σ_e ρ_e K_e for the bilinear ⊗ (eq. 8 applied at every bounce, section 7.1). Each step shoots the
patch with the most unshot power; iterations stop when that power falls below ``threshold`` times
the total emitted power.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Solution:
    B: np.ndarray  # (P, m) radiosity
    unshot: np.ndarray  # (P, m) radiosity not yet shot at the stop
    shots: int


def operators(rho: np.ndarray, method: str, K=None) -> np.ndarray:
    """(P, m, m) reflection operators: classical/spectral diag(ρ), bilinear Σ_e ρ_e K_e."""
    if method == "bilinear":
        return np.einsum("pe,ecd->pcd", rho, K.K)
    return rho[:, :, None] * np.eye(rho.shape[1])


def progressive(
    F: np.ndarray,
    E: np.ndarray,
    R: np.ndarray,
    area: np.ndarray,
    threshold: float = 1e-4,
    max_shots: int = 200_000,
    progress=None,
) -> Solution:
    """Shoot until max_j |ΔB_j|₁ A_j <= threshold Σ_j |E_j|₁ A_j.

    ``progress(fraction)`` is told, every 16 shots, how far the largest unshot power has come from
    the emitted power towards the threshold, on a log scale (0 at the start, 1 at convergence).
    """
    diagonal = np.allclose(R, R * np.eye(R.shape[1]))
    r = np.einsum("pcc->pc", R) if diagonal else R
    B, unshot = E.astype(float).copy(), E.astype(float).copy()
    emitted = (np.abs(E).sum(axis=1) * area).sum()
    shots = 0
    while shots < max_shots:
        power = np.abs(unshot).sum(axis=1) * area
        j = int(power.argmax())
        if power[j] <= threshold * emitted:
            break
        if progress is not None and shots % 16 == 0 and 0 < threshold < 1:
            progress(float(np.log(max(power[j] / emitted, threshold)) / np.log(threshold)))
        incident = F[:, j, None] * unshot[j]  # (P, m): irradiance each patch receives from j
        dB = r * incident if diagonal else np.einsum("pcd,pd->pc", r, incident)
        B += dB
        unshot += dB
        unshot[j] = 0.0
        shots += 1
    if progress is not None:
        progress(1.0)
    return Solution(B, unshot, shots)


def energy_balance(F: np.ndarray, sol: Solution, E: np.ndarray, rho: np.ndarray, area: np.ndarray) -> float:
    """|emitted - absorbed - unshot| / emitted, per component (classical or spectral transfer).

    Absorbed power is Σ_i A_i (1 - ρ_i) H_i with the irradiance H = F B recomputed from the solution,
    independently of the solver's book-keeping; the residual is the light the form factors lose.
    """
    H = F @ sol.B
    emitted = (E * area[:, None]).sum(axis=0)
    absorbed = ((1 - rho) * H * area[:, None]).sum(axis=0)
    unshot = (sol.unshot * area[:, None]).sum(axis=0)
    return float(np.max(np.abs(emitted - absorbed - unshot) / emitted))
