"""The radiosity comparisons of docs/validation.md: any representation against the full spectral solution.

Every representation shares the patches, the form factors, the solver and its threshold; they differ only
in the reflection operators R_i and in what B holds (RGB, k samples or bands, k basis coefficients), turned
into RGB of the working space at the end.
"""

from __future__ import annotations

import time

import numpy as np

from relight.scenes.radiosity import formfactors, hemicube, solve, subdivision
from relight.scenes.render import representations as reps
from relight.scenes.render.scene import scene as load_scene

#: Initial patch size of each built-in scene, in its units (mm, m).
MESH = {"cornell": 140.0, "lounge": 1.0}


class Setup:
    """A meshed scene with its form factors and spectra, ready to solve in any representation."""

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
        bar of the form factors (an object with ``advance()`` and ``finish()``, e.g. relight.batch.progress.Bar)."""
        log = log or (lambda msg: None)
        self.scene = load_scene(name)
        self.light = light or self.scene.default_light
        size = size or MESH.get(name, 1.0)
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
        self.threshold = threshold
        self.spectra = reps.scene_spectra(self.scene, self.light, space)
        self.cm = self.spectra.cm
        self.area = self.patches.area
        self.emission = self.patches.emission  # radiance factor per patch
        self.mask = (self.emission == 0) & np.array([q.visible for q in self.patches.quads])
        surfaces = self.scene.surfaces
        self.surface = np.array([surfaces.index(q.surface) for q in self.patches.quads])

    def paths(self, depth: int = 2) -> reps.Paths:
        """The scene's light paths up to ``depth`` reflections (what ``samples`` and ``basis`` fit on)."""
        return reps.paths(self.spectra, depth)

    def representation(self, spec: str, K=None) -> reps.Representation:
        return reps.build(spec, self.spectra, K=K, fit=self.paths(2))

    def operators(self, rep: reps.Representation) -> np.ndarray:
        """Each patch's reflection operator: (P, k) for a diagonal representation, else (P, k, k)."""
        return (rep.diagonals if rep.diagonal else rep.reflect)[self.patches.material]

    def solve(self, rep: reps.Representation, progress=None) -> tuple[np.ndarray, solve.Solution]:
        """The radiosity in ``rep``: (P, 3) RGB and the solver's :class:`~solve.Solution` (``progress``:
        see :func:`solve.progressive`)."""
        E = self.emission[:, None] * rep.emit[None]
        sol = solve.progressive(self.F, E, self.operators(rep), self.area, self.threshold, progress=progress)
        return sol.B @ rep.to_rgb, sol

    def balance(self, rep: reps.Representation, sol: solve.Solution) -> solve.Balance:
        """The energy balance of ``rep``'s solution in luminance (Y of each coefficient)."""
        E = self.emission[:, None] * rep.emit[None]
        return solve.energy_balance(self.F, sol, E, self.operators(rep), self.area, self.cm.xyz(rep.to_rgb)[:, 1])

    def white_y(self, ref) -> float:
        """Lab's white: the reference's 99th percentile luminance over the visible, non-emitting patches."""
        return float(np.percentile(self.cm.xyz(ref[self.mask])[:, 1], 99))

    def delta_e(self, rgb, ref) -> np.ndarray:
        """ΔE00 per patch (over ``mask``) against ``ref``."""
        return self.cm.delta_e00(rgb[self.mask], ref[self.mask], self.white_y(ref))

    def stats(self, de) -> dict:
        a = self.area[self.mask]
        return {"mean": float((de * a).sum() / a.sum()), "p95": float(np.percentile(de, 95)), "max": float(de.max())}

    def per_surface(self, de) -> dict:
        """{surface: area-weighted mean ΔE00 and max} over the visible, non-emitting patches of each."""
        a, s = self.area[self.mask], self.surface[self.mask]
        out = {}
        for i, name in enumerate(self.scene.surfaces):
            at = s == i
            if at.any():
                out[name] = {"mean": float((de[at] * a[at]).sum() / a[at].sum()), "max": float(de[at].max())}
        return out


def full_solution(setup: Setup, progress=None) -> tuple[np.ndarray, solve.Solution]:
    """The reference: every measured sample (76 bands of one sample)."""
    return setup.solve(reps.full(setup.spectra), progress=progress)
