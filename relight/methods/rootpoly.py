"""``spectral-fit:rootpoly``: a root-polynomial relight fitted per light pair (SPDs of both lights known).

Finlayson, Mackiewicz & Hurlbert, "Color Correction Using Root-Polynomial Regression" (IEEE TIP 2015):
the colour under the new light is a linear map of the degree-2 root-polynomial terms of the colour under
the old one,

    c' = M φ(c),   φ(r, g, b) = (r, g, b, √(rg), √(gb), √(rb)),   M 3x6,

and since every term is homogeneous of degree 1, φ(k c) = k φ(c) for k ≥ 0: the relight of 2·c is exactly
twice the relight of c, so an HDR exposure change commutes with it (a plain polynomial would not). For
negative values (wide-gamut, ACEScg) a product's root keeps the product's sign, sign(xy)·√|xy|, which is
continuous and keeps the homogeneity.

M is fitted on the measured training reflectances (:func:`relight.methods.training.measured_reflectances`)
under both lights, minimising a perceptually weighted error: each residual is taken through the Jacobian
of CIELAB at the true colour (white: the new light), its chroma and hue parts divided by CIE94's
S_C = 1 + 0.045 C and S_H = 1 + 0.015 C, so the fit minimises a linearised ΔE94 — closer to ΔE00 than RGB
error is, and a closed-form least-squares problem. The fit keeps white: M φ(s) = t exactly (a Lagrange
multiplier per channel), so a white reflector under the old light lands on the new light's RGB.

Why these choices (degree 2, this weighting, no synthetic reflectances): a validation on the training
data only (training lights, folds of the measured reflectances), ``python scripts/study_training.py``;
docs/methods.md has its table. The relight is per pixel (not one matrix): the engine runs it through
``Plan.per_pixel``, a numba loop (:func:`relight.methods.spectral_kernels.rootpoly_relight`; numpy,
:func:`terms`, is the reference and the fallback with ``Context(options={"kernel": "numpy"})``).
"""

from __future__ import annotations

import numpy as np

from relight.colorimetry import guard

from .base import Context, Method, Plan
from .spectral import FITS, _need_spds, colours_under, light_on_grid, spd_key

#: Pixels processed at once by the numpy path (bounds its temporaries).
CHUNK = 1 << 18
#: CIE94's weights of chroma and hue differences (graphic arts), used to weight the fit.
K_CHROMA, K_HUE = 0.045, 0.015
_DELTA = 6 / 29  # CIELAB's linear-segment threshold on f(t)


def terms(c: np.ndarray) -> np.ndarray:
    """Degree-2 root-polynomial terms (..., 6) of colours (..., 3): r, g, b, √(rg), √(gb), √(rb), each root
    with the sign of its product (homogeneous of degree 1 for any sign)."""
    c = np.asarray(c)
    r, g, b = c[..., 0], c[..., 1], c[..., 2]
    # √|x|·√|y| rather than √|xy|: the product of two HDR values overflows, of two tiny ones underflows
    sr, sg, sb = (np.sign(x) * np.sqrt(np.abs(x)) for x in (r, g, b))
    return np.stack([r, g, b, sr * sg, sg * sb, sr * sb], axis=-1)


def _f_prime(t: np.ndarray) -> np.ndarray:
    """d/dt of CIELAB's f(t) = t^(1/3) (linear below (6/29)³)."""
    with np.errstate(divide="ignore"):
        cube = np.cbrt(np.maximum(t, _DELTA**3)) ** -2 / 3
    return np.where(t > _DELTA**3, cube, 1 / (3 * _DELTA**2))


def de94_jacobians(rgb: np.ndarray, white_rgb: np.ndarray, space) -> np.ndarray:
    """(N, 3, 3): the Jacobian of (ΔL, ΔC/S_C, ΔH/S_H) with respect to working-space RGB at each colour.

    CIELAB relative to the white ``white_rgb``; the a, b rows are rotated onto the colour's chroma and
    hue directions and divided by CIE94's S_C and S_H, so ``||J Δrgb||`` is a linearised ΔE94.
    """
    import colour

    m = space.rgb_to_xyz
    xyz = rgb @ m.T
    wn = m @ white_rgb
    fx, fy, fz = (_f_prime(xyz[:, i] / wn[i]) / wn[i] for i in range(3))
    j = np.zeros((len(rgb), 3, 3))
    j[:, 0, 1] = 116 * fy
    j[:, 1, 0], j[:, 1, 1] = 500 * fx, -500 * fy
    j[:, 2, 1], j[:, 2, 2] = 200 * fy, -200 * fz
    lab = colour.XYZ_to_Lab(xyz, colour.XYZ_to_xy(wn))
    chroma, hue = np.hypot(lab[:, 1], lab[:, 2]), np.arctan2(lab[:, 2], lab[:, 1])
    cos, sin = np.cos(hue), np.sin(hue)
    s_c, s_h = 1 + K_CHROMA * chroma, 1 + K_HUE * chroma
    rot = np.zeros((len(rgb), 3, 3))
    rot[:, 0, 0] = 1
    rot[:, 1, 1], rot[:, 1, 2] = cos / s_c, sin / s_c
    rot[:, 2, 1], rot[:, 2, 2] = -sin / s_h, cos / s_h
    return rot @ j @ m


def fit_weighted(
    x: np.ndarray, y: np.ndarray, jac: np.ndarray, x_white: np.ndarray, y_white: np.ndarray, *,
    limit: float = guard.ROOTPOLY_CONDITION_LIMIT, report: list | None = None,
):  # fmt: skip
    """M (3, p) minimising Σ_k ||J_k (M x_k − y_k)||² subject to M x_white = y_white (closed form).

    ``x`` (N, p) are the terms, ``y`` (N, 3) the targets, ``jac`` (N, 3, 3) the per-sample weights. Normal
    equations whose condition number exceeds ``limit`` (a narrow-band old light: the six terms of its
    colours nearly collinear) are Tikhonov-regularised down to it; white stays exact. ``report``: a list
    the condition number before regularisation is appended to.
    """
    n, p = x.shape
    a = np.einsum("kij,kq->kijq", jac, x).reshape(n * 3, 3 * p)  # row-major vec(M): M[j, q] at j * p + q
    rhs = np.einsum("kij,kj->ki", jac, y).reshape(-1)
    constraint = np.kron(np.eye(3), x_white[None, :])  # (3, 3p): M x_white
    normal, cond = guard.regularised_normal(a.T @ a, limit)
    if report is not None:
        report.append(cond)
    kkt = np.block([[normal, constraint.T], [constraint, np.zeros((3, 3))]])
    solution = np.linalg.solve(kkt, np.concatenate([a.T @ rhs, y_white]))
    return solution[: 3 * p].reshape(3, p)


def fit_pair(source, target, ctx: Context) -> np.ndarray:
    """The 3x6 root-polynomial matrix for this light pair (uncached; :func:`plan` caches it)."""
    return _fit_with_notes(source, target, ctx)[0]


def _fit_with_notes(source, target, ctx: Context) -> tuple[np.ndarray, tuple[str, ...]]:
    """:func:`fit_pair` and the warning of a regularised fit."""
    from .training import measured_reflectances

    refl = measured_reflectances(ctx.cmfs)
    c_s = colours_under(refl, light_on_grid(source, ctx.cmfs), ctx.space, ctx.cmfs)
    c_t = colours_under(refl, light_on_grid(target, ctx.cmfs), ctx.space, ctx.cmfs)
    s, t = np.asarray(source.rgb, float), np.asarray(target.rgb, float)
    cond: list = []
    m = fit_weighted(terms(c_s), c_t, de94_jacobians(c_t, t, ctx.space), terms(s), t, report=cond)
    m.flags.writeable = False
    limit = guard.ROOTPOLY_CONDITION_LIMIT
    return m, (guard.regularised_note("spectral-fit:rootpoly", source, cond[0], limit),) if cond[0] > limit else ()


def apply_terms(c: np.ndarray, m: np.ndarray, *, kernel: str = "numba") -> np.ndarray:
    """``m @ terms(c)`` per pixel for colours (..., 3); float32 stays float32."""
    c = np.asarray(c)
    dtype = c.dtype if c.dtype in (np.float32, np.float64) else np.float32
    flat = np.ascontiguousarray(c, dtype=dtype).reshape(-1, 3)
    out = np.empty_like(flat)
    if kernel == "numba":
        from .spectral_kernels import rootpoly_relight

        rootpoly_relight(flat, np.ascontiguousarray(m, dtype=dtype), out)
        return out.reshape(c.shape)
    mt = m.T.astype(dtype)
    for i in range(0, flat.shape[0], CHUNK):
        out[i : i + CHUNK] = terms(flat[i : i + CHUNK]) @ mt
    return out.reshape(c.shape)


def _rootpoly(source, target, ctx: Context) -> Plan:
    name = "spectral-fit:rootpoly"
    _need_spds(name, source, target)
    key = ("rootpoly", spd_key(source, ctx.space, ctx.cmfs), spd_key(target, ctx.space, ctx.cmfs))
    m, notes = FITS.get(key, lambda: _fit_with_notes(source, target, ctx))
    kernel = ctx.options.get("kernel", "numba")

    def per_pixel(c, m=m):
        return apply_terms(c, m, kernel=kernel)

    return Plan(
        f"{name}: degree-2 root-polynomial, ΔE94-weighted least squares over 238 measured reflectances, "
        f"white preserved, per pixel, from {source.name} to {target.name}",
        per_pixel=per_pixel,
        warnings=notes,
    )


ROOTPOLY = Method(
    "spectral-fit:rootpoly",
    "SPDs",
    "degree-2 root-polynomial fit (Finlayson et al. 2015) over 238 measured reflectances, ΔE94-weighted, "
    "white preserved, exposure-invariant; per pixel",
    _rootpoly,
)
METHODS = (ROOTPOLY,)

__all__ = ["ROOTPOLY", "apply_terms", "de94_jacobians", "fit_pair", "fit_weighted", "terms"]
