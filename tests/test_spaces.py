import colour
import numpy as np
import pytest

import relight
from relight.spaces import working_space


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
    names = relight.spaces()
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
    from relight.spaces import _matrix, load_config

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
