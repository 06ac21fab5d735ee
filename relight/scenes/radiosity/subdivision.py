"""Adaptive subdivision of radiosity patches where the direct light varies (numpy only).

Subdivision criterion: a patch is split 2x2 while the direct irradiance from the emitters (point-to-
polygon form factors with visibility, at its corners and centre) varies across it by more than ``tol``
times the scene's area-weighted mean direct irradiance, down to ``min_size``. Direct light carries the
shadow edges and the steepest gradients; the smoother indirect light is left to the initial mesh.
At most ``levels`` rounds of splitting; emitters are never split.
"""

from __future__ import annotations

import numpy as np

from relight.scenes.radiosity.formfactors import point_to_polygon
from relight.scenes.radiosity.geometry import Patches, from_quads, mesh, occluded, samples
from relight.scenes.render.scene import Scene


def direct_irradiance(points, normals, scene: Scene, k: int = 3) -> np.ndarray:
    """Σ_emitters emission × F(point -> emitter) × visible fraction: the criterion's signal."""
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
        patches = from_quads(scene, quads)
    return patches
