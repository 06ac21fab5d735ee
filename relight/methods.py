"""The registry of relight methods: one signature, one dispatcher.

A method takes the old and new illuminants and a :class:`Context` and returns a :class:`Plan`: a 3x3
matrix in the working space when the relight is linear (every method here, for global lights), or a
per-pixel function when the lights are image maps. Names match regardless of case and punctuation
(``CAT16`` = ``cat:cat16``).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .coefficients import Coefficients, canonical_key


@dataclass(frozen=True)
class Context:
    """What a method may use besides the two lights."""

    space: object  # relight.spaces.WorkingSpace
    coefficients: Coefficients | None = None  # for bilinear; computed for the space when None
    threshold: float = 1e-3  # conditioning below which ⊘ is regularised
    cmfs: str = "CIE 1931 2 Degree Standard Observer"
    options: dict = field(default_factory=dict)


@dataclass(frozen=True, eq=False)
class Plan:
    """How to relight: ``matrix`` (3x3, working space) for global lights, else ``per_pixel(c, s, t)``."""

    description: str
    matrix: np.ndarray | None = None
    per_pixel: Callable | None = None
    warnings: tuple[str, ...] = ()


@dataclass(frozen=True)
class Method:
    name: str
    needs: str  # "RGB" or "SPDs"
    summary: str
    plan: Callable  # (source: Illuminant, target: Illuminant, ctx: Context) -> Plan


def _is_map(light) -> bool:
    return getattr(light, "map", None) is not None


def _rgb_or_map(light):
    return light.map if _is_map(light) else light.rgb


def _global_only(name: str, *lights) -> None:
    if any(_is_map(light) for light in lights):
        raise ValueError(f"method {name} needs global illuminants; per-pixel maps work with classical and bilinear")


# --- classical -------------------------------------------------------------------------------------


def _classical(source, target, ctx: Context) -> Plan:
    s, t = np.asarray(source.rgb, float), np.asarray(target.rgb, float)
    if _is_map(source) or _is_map(target):
        old, new = _rgb_or_map(source), _rgb_or_map(target)

        def per_pixel(c, old=old, new=new):
            with np.errstate(divide="ignore", invalid="ignore"):
                return (c * (np.asarray(new, c.dtype) / np.asarray(old, c.dtype))).astype(c.dtype, copy=False)

        return Plan("classical: c * new / old per channel and pixel", per_pixel=per_pixel)
    if (s == 0).any():
        raise ValueError(f"classical cannot divide by the old illuminant {s.tolist()}: a channel is zero")
    return Plan(f"classical: diag({fmt(t / s)})", matrix=np.diag(t / s))


# --- bilinear (the paper) --------------------------------------------------------------------------


_COMPUTED: dict[tuple, Coefficients] = {}


def coefficients_for(ctx: Context) -> Coefficients:
    """The context's coefficients, else those computed for its working space (cached per matrix)."""
    if ctx.coefficients is not None:
        return ctx.coefficients
    from .coefficients import for_space

    key = (ctx.space.name, ctx.space.rgb_to_xyz.tobytes(), ctx.cmfs)
    if key not in _COMPUTED:
        _COMPUTED[key] = for_space(ctx.space, cmfs=ctx.cmfs)
    return _COMPUTED[key]


def _bilinear(source, target, ctx: Context) -> Plan:
    from . import operators

    k = coefficients_for(ctx)
    if _is_map(source) or _is_map(target):
        old, new = _rgb_or_map(source), _rgb_or_map(target)

        def per_pixel(c, old=old, new=new):
            return operators.divide_multiply(c, old, new, k, threshold=ctx.threshold)

        return Plan(f"bilinear per pixel: (c ⊘ old) ⊗ new with {k.name}", per_pixel=per_pixel)
    with warnings.catch_warnings(record=True) as caught:  # an ill-conditioned old light: kept as a note
        warnings.simplefilter("always", operators.IllConditionedWarning)
        div = operators.division_matrix(source.rgb, k, threshold=ctx.threshold)
    m = operators.multiplication_matrix(target.rgb, k) @ div
    notes = tuple(str(w.message) for w in caught)
    return Plan(f"bilinear: (c ⊘ {fmt(source.rgb)}) ⊗ {fmt(target.rgb)} with {k.name}", matrix=m, warnings=notes)


# --- chromatic adaptation transforms (colour-science) ---------------------------------------------


def _cat(transform: str):
    def plan(source, target, ctx: Context) -> Plan:
        import colour

        _global_only(f"cat:{transform.lower()}", source, target)
        xyz_s, xyz_t = ctx.space.rgb_to_xyz @ source.rgb, ctx.space.rgb_to_xyz @ target.rgb
        if xyz_s[1] <= 0 or xyz_t[1] <= 0:
            raise ValueError("a chromatic adaptation needs illuminants with positive luminance")
        cat = colour.adaptation.matrix_chromatic_adaptation_VonKries(xyz_s, xyz_t, transform=transform)
        m = ctx.space.xyz_to_rgb @ cat @ ctx.space.rgb_to_xyz
        return Plan(f"{transform} chromatic adaptation from {fmt(source.rgb)} to {fmt(target.rgb)}", matrix=m)

    return plan


def fmt(v) -> str:
    return "(" + ", ".join(f"{x:.4g}" for x in np.asarray(v, float)) + ")"


METHODS: dict[str, Method] = {}


def register(method: Method) -> Method:
    METHODS[canonical_key(method.name)] = method
    return method


register(Method("classical", "RGB", "component-wise divide/multiply: von Kries in the working space", _classical))
register(Method("bilinear", "RGB", "Granier & Damez 2004: (c ⊘ old) ⊗ new with 27 coefficients", _bilinear))
for key, cat_name in (("bradford", "Bradford"), ("cat02", "CAT02"), ("cat16", "CAT16")):
    register(
        Method(f"cat:{key}", "RGB", f"{cat_name} chromatic adaptation (colour-science), via CIE XYZ", _cat(cat_name))
    )


def get(name: str) -> Method:
    """The method called ``name``; a clear error lists the others."""
    key = canonical_key(name)
    method = METHODS.get(key) or METHODS.get("cat" + key)  # "CAT16" names cat:cat16
    if method is None:
        raise ValueError(f"unknown method {name!r}; choose one of: {', '.join(m.name for m in METHODS.values())}")
    return method


def methods() -> list[Method]:
    """Every registered method, in registration order."""
    return list(METHODS.values())


from . import spectral  # noqa: E402,F401  (registers the spectral methods)

# isort: split
from . import auto  # noqa: E402,F401  (registers method="auto", after the spectral methods it may pick)
