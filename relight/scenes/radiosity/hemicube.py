"""Hemicube form factors (Cohen & Greenberg 1985), the patches rendered as an item buffer with moderngl.

For each patch, five views from its centre (the top face along the normal and the upper halves of four
side faces) are rendered at ``resolution`` pixels across; each pixel showing patch j adds its delta
form factor, ΔA / (π (x² + y² + 1)²) on the top face and y ΔA / (π (x² + y² + 1)²) on a side face
(y the height towards the normal). Back faces occlude but count for nothing: a patch emits from its front.
"""

from __future__ import annotations

import numpy as np

from relight.scenes.radiosity.geometry import Patches
from relight.scenes.render.camera import gl_matrix, look_at, perspective
from relight.scenes.render.direct import triangles


def delta_form_factors(resolution: int) -> tuple[np.ndarray, np.ndarray]:
    """(top, side) weights per pixel, rows bottom-up as OpenGL reads them; side is 0 below the horizon."""
    t = -1 + (np.arange(resolution) + 0.5) * 2 / resolution
    x, y = np.meshgrid(t, t)  # y varies along rows
    dA = (2 / resolution) ** 2
    top = dA / (np.pi * (x**2 + y**2 + 1) ** 2)
    side = np.where(y > 0, y * top, 0.0)
    return top, side


def hemicube(patches: Patches, resolution: int = 128, progress=None) -> np.ndarray:
    """The (P, P) matrix F[i, j] seen from each patch centre; ``progress()`` is called after each patch."""
    from relight.scenes.render.context import context, program

    ctx = context()
    prog = program("hemicube")
    P = len(patches)
    vbo = ctx.buffer(triangles(patches.quads, np.arange(1, P + 1)).tobytes())
    vao = ctx.vertex_array(prog, [(vbo, "3f 1f", "in_pos", "in_id")])
    tex = ctx.texture((resolution, resolution), 1, dtype="f4")
    fbo = ctx.framebuffer([tex], ctx.depth_renderbuffer((resolution, resolution)))
    top, side = delta_form_factors(resolution)
    centres, normals = patches.centre, patches.normal
    c = patches.corners.reshape(-1, 3)
    scale = float(np.linalg.norm(c.max(axis=0) - c.min(axis=0)))  # scene diagonal
    near, far = 1e-4 * scale, 2 * scale  # a tight depth range: the Cornell light is 0.5 mm off the ceiling
    proj = perspective(90.0, 1.0, near, far)
    F = np.zeros((P, P + 1))
    fbo.use()
    ctx.enable(ctx.DEPTH_TEST)
    for i in range(P):
        n = normals[i]
        t1 = patches.corners[i, 1] - patches.corners[i, 0]
        t1 /= np.linalg.norm(t1)
        t2 = np.cross(n, t1)
        eye = centres[i] + 1e-6 * scale * n  # just off the patch: coplanar neighbours fall below the horizon
        views = [(n, t2, top)] + [(d, n, side) for d in (t1, -t1, t2, -t2)]
        for forward, up, weight in views:
            prog["mvp"].write(gl_matrix(proj @ look_at(eye, eye + forward, up)))
            fbo.clear(0.0, 0.0, 0.0, 0.0)
            vao.render()
            ids = np.frombuffer(tex.read(), "f4").reshape(resolution, resolution)
            F[i] += np.bincount(np.rint(ids).astype(int).ravel(), weight.ravel(), minlength=P + 1)
        if progress is not None:
            progress()
    for obj in (vao, vbo, fbo, tex):
        obj.release()
    F = F[:, 1:]
    F[np.arange(P), np.arange(P)] = 0.0
    return F
