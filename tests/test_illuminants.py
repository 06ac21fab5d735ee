"""Illuminant forms, each checked against an independent colour-science computation."""

import itertools
import subprocess
import sys

import numpy as np
import pytest

from relight.colorimetry import illuminants
from relight.colorimetry.spaces import working_space

colour = pytest.importorskip("colour")

CIE1931 = "CIE 1931 2 Degree Standard Observer"


@pytest.fixture(scope="module")
def rec709():
    return working_space("lin_rec709")


@pytest.fixture(scope="module")
def acescg():
    return working_space("ACEScg")


def expected_rgb(sd, space):
    """RGB of an emitter by colour-science's own integration (its interpolation, not ours), Y = 1."""
    xyz = colour.sd_to_XYZ(sd, colour.MSDS_CMFS[CIE1931], method="Integration")
    return space.xyz_to_rgb @ (xyz / xyz[1])


def xy_of(rgb, space):
    xyz = space.rgb_to_xyz @ rgb
    return xyz[:2] / xyz.sum()


def assert_one_line_error(spec, space, *fragments):
    with pytest.raises(ValueError) as info:
        illuminants.resolve(spec, space)
    message = str(info.value)
    assert "\n" not in message
    for fragment in fragments:
        assert fragment in message
    return message


# --- the forms -----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "spec", [(0.4, 0.9, 1.0), [0.4, 0.9, 1.0], np.array([0.4, 0.9, 1.0]), "0.4,0.9,1.0", " 0.4, 0.9 1 "]
)
def test_rgb_triple_is_used_as_given(spec, rec709):
    light = illuminants.resolve(spec, rec709)
    assert light.kind == "rgb" and light.sd is None and light.map is None
    np.testing.assert_array_equal(light.rgb, [0.4, 0.9, 1.0])


def test_negative_component_is_allowed(rec709):
    # a saturated light can lie outside the working space's gamut
    np.testing.assert_array_equal(illuminants.resolve((1.2, 0.5, -0.01), rec709).rgb, [1.2, 0.5, -0.01])


def test_d65_is_the_white_of_a_d65_space(rec709):
    light = illuminants.resolve("D65", rec709)
    np.testing.assert_allclose(light.rgb, 1.0, atol=1e-3)
    np.testing.assert_allclose(expected_rgb(colour.SDS_ILLUMINANTS["D65"], rec709), light.rgb, atol=1e-3)


@pytest.mark.parametrize("spelling", ["d-65", "D 65", "cie illuminant d65", "D65 "])
def test_names_are_matched_forgivingly(spelling, rec709):
    light = illuminants.resolve(spelling, rec709)
    assert light.name == "D65" and light.kind == "cie"


def test_f_is_the_older_spelling_of_fl(rec709):
    assert illuminants.resolve("F2", rec709).name == "FL2"
    assert illuminants.resolve("f3.1", rec709).name == "FL3.1"


def test_illuminant_a_is_reddish_with_unit_luminance(rec709):
    light = illuminants.resolve("A", rec709)
    r, g, b = light.rgb
    assert r > g > b
    assert (rec709.rgb_to_xyz @ light.rgb)[1] == pytest.approx(1.0, abs=1e-9)
    np.testing.assert_allclose(xy_of(light.rgb, rec709), colour.CCS_ILLUMINANTS[CIE1931]["A"], atol=1e-3)
    np.testing.assert_allclose(light.rgb, expected_rgb(colour.SDS_ILLUMINANTS["A"], rec709), atol=1e-3)


@pytest.mark.parametrize("name", ["Incandescent", "Kinoton 75P", "F32T8/TL841 (Triphosphor)", "LED-B3", "HP1"])
def test_measured_light_sources_and_cie_spds(name, rec709):
    light = illuminants.resolve(name.lower(), rec709)
    assert light.name == name
    sd = colour.SDS_LIGHT_SOURCES.get(name) or colour.SDS_ILLUMINANTS[name]
    assert light.kind == ("light source" if name in colour.SDS_LIGHT_SOURCES else "cie")
    np.testing.assert_allclose(light.rgb, expected_rgb(sd, rec709), atol=2e-3)
    np.testing.assert_array_equal(light.sd.values, sd.values)


def test_same_light_in_another_space_is_the_same_colour(rec709, acescg):
    for name in ("A", "FL11", "Incandescent", "4000K"):
        in_709 = illuminants.resolve(name, rec709).rgb
        in_ap1 = illuminants.resolve(name, acescg).rgb
        np.testing.assert_allclose(in_ap1, acescg.xyz_to_rgb @ rec709.rgb_to_xyz @ in_709, atol=1e-3)


def test_planckian_below_4000k(rec709):
    light = illuminants.resolve("3200K", rec709)
    assert light.kind == "cct" and light.name == "3200K"
    np.testing.assert_allclose(light.rgb, expected_rgb(colour.sd_blackbody(3200), rec709), atol=1e-3)
    uv = colour.xy_to_UCS_uv(xy_of(light.rgb, rec709))
    cct, duv = colour.uv_to_CCT(uv, method="Ohno 2013")
    assert cct == pytest.approx(3200, abs=10) and abs(duv) < 5e-4  # on the Planckian locus
    assert light.rgb[0] > light.rgb[1] > light.rgb[2]


def test_cie_daylight_from_4000k(rec709):
    light = illuminants.resolve("6500 K", rec709)
    xy = colour.temperature.CCT_to_xy_CIE_D(6500)
    np.testing.assert_allclose(light.rgb, expected_rgb(colour.sd_CIE_illuminant_D_series(xy), rec709), atol=1e-3)
    np.testing.assert_allclose(xy_of(light.rgb, rec709), xy, atol=1e-3)  # on the daylight locus
    np.testing.assert_allclose(light.rgb, illuminants.resolve("D65", rec709).rgb, atol=3e-3)  # D65 is ~6504 K


def test_warmer_cct_is_redder(rec709):
    ratios = [illuminants.resolve(f"{k}K", rec709).rgb for k in (2000, 3200, 5000, 9000)]
    assert all(a[0] / a[2] > b[0] / b[2] for a, b in itertools.pairwise(ratios))


def test_spectral_distribution_object(rec709):
    sd = colour.SDS_LIGHT_SOURCES["HPS"]
    light = illuminants.resolve(sd, rec709)
    assert light.kind == "sd" and light.sd is sd
    np.testing.assert_allclose(light.rgb, expected_rgb(sd, rec709), atol=2e-3)


@pytest.mark.parametrize("sep", ["\t", ",", "  ", ";"])
def test_spd_csv_file(tmp_path, rec709, sep):
    sd = colour.SDS_ILLUMINANTS["FL2"]  # 380-780 nm at 5 nm, spiky: a fluorescent tube
    path = tmp_path / "tube.csv"
    lines = [f"Wavelength (nm){sep}Irradiance (W/m2/nm)"]
    lines += [f"{wl:g}{sep}{v * 0.0123:.8g}" for wl, v in zip(sd.wavelengths, sd.values, strict=True)]
    path.write_text("\n".join(lines) + "\n")
    light = illuminants.resolve(str(path), rec709)
    assert light.kind == "spd file" and light.name == "tube.csv"
    np.testing.assert_allclose(light.rgb, expected_rgb(sd, rec709), atol=2e-3)  # scale does not matter
    np.testing.assert_allclose(light.sd.values, sd.values * 0.0123, rtol=1e-6)
    assert illuminants.resolve(path, rec709).kind == "spd file"  # a pathlib.Path too


def write_exr(path, pixels, channels):
    import OpenImageIO as oiio

    spec = oiio.ImageSpec(pixels.shape[1], pixels.shape[0], pixels.shape[2], "float")
    spec.channelnames = channels
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), spec)
    assert out.write_image(pixels)
    out.close()


def test_image_map_exr(tmp_path, rec709, rng):
    rgb = rng.uniform(0.1, 2.0, (4, 6, 3)).astype(np.float32)
    depth = np.full((4, 6, 1), 7.0, np.float32)
    # OpenEXR sorts channels: this reads back as Z, light.R, light.G, light.B, so position alone is wrong
    pixels = np.concatenate([rgb[..., ::-1], depth], axis=-1)
    write_exr(tmp_path / "probe.exr", pixels, ("light.B", "light.G", "light.R", "Z"))
    light = illuminants.resolve(str(tmp_path / "probe.exr"), rec709)
    assert light.kind == "map" and light.sd is None
    np.testing.assert_array_equal(light.map, rgb)
    np.testing.assert_allclose(light.rgb, rgb.reshape(-1, 3).mean(axis=0), rtol=1e-6)


def test_image_map_without_rgb_names(tmp_path, rec709):
    mask = np.linspace(0.2, 1.0, 12, dtype=np.float32).reshape(3, 4, 1)
    write_exr(tmp_path / "mask.exr", mask, ("Y",))
    light = illuminants.resolve(str(tmp_path / "mask.exr"), rec709)
    np.testing.assert_array_equal(light.map, np.repeat(mask, 3, axis=-1))  # one channel: a grey light


def test_array_map_and_resample(rec709):
    ramp = np.linspace(0.5, 1.5, 4, dtype=np.float32)
    light_map = np.broadcast_to(ramp[None, :, None], (2, 4, 3)).copy()
    light = illuminants.resolve(light_map, rec709)
    assert light.kind == "map"
    big = illuminants.resample_map(light.map, 6, 8)
    assert big.shape == (6, 8, 3) and big.dtype == np.float32
    np.testing.assert_allclose(big[0], big[-1])  # constant along the height
    assert np.all(np.diff(big[0, :, 0]) >= 0) and big.min() >= 0.5 and big.max() <= 1.5


def test_resolved_lights_cannot_be_altered(rec709):
    light = illuminants.resolve("A", rec709)
    with pytest.raises(ValueError):
        light.rgb[0] = 0  # the rgb is cached and shared
    assert illuminants.resolve("A", rec709).rgb[0] > 1


def test_other_observer_keeps_d65_neutral(rec709):
    np.testing.assert_allclose(illuminants.resolve("D65", rec709, cmfs="1964").rgb, 1.0, atol=1e-9)
    a10 = illuminants.resolve("A", rec709, cmfs="1964").rgb
    assert not np.allclose(a10, illuminants.resolve("A", rec709).rgb, atol=1e-4)


# --- names ---------------------------------------------------------------------------------------


def test_names_lists_cie_and_light_sources(rec709):
    names = illuminants.names()
    assert {"D65", "A", "FL2", "Incandescent", "Kinoton 75P"} <= set(names)
    assert len(names) == len(set(names)) == len(colour.SDS_ILLUMINANTS) + len(colour.SDS_LIGHT_SOURCES)
    for name in names:  # every listed name resolves, to a light of luminance 1
        light = illuminants.resolve(name, rec709)
        assert light.name == name
        assert (rec709.rgb_to_xyz @ light.rgb)[1] == pytest.approx(1.0)


def test_describe_gives_the_cct():
    rows = {name: note for name, _, note in illuminants.describe()}
    assert rows.keys() == set(illuminants.names())
    assert rows["A"].startswith("CCT 2856 K") and rows["D65"].startswith("CCT 650")


def test_import_does_not_load_colour():
    code = "import sys, relight.colorimetry.illuminants; assert 'colour' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)


# --- bad specs -----------------------------------------------------------------------------------


@pytest.mark.parametrize("spec", ["foo", "D66", "FL3.99", "", "1,2", [1, 2], ("a", 1, 2), {"r": 1}, 3.5])
def test_unknown_specs_name_the_accepted_forms(spec, rec709):
    assert_one_line_error(spec, rec709, "CCT like 3200K", "SPD CSV", "image map", "r,g,b")


def test_close_name_is_suggested(rec709):
    assert_one_line_error("D66", rec709, "did you mean D65?")


@pytest.mark.parametrize("spec", ["99999K", "0K", "999 K", "-3200K"])
def test_cct_out_of_range(spec, rec709):
    assert_one_line_error(spec, rec709, "out of range", "1000-25000 K")


@pytest.mark.parametrize("spec", [(0, 0, 0), "0,0,0", (np.nan, 1, 1), (1, np.inf, 1), "nan,1,1"])
def test_black_or_non_finite_triples(spec, rec709):
    assert_one_line_error(spec, rec709, "illuminant")


def test_missing_file(tmp_path, rec709):
    for name in ("light.csv", "probe.exr"):
        assert_one_line_error(str(tmp_path / name), rec709, "not found", name)


def good_rows(step=10):
    return [f"{wl},{1 + wl / 1000}" for wl in range(380, 781, step)]


@pytest.mark.parametrize(
    "lines, fragment",
    [
        (["wavelength,value", "400,1", "500,1", "600,1"], "at least 5"),
        (["nm,a,b", *[f"{wl},1,2" for wl in range(380, 781, 10)]], "expected 2 columns"),
        (["nm,value", *good_rows()[:10], "banana,1", *good_rows()[10:]], "not two numbers"),
        (good_rows()[::-1], "increasing"),
        ([*good_rows()[:5], "430,-1", *good_rows()[6:]], "non-negative"),
        ([*good_rows()[:5], "430,nan", *good_rows()[6:]], "finite"),
        ([f"{wl / 1000},1" for wl in range(380, 781, 10)], "are the wavelengths in nm"),
        ([f"{wl},0" for wl in range(380, 781, 10)], "zero"),
    ],
)
def test_malformed_spd_files(tmp_path, rec709, lines, fragment):
    path = tmp_path / "bad.csv"
    path.write_text("\n".join(lines) + "\n")
    assert_one_line_error(str(path), rec709, fragment, "bad.csv")


def test_not_an_image(tmp_path, rec709):
    path = tmp_path / "probe.exr"
    path.write_bytes(b"not an exr")
    assert_one_line_error(str(path), rec709, "cannot read image map")
