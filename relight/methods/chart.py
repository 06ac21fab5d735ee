"""``chart-fit`` and ``chart-fit:rootpoly``: a relight fitted per plate on the colour chart the plate shows.

A ColorChecker Classic (24 patches) measured in the plate (:func:`relight.light.measure` with
``how="chart"``) says how the old light renders 24 known surfaces. The fit maps those measured patches onto
the same surfaces' colours under the *new* light, the chart's reference:

- **the reference under the new light** is computed from colour-science's ColorChecker reflectance spectra
  (``colour.SDS_COLOURCHECKERS``; :data:`DEFAULT_REFERENCE` unless the chart names another) times the new
  light's SPD, through the observer into the working space (:func:`relight.methods.spectral.colours_under`),
  whenever the new light has an SPD (a name, a CCT, a spectrum). When it has none (an r,g,b triple) the
  reflectances are integrated under D65, the working spaces' white, and adapted to the new light's white
  with CAT16 (colour-science's von Kries matrix); a chromaticity-only dataset (``colour.CCS_COLOURCHECKERS``,
  such as "ColorChecker24 - After November 2014") is always adapted so, from its own illuminant (D50).
  The plan's description says which.
- **exposure**: the plate's chart is at an unknown exposure k, taken from the neutral row (patches 19-24,
  white to black, spectrally nearly flat, so their luminance hardly depends on the light):
  k = Y(Σ measured neutrals) / Y(Σ reference neutrals). The fit maps measured/k onto the reference, and the
  fitted map is homogeneous of degree 1, so on the plate it maps the chart onto k x its reference: the relit
  plate keeps its exposure, as every other method's relight between two lights of Y = 1 does.
- **white preserved**: the neutral row as a whole lands exactly on its reference, M φ(n_m / k) = n_r with
  n the sums of the valid neutral patches (a Lagrange multiplier per channel,
  :func:`relight.methods.rootpoly.fit_weighted`): a grey of the chart stays that grey under the new light.
- ``chart-fit``: a 3x3 matrix, first the closed-form least squares weighted by a linearised ΔE94
  (:func:`relight.methods.rootpoly.de94_jacobians`, CIELAB relative to the new light), then refined to the
  least mean ΔE00 in the white-preserving subspace (scipy's BFGS). One matrix: it exports to OCIO
  exactly. ``chart-fit:rootpoly``: the degree-2 root-polynomial of Finlayson, Mackiewicz & Hurlbert (2015),
  3x6, the ΔE94-weighted closed form (white preserved), per pixel; exposure commutes with it too.

The anchor is colour-science's ``matrix_colour_correction`` on the same patches (Cheung 2004: the
unconstrained least-squares 3x3; Finlayson 2015: the root-polynomial): ``tests/test_chart_fit.py`` checks
that chart-fit's ΔE00 on the chart is no worse than its 3x3's; docs/methods.md gives the numbers.

Patches that are NaN (rejected by the detection: clipped, noisy) are left out. The method receives the
patches as the request's ``chart`` (:class:`Chart`, in the working space, Context.chart) and refuses without
one. :func:`synthetic_chart` renders a chart's patches from spectra, for tests and the benchmark.
colour-science and scipy are imported when a plan is made (``import relight`` stays light).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from ..errors import UsageError
from .base import Context, Method, Plan, fmt, global_only
from .rootpoly import apply_terms, de94_jacobians, fit_weighted, terms
from .spectral import colours_under, lab, light_on_grid, observer, on_grid

#: Patches of a ColorChecker Classic, in colour-science's order (row by row from dark skin), and its
#: neutral row (white 9.5 to black 2).
PATCHES = 24
NEUTRAL = tuple(range(18, 24))
#: The reference a chart is compared with when it names none: BabelColor's average of 30 measured charts.
DEFAULT_REFERENCE = "BabelColor Average"
#: The adaptation used when the new light has no SPD (colour-science's von Kries transform name).
ADAPTATION = "CAT16"
#: Fewest valid patches a fit accepts (the 3x3 has 6 free parameters once white is fixed, the 3x6 has 15).
MIN_PATCHES = {"3x3": 6, "rootpoly": 12}
#: Angle (degrees, RGB) between the old light given and the chart's neutral row beyond which a plan warns.
SOURCE_WARN_DEG = 2.0
NEEDS_CHART = "needs a chart: pass --from chart"  # the service says "pass from=chart" (http_wording)


@dataclass(frozen=True)
class Chart:
    """A chart measured in the plate: 24 (r, g, b) patches in the working space under the old light (NaN: a
    patch the detection rejected), in colour-science's order, and the name of the colour-science dataset
    they are compared with. Frozen, hashable and picklable: it travels in a :class:`RelightRequest`."""

    patches: tuple
    reference: str = DEFAULT_REFERENCE

    def __post_init__(self):
        try:
            values = np.array(self.patches, dtype=np.float64)
        except (TypeError, ValueError):
            raise UsageError("a chart's patches must be 24 r,g,b triples of numbers") from None
        if values.shape != (PATCHES, 3):
            raise UsageError(f"a chart has {PATCHES} patches of 3 values, got an array of shape {values.shape}")
        if np.isinf(values).any():
            raise UsageError("a chart's patches must be finite (NaN marks a rejected patch)")
        object.__setattr__(self, "patches", tuple(tuple(float(v) for v in row) for row in values))
        object.__setattr__(self, "reference", str(self.reference))

    @classmethod
    def of(cls, reading) -> Chart:
        """The chart of a :class:`relight.light.ChartReading` (or a LightReading holding one)."""
        chart = getattr(reading, "chart", reading)
        if chart is None or getattr(chart, "patches", None) is None:
            raise UsageError(f"{getattr(reading, 'source', 'this reading')} found no chart: use --from chart")
        return cls(np.asarray(chart.patches), getattr(chart, "reference_name", None) or DEFAULT_REFERENCE)

    def array(self) -> np.ndarray:
        return np.array(self.patches, dtype=np.float64)


# --- the reference ----------------------------------------------------------------------------------


@functools.lru_cache(maxsize=8)
def reflectances(name: str, cmfs: str) -> np.ndarray | None:
    """The 24 reflectances (24, n) of the colour-science dataset ``name`` on the observer's grid, or None
    when ``name`` is a chromaticity-only dataset; a :class:`UsageError` for an unknown name."""
    import colour

    if name in colour.SDS_COLOURCHECKERS and len(colour.SDS_COLOURCHECKERS[name]) == PATCHES:
        grid, _ = observer(cmfs)
        rows = [on_grid(sd.wavelengths, sd.values, grid)[0] for sd in colour.SDS_COLOURCHECKERS[name].values()]
        out = np.stack(rows)
        out.flags.writeable = False
        return out
    if name in colour.CCS_COLOURCHECKERS and len(colour.CCS_COLOURCHECKERS[name].data) == PATCHES:
        return None
    known = [n for n, d in colour.SDS_COLOURCHECKERS.items() if len(d) == PATCHES and not n.islower()]
    known += [n for n, d in colour.CCS_COLOURCHECKERS.items() if len(d.data) == PATCHES and not n.islower()]
    listed = ", ".join(dict.fromkeys(known))
    raise UsageError(f"unknown chart reference {name!r}; colour-science's 24-patch charts: {listed}")


def _adapted(xyz: np.ndarray, white_xyz: np.ndarray, target_rgb: np.ndarray, space) -> np.ndarray:
    import colour

    target_xyz = space.rgb_to_xyz @ target_rgb
    cat = colour.adaptation.matrix_chromatic_adaptation_VonKries(white_xyz, target_xyz, transform=ADAPTATION)
    return xyz @ (space.xyz_to_rgb @ cat).T


def reference_colours(name: str, target, space, cmfs: str) -> tuple[np.ndarray, str]:
    """(24, 3) the chart's reference colours under the light ``target`` (an Illuminant) in the working
    space, and how they were made (for the plan's description)."""
    import colour

    refl = reflectances(name, cmfs)
    if refl is not None and getattr(target, "sd", None) is not None:
        return colours_under(refl, light_on_grid(target, cmfs), space, cmfs), f"{name} spectra under the new SPD"
    if refl is not None:
        d65 = colour.SDS_ILLUMINANTS["D65"]
        under_d65 = colours_under(refl, on_grid(d65.wavelengths, d65.values, observer(cmfs)[0])[0], space, cmfs)
        xyz, white = under_d65 @ space.rgb_to_xyz.T, space.rgb_to_xyz @ np.ones(3)
        how = f"{name} spectra under D65, adapted ({ADAPTATION}) to the new light's white: it has no SPD"
    else:
        data = colour.CCS_COLOURCHECKERS[name]
        xyz = colour.xyY_to_XYZ(np.array(list(data.data.values()), float))
        white = colour.xy_to_XYZ(np.asarray(data.illuminant, float))
        how = f"{name} chromaticities adapted ({ADAPTATION}) from their illuminant to the new light's white"
    return _adapted(xyz, white, np.asarray(target.rgb, float), space), how


def synthetic_chart(
    light, space, cmfs: str, *, surfaces: str = "ColorChecker N Ohta", exposure: float = 1.0, noise: float = 0.0,
    seed: int = 0,
) -> np.ndarray:  # fmt: skip
    """(24, 3) the patches a plate lit by ``light`` (an Illuminant with an SPD) shows of a chart made of the
    colour-science reflectances ``surfaces``: ``exposure`` x their colours, each value with a relative
    Gaussian noise of ``noise`` (drawn from ``seed``). The one chart synthesis of tests and the benchmark."""
    refl = reflectances(surfaces, cmfs)
    if refl is None or getattr(light, "sd", None) is None:
        raise UsageError("a synthetic chart needs spectral surfaces and a light with an SPD")
    patches = exposure * colours_under(refl, light_on_grid(light, cmfs), space, cmfs)
    if noise:
        patches = patches * (1 + noise * np.random.default_rng(seed).standard_normal(patches.shape))
    return patches


# --- the fit ----------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class ChartFit:
    """A fitted map from measured patches to the reference: ``matrix`` (3x3, or 3x6 root-polynomial terms)
    applies to the plate's pixels; ``exposure`` k; ``used`` the patches fitted on; ``de00`` per patch
    (NaN where not used), CIELAB relative to the new light."""

    matrix: np.ndarray
    model: str
    exposure: float
    used: np.ndarray
    de00: np.ndarray

    @property
    def mean_de00(self) -> float:
        return float(np.nanmean(self.de00))

    @property
    def max_de00(self) -> float:
        return float(np.nanmax(self.de00))

    def apply(self, rgb: np.ndarray) -> np.ndarray:
        rgb = np.asarray(rgb, float)
        return rgb @ self.matrix.T if self.model == "3x3" else terms(rgb) @ self.matrix.T


def chart_de00(predicted: np.ndarray, reference: np.ndarray, white_rgb, space) -> np.ndarray:
    """ΔE00 per patch between two (N, 3) sets of working-space colours, CIELAB relative to ``white_rgb``."""
    import colour

    white_rgb = np.asarray(white_rgb, float)
    return np.asarray(colour.delta_E(lab(predicted, white_rgb, space), lab(reference, white_rgb, space), "CIE 2000"))


def _least_mean_de00(x, y, m0, x_white, white_rgb, space) -> np.ndarray:
    """Refine a 3x3 with M x_white fixed to the least mean ΔE00 (the chart's figure of merit, as darktable
    shows it): BFGS over the 6 directions that keep M x_white (a tenth of the time of least squares on
    √ΔE00 here, to the same optimum)."""
    import colour
    from scipy.optimize import minimize

    null = np.linalg.svd(x_white[None, :])[2][1:].T  # (3, 2): directions z with z·x_white = 0
    lab_y = lab(y, white_rgb, space)

    def mean_de00(z):
        m = m0 + z.reshape(3, 2) @ null.T
        return float(np.mean(colour.delta_E(lab(x @ m.T, white_rgb, space), lab_y, method="CIE 2000")))

    z = minimize(mean_de00, np.zeros(6), method="BFGS", options={"eps": 1e-7}).x
    return m0 + z.reshape(3, 2) @ null.T if mean_de00(z) <= mean_de00(np.zeros(6)) else m0


def fit_chart(measured, reference, white_rgb, space, *, model: str = "3x3", refine: bool = True) -> ChartFit:
    """Fit the map from ``measured`` patches (24, 3; NaN rows left out) onto ``reference`` (24, 3) under the
    new light ``white_rgb``, the neutral row preserved exactly; ``model`` "3x3" or "rootpoly"; ``refine``:
    the 3x3's ΔE00 refinement. A :class:`UsageError` when too few patches are usable."""
    measured, reference = np.asarray(measured, float), np.asarray(reference, float)
    white_rgb = np.asarray(white_rgb, float)
    used = np.isfinite(measured).all(-1) & np.isfinite(reference).all(-1)
    neutral = np.zeros(PATCHES, bool)
    neutral[list(NEUTRAL)] = True
    neutral &= used
    luminance = space.rgb_to_xyz[1]
    n_m, n_r = measured[neutral].sum(0), reference[neutral].sum(0)
    if not neutral.any() or not luminance @ n_m > 0:
        raise UsageError("the chart has no usable neutral patch (its bottom row): its white cannot be preserved")
    if used.sum() < MIN_PATCHES[model]:
        raise UsageError(
            f"the chart has {int(used.sum())} usable patches; a {model} chart fit needs at least {MIN_PATCHES[model]}"
        )
    k = float(luminance @ n_m / (luminance @ n_r))
    x, y, x_white = measured[used] / k, reference[used], n_m / k
    phi = (lambda c: c) if model == "3x3" else terms
    try:
        m = fit_weighted(phi(x), y, de94_jacobians(y, white_rgb, space), phi(x_white), n_r)
        if model == "3x3" and refine:
            m = _least_mean_de00(x, y, m, x_white, white_rgb, space)
    except np.linalg.LinAlgError:
        raise UsageError("the chart's patches do not determine a fit (too few distinct colours)") from None
    m.flags.writeable = False
    de = np.full(PATCHES, np.nan)
    de[used] = chart_de00(phi(x) @ m.T, y, white_rgb, space)
    return ChartFit(m, model, k, used, de)


# --- the methods ------------------------------------------------------------------------------------


def _angle(a: np.ndarray, b: np.ndarray) -> float:
    cos = float(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)))
    return float(np.degrees(np.arccos(np.clip(cos, -1, 1))))


def _chart_fit(model: str):
    name = "chart-fit" if model == "3x3" else "chart-fit:rootpoly"

    def plan(source, target, ctx: Context) -> Plan:
        global_only(name, source, target)
        chart = getattr(ctx, "chart", None)
        if chart is None:
            raise UsageError(f"{name} {NEEDS_CHART}")
        if not isinstance(chart, Chart):
            chart = Chart(chart)
        t = np.asarray(target.rgb, float)
        reference, how = reference_colours(chart.reference, target, ctx.space, ctx.cmfs)
        fit = fit_chart(chart.array(), reference, t, ctx.space, model=model)
        warnings = []
        if (rejected := PATCHES - int(fit.used.sum())) > 0:
            missing = ", ".join(str(i + 1) for i in np.flatnonzero(~fit.used))
            warnings.append(f"{name}: {rejected} chart patches left out of the fit (rejected: {missing})")
        neutral = chart.array()[[i for i in NEUTRAL if fit.used[i]]].sum(0)
        if (angle := _angle(np.asarray(source.rgb, float), neutral)) > SOURCE_WARN_DEG:
            warnings.append(
                f"{name}: the old light given, {source.name} {fmt(source.rgb)}, is {angle:.1f}° from the chart's "
                "neutral row; the fit takes the old light from the chart"
            )
        what = (
            "3x3 fitted (ΔE94-weighted least squares, then least mean ΔE00)"
            if model == "3x3"
            else "degree-2 root-polynomial fitted (ΔE94-weighted least squares), per pixel"
        )
        description = (
            f"{name}: {what} on the plate's chart, {int(fit.used.sum())} patches, neutral row preserved; "
            f"reference: {how}; to {target.name}; chart ΔE00 mean {fit.mean_de00:.2f}, max {fit.max_de00:.2f}"
        )
        if model == "3x3":
            return Plan(description, matrix=fit.matrix, warnings=tuple(warnings))
        kernel = ctx.options.get("kernel", "numba")

        def per_pixel(c, m=fit.matrix):
            return apply_terms(c, m, kernel=kernel)

        return Plan(description, per_pixel=per_pixel, warnings=tuple(warnings))

    return plan


CHART_FIT = Method(
    "chart-fit",
    "chart",
    "3x3 fitted per plate on its ColorChecker (measured patches -> reference under the new light), white kept",
    _chart_fit("3x3"),
)
CHART_FIT_ROOTPOLY = Method(
    "chart-fit:rootpoly",
    "chart",
    "degree-2 root-polynomial fitted per plate on its ColorChecker (Finlayson et al. 2015), white kept; per pixel",
    _chart_fit("rootpoly"),
)
METHODS = (CHART_FIT, CHART_FIT_ROOTPOLY)

__all__ = [
    "CHART_FIT",
    "CHART_FIT_ROOTPOLY",
    "Chart",
    "ChartFit",
    "chart_de00",
    "fit_chart",
    "reference_colours",
    "synthetic_chart",
]
