"""The radiosity comparisons of docs/validation.md: each RGB transfer against the spectral solution.

All methods share the patches, the form factors, the solver and its threshold; they differ only in the
reflection operator R_i and in what B holds (RGB or n spectral bands turned into RGB at the end).
"""

from __future__ import annotations

import time

import numpy as np

from ..render import spectra
from ..render.scene import scene as load_scene
from . import formfactors, hemicube, solve, subdivision

CANDIDATE_BANDS = (3, 4, 5, 6, 8, 10, 13, 19, 25, 38, 76)


class Setup:
    """A meshed scene with its form factors and spectra, ready to solve with any transfer."""

    def __init__(
        self,
        name="cornell",
        size=None,
        tol=1.0,
        levels=2,
        method="hemicube",
        resolution=128,
        light=None,
        threshold=1e-4,
        space="lin_rec709",
        log=None,
        bar=None,
    ):
        """``log(message)`` gets a line per phase; ``bar(total, label)``, if given, makes the progress
        bar of the form factors (an object with ``advance()`` and ``finish()``, e.g. relight.progress.Bar)."""
        log = log or (lambda msg: None)
        self.scene = load_scene(name)
        self.light = light or self.scene.default_light
        size = size or (140.0 if name == "cornell" else 1.0)
        t = time.perf_counter()
        self.patches = subdivision.refine(self.scene, size, tol=tol, levels=levels)
        log(f"{name}: {len(self.patches)} patches (mesh {size:g}, refine tol {tol:g})")
        b = bar(len(self.patches), f"form factors ({method})") if bar else None
        step = b.advance if b else None
        if method == "hemicube":
            self.F = hemicube.hemicube(self.patches, resolution, progress=step)
        else:
            self.F = formfactors.analytic(self.patches, progress=step)
        if b:
            b.finish()
        self.ff_seconds = time.perf_counter() - t
        log(f"form factors ({method}) in {self.ff_seconds:.1f} s")
        self.threshold, self.cm = threshold, spectra.colorimetry(space)
        self.area = self.patches.area
        rho = np.array([spectra.reflectance(m) for m in self.patches.materials])[self.patches.material]  # (P, N)
        self.rho_spectral, self.spd = rho, spectra.light_spd(self.light)
        self.emission = self.patches.emission  # radiance factor per patch
        self.rho_rgb = self.cm.rgb(rho * spectra.light_spd("white"))
        self.E_rgb = self.emission[:, None] * self.cm.rgb(self.spd)
        self.mask = (self.emission == 0) & np.array([q.visible for q in self.patches.quads])

    def rgb(self, method: str, K=None, progress=None) -> tuple[np.ndarray, solve.Solution]:
        """``progress(fraction)``: see :func:`solve.progressive`."""
        R = solve.operators(self.rho_rgb, method, K)
        sol = solve.progressive(self.F, self.E_rgb, R, self.area, self.threshold, progress=progress)
        return sol.B, sol

    def spectral(self, n_or_edges=76, progress=None) -> tuple[np.ndarray, solve.Solution]:
        """All n bands in one solve (B is (P, n)); ``progress(fraction)``: see :func:`solve.progressive`."""
        b = spectra.bands(n_or_edges, self.cm)
        E = self.emission[:, None] * (b.average @ self.spd)[None]
        rho = self.rho_spectral @ b.average.T
        R = solve.operators(rho, "spectral")
        sol = solve.progressive(self.F, E, R, self.area, self.threshold, progress=progress)
        return sol.B @ b.weights, sol

    def delta_e(self, rgb, ref) -> np.ndarray:
        """ΔE00 per patch (over ``mask``) with Lab's white at the reference's 99th percentile luminance."""
        white_y = float(np.percentile(self.cm.xyz(ref[self.mask])[:, 1], 99))
        return self.cm.delta_e00(rgb[self.mask], ref[self.mask], white_y)

    def stats(self, de) -> dict:
        a = self.area[self.mask]
        return {"mean": float((de * a).sum() / a.sum()), "p95": float(np.percentile(de, 95)), "max": float(de.max())}


def choose_bands(setup: Setup, bound: float = 1.0, fine=None) -> tuple[int, dict]:
    """The fewest equal bands whose solution stays within ``bound`` ΔE00 (max over patches) of 76 bands."""
    fine = setup.spectral(76)[0] if fine is None else fine
    errors = {}
    for n in CANDIDATE_BANDS:
        errors[n] = float(setup.delta_e(setup.spectral(n)[0], fine).max())
        if errors[n] <= bound:
            return n, errors
    return 76, errors


def best_four_bands(setup: Setup, fine, rounds: int = 3) -> tuple[tuple, float]:
    """Four bands whose three inner edges are moved one at a time (coordinate descent on the 4 nm grid)
    to minimise the max ΔE00 against the fine solution: the best case for "four well-chosen samples"."""
    N = len(spectra.GRID)
    edges = list(np.linspace(0, N, 5).round().astype(int))
    err = lambda e: float(setup.delta_e(setup.spectral(e)[0], fine).max())  # noqa: E731
    best = err(edges)
    for _ in range(rounds):
        for k in (1, 2, 3):
            for pos in range(edges[k - 1] + 1, edges[k + 1], 2):
                trial = edges.copy()
                trial[k] = pos
                e = err(trial)
                if e < best:
                    best, edges = e, trial
    return tuple(int(e) for e in edges), best
