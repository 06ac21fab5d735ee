"""The spectral methods: Smits 1999, Mallett & Yuksel 2019 and spectral-fit, against spectral ground truth."""

import sys

import numpy as np
import pytest

import relight
from relight.colorimetry.illuminants import resolve
from relight.engine import plan_relight
from relight.methods import spectral

CMFS = "CIE 1931 2 Degree Standard Observer"
SPECTRAL = (
    "spectral:smits1999",
    "spectral:mallett2019",
    "spectral-fit",
    "spectral-fit:de2000",
    "spectral-fit:rootpoly",
)


@pytest.fixture(scope="module")
def ws():
    return relight.working_space("lin_rec709")


@pytest.fixture(scope="module")
def grid():
    import colour

    return np.asarray(colour.MSDS_CMFS[CMFS].wavelengths, float)


def truth(reflectances, wavelengths, light, ws):
    """Working-space colours of reflectances (N, m) at ``wavelengths`` under a named light, computed here
    from colour-science's data: x̄ȳz̄ → RGB per channel, scaled so a white reflector gives the light's RGB
    as relight.colorimetry.illuminants resolves it (D65 = (1, 1, 1), Y = 1)."""
    import colour

    obs = colour.MSDS_CMFS[CMFS]
    grid = np.asarray(obs.wavelengths, float)
    sd = resolve(light, ws).sd
    spd = np.interp(grid, sd.wavelengths, sd.values)
    refl = np.stack([np.interp(grid, wavelengths, r) for r in np.atleast_2d(reflectances)])
    rgb = ws.xyz_to_rgb @ (obs.values.T @ (refl * spd).T)  # (3, N)
    white = ws.xyz_to_rgb @ (obs.values.T @ spd)
    return (rgb / white[:, None] * resolve(light, ws).rgb[:, None]).T


def held_out():
    """CIE 1995 test colour samples (14) and NIST CQS 9.0 VS (15): measured, not in the training set."""
    from colour.quality.datasets import SDS_TCS, SDS_VS

    sds = [*SDS_TCS["CIE 1995"].values(), *SDS_VS["NIST CQS 9.0"].values()]
    wl = np.asarray(sds[0].wavelengths, float)
    assert all(np.array_equal(sd.wavelengths, wl) for sd in sds)
    return wl, np.stack([sd.values for sd in sds])


# --- Smits 1999 ----------------------------------------------------------------------------------


def test_smits_vectorised_equals_colour_science(rng):
    import colour

    rgb = np.vstack([rng.random((300, 3)) * 1.4 - 0.2, [[0.5, 0.5, 0.5], [0.2, 0.2, 0.7], [0.9, 0.9, 0.1]]])
    wl, spectra = spectral.smits_spectra(rgb)
    for v, s in zip(rgb, spectra, strict=True):
        ref = colour.recovery.RGB_to_sd_Smits1999(v)
        np.testing.assert_allclose(wl, ref.wavelengths)
        np.testing.assert_allclose(s, ref.values, atol=1e-12)


def test_smits_relight_same_light_is_identity_and_white_goes_to_the_light(rng, ws):
    refl = rng.random((2000, 3)).astype(np.float32)
    np.testing.assert_allclose(relight.relight(refl, "D65", "D65", method="spectral:smits1999"), refl, atol=1e-4)
    white = relight.relight(np.ones((1, 3)), "D65", "A", method="spectral:smits1999")
    np.testing.assert_allclose(white[0], resolve("A", ws).rgb, rtol=1e-3)


def test_smits_relight_is_the_spectrum_under_the_new_light_plus_the_classical_residual(rng, ws):
    """c' = F_T(ρ̂) + (t/s)(c - F_S(ρ̂)), ρ̂ colour-science's Smits spectrum of c/s in Rec.709."""
    import colour

    s, t = resolve("FL11", ws).rgb, resolve("A", ws).rgb
    c = rng.random((12, 3)) * s
    to_709 = colour.models.RGB_COLOURSPACE_BT709.matrix_XYZ_to_RGB @ ws.rgb_to_xyz
    sds = [colour.recovery.RGB_to_sd_Smits1999(v) for v in (c / s) @ to_709.T]
    wl, refl = sds[0].wavelengths, np.stack([sd.values for sd in sds])
    expected = truth(refl, wl, "A", ws) + (t / s) * (c - truth(refl, wl, "FL11", ws))
    out = relight.relight(c, "FL11", "A", method="spectral:smits1999")
    np.testing.assert_allclose(out, expected, rtol=1e-9, atol=1e-12)


def test_smits_runs_vectorised_on_a_million_pixels(rng):
    """No Python-level work per pixel: far fewer function calls than pixels (a per-pixel loop makes >= 1e6)."""
    pixels = rng.random((1000, 1000, 3), dtype=np.float32)
    plan = plan_relight("D65", "A", method="spectral:smits1999")
    calls = 0

    def count(frame, event, arg):
        nonlocal calls
        calls += event in ("call", "c_call")

    sys.setprofile(count)
    try:
        out = plan.plan.per_pixel(pixels)
    finally:
        sys.setprofile(None)
    assert out.shape == pixels.shape and out.dtype == np.float32 and np.isfinite(out).all()
    assert calls < 2000, calls


# --- Mallett 2019 ----------------------------------------------------------------------------------


def test_mallett_matrix_equals_direct_spectral_relight(rng, ws):
    import colour

    basis = colour.recovery.MSDS_BASIS_FUNCTIONS_sRGB_MALLETT2019
    wl = np.asarray(basis.wavelengths, float)
    c = rng.random((16, 3)) * resolve("FL2", ws).rgb
    # recover w: the basis weights whose spectrum has colour c under FL2, then integrate it under 3200K
    a_s = truth(np.asarray(basis.values, float).T, wl, "FL2", ws).T
    w = np.linalg.solve(a_s, c.T).T
    refl = np.stack([colour.recovery.RGB_to_sd_Mallett2019(v).values for v in w])
    np.testing.assert_allclose(truth(refl, wl, "FL2", ws), c, atol=1e-9)
    out = relight.relight(c, "FL2", "3200K", method="spectral:mallett2019")
    np.testing.assert_allclose(out, truth(refl, wl, "3200K", ws), rtol=1e-9, atol=1e-12)
    image = rng.random((8, 8, 3)).astype(np.float32)
    np.testing.assert_allclose(relight.relight(image, "D65", "D65", method="spectral:mallett2019"), image, atol=1e-6)


# --- spectral-fit ----------------------------------------------------------------------------------


@pytest.mark.parametrize("target", ["A", "FL11", "HPS"])
def test_spectral_fit_beats_classical_on_held_out_reflectances(ws, target):
    import colour

    wl, refl = held_out()
    c_s, c_t = truth(refl, wl, "D65", ws), truth(refl, wl, target, ws)
    lab_t = spectral.lab(c_t, resolve(target, ws).rgb, ws)
    errors = {}
    for method in ("classical", "spectral-fit"):
        out = relight.relight(c_s, "D65", target, method=method)
        de = colour.delta_E(spectral.lab(out, resolve(target, ws).rgb, ws), lab_t, method="CIE 2000")
        errors[method] = (np.sqrt(((out - c_t) ** 2).mean()), de.mean())
    assert errors["spectral-fit"][0] < errors["classical"][0], errors
    assert errors["spectral-fit"][1] < errors["classical"][1], errors


def test_held_out_sets_are_not_in_the_training_set(grid):
    wl, refl = held_out()
    held = np.stack([np.interp(grid, wl, r) for r in refl])
    train = spectral.training_reflectances(CMFS)
    assert train.shape == (24 + 24 + 190, grid.size)
    nearest = np.abs(held[:, None, :] - train[None, :, :]).max(-1).min(1)
    assert nearest.min() > 0.01


def test_spectral_fit_keeps_white_and_is_cached(ws):
    first = plan_relight("D65", "FL11", method="spectral-fit").plan.matrix
    again = plan_relight("D65", "FL11", method="spectral-fit").plan.matrix
    assert again is first and not first.flags.writeable
    np.testing.assert_allclose(first @ resolve("D65", ws).rgb, resolve("FL11", ws).rgb, atol=1e-12)
    other = plan_relight("D65", "A", method="spectral-fit").plan.matrix
    assert other is not first and not np.allclose(other, first)


def test_spectral_fit_de2000_lowers_training_delta_e(ws):
    import colour

    refl = spectral.training_reflectances(CMFS)
    s, t = (resolve(n, ws) for n in ("D65", "A"))
    c_s = spectral.colours_under(refl, spectral.light_on_grid(s, CMFS), ws, CMFS)
    c_t = spectral.colours_under(refl, spectral.light_on_grid(t, CMFS), ws, CMFS)
    lab_t = spectral.lab(c_t, t.rgb, ws)

    def mean_de(method):
        m = plan_relight("D65", "A", method=method).plan.matrix
        return colour.delta_E(spectral.lab(c_s @ m.T, t.rgb, ws), lab_t, method="CIE 2000").mean()

    assert mean_de("spectral-fit:de2000") < mean_de("spectral-fit")


# --- errors --------------------------------------------------------------------------------------


@pytest.mark.parametrize("method", SPECTRAL)
def test_lights_without_spd_get_one_clear_line(method):
    pixels = np.ones((2, 2, 3), np.float32)
    with pytest.raises(ValueError, match=r"the old illuminant .* has none: give .*CCT") as err:
        relight.relight(pixels, (0.4, 0.9, 1.0), "A", method=method)
    assert "\n" not in str(err.value)
    with pytest.raises(ValueError, match="new illuminant"):
        relight.relight(pixels, "D65", "1,0.9,0.1", method=method)
    light_map = np.ones((2, 2, 3), np.float32)
    with pytest.raises(ValueError, match="global illuminants"):
        relight.relight(pixels, light_map, "A", method=method)


def test_registry_lists_the_spectral_methods():
    listed = {m.name: m for m in relight.list_methods()}
    assert all(listed[name].needs == "SPDs" for name in SPECTRAL)
    assert relight.get_method("Spectral-Fit").name == "spectral-fit"


def test_smits_compiled_kernel_equals_the_numpy_path(rng):
    """The numba loop and the numpy expression (smits_weights) agree, in a wide-gamut space, with HDR
    values, negatives, ties and a NaN that stays in its pixel."""
    from relight.methods import Context

    ws = relight.working_space("ACEScg")
    s, t = resolve("FL11", ws), resolve("HPS", ws)
    pixels = (rng.random((4000, 3)) * 4 - 0.5).astype(np.float32)
    pixels[:10] = [[0.5, 0.5, 0.2]] * 5 + [[0.3, 0.7, 0.7]] * 5
    pixels[20, 1] = np.nan
    fast = spectral._smits(s, t, Context(ws)).per_pixel(pixels)
    slow = spectral._smits(s, t, Context(ws, options={"kernel": "numpy"})).per_pixel(pixels)
    assert fast.dtype == np.float32 and np.isnan(fast[20]).all()
    ok = np.ones(len(pixels), bool)
    ok[20] = False
    assert np.isfinite(fast[ok]).all()
    np.testing.assert_allclose(fast[ok], slow[ok], rtol=1e-5, atol=1e-5)


def test_method_options_reach_the_method(rng):
    pixels = (rng.random((8, 8, 3)) * 0.9).astype(np.float32)
    fast = relight.relight(pixels, "D65", "A", method="spectral:smits1999")
    reference = relight.relight(pixels, "D65", "A", method="spectral:smits1999", method_options={"kernel": "numpy"})
    np.testing.assert_allclose(fast, reference, rtol=1e-5, atol=1e-6)
