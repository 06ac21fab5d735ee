"""Direct lighting of a scene with shadows (paper section 7.1, fig. 4), on the GPU through moderngl.

The fragment program computes the geometry term G = (1/π) ∫ cosθ cosθ' V / r² dA over the area light
and then the reflection step of eq. 8 in the chosen :class:`~relight.scenes.render.representations.Representation`:
``classical`` ρ·(G L) and ``bilinear`` ρ ⊗ (G L) (eq. 3, K as uniforms) from RGB materials, as the paper's
shader does; any other (point samples, bands, a linear basis, the 76-sample reference) as G (R_m e) @ W
with each material's operator R_m read from a texture. G is exact where the light is unoccluded: Lambert's
contour integral over the part of the light in front of the surface's plane; shadows scale it by the
cosine-weighted share of stratified light samples that shadow rays reach.
"""

from __future__ import annotations

import numpy as np

from relight.scenes.render.camera import gl_matrix, look_at, perspective
from relight.scenes.render.scene import Scene

PROGRAMS = {"classical": 0, "bilinear": 1}  # GLSL METHOD; every other family is METHOD 2
MAX_MATERIALS, MAX_OCCLUDERS, MAX_K = 16, 32, 76


def triangles(quads, *columns) -> np.ndarray:
    """Two triangles per quad, with per-quad ``columns`` ((Q, k) arrays) repeated on each vertex."""
    corners = np.array([q.corners for q in quads])[:, [0, 1, 2, 0, 2, 3]]  # (Q, 6, 3)
    extra = [np.repeat(np.asarray(c, float).reshape(len(quads), 1, -1), 6, axis=1) for c in columns]
    return np.concatenate([corners, *extra], axis=2).reshape(-1, 3 + sum(e.shape[2] for e in extra)).astype("f4")


def camera_matrix(scene: Scene, aspect: float = 1.0) -> np.ndarray:
    size = 1.0 / scene.unit  # one metre in scene units
    cam = scene.camera
    return perspective(cam.fov_deg, aspect, 0.01 * size, 50 * size) @ look_at(cam.eye, cam.target, cam.up)


class DirectRenderer:
    """Renders one scene at one size; programs are built once per kind (so they can be timed)."""

    def __init__(self, scene: Scene, size=(400, 400), light_samples: int = 4):
        from relight.scenes.render.context import context

        if light_samples < 1:
            raise ValueError(f"light samples must be 1 or more, got {light_samples}")
        self.ctx, self.scene, self.size, self.light_samples = context(), scene, tuple(size), light_samples
        self.materials, self.surfaces = scene.materials, scene.surfaces
        visible = [q for q in scene.quads if q.visible]
        mat = [self.materials.index(q.material) for q in visible]
        surf = [self.surfaces.index(q.surface) for q in visible]
        data = triangles(visible, [q.normal for q in visible], mat, [q.emission for q in visible], surf)
        self.vbo = self.ctx.buffer(data.tobytes())
        w, h = self.size
        self.colour = self.ctx.texture((w, h), 4, dtype="f4")
        self.geometry = self.ctx.texture((w, h), 4, dtype="f4")
        self.fbo = self.ctx.framebuffer([self.colour, self.geometry], self.ctx.depth_renderbuffer((w, h)))
        self.programs: dict = {}
        emitters = [q for q in scene.quads if q.emission > 0]
        if len(emitters) != 1:
            raise ValueError("the direct renderer handles scenes with exactly one emitter")
        self.light_quad = emitters[0]
        occ = [q for q in scene.quads if q.occluder]
        if len(occ) > MAX_OCCLUDERS or len(self.materials) > MAX_MATERIALS:
            raise ValueError("scene too large for the direct renderer's uniform arrays")
        self.occluders = occ
        self._operators = None

    def _vao(self, method: int, diagonal: bool):
        key = (method, diagonal)
        if key not in self.programs:
            from relight.scenes.render.context import program

            prog = program("direct", METHOD=method, DIAGONAL=int(diagonal))
            vao = self.ctx.vertex_array(
                prog,
                [(self.vbo, "3f 3f 1f 1f 1f", "in_pos", "in_normal", "in_material", "in_emission", "in_surface")],
            )
            self.programs[key] = (prog, vao)
        return self.programs[key]

    def setup(self, rep):
        """Upload the uniforms of representation ``rep`` (built for this scene's materials and light)."""
        if rep.k > MAX_K:
            raise ValueError(f"representations of up to {MAX_K} coefficients, got {rep.k}")
        method = PROGRAMS.get(rep.family, 2)
        prog, vao = self._vao(method, rep.diagonal)
        w, h = self.size
        radiance = self.light_quad.emission
        uniforms = {
            "mvp": gl_matrix(camera_matrix(self.scene, w / h)),
            "light_samples": self.light_samples,
            "epsilon": 1e-3 / self.scene.unit,
            "radiance": float(radiance),
        }
        p0, p1, _, p3 = self.light_quad.corners
        uniforms |= {"light_p0": tuple(p0), "light_u": tuple(p1 - p0), "light_v": tuple(p3 - p0)}
        if method < 2:
            rho_rgb, light_rgb, K = rep.rgb_inputs
            uniforms["light_rgb"] = tuple(float(v) for v in light_rgb)
            self._array(prog, "rho_rgb", rho_rgb, MAX_MATERIALS)
            if method == 1:
                for e, name in enumerate(("K_r", "K_g", "K_b")):
                    prog[name].write(np.asarray(K.K[e], "f4").T.tobytes())  # column-major: columns are d
        else:
            ops = rep.diagonals if rep.diagonal else rep.reflect.reshape(len(rep.reflect), -1)  # row-major i*k + j
            if self._operators is not None:
                self._operators.release()
            data = np.ascontiguousarray(ops, "f4").tobytes()
            self._operators = self.ctx.texture(ops.shape[::-1], 1, data, dtype="f4")
            self._operators.filter = (self.ctx.NEAREST, self.ctx.NEAREST)
            self._operators.use(0)
            prog["operators"].value = 0
            prog["k"].value = rep.k
            self._array(prog, "emit", rep.emit[:, None], MAX_K)
            self._array(prog, "to_rgb", rep.to_rgb, MAX_K)
        for key, val in uniforms.items():
            if key in prog:
                prog[key].write(val) if isinstance(val, bytes) else setattr(prog[key], "value", val)
        if self.occluders:
            c = np.array([q.corners for q in self.occluders])
            self._array(prog, "occ_p0", c[:, 0], MAX_OCCLUDERS)
            self._array(prog, "occ_u", c[:, 1] - c[:, 0], MAX_OCCLUDERS)
            self._array(prog, "occ_v", c[:, 3] - c[:, 0], MAX_OCCLUDERS)
        if "n_occluders" in prog:
            prog["n_occluders"].value = len(self.occluders)
        return vao

    @staticmethod
    def _array(prog, name, rows, size):
        if name not in prog:  # unused by this program: the compiler dropped it
            return
        rows = np.asarray(rows, "f4")
        padded = np.zeros((size, rows.shape[1]), "f4")
        padded[: len(rows)] = rows
        prog[name].write(padded.tobytes())

    def draw(self, vao):
        self.fbo.use()
        self.fbo.clear(0.0, 0.0, 0.0, 0.0)
        self.ctx.enable(self.ctx.DEPTH_TEST)
        vao.render()

    def read(self) -> dict:
        """The last draw as arrays, top row first: ``rgb`` (H, W, 3), ``g``, ``material`` and ``surface``
        (indices into the scene's lists; -1: nothing drawn), ``emission``."""
        w, h = self.size
        rgba = np.frombuffer(self.colour.read(), "f4").reshape(h, w, 4)[::-1]
        geo = np.frombuffer(self.geometry.read(), "f4").reshape(h, w, 4)[::-1]
        drawn = geo[..., 3] > 0
        material = np.where(drawn, np.rint(geo[..., 1]), -1).astype(int)
        surface = np.where(drawn, np.rint(geo[..., 3]) - 1, -1).astype(int)
        return {
            "rgb": rgba[..., :3].copy(),
            "g": geo[..., 0].copy(),
            "material": material,
            "surface": surface,
            "emission": geo[..., 2].copy(),
        }

    def render(self, rep) -> dict:
        self.draw(self.setup(rep))
        return self.read()


def compose(frame: dict, rep, radiance: float) -> np.ndarray:
    """The image :meth:`DirectRenderer.render` draws for ``rep``, from another render's G-buffer (any
    representation's: G and the materials are the same for all): G · radiance · (R_m e) @ W per pixel,
    plus the light's own colour where it is seen, as the fragment program computes it. No draw, no shadow
    ray: what the adaptive model's image costs once the chooser has a G-buffer."""
    if rep.diagonal:  # (R_m e) @ W per material, as chooser.material_colours
        per_material = (rep.diagonals * rep.emit) @ rep.to_rgb
    else:
        per_material = np.einsum("mij,j->mi", rep.reflect, rep.emit) @ rep.to_rgb
    colours = np.vstack([per_material, np.zeros((1, 3))])  # row -1: nothing drawn
    rgb = (frame["g"][..., None] * radiance) * colours[frame["material"]]
    emitted = radiance * (rep.emit @ rep.to_rgb)
    rgb += (frame["emission"] > 0)[..., None] * emitted
    return rgb.astype(np.float32)


def lit(frame: dict) -> np.ndarray:
    """Pixels of a surface that is not the light and receives some of it: where errors are measured."""
    return (frame["material"] >= 0) & (frame["emission"] == 0) & (frame["g"] > 0)


def render(scene: Scene, models: dict, size=(400, 400), light_samples: int = 4, progress=None) -> dict:
    """Render ``scene`` with each representation of ``models`` ({name: Representation}, built for this
    scene's materials and light); returns {name: :meth:`DirectRenderer.read` dict}.

    ``progress()`` is called after each representation."""
    r = DirectRenderer(scene, size, light_samples)
    out = {}
    for name, rep in models.items():
        out[name] = r.render(rep)
        if progress is not None:
            progress()
    return out
