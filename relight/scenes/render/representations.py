"""Spectral models of light transport for the validation scenes, from 3 RGB values to the 76 measured samples.

A :class:`Representation` stores a radiance as k coefficients, for one scene and one light: ``emit`` (k,)
is the light per unit emission factor, ``reflect`` (M, k, k) each material's reflection operator (radiance
in -> reflected radiance out) and ``to_rgb`` (k, 3) the working-space RGB of each coefficient. Direct
lighting is G (R_m e) @ W; radiosity solves B = E + R_i Σ_j F_ij B_j in the k coefficients. The families:

- ``classical``: RGB, diag(ρ_rgb), the per-channel product;
- ``bilinear[:t]``: RGB, Σ_e ρ_e K_e (the paper's ⊗, eq. 3), blended with classical by t (section 6);
- ``samples:k``: k point samples ρ(λ_i), L(λ_i) at wavelengths chosen for the scene, with RGB weights
  fitted on the scene's spectra (after Zeghers, Carré & Bouville's few well-placed samples);
- ``bands:n``: n equal box bands (band means weighted by their CMF integrals); ``bands:76`` is the
  full solution, every measured sample;
- ``basis:k``: a k-function linear model (Peercy 1993) whose functions are the principal components
  of the scene's light paths L, ρ_a L, ρ_b ρ_a L; R_m = Φᵀ diag(ρ_m) Φ (Galerkin), exact in its span.

:class:`Paths` are those spectra, the light after 0..depth reflections: what ``samples`` and ``basis`` are
fitted on, and what :mod:`relight.scenes.chooser` estimates errors on.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from relight.scenes.render import spectra

FULL = "bands:76"


@dataclass(frozen=True, eq=False)
class SceneSpectra:
    """A scene's measured spectra on :data:`spectra.GRID`: reflectance per material, the light's SPD."""

    materials: tuple[str, ...]
    reflectance: np.ndarray  # (M, N)
    light: np.ndarray  # (N,), luminance of D65 = 1
    cm: spectra.Colorimetry
    light_name: str = ""


def scene_spectra(scene, light: str, space: str = "lin_rec709") -> SceneSpectra:
    materials = tuple(scene.materials)
    rho = np.array([spectra.reflectance(m) for m in materials])
    return SceneSpectra(materials, rho, spectra.light_spd(light), spectra.colorimetry(space), light)


@dataclass(frozen=True, eq=False)
class Paths:
    """Spectra of the light after 0..``depth`` diffuse reflections: L, ρ_a L, ρ_b ρ_a L, ...

    ``sequence[i]`` is the materials met, first to last; paths that carry next to nothing (luminance under
    1e-6 of their depth's brightest, e.g. through black) are left out."""

    spectra: np.ndarray  # (n, N)
    sequence: tuple[tuple[int, ...], ...]
    depth: np.ndarray  # (n,)
    keep: tuple[np.ndarray, ...]  # per depth, the indices kept out of all M**d products

    @property
    def max_depth(self) -> int:
        return len(self.keep) - 1


def paths(sp: SceneSpectra, depth: int) -> Paths:
    level = sp.light[None]
    seqs: list[tuple[int, ...]] = [()]
    out, sequence, depths, keep = [], [], [], []
    M = len(sp.materials)
    for d in range(depth + 1):
        if d:
            level = (level[:, None, :] * sp.reflectance[None]).reshape(-1, level.shape[1])
            seqs = [(*s, m) for s in seqs for m in range(M)]
        y = sp.cm.xyz(sp.cm.rgb(level))[:, 1]
        kept = np.flatnonzero(y > 1e-6 * y.max())
        out.append(level[kept])
        sequence += [seqs[i] for i in kept]
        depths.append(np.full(len(kept), d))
        keep.append(kept)
    return Paths(np.concatenate(out), tuple(sequence), np.concatenate(depths), tuple(keep))


@dataclass(frozen=True, eq=False)
class Representation:
    """k coefficients per radiance: ``emit`` (k,), ``reflect`` (M, k, k), ``to_rgb`` (k, 3)."""

    name: str
    family: str
    emit: np.ndarray
    reflect: np.ndarray
    to_rgb: np.ndarray
    diagonal: bool
    cm: spectra.Colorimetry  # the working space of to_rgb
    detail: str = ""
    #: classical and bilinear: (ρ_rgb (M, 3), light RGB (3,), Coefficients or None) for the GLSL programs
    rgb_inputs: tuple | None = None
    extra: dict = field(default_factory=dict)

    @property
    def k(self) -> int:
        return len(self.emit)

    @property
    def cost(self) -> int:
        """Multiply-adds of one reflection of one radiance: k for a diagonal operator, k² for a full one."""
        return self.k if self.diagonal else self.k * self.k

    @property
    def diagonals(self) -> np.ndarray:
        """(M, k): the diagonal of each operator (diagonal representations)."""
        return np.einsum("mkk->mk", self.reflect)

    def path_rgb(self, paths: Paths) -> np.ndarray:
        """(n, 3) RGB of each path's light, carried through this representation's operators."""
        level = self.emit[None]
        out = []
        for d, kept in enumerate(paths.keep):
            if d:
                if self.diagonal:
                    level = (level[:, None, :] * self.diagonals[None]).reshape(-1, self.k)
                else:
                    level = np.einsum("mij,pj->pmi", self.reflect, level).reshape(-1, self.k)
            out.append(level[kept] @ self.to_rgb)
        return np.concatenate(out)


def errors(rep: Representation, paths: Paths, reference: np.ndarray | None = None) -> np.ndarray:
    """ΔE00 of each path against its exact (76-sample) colour; each depth is seen at its own exposure,
    its brightest path at L* = 100, as it would be where that bounce lights the image."""
    cm = rep.cm
    ref = cm.rgb(paths.spectra) if reference is None else reference
    got = rep.path_rgb(paths)
    de = np.zeros(len(ref))
    for d in range(paths.max_depth + 1):
        at = paths.depth == d
        if at.any():
            white_y = float(cm.xyz(ref[at])[:, 1].max())
            de[at] = cm.delta_e00(got[at], ref[at], white_y)
    return de


def _diagonal(name, family, emit, rho, to_rgb, sp, detail="", **extra) -> Representation:
    reflect = rho[:, :, None] * np.eye(rho.shape[1])
    return Representation(name, family, emit, reflect, to_rgb, True, sp.cm, detail, extra=extra)


def classical(sp: SceneSpectra) -> Representation:
    """RGB with the per-channel product; ρ_rgb is the reflectance's colour under D65."""
    rho_rgb, light_rgb = sp.cm.rgb(sp.reflectance * spectra.light_spd("white")), sp.cm.rgb(sp.light)
    rep = _diagonal("classical", "classical", light_rgb, rho_rgb, np.eye(3), sp, "RGB, ρ·L per channel")
    return _with_rgb(rep, (rho_rgb, light_rgb, None))


def bilinear(sp: SceneSpectra, K, blend: float = 1.0) -> Representation:
    """RGB with the bilinear ⊗ of ``K`` (blend 1) or its blend with the classical product."""
    K = K if blend == 1.0 else K.blend(blend)
    rho_rgb, light_rgb = sp.cm.rgb(sp.reflectance * spectra.light_spd("white")), sp.cm.rgb(sp.light)
    reflect = np.einsum("me,ecd->mcd", rho_rgb, K.K)
    name = "bilinear" if blend == 1.0 else f"bilinear:{blend:g}"
    detail = f"RGB, ρ ⊗ L ({K.name})"
    return Representation(
        name, "bilinear", light_rgb, reflect, np.eye(3), False, sp.cm, detail, (rho_rgb, light_rgb, K)
    )


def _with_rgb(rep: Representation, rgb_inputs) -> Representation:
    import dataclasses

    return dataclasses.replace(rep, rgb_inputs=rgb_inputs)


def bands(sp: SceneSpectra, n_or_edges) -> Representation:
    """Box bands: each spectrum averaged over the band, each band weighted by its CMF integral."""
    b = spectra.bands(n_or_edges, sp.cm)
    edges = ", ".join(f"{spectra.GRID[a]:g}" for a in b.edges[1:-1])
    name = f"bands:{b.n}" if np.isscalar(n_or_edges) else f"bands:{b.n}@{edges}"
    detail = f"{b.n} box bands" + (f", edges at {edges} nm" if b.n <= 8 else "")
    return _diagonal(name, "bands", b.average @ sp.light, sp.reflectance @ b.average.T, b.weights, sp, detail)


def full(sp: SceneSpectra) -> Representation:
    """Every measured sample: the reference every other representation is measured against."""
    return bands(sp, len(spectra.GRID))


def _sample_fit(fit: np.ndarray, target: np.ndarray, idx) -> tuple[np.ndarray, float]:
    """RGB weights (k, 3) of the samples ``idx`` by least squares on ``fit`` spectra (each scaled to unit
    luminance: relative error), and the residual sum of squares."""
    w = np.linalg.lstsq(fit[:, idx], target, rcond=None)[0]
    return w, float(((fit[:, idx] @ w - target) ** 2).sum())


def _best_addition(fit: np.ndarray, target: np.ndarray, chosen: list[int]) -> int:
    """The sample whose addition to ``chosen`` leaves the smallest residual: every candidate at once, by
    the normal equations of [chosen, i] (a tiny ridge keeps coincident samples solvable). The Gram matrix
    and right-hand side of [chosen, i] are assembled from blocks shared by every candidate, and the
    residual from the chosen columns and the candidate's, without an (n, k + 1) copy per candidate."""
    N = fit.shape[1]
    cand = np.array([i for i in range(N) if i not in chosen])
    Fc, Fi = fit[:, chosen], fit[:, cand]  # (n, k), (n, c)
    k = len(chosen)
    G = np.empty((len(cand), k + 1, k + 1))
    G[:, :k, :k] = Fc.T @ Fc
    G[:, :k, k] = G[:, k, :k] = (Fc.T @ Fi).T
    G[:, k, k] = (Fi * Fi).sum(axis=0)
    G += (1e-12 * np.einsum("ckk->c", G)[:, None, None] + 1e-300) * np.eye(k + 1)  # zero columns too
    rhs = np.empty((len(cand), k + 1, target.shape[1]))
    rhs[:, :k] = Fc.T @ target
    rhs[:, k] = Fi.T @ target
    W = np.linalg.solve(G, rhs)
    fitted = Fc @ W[:, :k] + Fi.T[:, :, None] * W[:, k][:, None, :]  # (c, n, 3)
    residual = ((fitted - target) ** 2).sum(axis=(1, 2))
    return int(cand[residual.argmin()])


_GREEDY: dict = {}  # id(fit) -> (fit, the samples added one at a time so far): one chooser's candidates share it


def _greedy(fit: Paths, S: np.ndarray, T: np.ndarray, k: int) -> list[int]:
    """The first ``k`` samples added one at a time (each the best addition to those before): the same for
    every k, so computed once per ``fit`` and extended as larger k are asked for."""
    held = _GREEDY.get(id(fit))
    if held is None or held[0] is not fit:
        if len(_GREEDY) > 8:
            _GREEDY.clear()
        held = _GREEDY[id(fit)] = (fit, [])
    added = held[1]
    while len(added) < k:
        added.append(_best_addition(S, T, added))
    return list(added[:k])


def choose_samples(sp: SceneSpectra, k: int, fit: Paths, rounds: int = 2) -> tuple[int, ...]:
    """k wavelengths (indices of GRID) for the scene: added one at a time, each the best for the fitted
    weights' relative residual on the ``fit`` paths, then each moved while that residual falls."""
    y = sp.cm.xyz(sp.cm.rgb(fit.spectra))[:, 1]
    S = fit.spectra / y[:, None]
    T = sp.cm.rgb(S)
    chosen = _greedy(fit, S, T, k)
    for _ in range(rounds):
        moved = False
        for pos in range(k):
            others = chosen[:pos] + chosen[pos + 1 :]
            best = _best_addition(S, T, others)
            if best != chosen[pos]:
                chosen[pos], moved = best, True
        if not moved:
            break
    return tuple(sorted(chosen))


def samples(sp: SceneSpectra, k_or_indices, fit: Paths) -> Representation:
    """Point samples at wavelengths chosen for the scene (or the given GRID indices), RGB weights fitted."""
    idx = choose_samples(sp, k_or_indices, fit) if np.isscalar(k_or_indices) else tuple(k_or_indices)
    y = sp.cm.xyz(sp.cm.rgb(fit.spectra))[:, 1]
    S = fit.spectra / y[:, None]
    weights, _ = _sample_fit(S, sp.cm.rgb(S), list(idx))
    nm = ", ".join(f"{spectra.GRID[i]:g}" for i in idx)
    rep = _diagonal(
        f"samples:{len(idx)}", "samples", sp.light[list(idx)], sp.reflectance[:, idx], weights, sp,
        f"{len(idx)} point samples at {nm} nm", wavelengths=spectra.GRID[list(idx)],
    )  # fmt: skip
    return rep


def basis(sp: SceneSpectra, k: int, fit: Paths) -> Representation:
    """A k-function basis: the first principal components (uncentred) of the ``fit`` paths, each scaled to
    unit luminance, in the inner product weighted by the CMFs' sum (so that the basis spends itself where
    the eye sees); orthonormal in it. R_m = Φᵀ w ρ_m Φ, e = Φᵀ w L, W = Φᵀ (CMF weights)."""
    y = sp.cm.xyz(sp.cm.rgb(fit.spectra))[:, 1]
    w = cmf_weight()
    u, s, _ = np.linalg.svd((fit.spectra / y[:, None] * np.sqrt(w)).T, full_matrices=False)
    if not 1 <= k <= len(s):
        raise ValueError(f"a basis of the scene's spectra has 1..{len(s)} functions, got {k}")
    phi = u[:, :k] / np.sqrt(w)[:, None]
    return basis_of(sp, phi, w, f"basis:{k}", f"{k} principal spectra of the scene's light paths")


def cmf_weight() -> np.ndarray:
    """x̄ + ȳ + z̄ on GRID, peak 1: the inner product of :func:`basis`."""
    w = spectra.cmfs().sum(axis=1)
    return w / w.max()


def basis_of(sp: SceneSpectra, phi: np.ndarray, w: np.ndarray, name: str = "basis", detail: str = "") -> Representation:
    """The linear model of a basis ``phi`` (N, k) orthonormal in the inner product Σ f g w."""
    reflect = np.einsum("nk,n,mn,nj->mkj", phi, w, sp.reflectance, phi)
    emit, to_rgb = phi.T @ (w * sp.light), phi.T @ sp.cm.sample_weights
    return Representation(name, "basis", emit, reflect, to_rgb, False, sp.cm, detail, extra={"phi": phi, "weight": w})


def build(spec: str, sp: SceneSpectra, *, K=None, fit: Paths | None = None) -> Representation:
    """A representation by name: ``classical``, ``bilinear``, ``bilinear:0.5``, ``samples:4``, ``bands:19``,
    ``basis:4`` or ``full`` (= ``bands:76``). ``samples`` and ``basis`` are fitted on ``fit``."""
    family, _, size = spec.partition(":")
    if spec in ("full", FULL):
        return full(sp)
    if spec == "classical":
        return classical(sp)
    if family == "bilinear":
        if K is None:
            raise ValueError("the bilinear representation needs coefficients K")
        return bilinear(sp, K, _number(spec, size, float) if size else 1.0)
    if family in ("samples", "bands", "basis") and size:
        n = _number(spec, size, int)
        if not 1 <= n <= len(spectra.GRID):
            raise ValueError(f"{spec}: the size must be in 1..{len(spectra.GRID)}")
        if family == "bands":
            return bands(sp, n)
        if fit is None:
            raise ValueError(f"{spec}: needs the scene's light paths to fit on")
        return samples(sp, n, fit) if family == "samples" else basis(sp, n, fit)
    raise ValueError(
        f"unknown representation {spec!r}; use classical, bilinear[:t], samples:k, bands:n, basis:k or full"
    )


def cost_of(spec: str) -> int:
    """:attr:`Representation.cost` of the representation ``spec`` names, without building it."""
    family, _, size = spec.partition(":")
    if spec in ("full", FULL):
        return len(spectra.GRID)
    if family == "classical":
        return 3
    if family == "bilinear":
        return 9
    n = _number(spec, size, int)
    return n * n if family == "basis" else n


def _number(spec, text, kind):
    try:
        return kind(text)
    except ValueError:
        raise ValueError(f"bad representation {spec!r}: {text!r} is not a number") from None
