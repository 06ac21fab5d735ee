"""Direct lighting of a scene with shadows (paper section 7.1, fig. 4), on the GPU through moderngl.

The fragment program computes the geometry term G = (1/π) ∫ cosθ cosθ' V / r² dA over the area light
(stratified samples, shadow rays against the occluders) and then the reflection step of eq. 8 with the
chosen method: ``classical`` ρ·(G L), ``bilinear`` ρ ⊗ (G L) (eq. 3, K as uniforms), or ``spectral``
G Σ_b ρ_b L_b w_b over n bands (the reference; :mod:`relight.render.spectra`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .camera import gl_matrix, look_at, perspective
from .scene import Scene

METHODS = {"classical": 0, "bilinear": 1, "spectral": 2}
MAX_MATERIALS, MAX_OCCLUDERS = 16, 32


def triangles(quads, *columns) -> np.ndarray:
    """Two triangles per quad, with per-quad ``columns`` ((Q, k) arrays) repeated on each vertex."""
    corners = np.array([q.corners for q in quads])[:, [0, 1, 2, 0, 2, 3]]  # (Q, 6, 3)
    extra = [np.repeat(np.asarray(c, float).reshape(len(quads), 1, -1), 6, axis=1) for c in columns]
    return np.concatenate([corners, *extra], axis=2).reshape(-1, 3 + sum(e.shape[2] for e in extra)).astype("f4")


def camera_matrix(scene: Scene, aspect: float = 1.0) -> np.ndarray:
    size = 1.0 / scene.unit  # one metre in scene units
    cam = scene.camera
    return perspective(cam.fov_deg, aspect, 0.01 * size, 50 * size) @ look_at(cam.eye, cam.target, cam.up)


@dataclass
class Inputs:
    """What every method is fed: the same RGB materials and light, and their n-band spectra."""

    materials: list[str]
    rho_rgb: np.ndarray  # (M, 3) reflectance RGB under D65
    light_rgb: np.ndarray  # (3,) emitted radiance RGB
    rho_bands: np.ndarray  # (M, n)
    band_rgb: np.ndarray  # (n, 3) band-mean radiance times band RGB weight
    light: str


def inputs(scene: Scene, light: str, n_bands=76, space: str = "lin_rec709") -> Inputs:
    from . import spectra

    cm = spectra.colorimetry(space)
    b = spectra.bands(n_bands, cm)
    white, spd = spectra.light_spd("white"), spectra.light_spd(light)
    materials = scene.materials
    rho = np.array([spectra.reflectance(m) for m in materials])
    radiance = next(q.emission for q in scene.quads if q.emission > 0)
    return Inputs(
        materials,
        cm.rgb(rho * white),
        cm.rgb(spd) * radiance,
        rho @ b.average.T,
        (b.average @ spd)[:, None] * b.weights * radiance,
        light,
    )


class DirectRenderer:
    """Renders one scene at one size; programs are built once per method (so they can be timed)."""

    def __init__(self, scene: Scene, size=(400, 400), light_samples: int = 4):
        from .context import context

        self.ctx, self.scene, self.size, self.light_samples = context(), scene, tuple(size), light_samples
        self.materials = scene.materials
        visible = [q for q in scene.quads if q.visible]
        mat = [self.materials.index(q.material) for q in visible]
        data = triangles(visible, [q.normal for q in visible], mat, [q.emission for q in visible])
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

    def _vao(self, method: str):
        if method not in self.programs:
            from .context import program

            prog = program("direct", METHOD=METHODS[method])
            vao = self.ctx.vertex_array(
                prog, [(self.vbo, "3f 3f 1f 1f", "in_pos", "in_normal", "in_material", "in_emission")]
            )
            self.programs[method] = (prog, vao)
        return self.programs[method]

    def setup(self, method: str, inp: Inputs, K=None):
        """Upload the uniforms of ``method`` for these inputs (K: a Coefficients, for bilinear)."""
        prog, vao = self._vao(method)
        w, h = self.size
        uniforms = {
            "mvp": gl_matrix(camera_matrix(self.scene, w / h)),
            "light_rgb": tuple(inp.light_rgb),
            "light_samples": self.light_samples,
            "epsilon": 1e-3 / self.scene.unit,
        }
        p0, p1, _, p3 = self.light_quad.corners
        uniforms |= {"light_p0": tuple(p0), "light_u": tuple(p1 - p0), "light_v": tuple(p3 - p0)}
        for key, val in uniforms.items():
            if key in prog:
                prog[key].write(val) if isinstance(val, bytes) else setattr(prog[key], "value", val)
        self._array(prog, "rho_rgb", inp.rho_rgb, MAX_MATERIALS)
        if self.occluders:
            c = np.array([q.corners for q in self.occluders])
            self._array(prog, "occ_p0", c[:, 0], MAX_OCCLUDERS)
            self._array(prog, "occ_u", c[:, 1] - c[:, 0], MAX_OCCLUDERS)
            self._array(prog, "occ_v", c[:, 3] - c[:, 0], MAX_OCCLUDERS)
        if "n_occluders" in prog:
            prog["n_occluders"].value = len(self.occluders)
        if method == "bilinear":
            for e, name in enumerate(("K_r", "K_g", "K_b")):
                prog[name].write(np.asarray(K.K[e], "f4").T.tobytes())  # column-major: columns are d
        if method == "spectral":
            self.spectra = self.ctx.texture(
                inp.rho_bands.shape[::-1], 1, inp.rho_bands.astype("f4").tobytes(), dtype="f4"
            )
            self.spectra.filter = (self.ctx.NEAREST, self.ctx.NEAREST)
            self.spectra.use(0)
            prog["spectra"].value = 0
            prog["n_bands"].value = inp.rho_bands.shape[1]
            self._array(prog, "band_rgb", inp.band_rgb, 76)
        return vao

    @staticmethod
    def _array(prog, name, rows, size):
        if name not in prog:  # unused by this method: the compiler dropped it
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
        """The last draw as arrays, top row first: ``rgb`` (H, W, 3), ``g``, ``material`` (-1: none)."""
        w, h = self.size
        rgba = np.frombuffer(self.colour.read(), "f4").reshape(h, w, 4)[::-1]
        geo = np.frombuffer(self.geometry.read(), "f4").reshape(h, w, 4)[::-1]
        material = np.where(geo[..., 3] > 0, np.rint(geo[..., 1]), -1).astype(int)
        return {"rgb": rgba[..., :3].copy(), "g": geo[..., 0].copy(), "material": material, "emission": geo[..., 2]}

    def render(self, method: str, inp: Inputs, K=None) -> dict:
        if method not in METHODS:
            raise ValueError(f"unknown method {method!r}; choose one of: {', '.join(METHODS)}")
        if method == "bilinear" and K is None:
            raise ValueError("the bilinear method needs coefficients K")
        self.draw(self.setup(method, inp, K))
        return self.read()


def render(
    scene: Scene,
    light: str = "white",
    methods=("classical", "bilinear", "spectral"),
    K=None,
    size=(400, 400),
    n_bands=76,
    light_samples: int = 4,
    progress=None,
) -> dict:
    """Render ``scene`` under ``light`` with each method; returns {method: read() dict}.

    ``progress()`` is called after each method (the spectral one is a single pass over all bands)."""
    r = DirectRenderer(scene, size, light_samples)
    inp = inputs(scene, light, n_bands)
    out = {}
    for m in methods:
        out[m] = r.render(m, inp, K)
        if progress is not None:
            progress()
    return out | {"inputs": inp}
