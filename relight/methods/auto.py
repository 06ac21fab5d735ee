"""``method="auto"``: the cheapest method whose expected error, measured on training data, is near the best.

Candidates, cheapest first: the 3x3 matrix methods (``classical``, ``bilinear``, ``bilinear:learned``,
``cat:bradford``, ``cat:learned``, then the spectral ones, ``spectral:mallett2019`` and ``spectral-fit``),
then the per-pixel ``spectral-fit:rootpoly`` (a few times the cost of a matrix per pixel). Every expected
error is a mean CIEDE2000 over the 238 measured *training* reflectances
(:func:`relight.methods.training.measured_reflectances`); nothing of the evaluation data is seen
(docs/methods.md, the protocol).

- **Both lights have SPDs** (names, CCTs, spectra): each candidate relights the training reflectances from
  the old light to the new one, and is compared with their spectral colours under the new light. The
  fitted methods (``spectral-fit``, ``spectral-fit:rootpoly``) are scored by 4-fold cross-validation over
  those reflectances (fitted on three folds, scored on the fourth), so a fit is not scored on the data it
  was fitted on.
- **RGB only** (a light without SPD): the RGB methods (:data:`RGB_CANDIDATES`) are scored on the
  :data:`NEIGHBOURS` pairs of training lights nearest this pair in chromaticity (u'v', both lights), relit
  with those training lights' own RGBs; the cheapest within ``tolerance`` there is taken (lights close to
  each other). Otherwise the RGB is too little to tell lights apart (a fluorescent and a daylight of the
  same chromaticity need different relights), so the candidates are ranked over :data:`BANK_PAIRS` pairs
  of the whole training bank and the best is taken.
- **Light maps**: only classical and bilinear work per pixel: classical when both lights are within
  :data:`NEAR_WHITE_UV` of white or of each other, else bilinear.
- ``method_options={"matrix_only": True}`` (what ``relight ocio export`` asks for): only candidates that
  give one 3x3 matrix, which an OCIO transform holds exactly.
- **Bounded first** (:func:`bounded`): before any scoring, every candidate is planned for the actual pair;
  one that cannot plan is dropped, and so is one whose grey gain
  (:func:`relight.colorimetry.guard.grey_gain`) exceeds :data:`relight.colorimetry.guard.GAIN_LIMIT` while
  another stays within it (if none does, the one of least gain is kept); the reason ends with what was
  dropped and why. Cross-validated fits that cannot be made score infinite, never raise.

The rule (:func:`choose`), with SPDs: the cheapest candidate whose expected error is at most
``max(tolerance, (1 + MARGIN) x best)`` (``method_options={"tolerance": ...}``, default
:data:`DEFAULT_TOLERANCE` ΔE00; MARGIN :data:`MARGIN`). The decision and its table of expected errors
are the first words of the plan's description (``relight apply -v``); decisions are cached per light pair
(:data:`DECISIONS`).

The registry (:mod:`relight.methods`) builds the method with :func:`make_method`, handing it the methods
it may choose among; this module never looks methods up by itself.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from relight.colorimetry import guard

from . import rootpoly, spectral
from .base import LRU, Context, Method, Plan, fmt, is_map

#: Every candidate, cheapest first (names; :func:`make_method` is given the methods).
CANDIDATES = (
    "classical",
    "bilinear",
    "bilinear:learned",
    "cat:bradford",
    "cat:learned",
    "spectral:mallett2019",
    "spectral-fit",
    "spectral-fit:rootpoly",
)
#: The candidates that need only the lights' RGB.
RGB_CANDIDATES = ("classical", "bilinear", "bilinear:learned", "cat:bradford", "cat:learned")
#: The candidates that work per pixel, left out with ``method_options={"matrix_only": True}`` (what an OCIO
#: export asks for: one matrix it can write exactly).
PER_PIXEL = ("spectral-fit:rootpoly",)
#: An expected mean ΔE00 at or below which the cheapest such candidate is taken.
DEFAULT_TOLERANCE = 0.5
#: A costlier candidate is chosen only if it is more than this fraction better than every cheaper one.
MARGIN = 0.05
#: Pairs of training lights nearest an RGB light pair (in u'v', both lights together) that auto scores the RGB
#: candidates on.
NEIGHBOURS = 5
#: Δu'v' within which a light map counts as white or as the other light.
NEAR_WHITE_UV = 0.005
#: Folds of the cross-validation of the fitted candidates.
FOLDS = 4
#: Pairs of training lights (drawn from a seed) that rank the RGB candidates when the lights are far apart.
BANK_PAIRS, BANK_SEED = 200, 2004

#: (method, reason) per light pair, space, coefficients, tolerance and candidates: bounded, see
#: :class:`~relight.methods.base.LRU`.
DECISIONS = LRU()


@dataclass(frozen=True, eq=False)
class _RGBLight:
    """A training light as an RGB-only method sees it: a name and r,g,b (what ``Illuminant`` gives them)."""

    name: str
    rgb: np.ndarray
    sd: object = None
    map: object = None


def _folds(n: int) -> tuple[np.ndarray, ...]:
    """Index arrays of the ``n`` measured training reflectances per fold: a ColorChecker patch and its
    other measurement (Ohta, BabelColor: the first 48) stay in one fold."""
    patch = np.r_[np.arange(24), np.arange(24), np.arange(n - 48)]
    return tuple(np.flatnonzero(patch % FOLDS == k) for k in range(FOLDS))


def _uv(rgb, space) -> np.ndarray:
    xyz = np.asarray(rgb, float) @ space.rgb_to_xyz.T
    d = xyz[..., 0] + 15 * xyz[..., 1] + 3 * xyz[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.stack([4 * xyz[..., 0] / d, 9 * xyz[..., 1] / d], axis=-1)


def _map_rule(source, target, ctx: Context) -> tuple[str, str]:
    white = _uv((1.0, 1.0, 1.0), ctx.space)
    s, t = _uv(source.rgb, ctx.space), _uv(target.rgb, ctx.space)
    from_white = max(np.linalg.norm(s - white), np.linalg.norm(t - white))
    between = np.linalg.norm(s - t)
    if np.isfinite(from_white) and from_white <= NEAR_WHITE_UV:
        return "classical", f"light maps; both lights within Δu'v' {from_white:.4f} <= {NEAR_WHITE_UV} of white"
    if np.isfinite(between) and between <= NEAR_WHITE_UV:
        return "classical", f"light maps; the lights are within Δu'v' {between:.4f} <= {NEAR_WHITE_UV} of each other"
    return "bilinear", f"light maps; lights away from white (Δu'v' up to {from_white:.3f}): bilinear works per pixel"


def _scores(preds: dict, truth: np.ndarray, whites: np.ndarray, space) -> dict[str, float]:
    """Mean ΔE00 of each candidate's prediction (N, 3) against ``truth`` (N, 3), CIELAB relative to
    ``whites`` (N, 3), in one colour-science call; None (it could not plan) or a non-finite result: inf."""
    import colour

    done = {n: p for n, p in preds.items() if p is not None}
    out = dict.fromkeys(preds, float("inf"))
    if not done:
        return out
    k = len(done)
    white_xy = np.tile(colour.XYZ_to_xy(whites @ space.rgb_to_xyz.T), (k, 1))
    with np.errstate(all="ignore"):
        lab_pred = colour.XYZ_to_Lab(np.concatenate(list(done.values())) @ space.rgb_to_xyz.T, white_xy)
        lab_truth = colour.XYZ_to_Lab(np.tile(truth, (k, 1)) @ space.rgb_to_xyz.T, white_xy)
        de = np.asarray(colour.delta_E(lab_pred, lab_truth, method="CIE 2000")).reshape(k, -1)
    for name, d in zip(done, de, strict=True):
        out[name] = float(d.mean()) if np.isfinite(d).all() else float("inf")
    return out


def _cross_validated(name: str, c_s, c_t, s, t, space) -> np.ndarray:
    """Predictions of a fitted candidate for every reflectance, each from a fit without its fold."""
    pred = np.empty_like(c_t)
    for fold in _folds(len(c_s)):
        train = np.setdiff1d(np.arange(len(c_s)), fold)
        if name == "spectral-fit":
            m = spectral.fit_matrix(c_s[train], c_t[train], s, t)
            pred[fold] = c_s[fold] @ m.T
        else:
            jac = rootpoly.de94_jacobians(c_t[train], t, space)
            m = rootpoly.fit_weighted(rootpoly.terms(c_s[train]), c_t[train], jac, rootpoly.terms(s), t)
            pred[fold] = rootpoly.terms(c_s[fold]) @ m.T
    return pred


def expected_errors(source, target, ctx: Context, candidates: Sequence[Method]) -> dict[str, float]:
    """Mean ΔE00 of each candidate over the measured training reflectances for this pair of SPDs (inf where
    it cannot plan); fitted candidates cross-validated."""
    from .training import measured_reflectances

    refl = measured_reflectances(ctx.cmfs)
    c_s = spectral.colours_under(refl, spectral.light_on_grid(source, ctx.cmfs), ctx.space, ctx.cmfs)
    c_t = spectral.colours_under(refl, spectral.light_on_grid(target, ctx.cmfs), ctx.space, ctx.cmfs)
    s, t = np.asarray(source.rgb, float), np.asarray(target.rgb, float)
    eval_ctx = Context(ctx.space, ctx.coefficients, ctx.threshold, ctx.cmfs, {"kernel": "numpy"})
    preds = {}
    for method in candidates:
        try:  # a candidate that cannot plan (or fit, cross-validated) is dropped, never raised
            if method.name in ("spectral-fit", "spectral-fit:rootpoly"):
                preds[method.name] = _cross_validated(method.name, c_s, c_t, s, t, ctx.space)
                continue
            plan = method.plan(source, target, eval_ctx)
        except ValueError:  # numpy's LinAlgError and relight's UnstableRelight are ValueErrors
            preds[method.name] = None
            continue
        preds[method.name] = c_s @ plan.matrix.T if plan.matrix is not None else plan.per_pixel(c_s.copy())
    return _scores(preds, c_t, np.broadcast_to(t, c_t.shape), ctx.space)


#: The training lights' RGB, u'v' and colours per working space and observer, and the RGB candidates'
#: ranking over the bank per space and coefficients (bounded; neither depends on the light pair).
BANKS = LRU(8)
RANKINGS = LRU(8)


def _training_bank(space, cmfs: str):
    """(names, RGB (L, 3), u'v' (L, 2), colours (L, N, 3)) of the training lights in a working space."""
    from .training import measured_reflectances, training_lights

    def compute():
        refl = measured_reflectances(cmfs)
        names, rgb, colours = [], [], []
        for name, (_, spd) in training_lights(cmfs).items():
            c = spectral.colours_under(np.vstack([np.ones(spd.size), refl]), spd, space, cmfs)
            names.append(name)
            rgb.append(c[0])
            colours.append(c[1:])
        rgb = np.stack(rgb)
        return names, rgb, _uv(rgb, space), np.stack(colours)

    key = (space.name, np.ascontiguousarray(space.rgb_to_xyz, float).tobytes(), cmfs)
    return BANKS.get(key, compute)


def neighbour_errors(source, target, ctx: Context, candidates: Sequence[Method]) -> tuple[dict[str, float], str]:
    """Mean ΔE00 of each RGB candidate over the :data:`NEIGHBOURS` pairs of training lights nearest this pair
    (the sum of both lights' u'v' distances; the training reflectances), and which pairs those are."""
    names, rgb, uv, colours = _training_bank(ctx.space, ctx.cmfs)
    d_s, d_t = (np.linalg.norm(uv - _uv(x.rgb, ctx.space), axis=1) for x in (source, target))
    joint = d_s[:, None] + d_t[None, :]  # how far a training pair (i, j) is from this one, both lights together
    nearest = np.argsort(joint, axis=None, kind="stable")[:NEIGHBOURS]
    pairs = [divmod(int(k), len(names)) for k in nearest]
    eval_ctx = Context(ctx.space, ctx.coefficients, ctx.threshold, ctx.cmfs, {"kernel": "numpy"})
    errors = _relit(candidates, pairs, names, rgb, colours, eval_ctx)
    return errors, ", ".join(f"{names[i]} -> {names[j]}" for i, j in pairs)


def _relit(candidates, pairs, names, rgb, colours, ctx: Context) -> dict[str, float]:
    """Mean ΔE00 of each RGB candidate relighting the training colours between the training light pairs."""
    preds = {}
    for method in candidates:
        try:
            preds[method.name] = np.concatenate(
                [
                    colours[i] @ method.plan(_RGBLight(names[i], rgb[i]), _RGBLight(names[j], rgb[j]), ctx).matrix.T
                    for i, j in pairs
                ]
            )
        except ValueError:
            preds[method.name] = None
    truth = np.concatenate([colours[j] for _, j in pairs])
    whites = np.repeat(rgb[[j for _, j in pairs]], colours.shape[1], axis=0)
    return _scores(preds, truth, whites, ctx.space)


def _table(errors: dict[str, float]) -> str:
    return ", ".join(f"{n} {e:.2f}" for n, e in errors.items())


def bank_errors(ctx: Context, candidates: Sequence[Method]) -> dict[str, float]:
    """Mean ΔE00 of each RGB candidate over :data:`BANK_PAIRS` pairs of training lights (drawn from
    :data:`BANK_SEED`; the training reflectances), in this working space: how they rank when nothing
    narrows the lights down. Cached per space, coefficients and candidates (:data:`RANKINGS`)."""
    names, rgb, _, colours = _training_bank(ctx.space, ctx.cmfs)
    k = ctx.coefficients
    key = (
        "bank",
        ctx.space.name,
        ctx.space.rgb_to_xyz.tobytes(),
        ctx.cmfs,
        None if k is None else k.K.tobytes(),
        tuple(m.name for m in candidates),
    )

    def compute() -> dict[str, float]:
        n = len(names)
        drawn = np.random.default_rng(BANK_SEED).choice(n * (n - 1), BANK_PAIRS, replace=False)
        src, dst = drawn // (n - 1), drawn % (n - 1)
        dst = dst + (dst >= src)
        eval_ctx = Context(ctx.space, ctx.coefficients, ctx.threshold, ctx.cmfs, {"kernel": "numpy"})
        return _relit(candidates, list(zip(src, dst, strict=True)), names, rgb, colours, eval_ctx)

    return RANKINGS.get(key, compute)


def choose(errors: dict[str, float], tolerance: float, margin: float = MARGIN) -> tuple[str, str]:
    """(method, reason) from candidates' expected errors, cheapest first (the dict's order): the first whose
    error is at most ``max(tolerance, (1 + margin) * best)``."""
    table = _table(errors)
    best = min(errors.values())
    if not np.isfinite(best):
        return "bilinear", f"no candidate could plan ({table})"  # pragma: no cover
    bound = max(tolerance, (1 + margin) * best)
    for name, err in errors.items():
        if err <= bound:
            if err <= tolerance:
                why = f"expected mean ΔE00 {err:.2f} <= tolerance {tolerance:g}"
            elif err == best:
                why = f"the lowest expected mean ΔE00, {err:.2f}"
            else:
                why = f"expected mean ΔE00 {err:.2f}, within {margin:.0%} of the best {best:.2f}"
            return name, f"{why} ({table})"
    raise AssertionError("unreachable: the best is within its own bound")  # pragma: no cover


def bounded(source, target, ctx: Context, pool: Sequence[Method]) -> tuple[list[Method], str]:
    """The candidates of ``pool`` that can plan this pair with a grey gain of at most
    :data:`relight.colorimetry.guard.GAIN_LIMIT` (:func:`relight.colorimetry.guard.grey_gain`), and what
    was dropped and why; when none is bounded, the one of least gain."""
    eval_ctx = Context(ctx.space, ctx.coefficients, ctx.threshold, ctx.cmfs, {"kernel": "numpy"})
    gains, dropped = {}, []
    for method in pool:
        try:
            gains[method.name] = guard.grey_gain(method.plan(source, target, eval_ctx), source, target, ctx.space)
        except ValueError:  # refused by its own conditioning test, or a fit that cannot be made
            dropped.append(f"{method.name} cannot plan these lights")
    kept = [m for m in pool if gains.get(m.name, np.inf) <= guard.GAIN_LIMIT]
    dropped += [f"{n} amplifies a grey {g:.3g}x" for n, g in gains.items() if g > guard.GAIN_LIMIT]
    if not kept and gains:
        least = min(gains, key=gains.get)
        kept = [m for m in pool if m.name == least]
        dropped.append(f"none within a grey gain of {guard.GAIN_LIMIT:g}, so the least, {least}, was kept")
    if not kept:
        raise guard.UnstableRelight(
            f"auto: no candidate can relight from {guard.label(source)} to {guard.label(target)} "
            f"({'; '.join(dropped)}); check the lights"
        )
    return kept, (f"; dropped: {', '.join(dropped)}" if dropped else "")


def decide(source, target, ctx: Context, candidates: Sequence[Method]) -> tuple[str, str]:
    """(method, reason) for this light pair; cached per pair, space, coefficients, tolerance and candidates."""
    tolerance = float(ctx.options.get("tolerance", DEFAULT_TOLERANCE))
    if is_map(source) or is_map(target):
        name, why = _map_rule(source, target, ctx)
        if name == "classical":
            try:
                guard.check_divisor(source, "classical", ctx.threshold)
            except ValueError:
                return "bilinear", f"{why}, but classical cannot divide by the old map (a channel near zero): bilinear"
        return name, why
    spectral_mode = source.sd is not None and target.sd is not None
    pool = candidates if spectral_mode else [m for m in candidates if m.name in RGB_CANDIDATES]
    if ctx.options.get("matrix_only"):
        pool = [m for m in pool if m.name not in PER_PIXEL]
    k = ctx.coefficients
    lights = (
        (spectral.spd_key(source, ctx.space, ctx.cmfs), spectral.spd_key(target, ctx.space, ctx.cmfs))
        if spectral_mode
        else (source.rgb.tobytes(), target.rgb.tobytes(), ctx.space.rgb_to_xyz.tobytes(), ctx.cmfs)
    )
    key = (lights, None if k is None else k.K.tobytes(), ctx.threshold, tolerance, tuple(m.name for m in pool))

    def decision() -> tuple[str, str]:
        kept, dropped = bounded(source, target, ctx, pool)
        name, why = _ranked(kept)
        return name, why + dropped

    def _ranked(pool) -> tuple[str, str]:
        if len(pool) == 1:
            return pool[0].name, "the only candidate left"
        if spectral_mode:
            name, why = choose(expected_errors(source, target, ctx, pool), tolerance)
            return name, f"{why}, over the 238 measured training reflectances (fits cross-validated)"
        near, neighbours = neighbour_errors(source, target, ctx, pool)
        for name, err in near.items():  # cheapest first: lights this close to each other need no more
            if err <= tolerance:
                return name, (
                    f"no SPD for both lights; expected mean ΔE00 {err:.2f} <= tolerance {tolerance:g} between the "
                    f"nearest training lights ({neighbours}: {_table(near)})"
                )
        name, why = choose(bank_errors(ctx, pool), 0.0, margin=0.0)  # the matrices cost the same: the best
        return name, (
            f"no SPD for both lights; none within tolerance {tolerance:g} between the nearest training lights "
            f"({neighbours}: {_table(near)}); over {BANK_PAIRS} pairs of training lights, {why}"
        )

    return DECISIONS.get(key, decision)


def make_method(methods: Iterable[Method]) -> Method:
    """The ``auto`` method, choosing among the :data:`CANDIDATES` taken from ``methods`` (by name)."""
    by_name = {m.name: m for m in methods}
    missing = [n for n in CANDIDATES if n not in by_name]
    if missing:
        raise ValueError(f"auto needs the candidate methods {', '.join(missing)}")
    candidates = tuple(by_name[n] for n in CANDIDATES)
    by_name = {m.name: m for m in candidates}

    def plan_auto(source, target, ctx: Context) -> Plan:
        name, why = decide(source, target, ctx, candidates)
        plan = by_name[name].plan(source, target, ctx)
        return Plan(
            f"auto chose {name}: {why}; {plan.description}",
            matrix=plan.matrix,
            per_pixel=plan.per_pixel,
            warnings=plan.warnings,
        )

    return Method(
        "auto",
        "RGB",
        "the cheapest method whose expected ΔE00 on training data is near the best for these lights "
        "(SPDs used when known)",
        plan_auto,
    )


__all__ = ["CANDIDATES", "RGB_CANDIDATES", "choose", "decide", "expected_errors", "fmt", "make_method"]
