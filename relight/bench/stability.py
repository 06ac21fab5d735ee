"""Where each method fails: failure rates per method and condition, and what the engine does in each.

A sample *fails* when its result is non-finite where the truth is finite, blown up (a channel above
:data:`relight.bench.accuracy.BLOWN_UP` times the largest input or light value), or, for the scaling
conditions, off the exactly-scaled result by more than 1e-3 relative; a plan that raises is "refused"
(a clear error, not a failure). Near-monochromatic lights also report the share of grossly wrong
colours (ΔE00 > :data:`GROSS`), which no 3-channel method can avoid there: the light has erased the
information.
"""

from __future__ import annotations

import warnings

import numpy as np

from . import data
from .accuracy import BLOWN_UP, delta_e

GROSS = 20.0
PAIR = ("A", "FL11")  # the global pair of the pixel-value conditions (named: every method can plan it)

ENGINE = {
    "near-monochromatic light": "the one light check (relight/colorimetry/guard.py): a near-singular old light's "
    "divisor is regularised (bilinear: a plan warning), the spectral fits are Tikhonov-regularised, Mallett's basis "
    "and CATs with a non-positive or tiny cone response are refused, a grey gain over 100 is warned, over 1e4 refused",
    "near-singular divisor (light map)": "per pixel: conditioning < 1e-3 -> Tikhonov-regularised quotient (bounded), "
    "mask available; classical refuses a map with a pixel conditioned below 1e-3 (it has no regularised form)",
    "near-singular divisor (global RGB light)": "the constant divisor's matrix is regularised below threshold "
    "and the plan carries the warning",
    "near-black pixels (1e-30)": "linear: exact scaling; denormals kept (no flush-to-zero)",
    "near-black light map (1e-6)": (
        "the conditioning test is scale-free (|det A| against ||A||³): a dim light divides exactly; below "
        "about 1e-12 float32 underflows and the pixel goes to the float64 regularised path (masked)"
    ),
    "negative values (ACEScg)": "matrices apply as is; Smits extends linearly; ⊘ of a negative divisor is exact "
    "unless ill-conditioned",
    "HDR 1e6 pixels": "linear in the pixel: exact scaling in float32",
    "HDR 1e6 light map": (
        "the test uses ||A||³, not its square: float32 holds divisors to about 1e12; beyond, the pixel goes "
        "to the float64 regularised path (masked)"
    ),
    "NaN/Inf pixels": "IEEE semantics: the bad pixel stays non-finite, its neighbours are untouched",
    "NaN/Inf in light map": "refused when the map is resolved: one-line error naming the map (no output)",
}


def _plan(method, s, t, space=data.SPACE, **kw):
    from relight.engine import plan_relight

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return plan_relight(s, t, space=space, method=method, cmfs=data.CMFS, **kw)


def _rate(mask) -> float:
    mask = np.asarray(mask)
    return float(mask.mean()) if mask.size else float("nan")


def _blown(out, scale) -> np.ndarray:
    with np.errstate(all="ignore"):
        return ~np.isfinite(out).all(-1) | (np.abs(out) > BLOWN_UP * scale).any(-1)


def monochromatic(methods, refl, ws) -> list[dict]:
    from relight.colorimetry.illuminants import resolve

    d65 = resolve("D65", ws, cmfs=data.CMFS)
    c_white = data.truth(refl, d65, ws)
    rows = []
    for label, spec in data.narrow_lights().items():
        light = resolve(spec, ws, cmfs=data.CMFS)
        c_l = data.truth(refl, light, ws)
        for m in methods:
            fails, gross, refused, de_all = [], [], 0, []
            for src, dst, c_in, c_true in ((d65, light, c_white, c_l), (light, d65, c_l, c_white)):
                try:
                    p = _plan(m, src, dst)
                except ValueError:
                    refused += 1
                    continue
                out = p.apply(c_in.astype(np.float32)[None])[0].astype(float)
                bad = _blown(out, max(1.0, float(np.abs(c_in).max()), float(np.abs(dst.rgb).max())))
                de = delta_e(out, c_true, dst.rgb, ws)
                fails.append(bad)
                gross.append(~bad & (~np.isfinite(de) | (de > GROSS)))
                de_all.append(de[~bad])
            rows.append(
                dict(
                    condition="near-monochromatic light",
                    case=label,
                    method=m,
                    failure_rate=_rate(np.concatenate(fails)) if fails else float("nan"),
                    gross_rate=_rate(np.concatenate(gross)) if gross else float("nan"),
                    mean_de00=float(np.nanmean(np.concatenate(de_all))) if de_all else float("nan"),
                    refused=refused,
                )
            )
    return rows


def _inside(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Even-odd rule: which points lie inside the closed polygon."""
    x, y = points[:, 0:1], points[:, 1:2]
    x1, y1 = polygon[:, 0], polygon[:, 1]
    x2, y2 = np.roll(x1, -1), np.roll(y1, -1)
    with np.errstate(divide="ignore", invalid="ignore"):
        cross = ((y1 > y) != (y2 > y)) & (x < (x2 - x1) * (y - y1) / (y2 - y1) + x1)
    return cross.sum(1) % 2 == 1


def xy_grid(n: int):
    """(xy (n*n, 2), inside the spectral locus (n*n,)) on [0, 0.8] x [0, 0.9]."""
    import colour

    x, y = np.meshgrid(np.linspace(0.0, 0.8, n), np.linspace(0.0, 0.9, n))
    xy = np.stack([x.ravel(), y.ravel()], -1)
    locus = colour.XYZ_to_xy(colour.MSDS_CMFS[data.CMFS].values)
    inside = _inside(xy, locus)
    return xy, inside


def divisor_rgb(xy: np.ndarray, ws) -> np.ndarray:
    """Working-space RGB of chromaticities at luminance Y = 1."""
    x, y = xy[:, 0], np.maximum(xy[:, 1], 1e-9)
    xyz = np.stack([x / y, np.ones_like(x), (1 - x - y) / y], -1)
    return xyz @ ws.xyz_to_rgb.T


def singular_divisors(refl, ws, n: int) -> list[dict]:
    from relight.maths.operators import conditioning

    xy, inside = xy_grid(n)
    rgb = divisor_rgb(xy[inside], ws)
    in_gamut = (rgb >= 0).all(-1)
    rows = []
    albedo = data.truth(refl, _plan("classical", "D65", "D65").source, ws)[:8]  # a few surfaces
    for method in ("classical", "bilinear", "auto"):
        # per pixel: the old light map holds every in-locus chromaticity, the new one is D65 white
        old = np.ascontiguousarray(rgb[:, None, :].repeat(len(albedo), 1).astype(np.float32))
        pixels = (old * albedo[None].astype(np.float32)).astype(np.float32)
        case = f"{len(rgb)} chromaticities in the locus, Y=1"
        try:
            p = _plan(method, old, np.ones_like(old))
        except ValueError:  # classical refuses a map it would divide a near-zero channel by (the guard)
            rows.append(dict(condition="near-singular divisor (light map)", case=case, method=method, refused=1))
        else:
            with np.errstate(all="ignore"):
                out = p.apply(pixels)
            bad = _blown(out, max(1.0, float(np.abs(pixels).max())))
            rows.append(
                dict(
                    condition="near-singular divisor (light map)",
                    case=case,
                    method=method,
                    failure_rate=_rate(bad),
                    refused=0,
                )
            )
        # global: each chromaticity as an RGB old light
        fails, refused, regularised = [], 0, 0
        for c in rgb[:: max(1, len(rgb) // 400)]:
            try:
                pl = _plan(method, tuple(c), (1.0, 1.0, 1.0))
            except ValueError:
                refused += 1
                continue
            regularised += bool(pl.plan.warnings)
            fails.append(not np.isfinite(pl.matrix).all() or np.abs(pl.matrix).max() > 1e4)
        rows.append(
            dict(
                condition="near-singular divisor (global RGB light)",
                case=f"{len(fails) + refused} chromaticities",
                method=method,
                failure_rate=_rate(fails),
                refused=refused,
                regularised=regularised,
            )
        )
    k = __import__("relight").coefficients(data.SPACE)
    cond = conditioning(rgb, k)
    rows.append(
        dict(
            condition="conditioning",
            case="share of in-locus chromaticities (Y=1) below 1e-3",
            method="bilinear",
            failure_rate=_rate(cond < 1e-3),
            in_gamut_share=_rate(cond[in_gamut] < 1e-3),
        )
    )
    return rows


def scaling(methods, refl, ws) -> list[dict]:
    """Near-black, HDR and NaN/Inf pixels through global plans; light maps for classical and bilinear."""
    from relight.colorimetry.illuminants import resolve
    from relight.colorimetry.spaces import working_space

    src = resolve(PAIR[0], ws, cmfs=data.CMFS)
    c = data.truth(refl, src, ws).astype(np.float32)
    rng = np.random.default_rng(7)
    aces = working_space("ACEScg")
    neg = rng.uniform(-0.3, 1.0, (500, 3)).astype(np.float32)
    rows = []
    for m in methods:
        try:
            p = _plan(m, *PAIR)
        except ValueError:
            continue
        ref = p.apply(c[None].astype(np.float64))[0]

        def scaled(f, p=p, ref=ref):
            out = p.apply((c * np.float32(f))[None])[0].astype(np.float64)
            with np.errstate(all="ignore"):
                return ~np.isfinite(out).all(-1) | (
                    np.abs(out - ref * f) > 1e-3 * np.abs(ref * f).max(-1, keepdims=True)
                ).any(-1)

        rows.append(dict(condition="near-black pixels (1e-30)", case=PAIR, method=m, failure_rate=_rate(scaled(1e-30))))
        rows.append(dict(condition="HDR 1e6 pixels", case=PAIR, method=m, failure_rate=_rate(scaled(1e6))))
        img = np.tile(c, (4, 1)).copy()
        bad = rng.random(len(img)) < 0.05
        img[bad, rng.integers(0, 3, bad.sum())] = rng.choice([np.nan, np.inf, -np.inf], bad.sum())
        with np.errstate(all="ignore"):
            out = p.apply(img[None])[0]
        leak = ~np.isfinite(out[~bad]).all(-1)
        rows.append(
            dict(
                condition="NaN/Inf pixels",
                case="5% of pixels, one channel",
                method=m,
                failure_rate=_rate(leak),
                bad_pixels_nonfinite=_rate(~np.isfinite(out[bad]).all(-1)),
            )
        )
        try:
            pa = _plan(m, *PAIR, space="ACEScg")
        except ValueError:
            continue
        with np.errstate(all="ignore"):
            out = pa.apply(neg[None])[0]
        rows.append(
            dict(
                condition="negative values (ACEScg)",
                case="500 pixels in [-0.3, 1]",
                method=m,
                failure_rate=_rate(_blown(out, 1.0)),
            )
        )
    del aces
    # light maps (per-pixel path)
    lights = np.ascontiguousarray(np.tile(c, (4, 1))[None] + np.float32(0.05))
    pix = (np.tile(c, (4, 1))[None] * np.float32(0.8)).astype(np.float32)
    for m in ("classical", "bilinear", "auto"):
        for case, f in (("near-black light map (1e-6)", 1e-6), ("HDR 1e6 light map", 1e6)):
            p1 = _plan(m, lights, np.ones_like(lights))
            pf = _plan(m, (lights * np.float32(f)).astype(np.float32), np.ones_like(lights))
            with np.errstate(all="ignore"):
                o1, of = p1.apply(pix)[0].astype(float), pf.apply(pix * np.float32(f))[0].astype(float)
            fail = ~np.isfinite(of).all(-1) | (
                np.abs(of - o1) > 1e-3 * (np.abs(o1).max(-1, keepdims=True) + 1e-12)
            ).any(-1)
            rows.append(
                dict(condition=case, case="light map scaled, pixels scaled alike", method=m, failure_rate=_rate(fail))
            )
        nan_map = lights.copy()
        nan_map[0, ::20, 1] = np.nan
        try:
            _plan(m, nan_map, np.ones_like(lights))
        except ValueError:  # the engine refuses a light map holding NaN/Inf, with one line
            rows.append(
                dict(
                    condition="NaN/Inf in light map",
                    case="NaN in 5% of map pixels",
                    method=m,
                    failure_rate=0.0,
                    refused=1,
                )
            )
    return rows


def run(quick: bool = False, log=print) -> dict:
    import relight
    from relight.colorimetry.spaces import working_space

    ws = working_space(data.SPACE)
    refl = data.evaluation_reflectances(quick)
    from .accuracy import SLOW

    # quick: no slow fits; the chart fits are fitted on the plate's chart, which these conditions do not have
    methods = [m.name for m in relight.list_methods() if not (quick and m.name in SLOW) and m.needs != "chart"]
    rows = (
        monochromatic(methods, refl, ws)
        + singular_divisors(refl, ws, 40 if quick else 120)
        + scaling(methods, refl, ws)
    )
    for r in rows:
        r["case"] = str(r["case"])
    log(f"  {len(rows)} stability rows")
    return dict(rows=rows, engine=ENGINE, gross_de00=GROSS)
