import colour
import numpy as np
import pytest

import relight
from relight.colorimetry.spaces import working_space


@pytest.mark.parametrize(
    ("name", "colourspace"),
    [("lin_rec709", "ITU-R BT.709"), ("lin_rec2020", "ITU-R BT.2020"), ("lin_p3d65", "P3-D65")],
)
def test_d65_spaces_match_colour_science(name, colourspace):
    m = working_space(name).rgb_to_xyz
    np.testing.assert_allclose(m, colour.RGB_COLOURSPACES[colourspace].matrix_RGB_to_XYZ, atol=1e-8)


@pytest.mark.parametrize("name", ["ACEScg", "lin_ap1", "ACES2065-1"])
def test_aces_spaces_are_their_primaries_adapted_to_d65_with_bradford(name):
    cs = colour.RGB_COLOURSPACES["ACEScg" if name != "ACES2065-1" else "ACES2065-1"]
    d65 = colour.CCS_ILLUMINANTS["CIE 1931 2 Degree Standard Observer"]["D65"]
    cat = colour.adaptation.matrix_chromatic_adaptation_VonKries(
        colour.xy_to_XYZ(cs.whitepoint), colour.xy_to_XYZ(d65), "Bradford"
    )
    np.testing.assert_allclose(working_space(name).rgb_to_xyz, cat @ cs.matrix_RGB_to_XYZ, atol=1e-8)


def test_aliases_resolve_to_the_same_space():
    assert working_space("lin_ap1").name == working_space("ACEScg").name == "ACEScg"
    assert working_space("lin_rec709").name == "Linear Rec.709 (sRGB)"


def test_space_list_holds_only_scene_linear_spaces():
    names = relight.list_spaces()
    assert "ACEScg" in names and "Linear Rec.709 (sRGB)" in names
    assert "ACEScct" not in names and "Raw" not in names


def test_missing_config_file_is_a_clear_error(tmp_path):
    with pytest.raises(ValueError, match="not found"):
        working_space("ACEScg", config=tmp_path / "none.ocio")
    bad = tmp_path / "bad.ocio"
    bad.write_text("ocio_profile_version: 2\nroles: [\n")
    with pytest.raises(ValueError, match="cannot read"):
        working_space("ACEScg", config=bad)


def test_matrices_are_read_in_double_precision_not_probed_in_float32():
    # the chain ACEScg -> ACES2065-1 is read from the processor's ops, so it inverts to the last digits
    from relight.colorimetry.spaces import _matrix, load_config

    cfg = load_config()
    there, back = _matrix(cfg, "ACEScg", "ACES2065-1"), _matrix(cfg, "ACES2065-1", "ACEScg")
    np.testing.assert_allclose(there @ back, np.eye(3), atol=1e-12)


def test_a_config_without_aces_interchange_uses_a_scene_referred_xyz_role(tmp_path):
    import PyOpenColorIO as ocio

    xyz = "ocio_profile_version: 2.1\nroles:\n  default: xyz\n  scene_linear: rec709\n  cie_xyz_d65_interchange: xyz\n"
    xyz += "file_rules:\n  - !<Rule> {name: Default, colorspace: default}\n"
    xyz += "displays:\n  d:\n    - !<View> {name: Raw, colorspace: xyz}\ncolorspaces:\n"
    xyz += "  - !<ColorSpace> {name: xyz, encoding: scene-linear}\n"
    m = colour.RGB_COLOURSPACES["ITU-R BT.709"].matrix_RGB_to_XYZ
    values = ", ".join(repr(float(v)) for v in np.pad(m, ((0, 1), (0, 1))).ravel()[:-1]) + ", 1"
    xyz += "  - !<ColorSpace> {name: rec709, encoding: scene-linear, "
    xyz += f"to_scene_reference: !<MatrixTransform> {{matrix: [{values}]}}}}\n"
    path = tmp_path / "xyz.ocio"
    path.write_text(xyz)
    ocio.Config.CreateFromFile(str(path)).validate()
    np.testing.assert_allclose(working_space("rec709", config=path).rgb_to_xyz, m, atol=1e-15)
    with pytest.raises(ValueError, match=r"unknown colour space 'nope'; working spaces of this config: xyz, rec709"):
        working_space("nope", config=path)


# Linearisation: an encoded space that is per-channel curves then matrices (issue 4, Import)

CURVE_THEN_MATRIX = {
    "ACEScct": "ACEScg",
    "ARRI LogC3 (EI800)": "Linear ARRI Wide Gamut 3",
    "ARRI LogC4": "Linear ARRI Wide Gamut 4",
    "S-Log3 S-Gamut3": "Linear S-Gamut3",
    "S-Log3 S-Gamut3.Cine": "Linear S-Gamut3.Cine",
    "V-Log V-Gamut": "Linear V-Gamut",
    "Log3G10 REDWideGamutRGB": "Linear REDWideGamutRGB",
    "CanonLog3 CinemaGamut D55": "Linear CinemaGamut D55",
    "Apple Log": "Linear Rec.2020",
    "sRGB Encoded Rec.709 (sRGB)": "Linear Rec.709 (sRGB)",
    "Gamma 2.2 Encoded AP1": "ACEScg",
}


def _apply(cpu, values):
    import PyOpenColorIO as ocio

    flat = np.ascontiguousarray(values, dtype=np.float32).copy()
    cpu.apply(ocio.PackedImageDesc(flat, flat.shape[0], 1, 3))
    return flat


@pytest.mark.parametrize(("encoded", "linear"), sorted(CURVE_THEN_MATRIX.items()))
def test_a_curve_then_matrix_chain_is_linearised(encoded, linear):
    from relight.colorimetry.spaces import linear_counterpart, linearisation, load_config

    cfg = load_config()
    curve, matrix = linearisation(encoded, cfg)
    assert matrix.dtype == np.float64
    np.testing.assert_allclose(matrix, working_space(linear).rgb_to_xyz, rtol=0, atol=1e-9)
    assert linear_counterpart(matrix, cfg) == linear
    # a few hundred encoded values, channels apart, a little outside [0, 1]
    rng = np.random.default_rng(4)
    values = np.vstack([np.linspace(-0.05, 1.05, 300)[:, None].repeat(3, 1), rng.uniform(0, 1, (200, 3))])
    full = _apply(cfg.getProcessor(encoded, linear).getDefaultCPUProcessor(), values)
    np.testing.assert_allclose(_apply(curve, values), full, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize(
    "name",
    [
        "ACEScc",  # a clamp after the matrix
        "ADX10",  # matrices before the curve
        "sRGB - Display",  # display-referred
        "Rec.2100-PQ - Display",
        "Raw",  # data
        "ACEScg",  # already linear: no curve
        "no such space",
    ],
)
def test_other_chains_are_not_linearised(name):
    from relight.colorimetry.spaces import linearisation

    assert linearisation(name) is None


def test_a_space_with_a_3d_lut_is_not_linearised():
    import PyOpenColorIO as ocio

    from relight.colorimetry.spaces import BUILTIN_CONFIG, linearisation

    cfg = ocio.Config.CreateFromBuiltinConfig(BUILTIN_CONFIG)  # a copy of its own, not the cached one
    lut = ocio.Lut3DTransform(gridSize=2)
    lut.setValue(1, 0, 0, 0.9, 0.1, 0.0)  # not the identity, so OCIO keeps it
    to_ref = ocio.GroupTransform([ocio.LogCameraTransform([0.18] * 3, base=2), lut, ocio.MatrixTransform()])
    cs = ocio.ColorSpace(ocio.REFERENCE_SPACE_SCENE, "log with a lut", encoding="log")
    cs.setTransform(to_ref, ocio.COLORSPACE_DIR_TO_REFERENCE)
    cfg.addColorSpace(cs)
    assert linearisation("log with a lut", cfg) is None
    with pytest.raises(ValueError, match="not a scene-linear") as err:
        working_space("log with a lut", config=cfg)
    assert "--input-space" not in str(err.value)


def test_a_curve_then_matrix_space_is_refused_naming_its_linear_counterpart():
    with pytest.raises(ValueError) as err:
        working_space("ARRI LogC3 (EI800)")
    message = str(err.value)
    assert message.startswith("not a scene-linear colour space 'ARRI LogC3 (EI800)': a log curve over the primaries")
    assert "--space 'Linear ARRI Wide Gamut 3' --input-space 'ARRI LogC3 (EI800)'" in message
    assert message.endswith(", ".join(relight.list_spaces()))  # still lists the working spaces
    with pytest.raises(ValueError, match=r"not a scene-linear colour space 'ACEScc'; working spaces"):
        working_space("ACEScc")  # no curve + matrix chain: only the list


def test_the_suggested_space_and_input_space_relight_the_linearised_pixels():
    from relight.colorimetry.spaces import linearisation

    encoded = np.random.default_rng(1).uniform(0.1, 0.8, (16, 3)).astype(np.float32)
    plan = relight.plan_relight(
        (0.4, 0.9, 1.0),
        (1.0, 0.9, 0.1),
        space="Linear ARRI Wide Gamut 3",
        input_space="ARRI LogC3 (EI800)",
        method="classical",
    )
    curve, _ = linearisation("ARRI LogC3 (EI800)")
    out = plan.apply(encoded)
    expected = _apply(curve, encoded) @ plan.plan.matrix.T  # relit in the linear gamut
    # float32 log encode and decode around the relight: about 1e-5 relative
    np.testing.assert_allclose(_apply(curve, out), expected, rtol=1e-4, atol=1e-6)


@pytest.mark.parametrize(
    ("name", "vendor"), [("Linear ARRI Wide Gamut 4", "ARRI Wide Gamut 4"), ("Linear S-Gamut3.Cine", "S-Gamut3.Cine")]
)
def test_camera_gamuts_take_the_matrix_the_config_builds(name, vendor):
    """The config's own chain (CAT02 to the ACES white in its built-in transform, Bradford back to D65 in
    its view transform), as OCIO's processor applies it: not the vendor's primaries, which it differs from."""
    import PyOpenColorIO as ocio

    from relight.colorimetry.spaces import XYZ_D65, load_config

    cfg = load_config()
    flat = np.eye(3, dtype=np.float32).copy()
    xyz = cfg.getRoleColorSpace("cie_xyz_d65_interchange")
    cfg.getProcessor(name, xyz).getDefaultCPUProcessor().apply(ocio.PackedImageDesc(flat, 3, 1, 3))
    m = working_space(name).rgb_to_xyz
    np.testing.assert_allclose(m, flat.T, rtol=0, atol=2e-7)  # OCIO's float32 processor
    off = np.abs(m - colour.RGB_COLOURSPACES[vendor].matrix_RGB_to_XYZ).max()
    print(f"{name}: {off:.2g} from the vendor's {vendor} primaries (the config's adaptation)")
    assert 4e-3 < off < 6e-3
    np.testing.assert_allclose(m @ np.ones(3), XYZ_D65, rtol=0, atol=1e-9)  # its white stays D65
