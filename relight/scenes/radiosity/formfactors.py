"""Analytic form factors: point-to-polygon (Lambert's contour integral) with ray-cast visibility.

F_ij, the fraction of the energy leaving patch i that reaches patch j, is estimated as the mean over
k x k points x on patch i of F(x -> polygon j) V(x, j), with F(x -> P) = (1/2π) Σ_edges γ_e n·ĝ_e
(Baum, Rushmeier & Winget 1989, eq. 2) and V the unblocked fraction of rays from x to k x k points of j.
Where a polygon crosses the plane of x (the contour formula needs it in front), the differential
area-to-area kernel cos θ cos θ' / (π r²) over j's points is used instead.
"""

from __future__ import annotations

import numpy as np

from relight.scenes.radiosity.geometry import Patches, occluded, samples


def point_to_polygon(x: np.ndarray, n: np.ndarray, polys: np.ndarray) -> np.ndarray:
    """(S, J) form factors from differential areas (points x, normals n: (S, 3)) to polygons (J, V, 3).

    Polygons must face x and lie in front of its plane; the result is clipped at 0.
    """
    r = polys[None] - x[:, None, None]  # (S, J, V, 3)
    r = r / np.linalg.norm(r, axis=-1, keepdims=True)
    a, b = r, np.roll(r, -1, axis=2)
    c = np.cross(a, b)
    norm = np.linalg.norm(c, axis=-1)
    gamma = np.arccos(np.clip((a * b).sum(-1), -1, 1))
    with np.errstate(invalid="ignore", divide="ignore"):
        term = np.where(norm > 1e-15, gamma * np.einsum("sjvk,sk->sjv", c, n) / norm, 0.0)
    return np.maximum(-term.sum(axis=2) / (2 * np.pi), 0.0)  # CCW polygons seen from their front: negative sum


def clip_to_front(poly: np.ndarray, x: np.ndarray, n: np.ndarray) -> np.ndarray:
    """The part of a convex polygon (V, 3) in front of the plane through ``x`` with normal ``n``
    (Sutherland-Hodgman; the vertex order is kept), possibly empty."""
    out = []
    for a, b in zip(poly, np.roll(poly, -1, axis=0), strict=True):
        da, db = (a - x) @ n, (b - x) @ n
        if da > 0:
            out.append(a)
        if (da > 0) != (db > 0):
            out.append(a + (b - a) * da / (da - db))
    return np.array(out).reshape(-1, 3)


def point_to_emitter(x: np.ndarray, n: np.ndarray, poly: np.ndarray, emitter_normal: np.ndarray) -> float:
    """The unoccluded form factor from a point to the part of a one-sided emitter in front of it: exact
    also where the point's plane cuts the emitter; 0 behind the emitter."""
    if (x - poly[0]) @ emitter_normal <= 0:
        return 0.0
    front = clip_to_front(poly, x, n)
    return float(point_to_polygon(x[None], n[None], front[None])[0, 0]) if len(front) >= 3 else 0.0


def analytic(patches: Patches, k: int = 2, occluders: np.ndarray | None = None, progress=None) -> np.ndarray:
    """The (P, P) matrix F[i, j] with k x k points per patch for both the integral and visibility;
    ``progress()`` is called after each (shooting) patch."""
    corners, normals = patches.corners, patches.normal
    centres = corners.mean(axis=1)
    occ = (
        np.array([q.corners for q in patches.quads if q.occluder]).reshape(-1, 4, 3) if occluders is None else occluders
    )
    pts = samples(corners, k)  # (P, S, 3)
    P, S = pts.shape[:2]
    F = np.zeros((P, P))
    for i in range(P):
        if progress is not None and i:
            progress()
        x, n = pts[i], np.broadcast_to(normals[i], (S, 3))
        facing = ((centres - centres[i]) @ normals[i] > -1e-9) & (
            np.einsum("jk,jk->j", centres[i] - centres, normals) > 0
        )
        facing[i] = False
        js = np.flatnonzero(facing)
        if js.size == 0:
            continue
        behind = ((corners[js] - pts[i][:, None, None]) @ normals[i] < -1e-6).any(axis=(0, 2))
        f = point_to_polygon(x, n, corners[js])  # (S, J)
        if behind.any():  # differential kernel over j's sample points, both cosines clamped
            jb = js[behind]
            d = pts[jb][None] - x[:, None, None]  # (S, Jb, S', 3)
            r2 = (d**2).sum(-1)
            cos_i = np.maximum(d @ normals[i], 0) / np.sqrt(r2)
            cos_j = np.maximum(-np.einsum("sjtk,jk->sjt", d, normals[jb]), 0) / np.sqrt(r2)
            dA = patches.area[jb] / S
            f[:, behind] = (cos_i * cos_j / (np.pi * r2)).sum(-1) * dA
        if occ.size:
            d = pts[js][None] - x[:, None, None]  # (S, J, S', 3)
            vis = 1.0 - occluded(np.broadcast_to(x[:, None, None], d.shape), d, occ).mean(axis=2)
            f = f * vis
        F[i, js] = f.mean(axis=0)
    if progress is not None and P:
        progress()
    return F
