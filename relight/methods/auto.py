"""``method="auto"``: the cheapest method whose expected error is below a tolerance for the given lights.

Candidates, cheapest first (:data:`CANDIDATES`): ``classical``, ``bilinear``, ``cat:bradford``,
``spectral:mallett2019``, ``spectral-fit``, ``spectral:smits1999``. Every global method is one 3x3 matrix,
so they differ in the cost of planning (nothing, the coefficients, colour-science, a fit); Smits is a
per-pixel kernel, several times the cost of a matrix. ``spectral-fit:de2000`` is left out: its fit takes
about half a second and it is not consistently better than ``spectral-fit`` on held-out data
(docs/methods.md).

- **Both lights have SPDs** (names, CCTs, spectra): each candidate relights the 48 reflectances of the
  ColorChecker N Ohta and BabelColor Average sets (:data:`DECISION_SETS`) from the old light to the new
  one; the expected error is the mean CIEDE2000 against their spectral colours under the new light. auto
  takes the cheapest candidate at or below ``tolerance`` (``method_options={"tolerance": ...}``, default
  :data:`DEFAULT_TOLERANCE`); when none reaches it, the cheapest within :data:`GAIN` ΔE00 of the best, so a
  costlier method is chosen only when its gain is real. The evaluation (a few ms) is cached per light pair.
  The bench's accuracy sets are disjoint from these 48, so its figures for auto are held out; these 48
  are part of spectral-fit's training set, so spectral-fit's estimate here is slightly optimistic.
- **An RGB-only light or a light map**: no spectral evaluation is possible. Both lights within
  :data:`NEAR_WHITE_UV` (Δu'v') of the working space's white, or of each other: ``classical``; else
  ``bilinear`` (the matrix method that needs RGB only, and works per pixel).

The choice and its reasons are the first words of the plan's description (``relight apply -v``).

The registry (:mod:`relight.methods`) builds the method with :func:`make_method`, handing it the methods
it may choose among; this module never looks methods up by itself.
"""

from __future__ import annotations

import functools
from collections.abc import Iterable, Sequence

import numpy as np

from . import spectral
from .base import LRU, Context, Method, Plan, fmt, is_map

#: The methods auto chooses among, cheapest first (names; :func:`make_method` is given the methods).
CANDIDATES = ("classical", "bilinear", "cat:bradford", "spectral:mallett2019", "spectral-fit", "spectral:smits1999")
#: The default tolerance: mean ΔE00 over the decision set.
DEFAULT_TOLERANCE = 1.0
#: A costlier candidate must lower the expected mean ΔE00 by more than this to be chosen over a cheaper one.
GAIN = 0.5
#: Δu'v' within which a light counts as white (D65, the working space's (1, 1, 1)) or as the other light.
NEAR_WHITE_UV = 0.005
DECISION_SETS = ("ColorChecker N Ohta", "BabelColor Average")

#: (method, reason) per light pair, space, coefficients, tolerance and candidates: bounded, see
#: :class:`~relight.methods.base.LRU`.
DECISIONS = LRU()


@functools.lru_cache(maxsize=4)
def decision_reflectances(cmfs: str):
    """The 48 reflectances (48, n) auto evaluates candidates on, on the observer's grid."""
    import colour

    grid, _ = spectral.observer(cmfs)
    rows = [
        spectral.on_grid(sd.wavelengths, sd.values, grid)[0]
        for s in DECISION_SETS
        for sd in colour.SDS_COLOURCHECKERS[s].values()
    ]
    out = np.stack(rows)
    out.flags.writeable = False
    return out


def _uv(rgb, space) -> np.ndarray:
    xyz = space.rgb_to_xyz @ np.asarray(rgb, float)
    d = xyz[0] + 15 * xyz[1] + 3 * xyz[2]
    return np.array([4 * xyz[0], 9 * xyz[1]]) / d if d > 0 else np.array([np.nan, np.nan])


def _rule(source, target, ctx: Context) -> tuple[str, str]:
    white = _uv((1.0, 1.0, 1.0), ctx.space)
    s, t = _uv(source.rgb, ctx.space), _uv(target.rgb, ctx.space)
    from_white = max(np.linalg.norm(s - white), np.linalg.norm(t - white))
    between = np.linalg.norm(s - t)
    why = "light maps" if (is_map(source) or is_map(target)) else "no SPD for both lights"
    if np.isfinite(from_white) and from_white <= NEAR_WHITE_UV:
        return "classical", f"{why}; both lights within Δu'v' {from_white:.4f} <= {NEAR_WHITE_UV} of white"
    if np.isfinite(between) and between <= NEAR_WHITE_UV:
        return "classical", f"{why}; the lights are within Δu'v' {between:.4f} <= {NEAR_WHITE_UV} of each other"
    return "bilinear", f"{why}; lights away from white (Δu'v' up to {from_white:.3f}): the RGB matrix method"


def expected_errors(source, target, ctx: Context, candidates: Sequence[Method]) -> dict[str, float]:
    """Mean ΔE00 of each candidate over the decision set for this light pair (inf where it cannot plan)."""
    import colour

    refl = decision_reflectances(ctx.cmfs)
    c_s = spectral.colours_under(refl, spectral.light_on_grid(source, ctx.cmfs), ctx.space, ctx.cmfs)
    c_t = spectral.colours_under(refl, spectral.light_on_grid(target, ctx.cmfs), ctx.space, ctx.cmfs)
    lab_t = spectral.lab(c_t, target.rgb, ctx.space)
    eval_ctx = Context(ctx.space, ctx.coefficients, ctx.threshold, ctx.cmfs, {"kernel": "numpy"})
    errors = {}
    for method in candidates:
        name = method.name
        try:
            plan = method.plan(source, target, eval_ctx)
        except ValueError:
            errors[name] = float("inf")
            continue
        pred = c_s @ plan.matrix.T if plan.matrix is not None else plan.per_pixel(c_s.copy())
        with np.errstate(all="ignore"):
            de = colour.delta_E(spectral.lab(pred, target.rgb, ctx.space), lab_t, method="CIE 2000")
        errors[name] = float(np.mean(de)) if np.isfinite(de).all() else float("inf")
    return errors


def choose(errors: dict[str, float], tolerance: float) -> tuple[str, str]:
    """(method, reason) from candidates' expected errors, cheapest first (the order of :data:`CANDIDATES`)."""
    table = ", ".join(f"{n} {e:.2f}" for n, e in errors.items())
    for name, err in errors.items():
        if err <= tolerance:
            return name, f"expected mean ΔE00 {err:.2f} <= tolerance {tolerance:g} ({table})"
    best = min(errors.values())
    for name, err in errors.items():
        if err <= best + GAIN:
            return name, (
                f"no candidate reaches tolerance {tolerance:g}; cheapest within {GAIN} of the best {best:.2f}: "
                f"{err:.2f} ({table})"
            )
    return "bilinear", f"no candidate could plan ({table})"  # pragma: no cover


def decide(source, target, ctx: Context, candidates: Sequence[Method]) -> tuple[str, str]:
    """(method, reason) for this light pair; cached per pair of SPDs, space, coefficients, tolerance and
    candidates (:data:`DECISIONS`)."""
    tolerance = float(ctx.options.get("tolerance", DEFAULT_TOLERANCE))
    if is_map(source) or is_map(target) or source.sd is None or target.sd is None:
        return _rule(source, target, ctx)
    k = ctx.coefficients
    key = (
        spectral.spd_key(source, ctx.space, ctx.cmfs),
        spectral.spd_key(target, ctx.space, ctx.cmfs),
        None if k is None else k.K.tobytes(),
        ctx.threshold,
        tolerance,
        tuple(m.name for m in candidates),
    )

    def decision() -> tuple[str, str]:
        name, why = choose(expected_errors(source, target, ctx, candidates), tolerance)
        return name, f"{why} over {len(decision_reflectances(ctx.cmfs))} ColorChecker reflectances"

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
        "the cheapest method whose expected ΔE00 is below a tolerance for these lights (SPDs used when known)",
        plan_auto,
    )


__all__ = ["CANDIDATES", "choose", "decide", "expected_errors", "fmt", "make_method"]
