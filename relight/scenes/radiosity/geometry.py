"""Patches for radiosity: meshing, stratified sample points and shadow rays (numpy only).

The adaptive subdivision driven by direct light is :mod:`relight.scenes.radiosity.subdivision` (it needs the
form factors of :mod:`relight.scenes.radiosity.formfactors`, which need these patches).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from relight.scenes.render.scene import Quad, Scene


@dataclass(frozen=True, eq=False)
class Patches:
    quads: tuple[Quad, ...]
    material: np.ndarray  # (P,) index into ``materials``
    materials: list[str]

    @property
    def corners(self) -> np.ndarray:
        return np.array([q.corners for q in self.quads])

    @property
    def normal(self) -> np.ndarray:
        n = self._cross()
        return n / np.linalg.norm(n, axis=1, keepdims=True)

    @property
    def area(self) -> np.ndarray:
        return np.linalg.norm(self._cross(), axis=1)

    def _cross(self) -> np.ndarray:
        """(P, 3): each parallelogram's edge vectors crossed, as :class:`Quad` does one at a time (vectorised:
        a patch's area is read on every solve)."""
        c = self.corners
        return np.cross(c[:, 1] - c[:, 0], c[:, 3] - c[:, 0])

    @property
    def centre(self) -> np.ndarray:
        return self.corners.mean(axis=1)

    @property
    def emission(self) -> np.ndarray:
        return np.array([q.emission for q in self.quads])

    def __len__(self) -> int:
        return len(self.quads)


def samples(corners: np.ndarray, k: int) -> np.ndarray:
    """(P, k*k, 3) stratified points (cell centres) on parallelograms (P, 4, 3)."""
    t = (np.arange(k) + 0.5) / k
    u, v = np.meshgrid(t, t, indexing="ij")
    p0, e1, e2 = corners[:, 0], corners[:, 1] - corners[:, 0], corners[:, 3] - corners[:, 0]
    return p0[:, None] + u.reshape(1, -1, 1) * e1[:, None] + v.reshape(1, -1, 1) * e2[:, None]


def occluded(o: np.ndarray, d: np.ndarray, occluders: np.ndarray) -> np.ndarray:
    """For rays o + t d, t in (1e-4, 1 - 1e-4), whether any occluder parallelogram (Q, 4, 3) is hit."""
    hit = np.zeros(o.shape[:-1], bool)
    for q in occluders:
        p0, u, v = q[0], q[1] - q[0], q[3] - q[0]
        nq = np.cross(u, v)
        denom = d @ nq
        with np.errstate(divide="ignore", invalid="ignore"):
            t = ((p0 - o) @ nq) / denom
            x = o + t[..., None] * d - p0
            uu, uv, vv = u @ u, u @ v, v @ v
            xu, xv = x @ u, x @ v
            det = uu * vv - uv * uv
            a, b = (vv * xu - uv * xv) / det, (uu * xv - uv * xu) / det
        hit |= (np.abs(denom) > 1e-12) & (t > 1e-4) & (t < 1 - 1e-4) & (a >= 0) & (a <= 1) & (b >= 0) & (b <= 1)
    return hit


def mesh(scene: Scene, size: float) -> Patches:
    """Split every quad into cells no longer than ``size`` (scene units) along either edge."""
    quads = []
    for q in scene.quads:
        p0, p1, _, p3 = q.corners
        nu = max(1, int(np.ceil(np.linalg.norm(p1 - p0) / size)))
        nv = max(1, int(np.ceil(np.linalg.norm(p3 - p0) / size)))
        quads += q.split(nu, nv) if q.emission == 0 else [q]  # emitters stay whole: uniform by definition
    return from_quads(scene, quads)


def from_quads(scene: Scene, quads) -> Patches:
    """Patches of ``quads``, with their materials indexed in the scene's."""
    materials = scene.materials
    return Patches(tuple(quads), np.array([materials.index(q.material) for q in quads]), materials)
