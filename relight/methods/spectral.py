"""Spectral relight methods: relight through spectra instead of through RGB alone.

Every method here integrates spectra under the two lights' SPDs against the observer, normalised as the
rest of relight: the RGB colour matching functions are b̄ = M⁻¹ x̄ȳz̄ (M the working space's RGB->XYZ
matrix), each channel scaled so that D65 is (1, 1, 1), and a light is scaled to luminance Y = 1 (as
:mod:`relight.colorimetry.illuminants` resolves it). The colour of a reflectance ρ under a light L is then

    F_L(ρ)_c = Σ_λ ρ(λ) L(λ) b̄_c(λ) / k_L,    k_L = Y of Σ_λ L(λ) b̄(λ),

so a perfect white reflector under L gives exactly L's RGB. Spectra (lights, reflectances, bases) are
interpolated linearly onto the observer's 1 nm grid and held constant beyond their ends, as
:mod:`relight.colorimetry.illuminants` does.

Methods (:data:`METHODS`; all need SPDs; per-pixel light maps are refused, as by the CAT methods):

- ``spectral:smits1999`` — Smits (1999) reflectance recovery, per pixel (nonlinear, piecewise linear in
  six hue cases): a numba loop (:mod:`relight.methods.spectral_kernels`), numpy as the reference.
- ``spectral:mallett2019`` — Mallett & Yuksel (2019) spectral primary decomposition: a 3x3 matrix.
- ``spectral-fit`` — the 3x3 matrix that best maps colours of measured reflectances under the old light
  to their colours under the new one (least squares in RGB, white preserved); ``spectral-fit:de2000``
  minimises CIEDE2000 instead.

colour-science is imported inside the functions that use it (``import relight`` stays light).
"""

from __future__ import annotations

import functools

import numpy as np

from relight.colorimetry import guard
from relight.maths.coefficients import resolve_cmfs

from .base import LRU, Context, Method, Plan, global_only

#: Pixels processed at once by the per-pixel Smits kernel (bounds its temporaries to a few tens of MB).
CHUNK = 1 << 18
#: Smits' seven basis spectra, in the order of the weights of :func:`smits_weights`.
SMITS_BASIS = ("white", "cyan", "magenta", "yellow", "red", "green", "blue")
#: The default training set of ``spectral-fit``: (colour-science dataset, name).
TRAINING_SETS = (
    ("colour.SDS_COLOURCHECKERS", "ColorChecker N Ohta"),
    ("colour.SDS_COLOURCHECKERS", "BabelColor Average"),
    ("colour.characterisation.read_training_data_rawtoaces_v1()", "rawtoaces v1, 190 patches"),
)
SPD_FORMS = (
    "a CIE illuminant or light source name (D65, A, FL11...), a CCT like 3200K, an SPD CSV file "
    "or a colour.SpectralDistribution"
)


# --- spectra on the observer's grid ----------------------------------------------------------------


@functools.lru_cache(maxsize=8)
def observer(cmfs: str) -> tuple[np.ndarray, np.ndarray]:
    """(wavelengths (n,), x̄ȳz̄ (n, 3)) of the CIE observer ``cmfs``."""
    import colour

    obs = colour.MSDS_CMFS[resolve_cmfs(cmfs)]
    wl, values = np.array(obs.wavelengths, float), np.array(obs.values, float)
    wl.flags.writeable = values.flags.writeable = False
    return wl, values


def on_grid(wavelengths, values, grid: np.ndarray) -> np.ndarray:
    """Values (..., m) sampled at ``wavelengths`` (m,), linearly interpolated onto ``grid``, held constant beyond."""
    values = np.atleast_2d(np.asarray(values, float))
    wavelengths = np.asarray(wavelengths, float)
    out = np.stack([np.interp(grid, wavelengths, v) for v in values.reshape(-1, values.shape[-1])])
    return out.reshape(*values.shape[:-1], grid.size)


@functools.lru_cache(maxsize=16)
def _rgb_cmfs(rgb_to_xyz_bytes: bytes, cmfs: str) -> np.ndarray:
    """b̄ (3, n): the working space's RGB colour matching functions with D65 at (1, 1, 1)."""
    import colour

    wl, xyz = observer(cmfs)
    m = np.frombuffer(rgb_to_xyz_bytes).reshape(3, 3)
    bbar = np.linalg.inv(m) @ xyz.T
    d65 = colour.SDS_ILLUMINANTS["D65"]
    white = bbar @ on_grid(d65.wavelengths, d65.values, wl)[0]
    out = bbar / white[:, None]
    out.flags.writeable = False
    return out


def rgb_cmfs(space, cmfs: str) -> np.ndarray:
    return _rgb_cmfs(np.ascontiguousarray(space.rgb_to_xyz, float).tobytes(), resolve_cmfs(cmfs))


def light_on_grid(light, cmfs: str) -> np.ndarray:
    """A light's SPD on the observer's grid (n,)."""
    wl, _ = observer(cmfs)
    return on_grid(light.sd.wavelengths, light.sd.values, wl)[0]


def colours_under(reflectances: np.ndarray, spd: np.ndarray, space, cmfs: str) -> np.ndarray:
    """F_L(ρ): working-space RGB (N, 3) of reflectances (N, n) on the observer's grid under the SPD (n,).

    A perfect white reflector gives the light's RGB as :func:`relight.colorimetry.illuminants.resolve` computes it.
    """
    bbar = rgb_cmfs(space, cmfs)
    light = bbar @ spd
    k = (space.rgb_to_xyz @ light)[1]
    return (np.atleast_2d(reflectances) * spd) @ bbar.T / k


# --- checks ------------------------------------------------------------------------------------------


def _need_spds(name: str, source, target) -> None:
    global_only(name, source, target)
    for which, light in (("old", source), ("new", target)):
        if getattr(light, "sd", None) is None:
            raise ValueError(
                f"method {name} needs SPDs, but the {which} illuminant {light.name!r} has none: give {SPD_FORMS}"
            )


def spd_key(light, space, cmfs: str) -> tuple:
    """A hashable key of a light's SPD on the observer's grid, with the working space and observer."""
    import hashlib  # here: OpenSSL's start is 5 ms of every `relight apply` that never needs an SPD

    digest = hashlib.sha1(np.ascontiguousarray(light_on_grid(light, cmfs)).tobytes()).hexdigest()
    return digest, space.name, np.ascontiguousarray(space.rgb_to_xyz, float).tobytes(), resolve_cmfs(cmfs)


def _readonly(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


@functools.lru_cache(maxsize=1)
def _rec709_to_xyz() -> np.ndarray:
    """Linear Rec.709/sRGB primaries, D65 (x 0.3127, y 0.3290) -> XYZ: the space both bases are defined in."""
    import colour

    from relight.colorimetry.spaces import XYZ_D65

    primaries = colour.models.RGB_COLOURSPACE_BT709.primaries
    return _readonly(colour.normalised_primary_matrix(primaries, colour.XYZ_to_xy(XYZ_D65)))


def working_to_rec709(space) -> np.ndarray:
    """Working space -> linear Rec.709 (both D65-adapted, so (1, 1, 1) stays (1, 1, 1))."""
    return np.linalg.inv(_rec709_to_xyz()) @ space.rgb_to_xyz


# --- Smits 1999 ------------------------------------------------------------------------------------


@functools.lru_cache(maxsize=1)
def smits_basis() -> tuple[np.ndarray, np.ndarray]:
    """(wavelengths (10,), basis (7, 10)): Smits' spectra in the order of :data:`SMITS_BASIS`."""
    import colour

    sds = colour.recovery.SDS_SMITS1999
    wl = np.array(sds["white"].wavelengths, float)
    return _readonly(wl), _readonly(np.stack([np.asarray(sds[n].values, float) for n in SMITS_BASIS]))


def smits_weights(rgb: np.ndarray) -> np.ndarray:
    """Weights (N, 7) of Smits' basis for linear Rec.709 RGBs (N, 3): the spectrum is ``weights @ basis``.

    Smits' six hue cases in one expression: the smallest channel weights white, the middle minus the
    smallest weights the secondary opposite the smallest channel (cyan for red, magenta for green,
    yellow for blue), the largest minus the middle weights the primary of the largest channel. Ties give
    a zero weight, so any tie-break gives the same spectrum as ``colour.recovery.RGB_to_sd_Smits1999``.
    """
    rgb = np.asarray(rgb)
    n = rgb.shape[0]
    lo, hi = rgb.min(axis=1), rgb.max(axis=1)
    mid = rgb.sum(axis=1) - lo - hi
    w = np.zeros((n, 7), dtype=rgb.dtype)
    rows = np.arange(n)
    w[:, 0] = lo
    w[rows, 1 + rgb.argmin(axis=1)] = mid - lo
    w[rows, 4 + rgb.argmax(axis=1)] = hi - mid
    return w


def smits_spectra(rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(wavelengths (10,), spectra (N, 10)): Smits 1999 reflectances of linear Rec.709 RGBs (N, 3)."""
    wl, basis = smits_basis()
    return wl, smits_weights(np.asarray(rgb, float)) @ basis


def _smits(source, target, ctx: Context) -> Plan:
    """c' = (t/s)·c + D·w(P·(c/s)), D = F_T(B) - diag(t/s)·F_S(B): see docs/methods.md.

    The reflectance estimate is ρ = c / s per channel in the working space, taken to linear Rec.709
    (P), where Smits' basis B is defined; its spectrum Σ w_j B_j is integrated under T. The part of the
    pixel the Smits spectrum does not reproduce under S, c - F_S(ρ̂), is relit classically (t/s), so that
    a relight to the same light is exactly the identity and the spectral part is what changes.
    """
    _need_spds("spectral:smits1999", source, target)
    s, t = np.asarray(source.rgb, float), np.asarray(target.rgb, float)
    wl, basis = smits_basis()
    grid, _ = observer(ctx.cmfs)
    b = on_grid(wl, basis, grid)  # (7, n)
    a_s = colours_under(b, light_on_grid(source, ctx.cmfs), ctx.space, ctx.cmfs).T  # (3, 7)
    a_t = colours_under(b, light_on_grid(target, ctx.cmfs), ctx.space, ctx.cmfs).T
    gain = t / s
    d = a_t - gain[:, None] * a_s
    p = working_to_rec709(ctx.space) / s[None, :]  # c -> ρ in Rec.709

    use_numba = ctx.options.get("kernel", "numba") == "numba"

    def per_pixel(c, gain=gain, d=d, p=p):
        c = np.asarray(c)
        dtype = c.dtype if c.dtype in (np.float32, np.float64) else np.float32
        flat = np.ascontiguousarray(c, dtype=dtype).reshape(-1, 3)
        out = np.empty_like(flat)
        if use_numba:
            from .spectral_kernels import smits_relight

            smits_relight(flat, p.astype(dtype), gain.astype(dtype), d.astype(dtype), out)
            return out.reshape(c.shape)
        pt, dt, g = p.T.astype(dtype), d.T.astype(dtype), gain.astype(dtype)
        for i in range(0, flat.shape[0], CHUNK):  # numpy: the same arithmetic, CHUNK pixels at a time
            chunk = flat[i : i + CHUNK]
            np.multiply(chunk, g, out=out[i : i + CHUNK])
            out[i : i + CHUNK] += smits_weights(chunk @ pt) @ dt
        return out.reshape(c.shape)

    return Plan(f"Smits 1999 spectra per pixel, from {source.name} to {target.name}", per_pixel=per_pixel)


# --- Mallett & Yuksel 2019 -------------------------------------------------------------------------


def _mallett_a(light, ctx: Context) -> np.ndarray:
    """A_L (3, 3): column i is the working-space colour of basis spectrum B_i under L."""
    import colour

    basis = colour.recovery.MSDS_BASIS_FUNCTIONS_sRGB_MALLETT2019
    grid, _ = observer(ctx.cmfs)
    b = on_grid(basis.wavelengths, np.asarray(basis.values, float).T, grid)  # (3, n)
    return colours_under(b, light_on_grid(light, ctx.cmfs), ctx.space, ctx.cmfs).T


def _mallett(source, target, ctx: Context) -> Plan:
    """M = A_T A_S⁻¹: the weights w = A_S⁻¹ c of Mallett's basis (a spectral divide), integrated under T.

    Under a narrow-band old light the three basis spectra give nearly one colour and A_S is nearly
    singular: refused past :data:`relight.colorimetry.guard.BASIS_CONDITION_LIMIT` (no regularised A_S⁻¹
    would still map white to white)."""
    _need_spds("spectral:mallett2019", source, target)
    a_s = _mallett_a(source, ctx)
    guard.check_basis("spectral:mallett2019", a_s, source)
    m = _mallett_a(target, ctx) @ np.linalg.inv(a_s)
    return Plan(f"Mallett 2019 spectral primaries: A_T A_S⁻¹ from {source.name} to {target.name}", matrix=m)


# --- spectral-fit ----------------------------------------------------------------------------------


@functools.lru_cache(maxsize=4)
def training_reflectances(cmfs: str) -> np.ndarray:
    """The default training set (N, n) on the observer's grid: ColorChecker N Ohta, BabelColor Average,
    and the 190 rawtoaces training patches (238 reflectances)."""
    import colour

    grid, _ = observer(cmfs)
    rows = []
    for name in ("ColorChecker N Ohta", "BabelColor Average"):
        for sd in colour.SDS_COLOURCHECKERS[name].values():
            rows.append(on_grid(sd.wavelengths, sd.values, grid)[0])
    patches = colour.characterisation.read_training_data_rawtoaces_v1()
    rows.extend(on_grid(patches.wavelengths, np.asarray(patches.values, float).T, grid))
    return _readonly(np.stack(rows))


def fit_matrix(
    c_s: np.ndarray, c_t: np.ndarray, white_s=None, white_t=None, *, limit: float = guard.FIT_CONDITION_LIMIT,
    report: list | None = None,
) -> np.ndarray:  # fmt: skip
    """The 3x3 M minimising Σ ||M c_s - c_t||² over the rows; with ``white_s``/``white_t``, subject to
    M white_s = white_t exactly (a Lagrange multiplier per row).

    Normal equations whose condition number exceeds ``limit`` (colours under a narrow-band light, nearly
    of one chromaticity) are Tikhonov-regularised down to it
    (:func:`relight.colorimetry.guard.regularised_normal`); white stays exact. ``report``: a list the
    condition number before regularisation is appended to."""
    gram, cond = guard.regularised_normal(c_s.T @ c_s, limit)
    if report is not None:
        report.append(cond)
    m = np.linalg.solve(gram, c_s.T @ c_t).T
    if white_s is not None:
        u = np.linalg.solve(gram, white_s)
        m = m + np.outer(white_t - m @ white_s, u) / (white_s @ u)
    return m


#: Fitted matrices per (objective, old SPD, new SPD, space, observer): bounded, see :class:`~relight.methods.base.LRU`.
FITS = LRU()


def lab(rgb: np.ndarray, white_rgb: np.ndarray, space) -> np.ndarray:
    """CIE Lab of working-space RGBs relative to the white ``white_rgb`` (a light's RGB, Y = 1)."""
    import colour

    white_xyz = space.rgb_to_xyz @ white_rgb
    return colour.XYZ_to_Lab(rgb @ space.rgb_to_xyz.T, colour.XYZ_to_xy(white_xyz))


def _fit_de2000(c_s, c_t, m0, white_s, white_t, space) -> np.ndarray:
    """Refine a white-preserving M to minimise Σ ΔE00² (Lab relative to the new light), M s = t kept."""
    import colour
    from scipy.optimize import least_squares

    null = np.linalg.svd(white_s[None, :])[2][1:].T  # (3, 2): directions z with z·s = 0
    lab_t = lab(c_t, white_t, space)

    def residuals(z):
        m = m0 + z.reshape(3, 2) @ null.T
        return colour.delta_E(lab(c_s @ m.T, white_t, space), lab_t, method="CIE 2000")

    z = least_squares(residuals, np.zeros(6), method="lm", x_scale=1e-2).x
    return m0 + z.reshape(3, 2) @ null.T


def _spectral_fit(objective: str):
    name = "spectral-fit" if objective == "rgb" else f"spectral-fit:{objective}"

    def plan(source, target, ctx: Context) -> Plan:
        _need_spds(name, source, target)
        key = (objective, spd_key(source, ctx.space, ctx.cmfs), spd_key(target, ctx.space, ctx.cmfs))

        def fit() -> tuple[np.ndarray, tuple[str, ...]]:
            refl = training_reflectances(resolve_cmfs(ctx.cmfs))
            c_s = colours_under(refl, light_on_grid(source, ctx.cmfs), ctx.space, ctx.cmfs)
            c_t = colours_under(refl, light_on_grid(target, ctx.cmfs), ctx.space, ctx.cmfs)
            s, t = np.asarray(source.rgb, float), np.asarray(target.rgb, float)
            cond: list = []
            m = fit_matrix(c_s, c_t, s, t, report=cond)
            if objective == "de2000":
                m = _fit_de2000(c_s, c_t, m, s, t, ctx.space)
            limit = guard.FIT_CONDITION_LIMIT
            notes = (guard.regularised_note(name, source, cond[0], limit),) if cond[0] > limit else ()
            return _readonly(m), notes

        matrix, notes = FITS.get(key, fit)
        what = "least squares in RGB" if objective == "rgb" else "least ΔE00²"
        return Plan(
            f"{name}: {what} over {len(training_reflectances(resolve_cmfs(ctx.cmfs)))} measured reflectances, "
            f"white preserved, from {source.name} to {target.name}",
            matrix=matrix,
            warnings=notes,
        )

    return plan


SMITS1999 = Method(
    "spectral:smits1999",
    "SPDs",
    "Smits 1999 reflectance spectra per pixel (c/s in the working space), integrated under the new light",
    _smits,
)
MALLETT2019 = Method(
    "spectral:mallett2019",
    "SPDs",
    "Mallett & Yuksel 2019 spectral primaries: 3x3 A_new A_old⁻¹ from the basis under each light",
    _mallett,
)
SPECTRAL_FIT = Method(
    "spectral-fit",
    "SPDs",
    "3x3 least-squares RGB fit over 238 measured reflectances under both lights, white preserved",
    _spectral_fit("rgb"),
)
SPECTRAL_FIT_DE2000 = Method(
    "spectral-fit:de2000",
    "SPDs",
    "as spectral-fit, minimising CIEDE2000 (Lab relative to the new light) instead of RGB error",
    _spectral_fit("de2000"),
)
METHODS = (SMITS1999, MALLETT2019, SPECTRAL_FIT, SPECTRAL_FIT_DE2000)

__all__ = ["colours_under", "fit_matrix", "smits_spectra", "smits_weights", "training_reflectances"]
