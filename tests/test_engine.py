import numpy as np
import pytest

import relight
from relight.engine import plan_relight

SKY, YELLOW = (0.4, 0.9, 1.0), (1.0, 0.9, 0.1)  # the paper's section 7.2 example


@pytest.fixture
def image(rng):
    return (rng.random((24, 32, 3)) * 3).astype(np.float32)


def test_bilinear_relight_is_divide_then_multiply_of_the_core(image, rec709):
    out = relight.relight(image, SKY, YELLOW, space="lin_rec709", method="bilinear")
    expected = relight.multiply(relight.divide(image, SKY, rec709), YELLOW, rec709)
    assert out.dtype == np.float32
    np.testing.assert_allclose(out, expected, rtol=2e-5, atol=1e-6)


def test_classical_relight_is_per_channel(image):
    out = relight.relight(image, SKY, YELLOW, method="classical")
    np.testing.assert_allclose(out, image * (np.array(YELLOW) / np.array(SKY)).astype(np.float32), rtol=1e-6)


def test_preset_coefficients_and_transfer_control(image, paper):
    out = relight.relight(image, SKY, YELLOW, coefficients="iso_rgb_rr5227")
    expected = relight.multiply(relight.divide(image, SKY, paper), YELLOW, paper)
    np.testing.assert_allclose(out, expected, rtol=2e-5, atol=1e-6)
    classical = relight.relight(image, SKY, YELLOW, method="classical")
    np.testing.assert_allclose(relight.relight(image, SKY, YELLOW, blend=0.0), classical, rtol=1e-6)
    with pytest.raises(ValueError, match="bilinear method only"):
        relight.relight(image, SKY, YELLOW, method="classical", alpha=(0, 0, 1))


@pytest.mark.parametrize("method", ["cat:bradford", "cat:cat02", "cat:cat16"])
def test_chromatic_adaptation_matches_colour_science(image, method):
    import colour

    ws = relight.working_space("lin_rec709")
    out = relight.relight(image, SKY, YELLOW, method=method)
    xyz = image.astype(np.float64) @ ws.rgb_to_xyz.T
    transform = {"cat:bradford": "Bradford", "cat:cat02": "CAT02", "cat:cat16": "CAT16"}[method]
    adapted = colour.adaptation.chromatic_adaptation_VonKries(
        xyz, ws.rgb_to_xyz @ SKY, ws.rgb_to_xyz @ YELLOW, transform=transform
    )
    np.testing.assert_allclose(out, adapted @ ws.xyz_to_rgb.T, rtol=1e-4, atol=1e-5)


def test_same_light_is_the_identity_for_every_method(image):
    from relight.colorimetry.illuminants import resolve
    from relight.methods.chart import DEFAULT_REFERENCE, Chart, synthetic_chart

    for m in relight.list_methods():
        light = "FL11" if m.needs in ("SPDs", "chart") else SKY  # spectral methods need a light with an SPD
        kw = {}
        if m.needs == "chart":  # a plate's chart of the reference's own surfaces, under that light
            ws = relight.working_space("lin_rec709")
            lit = resolve(light, ws)
            cmfs = "CIE 1931 2 Degree Standard Observer"
            kw["chart"] = Chart(synthetic_chart(lit, ws, cmfs, surfaces=DEFAULT_REFERENCE))
        out = relight.relight(image, light, light, method=m.name, **kw)
        np.testing.assert_allclose(out, image, rtol=1e-5, atol=1e-5, err_msg=m.name)


def test_global_relight_is_one_matrix_with_input_space_folded_in(image):
    plan = plan_relight(SKY, YELLOW, space="ACEScg", input_space="lin_rec709")
    m_in = relight.working_space("ACEScg").xyz_to_rgb @ relight.working_space("lin_rec709").rgb_to_xyz
    np.testing.assert_allclose(plan.matrix, np.linalg.inv(m_in) @ plan.plan.matrix @ m_in, atol=1e-12)
    out = plan.apply(image)
    in_working = image.astype(np.float64) @ m_in.T
    k = relight.coefficients("ACEScg")
    expected = relight.multiply(relight.divide(in_working, SKY, k), YELLOW, k) @ np.linalg.inv(m_in).T
    np.testing.assert_allclose(out, expected, rtol=1e-4, atol=1e-5)


def test_encoded_input_is_linearised_and_encoded_back(rng):
    srgb = rng.random((8, 8, 3)).astype(np.float32)
    out = relight.relight(srgb, SKY, SKY, input_space="srgb_tx")
    np.testing.assert_allclose(out, srgb, atol=1e-4)
    brighter = relight.relight(srgb, (1, 1, 1), (2, 2, 2), input_space="srgb_tx", method="classical")
    assert (brighter >= srgb - 1e-6).all() and brighter.mean() > srgb.mean()


def test_per_pixel_light_maps(image, rec709):
    w = image.shape[1]
    ramp = np.linspace(0, 1, w, dtype=np.float32)[None, :, None]
    old = np.broadcast_to(np.array(SKY, np.float32) * (1 - ramp) + np.array(YELLOW, np.float32) * ramp, image.shape)
    lights = relight.divide_multiply(image, old, np.array(YELLOW, np.float32), rec709)
    from relight.colorimetry.illuminants import Illuminant

    source = Illuminant(name="ramp", rgb=old.reshape(-1, 3).mean(0), sd=None, map=np.ascontiguousarray(old), kind="map")
    out = relight.relight(image, source, YELLOW)
    np.testing.assert_allclose(out, lights, rtol=1e-5, atol=1e-6)
    classical = relight.relight(image, source, YELLOW, method="classical")
    np.testing.assert_allclose(classical, image * np.array(YELLOW, np.float32) / old, rtol=1e-5)
    with pytest.raises(ValueError, match="global illuminants"):
        relight.relight(image, source, YELLOW, method="cat:bradford")


def test_nan_pixels_stay_local(image):
    image[3, 4] = np.nan
    image[5, 6] = np.inf
    out = relight.relight(image, SKY, YELLOW)
    bad = ~np.isfinite(image).all(-1)
    assert np.isfinite(out[~bad]).all() and not np.isfinite(out[bad]).all(-1).any()


def test_unknown_method_and_space_name_the_choices(image):
    with pytest.raises(ValueError, match="cat:bradford"):
        relight.relight(image, SKY, YELLOW, method="magic")
    with pytest.raises(ValueError, match="ACEScg"):
        relight.relight(image, SKY, YELLOW, space="lin_nowhere")


def test_methods_registry_says_what_each_needs():
    listed = relight.list_methods()
    names = [m.name for m in listed]
    assert names[:2] == ["classical", "bilinear"] and "cat:cat16" in names
    assert all(m.needs in ("RGB", "SPDs", "chart") and m.summary for m in listed)
    assert relight.methods is not None and relight.get_method("CAT16").name == "cat:cat16"
