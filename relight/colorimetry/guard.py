"""The one light check every entry point uses, and the conditioning tests the methods share.

:func:`relight.engine.plan_relight` (so :func:`relight.relight`, the command line, the batch runner, the OCIO
export and the service) calls :func:`check_lights` on the resolved lights before any method plans, and
:func:`check_plan` on what the method planned; :meth:`relight.request.RelightRequest.checked` calls
:func:`check_lights` too, so a front refuses a bad light before it reads a file. Every refusal is a
one-line :class:`relight.errors.UnstableRelight` naming the light, the method and what to do; every
warning is one line in ``plan.warnings``. The policy (docs/stability.md):

- **every light** (whatever form it was given in: r,g,b, name, CCT, SPD, map): finite; a luminance Y in
  :data:`LUMINANCE_RANGE` and components within its upper bound (names, CCTs and spectra have Y = 1); an
  SPD must have energy the observer sees (:func:`visible_share` at least :data:`MIN_VISIBLE_SHARE`); a
  chromaticity outside the spectral locus (only an r,g,b light can have one) is a warning, and is refused
  by the methods that model real lights (the CATs);
- **a light to itself** is the identity, exactly, for every method (:func:`same_light`; the engine
  short-circuits it);
- **each method's conditioning**: classical's channel division (:func:`check_divisor`, any form of light),
  a CAT's cone responses (:func:`check_cone_gains`), and the condition numbers of the spectral fits
  (:func:`regularised_normal`, :data:`FIT_CONDITION_LIMIT`; Mallett's basis: :data:`BASIS_CONDITION_LIMIT`);
- **the plan**: its grey gain (:func:`grey_gain`: how much a neutral pixel is amplified beyond the lights'
  own scale) above :data:`GAIN_LIMIT` is a warning, above :data:`REFUSED_GAIN` a refusal.

This module imports numpy, :mod:`relight.errors` and :mod:`relight.maths.coefficients` (the observer's name), and
colour-science only for spectra (the default observer's spectral locus is shipped): the methods use it, so
it must not import them.
"""

from __future__ import annotations

import functools
import json
from pathlib import Path

import numpy as np

from relight.errors import UnstableRelight, UsageError

#: The luminance Y a light may have (in its working space, where D65 and every named or spectral light
#: have Y = 1), and the largest magnitude of each of its components. A relight scales the pixels by
#: Y_to / Y_from: beyond this, lights such as 1e-30,1e-30,1e-30 or 1e308,1e308,1e308 give Inf or NaN
#: pixels (and CLFs), not a relight. Bounds are inclusive, to :data:`RANGE_SLACK` relative (a grey of
#: 1e-6 has a luminance of 1e-6 to the rounding of the space's matrix).
LUMINANCE_RANGE = (1e-6, 1e6)
RANGE_SLACK = 1e-9
#: An SPD's response under the observer (x̄ + ȳ + z̄), as a share of the response the same power would have
#: at the observer's most sensitive wavelength, below which the light is refused: a 780 nm line (2.6e-5),
#: 820 nm (1.6e-6) and 360 nm (3.4e-4) are refused; 380 nm (3.6e-3), 700 nm (7.2e-3) and 1000 K (0.026)
#: are lights.
MIN_VISIBLE_SHARE = 1e-3
#: How far outside the spectral locus (in CIE xy) a chromaticity still counts as on it (a laser primary).
LOCUS_SLACK = 1e-4
#: A plan's grey gain (:func:`grey_gain`) above which the plan carries a warning, and above which it is
#: refused: no relight amplifies a neutral pixel ten thousand times beyond the lights' luminance ratio.
GAIN_LIMIT = 100.0
REFUSED_GAIN = 1e4
#: How far (relative to its largest channel) a plan may take the old light's white from the new light's
#: without a warning: every method maps it exactly but Smits' spectra (1.9e-4 for D65 -> A) and the
#: regularised quotients (which warn already).
WHITE_TOLERANCE = 1e-3
#: A chromatic adaptation's largest cone gain (new over old cone response, beyond the luminance ratio)
#: above which it is refused: the old light's response in that cone is tiny.
CONE_GAIN_LIMIT = GAIN_LIMIT
#: The condition number of a fit's normal equations above which they are Tikhonov-regularised down to it
#: (the training lights reach 2.3e4 for spectral-fit, 3.2e5 for the root-polynomial), and of Mallett's
#: basis matrix above which spectral:mallett2019 is refused (ordinary lights: under 20; 1000 K: 1e3).
FIT_CONDITION_LIMIT = 1e6
ROOTPOLY_CONDITION_LIMIT = 1e8
BASIS_CONDITION_LIMIT = 1e4
#: What to try instead, said by a refusal.
BOUNDED = "bilinear (which regularises its quotient) or auto (which keeps a bounded method)"


def label(light) -> str:
    """How a message names a light: its name (an r,g,b light is named by its numbers)."""
    return repr(getattr(light, "name", None) or light)


def luminance(rgb, space) -> float:
    with np.errstate(all="ignore"):
        return float(np.asarray(space.rgb_to_xyz, float)[1] @ np.asarray(rgb, float))


# --- one light -----------------------------------------------------------------------------------


def check_triple(rgb, space, what: str, shown) -> None:
    """:class:`UnstableRelight` unless ``rgb`` is finite, within ±LUMINANCE_RANGE[1], of luminance in range."""
    low, high = LUMINANCE_RANGE
    rgb = np.asarray(rgb, dtype=np.float64)
    y = luminance(rgb, space)
    finite = bool(np.all(np.isfinite(rgb)))
    if finite and np.abs(rgb).max() <= high and low * (1 - RANGE_SLACK) <= y <= high * (1 + RANGE_SLACK):
        return
    found = "is not finite" if not finite else f"has luminance {y:.6g} in {space.name}"
    if finite and low * (1 - RANGE_SLACK) <= y <= high * (1 + RANGE_SLACK):
        found = f"has a component beyond ±{high:g}"
    raise UnstableRelight(
        f"{what}: light {shown} {found}; a light needs a luminance from {low:g} to {high:g} (D65 and named "
        f"lights have 1) and components within ±{high:g}"
    )


@functools.lru_cache(maxsize=4)
def _observer(cmfs: str) -> tuple[np.ndarray, np.ndarray]:
    """(wavelengths (n,), x̄ȳz̄ (n, 3)) of an observer (colour-science's name)."""
    import colour

    from relight.maths.coefficients import resolve_cmfs

    obs = colour.MSDS_CMFS[resolve_cmfs(cmfs)]
    return np.array(obs.wavelengths, float), np.array(obs.values, float)


def visible_share(sd, cmfs: str) -> float:
    """The observer's response to an SPD, as a share of its response to the same power at its most
    sensitive wavelength: ∫ L (x̄ + ȳ + z̄) / (max(x̄ + ȳ + z̄) ∫ L), on the observer's 1 nm grid and the
    SPD's own range, the SPD interpolated linearly and held constant beyond its ends (as
    :mod:`relight.colorimetry.illuminants` resolves it)."""
    wl, cmf = _observer(cmfs)
    own = np.asarray(sd.wavelengths, float)
    values = np.asarray(sd.values, float)
    grid = np.arange(min(own[0], wl[0]), max(own[-1], wl[-1]) + 0.5, 1.0)
    power = np.interp(grid, own, values)
    response = np.interp(wl, own, values) @ cmf.sum(axis=1)
    total = power.sum()
    return float(response / (cmf.sum(axis=1).max() * total)) if total > 0 else 0.0


#: The spectral locus of the default observer in xy, shipped (:func:`write_locus`) so that checking an
#: r,g,b light imports no colour-science; other observers' loci are computed.
LOCUS_FILE = Path(__file__).resolve().parents[1] / "data" / "spectral_locus.json"


def computed_locus(cmfs: str) -> np.ndarray:
    """The spectral locus in xy from colour-science's observer, 1 nm apart, closed by the line of purples
    (the polygon's last edge)."""
    _, xyz = _observer(cmfs)
    xyz = xyz[xyz.sum(axis=1) > 1e-9]
    return xyz[:, :2] / xyz.sum(axis=1, keepdims=True)


def write_locus(path: Path = LOCUS_FILE, cmfs: str = "CIE 1931 2 Degree Standard Observer") -> None:
    """Write the shipped locus: ``python -c "from relight.colorimetry import guard; guard.write_locus()"``."""
    points = [[round(float(x), 9), round(float(y), 9)] for x, y in computed_locus(cmfs)]
    path.write_text(json.dumps({cmfs: points}, separators=(",", ":")) + "\n", encoding="utf-8")


@functools.lru_cache(maxsize=4)
def _locus(cmfs: str) -> np.ndarray:
    from relight.maths.coefficients import resolve_cmfs

    name = resolve_cmfs(cmfs)
    shipped = json.loads(LOCUS_FILE.read_text(encoding="utf-8")) if LOCUS_FILE.is_file() else {}
    return np.array(shipped[name], float) if name in shipped else computed_locus(name)


def _distance_outside(point: np.ndarray, polygon: np.ndarray) -> float:
    """0 inside the closed polygon (even-odd rule), else the distance to its nearest edge."""
    x, y = point
    x1, y1 = polygon[:, 0], polygon[:, 1]
    x2, y2 = np.roll(x1, -1), np.roll(y1, -1)
    with np.errstate(divide="ignore", invalid="ignore"):
        crossings = ((y1 > y) != (y2 > y)) & (x < (x2 - x1) * (y - y1) / (y2 - y1) + x1)
    if crossings.sum() % 2 == 1:
        return 0.0
    dx, dy = x2 - x1, y2 - y1
    length2 = np.maximum(dx * dx + dy * dy, 1e-30)
    u = np.clip(((x - x1) * dx + (y - y1) * dy) / length2, 0, 1)
    return float(np.hypot(x1 + u * dx - x, y1 + u * dy - y).min())


def chromaticity(rgb, space) -> np.ndarray | None:
    """CIE xy of a working-space colour, or None when X + Y + Z is not positive."""
    xyz = np.asarray(space.rgb_to_xyz, float) @ np.asarray(rgb, float)
    total = xyz.sum()
    return xyz[:2] / total if total > 0 else None


def outside_locus(rgb, space, cmfs: str) -> np.ndarray | None:
    """The xy of a light whose chromaticity lies outside the spectral locus (no real light has it), else None."""
    xy = chromaticity(rgb, space)
    if xy is None:
        return np.array([np.nan, np.nan])
    return xy if _distance_outside(xy, _locus(cmfs)) > LOCUS_SLACK else None


def check_light(light, space, cmfs: str, what: str) -> tuple[str, ...]:
    """Warnings for a resolved light, or an :class:`UnstableRelight` when it is no light (see the module)."""
    shown = label(light)
    if getattr(light, "map", None) is not None:
        return ()  # finite and not black: checked when the map was read; per-pixel methods regularise
    check_triple(light.rgb, space, what, shown)
    sd = getattr(light, "sd", None)
    if sd is not None:
        share = visible_share(sd, cmfs)
        if share < MIN_VISIBLE_SHARE:
            raise UnstableRelight(
                f"{what}: light {shown} has almost no energy the observer sees (a response {share:.2g} of the "
                f"same power at the most visible wavelength; a light needs {MIN_VISIBLE_SHARE:g}): give a light "
                "with power between 380 and 780 nm"
            )
        return ()
    xy = outside_locus(light.rgb, space, cmfs)
    if xy is not None:
        return (
            f"{what}: light {shown} lies outside the spectral locus (xy {xy[0]:.4f}, {xy[1]:.4f} in {space.name}): "
            "no real light has this colour; the relight is algebraic (the CATs refuse it)",
        )
    return ()


def same_light(source, target) -> bool:
    """Whether two resolved lights are the same light: the same r,g,b, map and SPD (then the relight is
    the identity, exactly, whatever the method)."""
    if not np.array_equal(source.rgb, target.rgb):
        return False
    maps = getattr(source, "map", None), getattr(target, "map", None)
    if (maps[0] is None) != (maps[1] is None) or (maps[0] is not None and not np.array_equal(*maps)):
        return False
    sds = getattr(source, "sd", None), getattr(target, "sd", None)
    if sds[0] is None or sds[1] is None:
        return sds[0] is None and sds[1] is None
    return sds[0] is sds[1] or (
        np.array_equal(np.asarray(sds[0].wavelengths), np.asarray(sds[1].wavelengths))
        and np.array_equal(np.asarray(sds[0].values), np.asarray(sds[1].values))
    )


def check_lights(
    source, target, space, *, cmfs: str = "CIE 1931 2 Degree Standard Observer", method_check=None
) -> tuple[str, ...]:
    """Warnings for a pair of resolved lights, or an :class:`UnstableRelight`: each light checked
    (:func:`check_light`), then, unless they are the same light, ``method_check(source, target)`` (the
    method's own cheap test, e.g. classical's divisor or a CAT's cones; it returns warnings or raises)."""
    notes = check_light(source, space, cmfs, "from") + check_light(target, space, cmfs, "to")
    if method_check is not None and not same_light(source, target):
        notes += tuple(method_check(source, target) or ())
    return notes


def check_controls(alpha=None, blend=None) -> None:
    """:class:`UsageError` for a bilinear control outside [0, 1]: alpha (the energy each channel transfers,
    section 6) and blend (0 classical, 1 the native coefficients) would extrapolate the coefficients."""
    if blend is not None:
        b = float(blend)
        if not (np.isfinite(b) and 0.0 <= b <= 1.0):
            raise UsageError(
                f"blend must be within [0, 1] (0: classical, 1: the native coefficients), got {blend!r}: "
                "outside it the coefficients are extrapolated"
            )
    if alpha is not None:
        a = np.asarray(alpha, dtype=np.float64).reshape(-1)
        if a.size != 3 or not (np.all(np.isfinite(a)) and np.all((a >= 0) & (a <= 1))):
            shown = ",".join(f"{v:g}" for v in a)
            raise UsageError(
                f"alpha must be three numbers within [0, 1] (the energy each channel transfers, section 6), got "
                f"{shown}: outside it the coefficients are extrapolated"
            )


# --- per method ----------------------------------------------------------------------------------


def check_divisor(light, method: str, threshold: float) -> None:
    """A division channel by channel (classical) held to ⊘'s conditioning policy, whatever form the light
    came in: below ``threshold`` it would blow a channel up, and it has no regularised form. A map is
    tested pixel by pixel."""
    rgb = np.asarray(light.map if getattr(light, "map", None) is not None else light.rgb, dtype=np.float64)
    rgb = rgb.reshape(-1, 3)
    with np.errstate(all="ignore"):  # 3√3 |rgb| / ||rgb||³: ⊘'s conditioning of a diagonal divisor
        score = np.sqrt(27.0) * np.abs(rgb.prod(axis=1)) / (rgb * rgb).sum(axis=1) ** 1.5
    score = np.where(np.isfinite(score), score, 0.0)
    bad = int((score < threshold).sum())
    if not bad:
        return
    if rgb.shape[0] == 1:
        found = f"whose conditioning {float(score[0]):.2g} is below {threshold:g}"
    else:
        found = f"with {bad} of {rgb.shape[0]} pixels conditioned below {threshold:g} (the worst {score.min():.2g})"
    raise UnstableRelight(
        f"from: {method} divides channel by channel by the light {label(light)}, {found}: a channel would blow "
        f"up; use {BOUNDED}"
    )


def check_cone_gains(method: str, responses_s, responses_t, y_s: float, y_t: float, source, target,
                     *, signed: bool = False) -> None:  # fmt: skip
    """A von Kries adaptation's cone (or sensor) responses: refused when one is not positive in either light
    (``signed``: when one changes sign between them, for learned sensors that may be negative), or when a gain
    ``|ρ_t / ρ_s| · (Y_s / Y_t)`` exceeds :data:`CONE_GAIN_LIMIT` (a tiny old response)."""
    rs, rt = np.asarray(responses_s, float), np.asarray(responses_t, float)
    pair = f"from {label(source)} to {label(target)}"
    fit = rs * rt > 0 if signed else (rs > 0) & (rt > 0)
    if not (np.all(np.isfinite(rs)) and np.all(np.isfinite(rt)) and np.all(fit)):
        what = "changes sign between the lights" if signed else "is not positive"
        raise UnstableRelight(
            f"{method} cannot adapt {pair}: a cone response {what} (old {_short(rs)}, new {_short(rt)}); "
            f"a light far from white or outside the spectral locus: use {BOUNDED}"
        )
    gains = np.abs(rt / rs) * (y_s / y_t)
    if gains.max() > CONE_GAIN_LIMIT:
        raise UnstableRelight(
            f"{method} cannot adapt {pair}: the old light's response in a cone is tiny (old {_short(rs)}): a "
            f"cone gain of {gains.max():.3g} beyond the luminance ratio, over the limit {CONE_GAIN_LIMIT:g}; "
            f"use {BOUNDED}"
        )


def check_in_locus(method: str, source, target, space, cmfs: str) -> None:
    """Methods that model real lights (chromatic adaptations) refuse a light outside the spectral locus."""
    for what, light in (("from", source), ("to", target)):
        if getattr(light, "sd", None) is None and outside_locus(light.rgb, space, cmfs) is not None:
            raise UnstableRelight(
                f"{what}: {method} adapts between real lights, and {label(light)} lies outside the spectral locus "
                f"in {space.name}; use bilinear or classical (algebraic), or a light inside the locus"
            )


def check_basis(method: str, matrix, source) -> None:
    """A basis matrix (Mallett's A_S) refused above :data:`BASIS_CONDITION_LIMIT`."""
    cond = float(np.linalg.cond(matrix)) if np.all(np.isfinite(matrix)) else float("inf")
    if not cond <= BASIS_CONDITION_LIMIT:
        raise UnstableRelight(
            f"{method}: under the old light {label(source)} the basis spectra are nearly indistinguishable (its "
            f"matrix's condition number {cond:.2g} > {BASIS_CONDITION_LIMIT:g}, a narrow-band light): "
            f"use spectral-fit or {BOUNDED}"
        )


def regularised_normal(normal: np.ndarray, limit: float = FIT_CONDITION_LIMIT) -> tuple[np.ndarray, float]:
    """(normal matrix, its condition number before): a symmetric positive semi-definite ``normal`` with
    ``μ² I`` added when its condition number exceeds ``limit``, μ² = λ_max / limit (Tikhonov: the
    regularised system's condition number is then at most about ``limit``)."""
    eig = np.linalg.eigvalsh(normal)
    top, bottom = float(eig[-1]), float(eig[0])
    if not (np.isfinite(top) and top > 0):
        raise UnstableRelight("the fit's colours are all zero or not finite")
    cond = top / bottom if bottom > 0 else float("inf")
    if cond <= limit:
        return normal, cond
    return normal + (top / limit) * np.eye(len(normal)), cond


def regularised_note(method: str, source, cond: float, limit: float) -> str:
    return (
        f"{method}: the fit under the old light {label(source)} is ill-conditioned (condition number {cond:.2g} "
        f"> {limit:g}: a narrow-band light); it was Tikhonov-regularised"
    )


def _short(v) -> str:
    return "(" + ", ".join(f"{x:.3g}" for x in np.asarray(v, float)) + ")"


# --- the plan ------------------------------------------------------------------------------------


def grey_gain(plan, source, target, space) -> float:
    """How much a plan amplifies a neutral pixel beyond the lights' own scale:
    ``max_c |relight(1, 1, 1)_c| · max_c |old_c| / max_c |new_c|`` (1 for a light to itself, a few
    between ordinary lights; the lights' largest components, not their luminances, set the scale, so that a
    saturated light of low luminance, such as a blue primary, is not taken for a dim one). NaN for light
    maps (a per-pixel plan of maps is regularised pixel by pixel)."""
    if getattr(source, "map", None) is not None or getattr(target, "map", None) is not None:
        return float("nan")
    # float32, as pixels mostly are (a per-pixel kernel then compiles or loads one signature, not two)
    grey = np.ones((1, 3), dtype=np.float32)
    with np.errstate(all="ignore"):
        out = grey @ np.asarray(plan.matrix, float).T if plan.matrix is not None else plan.per_pixel(grey)
        scale = np.abs(np.asarray(source.rgb, float)).max() / np.abs(np.asarray(target.rgb, float)).max()
        gain = float(np.abs(np.asarray(out, float)).max()) * scale
    return gain if np.isfinite(gain) else float("inf")


def white_error(plan, source, target) -> float:
    """How far a plan takes the old light's white from the new light's, relative to its largest channel
    (0 for every method but the regularised ones and Smits' spectra); NaN for light maps."""
    if getattr(source, "map", None) is not None or getattr(target, "map", None) is not None:
        return float("nan")
    s, t = np.asarray(source.rgb, np.float64), np.asarray(target.rgb, np.float64)
    with np.errstate(all="ignore"):
        out = plan.matrix @ s if plan.matrix is not None else np.asarray(plan.per_pixel(s[None]), np.float64)[0]
        err = float(np.abs(out - t).max() / np.abs(t).max())
    return err if np.isfinite(err) else float("inf")


def check_plan(plan, source, target, space, method: str) -> tuple[str, ...]:
    """Warnings for a planned relight, or an :class:`UnstableRelight`: its grey gain (:func:`grey_gain`)
    above :data:`REFUSED_GAIN` is refused, above :data:`GAIN_LIMIT` warned; a white that misses the new
    light's by more than :data:`WHITE_TOLERANCE` (:func:`white_error`) is warned."""
    gain = grey_gain(plan, source, target, space)
    pair = f"from {label(source)} to {label(target)} in {space.name}"
    white = white_error(plan, source, target)
    notes = ()
    if white > WHITE_TOLERANCE:
        notes = (f"{method} {pair} takes the old light's white {white:.2g} (relative) off the new light's",)
    if np.isnan(gain) or gain <= GAIN_LIMIT:
        return notes
    if gain > REFUSED_GAIN:
        raise UnstableRelight(
            f"{method} {pair} amplifies a grey {gain:.3g} times beyond the lights' scale (the limit is "
            f"{REFUSED_GAIN:g}): the old light is too narrow or saturated for it; use {BOUNDED}"
        )
    return (
        f"{method} {pair} amplifies a grey {gain:.3g} times beyond the lights' scale (over "
        f"{GAIN_LIMIT:g}): noise and out-of-gamut colours are amplified alike",
        *notes,
    )


__all__ = [
    "GAIN_LIMIT",
    "LUMINANCE_RANGE",
    "MIN_VISIBLE_SHARE",
    "REFUSED_GAIN",
    "check_controls",
    "check_light",
    "check_lights",
    "check_plan",
    "grey_gain",
    "same_light",
    "visible_share",
]
