"""Choose the cheapest spectral representation of a scene whose estimated error meets a tolerance (ΔE00).

Candidates (:data:`CANDIDATES`) are tried in order of cost, the multiply-adds of one reflection (k for a
diagonal operator, k² for a full one; equal costs in the order listed); the first within the tolerance wins,
and the full 76-sample model, the reference, always qualifies. The estimate is cheap and never a solve of
the scene as rendered:

- **direct lighting**: a direct image is G (R_m e) @ W, the geometry term (the same for every
  representation) times one colour per material. From one G-buffer (the image's own, or a 96x96 one),
  each lit material's colour in the representation against the 76 samples at its brightest pixels and a
  few quantiles, in the image's exposure: the render's own error, without rendering the candidate.
- **radiosity**: the scene solved exactly on a coarse mesh (cells a quarter of the scene's diagonal,
  analytic form factors) in the representation and in the 76 samples; per patch, the radiosity and also its
  indirect part alone (the light of the first bounce and after, B - E - R H_direct), which is what a
  patch in shadow shows and what a coarse patch averages away; e is the largest ΔE00 of either. The
  estimate is e + |e - e'|, with e' the same on a mesh twice as coarse: the coarse answer plus its own
  change with the mesh as an error bar for what the coarse mesh cannot see.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from relight.scenes.render import representations as reps

#: Every representation the chooser considers, cheapest first by family; ``full`` is the reference.
CANDIDATES = (
    "classical",
    *(f"samples:{k}" for k in (3, 4, 5, 6, 8, 10, 12, 16)),
    *(f"bands:{n}" for n in (3, 4, 5, 6, 8, 10, 13, 19, 25, 38)),
    "bilinear:0.5",
    "bilinear",
    *(f"basis:{k}" for k in (3, 4, 5, 6, 8)),
    reps.FULL,
)


@dataclass(frozen=True)
class Estimate:
    rep: reps.Representation
    error: float  # estimated max ΔE00

    @property
    def cost(self) -> int:
        return self.rep.cost


@dataclass
class Choice:
    """What the chooser picked, why, and what it cost to decide."""

    rep: reps.Representation
    estimate: float
    tolerance: float
    kind: str  # "direct" or "radiosity"
    tried: list[Estimate] = field(default_factory=list)
    seconds: float = 0.0
    coarse_patches: int = 0
    coarse_solves: int = 0

    def describe(self) -> list[str]:
        full = len(reps.spectra.GRID)
        coarse = f" from {self.coarse_solves} solves of a {self.coarse_patches}-patch coarse mesh"
        return [
            f"spectral model: {self.rep.name} ({self.rep.detail}), chosen for {self.kind} at tolerance "
            f"{self.tolerance:g} dE00: estimated max dE00 {self.estimate:.2f}",
            f"  cost: {self.rep.k} values per radiance, {self.rep.cost} multiply-adds per reflection "
            f"(full: {full} and {full}; {self.rep.cost / full:.0%})",
            f"  decided in {self.seconds:.2f} s{coarse if self.coarse_solves else ''}; tried: "
            + ", ".join(f"{e.rep.name} {e.error:.2f}" for e in self.tried),
        ]


def _pick(specs, build, estimate, tolerance: float) -> tuple[reps.Representation, float, list[Estimate]]:
    """The cheapest of ``specs`` whose estimate is within ``tolerance``; among equal costs the first in
    :data:`CANDIDATES` order (RGB before spectra: no more than the scene needs). Candidates are built only
    when their cost comes up; ``build(spec)`` returns None for one the scene cannot have."""
    order = sorted(specs, key=reps.cost_of)  # stable: equal costs keep the candidates' order
    tried: list[Estimate] = []
    i = 0
    while i < len(order):  # by cost; the candidates of one cost built only as long as none has passed
        cost = reps.cost_of(order[i])
        same = [s for s in order[i:] if reps.cost_of(s) == cost]
        i += len(same)
        for rep in map(build, same):  # in CANDIDATES order: the first within the tolerance wins its cost
            if rep is None:
                continue
            tried.append(Estimate(rep, 0.0 if rep.name == reps.FULL else estimate(rep)))
            if tried[-1].error <= tolerance:
                return rep, tried[-1].error, tried
    raise AssertionError("the full model always qualifies")  # pragma: no cover


def builder(sp, K, fit):
    """``build(spec)``: the representation for this scene, or None where it cannot have it (bilinear
    without K, a basis of more functions than the scene has spectra)."""

    def build(spec):
        family, _, size = spec.partition(":")
        if family == "bilinear" and K is None:
            return None
        if family == "basis" and int(size) > len(fit.spectra):  # more functions than the scene has spectra
            return None
        return reps.build(spec, sp, K=K, fit=fit)

    return build


def material_colours(rep: reps.Representation) -> np.ndarray:
    """(M, 3) RGB each material reflects of the light, per unit geometry term: (R_m e) @ W."""
    if rep.diagonal:
        return (rep.diagonals * rep.emit) @ rep.to_rgb
    return np.einsum("mij,j->mi", rep.reflect, rep.emit) @ rep.to_rgb


class Exposures:
    """What a direct image makes of each material's colour: its lit pixels' geometry terms (a G-buffer,
    the same for every representation), summarised per material by quantiles and the maximum, and the
    image's white (the reference's 99th percentile luminance over the lit pixels)."""

    QUANTILES = (0.5, 0.9, 0.99, 1.0)

    def __init__(self, frame: dict, full: reps.Representation):
        from relight.scenes.render.direct import lit

        at = lit(frame)
        g, mat = frame["g"][at], frame["material"][at]
        cm = full.cm
        self.white_y = float(np.percentile(cm.xyz(g[:, None] * material_colours(full)[mat])[:, 1], 99))
        rows = [(m, np.quantile(g[mat == m], self.QUANTILES)) for m in np.unique(mat)]
        self.material = np.repeat([m for m, _ in rows], len(self.QUANTILES))
        self.g = np.concatenate([q for _, q in rows])
        self.reference = self.g[:, None] * material_colours(full)[self.material]

    def error(self, rep: reps.Representation) -> float:
        got = self.g[:, None] * material_colours(rep)[self.material]
        return float(rep.cm.delta_e00(got, self.reference, self.white_y).max())


def gbuffer(scene, size=(96, 96)) -> dict:
    """A small direct render (classical, 2x2 shadow rays) for its geometry terms and materials."""
    from relight.scenes.render.direct import DirectRenderer

    sp = reps.scene_spectra(scene, "white")
    return DirectRenderer(scene, size, light_samples=2).render(reps.classical(sp))


def choose_direct(
    scene, sp: reps.SceneSpectra, tolerance: float = 1.0, K=None, candidates=CANDIDATES, frame: dict | None = None
) -> Choice:
    """The representation for a direct-lighting render of ``scene`` under ``sp``'s light. ``frame``: a
    :meth:`~relight.scenes.render.direct.DirectRenderer.read` of the scene (any representation: only its G and
    materials are read), else a 96x96 one is rendered. The estimate is then the render's own error at
    each material's brightest pixels, exactly, up to the pixels the quantiles skip."""
    t = time.perf_counter()
    fit = reps.paths(sp, 1)
    exposures = Exposures(frame if frame is not None else gbuffer(scene), reps.full(sp))
    rep, err, tried = _pick(candidates, builder(sp, K, fit), exposures.error, tolerance)
    return Choice(rep, err, tolerance, "direct lighting", tried, time.perf_counter() - t)


class Coarse:
    """The scene on a coarse mesh with analytic form factors: the radiosity chooser's test bench. With
    ``fine`` (the patches and form factors the scene will be solved with), the coarse cells' form factors
    are those of the fine patches in them, aggregated (:func:`aggregate`): no form factor is computed."""

    def __init__(self, scene, sp: reps.SceneSpectra, size: float, fine=None):
        from relight.scenes.radiosity import formfactors, geometry

        if fine is None:
            self.patches = geometry.mesh(scene, size)
            self.F = formfactors.analytic(self.patches, k=3)
        else:
            self.patches, self.F = aggregate(scene, size, *fine)
        self.sp = sp
        self.area, self.emission = self.patches.area, self.patches.emission
        self.mask = (self.emission == 0) & np.array([q.visible for q in self.patches.quads])
        self.solves = 0

    def radiance(self, rep: reps.Representation) -> tuple[np.ndarray, np.ndarray]:
        """(P, 3) RGB of the radiosity and of its indirect part, B - E - R H_direct; B = E + R F B solved
        exactly (a few dozen patches: one linear system per coefficient, or one of P·k unknowns)."""
        from relight.scenes.radiosity import solve

        P, k = len(self.area), rep.k
        E = self.emission[:, None] * rep.emit[None]
        R = (rep.diagonals if rep.diagonal else rep.reflect)[self.patches.material]
        if rep.diagonal:
            A = np.eye(P)[None] - R.T[:, :, None] * self.F[None]  # (k, P, P)
            B = np.linalg.solve(A, E.T[:, :, None])[..., 0].T
        else:
            A = np.eye(P * k) - np.einsum("iab,ij->iajb", R, self.F).reshape(P * k, P * k)
            B = np.linalg.solve(A, E.reshape(-1)).reshape(P, k)
        self.solves += 1
        direct = solve.reflect(R, self.F @ E)
        return B @ rep.to_rgb, (B - E - direct) @ rep.to_rgb

    def white_y(self, cm, ref_B) -> float:
        """Lab's white for this bench: its reference's 99th percentile luminance (once per reference)."""
        if getattr(self, "_white", (None,))[0] is not ref_B:
            self._white = (ref_B, float(np.percentile(cm.xyz(ref_B[self.mask])[:, 1], 99)))
        return self._white[1]

    def errors(self, rep, reference) -> float:
        return _largest_errors(self.sp.cm, [(self, self.radiance(rep), reference)])[0]


def _largest_errors(cm, runs) -> list[float]:
    """Per (bench, (B, indirect), reference) of ``runs``: the largest ΔE00 of the radiosity and of its
    indirect part over the bench's mask, each bench in its reference's white. One ΔE00 call for all of
    them (RGB scaled by each white beforehand: Lab relative to white Y is the same), not one per array."""
    got, ref, sizes = [], [], []
    for bench, (B, indirect), (ref_B, ref_indirect) in runs:
        white_y = bench.white_y(cm, ref_B)
        for x, r in ((B, ref_B), (indirect, ref_indirect)):
            got.append(x[bench.mask] / white_y)
            ref.append(r[bench.mask] / white_y)
        sizes.append(2 * int(bench.mask.sum()))
    de = cm.delta_e00(np.concatenate(got), np.concatenate(ref), 1.0)
    return [float(part.max()) for part in np.split(de, np.cumsum(sizes)[:-1])]


def aggregate(scene, size: float, patches, F):
    """The cells of :func:`relight.scenes.radiosity.geometry.mesh` (``scene``, ``size``) that hold at least one of
    the fine ``patches`` (by its centre), and their form factors from the fine ones: F_IJ = Σ_{i∈I} A_i
    Σ_{j∈J} F_ij / A_I, the area-weighted mean over I of the share of each patch's light that reaches J
    (exact for the fine form factors: what the scene is solved with, occlusion included)."""
    from relight.scenes.radiosity import geometry

    cells = geometry.mesh(scene, size)
    centre, fine_area = patches.centre, patches.area  # (properties: computed once)
    quads = scene.quads
    edges = np.array([[np.linalg.norm(q.corners[i] - q.corners[0]) for i in (1, 3)] for q in quads])
    split = np.maximum(1, np.ceil(edges / size)).astype(int)  # as mesh() splits: emitters stay whole
    split[np.array([q.emission > 0 for q in quads])] = 1
    first = np.concatenate([[0], np.cumsum(split.prod(axis=1))[:-1]])  # a quad's cells are consecutive in mesh()
    c = np.array([q.corners for q in quads])
    p0, u, v = c[:, 0], c[:, 1] - c[:, 0], c[:, 3] - c[:, 0]
    normal = np.cross(u, v)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    d = centre[None] - p0[:, None]  # (Q, P, 3)
    a = np.einsum("qpk,qk->qp", d, u) / (u * u).sum(axis=1)[:, None]
    b = np.einsum("qpk,qk->qp", d, v) / (v * v).sum(axis=1)[:, None]
    off = np.abs(np.einsum("qpk,qk->qp", d, normal))
    scale = np.linalg.norm(np.cross(u, v), axis=1)[:, None]
    same = np.array([patches.materials.index(q.material) for q in quads])[:, None] == patches.material[None]
    on = same & (off < 1e-6 * np.sqrt(scale) + 1e-9) & (a >= 0) & (a <= 1) & (b >= 0) & (b <= 1)
    if not on.any(axis=0).all() or int(first[-1] + split[-1].prod()) != len(cells):
        raise ValueError("the fine patches do not lie on the scene's quads")
    q = on.argmax(axis=0)  # the first scene quad each patch lies on
    nu, nv = split[q, 0], split[q, 1]
    iu = np.minimum((a[q, np.arange(len(q))] * nu).astype(int), nu - 1)
    iv = np.minimum((b[q, np.arange(len(q))] * nv).astype(int), nv - 1)
    cell_of = first[q] + iu * nv + iv  # Quad.split's order: u outer, v inner
    used, index = np.unique(cell_of, return_inverse=True)
    order = np.argsort(index, kind="stable")
    starts = np.flatnonzero(np.r_[True, np.diff(index[order]) > 0])  # each cell's first patch, in ``order``
    area = np.add.reduceat(fine_area[order], starts)
    rows = np.add.reduceat((fine_area[:, None] * F)[order], starts, axis=0)  # Σ_{i∈I} A_i F_ij
    coarse = np.add.reduceat(rows[:, order], starts, axis=1) / area[:, None]  # Σ_{j∈J}, per unit area of I
    return geometry.from_quads(scene, [cells.quads[c] for c in used]), coarse


def choose_radiosity(
    scene, sp: reps.SceneSpectra, tolerance: float = 1.0, K=None, candidates=CANDIDATES, fine=None
) -> Choice:
    """The representation for a radiosity solution of ``scene`` under ``sp``'s light. ``fine``: the
    (patches, form factors) it will be solved with, aggregated into the coarse benches (:func:`aggregate`)
    rather than computed again."""
    t = time.perf_counter()
    fit = reps.paths(sp, 2)
    corners = np.concatenate([q.corners for q in scene.quads])
    diagonal = float(np.linalg.norm(corners.max(axis=0) - corners.min(axis=0)))
    benches = [Coarse(scene, sp, diagonal / 4, fine), Coarse(scene, sp, diagonal / 2, fine)]
    full = reps.full(sp)
    references = [b.radiance(full) for b in benches]

    def estimate(rep):
        runs = [(b, b.radiance(rep), r) for b, r in zip(benches, references, strict=True)]
        fine, coarse = _largest_errors(sp.cm, runs)
        return fine + abs(fine - coarse)  # the coarse mesh's answer and, as its error bar, its change with the mesh

    rep, err, tried = _pick(candidates, builder(sp, K, fit), estimate, tolerance)
    solves = sum(b.solves for b in benches)
    return Choice(rep, err, tolerance, "radiosity", tried, time.perf_counter() - t, len(benches[0].patches), solves)
