"""Patches for radiosity: meshing, adaptive subdivision and shadow rays (numpy only).

Subdivision criterion: a patch is split 2x2 while the direct irradiance from the emitters (point-to-
polygon form factors with visibility, at its corners and centre) varies across it by more than ``tol``
times the scene's area-weighted mean direct irradiance, down to ``min_size``. Direct light carries the
shadow edges and the steepest gradients; the smoother indirect light is left to the initial mesh.
At most ``levels`` rounds of splitting; emitters are never split.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..render.scene import Quad, Scene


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
        return np.array([q.normal for q in self.quads])

    @property
    def area(self) -> np.ndarray:
        return np.array([q.area for q in self.quads])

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
    return _patches(scene, quads)


def _patches(scene: Scene, quads) -> Patches:
    materials = scene.materials
    return Patches(tuple(quads), np.array([materials.index(q.material) for q in quads]), materials)


def direct_irradiance(points, normals, scene: Scene, k: int = 3) -> np.ndarray:
    """Σ_emitters emission × F(point -> emitter) × visible fraction: the criterion's signal."""
    from .formfactors import point_to_polygon

    occ = np.array([q.corners for q in scene.quads if q.occluder]).reshape(-1, 4, 3)
    total = np.zeros(len(points))
    for e in (q for q in scene.quads if q.emission > 0):
        f = point_to_polygon(points, normals, e.corners[None])[:, 0]
        s = samples(e.corners[None], k)[0]  # (S, 3)
        d = s[None] - points[:, None]
        vis = 1.0 - occluded(np.broadcast_to(points[:, None], d.shape), d, occ).mean(axis=1)
        total += e.emission * f * vis
    return total


def refine(scene: Scene, size: float, tol: float = 0.5, min_size: float | None = None, levels: int = 3) -> Patches:
    """:func:`mesh`, then split 2x2 where direct irradiance varies by more than ``tol`` x its mean."""
    patches = mesh(scene, size)
    min_size = 0.0 if min_size is None else min_size  # by default only ``levels`` bounds the depth
    for _ in range(levels):
        corners, normals = patches.corners, patches.normal
        inset = 0.95 * corners + 0.05 * corners.mean(axis=1, keepdims=True)  # off the edges, inside the patch
        pts = np.concatenate([inset, corners.mean(axis=1, keepdims=True)], axis=1)  # (P, 5, 3)
        d = direct_irradiance(pts.reshape(-1, 3), np.repeat(normals, 5, axis=0), scene).reshape(-1, 5)
        mean = (d.mean(axis=1) * patches.area).sum() / patches.area.sum()
        edge = np.array([min(np.linalg.norm(c[1] - c[0]), np.linalg.norm(c[3] - c[0])) for c in corners])
        split = (d.max(axis=1) - d.min(axis=1) > tol * mean) & (edge / 2 >= min_size) & (patches.emission == 0)
        if not split.any():
            break
        quads = []
        for q, s in zip(patches.quads, split, strict=True):
            quads += q.split(2, 2) if s else [q]
        patches = _patches(scene, quads)
    return patches
