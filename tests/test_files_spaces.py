"""Colour spaces from the file itself: its own chromaticities define its RGB (relight.files.metadata.FileSpace).

Files with camera primaries (ARRI Wide Gamut 3) and XYZ files (OpenEXR's XYZ chromaticities), written by
OpenImageIO, are relit through the RGB their chromaticities define and written back in it, their
chromaticities kept; the pixels are compared with an independent computation through colour-science
(its RGB_Colourspace and RGB_to_RGB / XYZ_to_RGB), around the same relight in the working space.
"""

from __future__ import annotations

import colour
import numpy as np
import OpenImageIO as oiio
import pytest

import relight
from relight.cli import main
from relight.files.metadata import FileSpace, file_space

AWG3 = (0.6840, 0.3130, 0.2210, 0.8480, 0.0861, -0.1020, 0.3127, 0.3290)  # ARRI Wide Gamut 3, D65
XYZ = (1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1 / 3, 1 / 3)  # OpenEXR's chromaticities for XYZ pixels
BT709 = colour.RGB_COLOURSPACES["ITU-R BT.709"]


def write_exr(path, pixels, chromaticities=None, **attributes):
    h, w, n = pixels.shape
    spec = oiio.ImageSpec(w, h, n, "float")
    spec.channelnames = ("R", "G", "B", "A")[:n]
    if chromaticities is not None:
        spec.attribute("chromaticities", oiio.TypeDesc("float[8]"), chromaticities)
    for name, value in attributes.items():
        spec.attribute(name, value)
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), spec) and out.write_image(pixels) and out.close()


def read(path):
    inp = oiio.ImageInput.open(str(path))
    spec, pixels = oiio.ImageSpec(inp.spec()), inp.read_image("float")
    inp.close()
    return spec, pixels


@pytest.fixture
def pixels():
    return np.random.default_rng(2004).uniform(0, 2, (6, 7, 3)).astype(np.float32)


def working_relight(method):
    """The relight in the working space (lin_rec709) alone: relight's, shared by both sides."""
    return relight.plan_relight("D65", "A", space="lin_rec709", method=method).matrix


@pytest.mark.parametrize("method", ["bilinear", "cat:cat16"])
def test_camera_primaries_are_relit_through_their_own_rgb(tmp_path, capsys, pixels, method):
    src, out = tmp_path / "awg3.exr", tmp_path / "out.exr"
    write_exr(src, pixels, AWG3)
    assert main(["apply", str(src), "-o", str(out), "--from", "D65", "--to", "A", "--method", method]) == 0
    spec, got = read(out)
    awg3 = colour.RGB_Colourspace("ARRI Wide Gamut 3", np.reshape(AWG3[:6], (3, 2)), AWG3[6:])
    linear = colour.RGB_to_RGB(pixels, awg3, BT709, chromatic_adaptation_transform=None)
    expected = colour.RGB_to_RGB(linear @ working_relight(method).T, BT709, awg3, chromatic_adaptation_transform=None)
    np.testing.assert_allclose(got, expected, rtol=1e-5, atol=1e-6)
    # written back in its own primaries, and saying so: the chromaticities kept, no other tag added
    np.testing.assert_allclose(spec.getattribute("chromaticities"), AWG3, atol=1e-7)
    assert spec.getattribute("colorInteropID") is None
    assert "lin_rec709" not in capsys.readouterr().err


def test_xyz_files_are_relit_as_xyz(tmp_path, pixels):
    src, out = tmp_path / "xyz.exr", tmp_path / "out.exr"
    write_exr(src, pixels, XYZ)
    assert main(["apply", str(src), "-o", str(out), "--from", "D65", "--to", "A"]) == 0
    spec, got = read(out)
    rgb = colour.XYZ_to_RGB(pixels, BT709, chromatic_adaptation_transform=None)
    expected = colour.RGB_to_XYZ(rgb @ working_relight("bilinear").T, BT709, chromatic_adaptation_transform=None)
    np.testing.assert_allclose(got, expected, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(spec.getattribute("chromaticities"), XYZ, atol=1e-7)
    assert FileSpace(XYZ).is_xyz and np.allclose(FileSpace(XYZ).rgb_to_xyz(), np.eye(3))


def test_a_white_other_than_d65_is_adapted_with_bradford(pixels):
    """Chromaticities with the ACES white (AP1 primaries slightly moved, so that no known space matches)
    reach D65 XYZ as the config's ACES spaces do: Bradford from their white."""
    moved = (0.715, 0.293, 0.165, 0.830, 0.128, 0.044, 0.32168, 0.33767)
    spec = oiio.ImageSpec(1, 1, 3, "half")
    spec.attribute("chromaticities", oiio.TypeDesc("float[8]"), moved)
    own = file_space(spec)
    assert own is not None
    space = colour.RGB_Colourspace("moved", np.reshape(moved[:6], (3, 2)), moved[6:])
    d65 = colour.CCS_ILLUMINANTS["CIE 1931 2 Degree Standard Observer"]["D65"]
    expected = colour.RGB_to_XYZ(np.eye(3), space, d65, chromatic_adaptation_transform="Bradford").T
    np.testing.assert_allclose(own.rgb_to_xyz(), expected, atol=2e-4)  # colour's D65 xy is 0.3127, 0.3290 to 4 digits


def test_chromaticities_that_define_no_space_are_refused(tmp_path, capsys, pixels):
    src = tmp_path / "flat.exr"
    write_exr(src, pixels, (0.3, 0.3, 0.3, 0.3, 0.3, 0.3, 0.3127, 0.329))  # three equal primaries
    assert main(["apply", str(src), "-o", str(tmp_path / "out.exr"), "--from", "D65", "--to", "A"]) == 1
    err = capsys.readouterr().err
    assert "define no colour space" in err and "--input-space" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "out.exr").exists()
    # and --input-space does what it says
    assert main(["apply", str(src), "-o", str(tmp_path / "out.exr"), *"--from D65 --to A".split(),
                 "--input-space", "lin_rec709"]) == 0  # fmt: skip


def test_info_says_the_file_defines_its_own_rgb(tmp_path, capsys, pixels):
    src = tmp_path / "awg3.exr"
    write_exr(src, pixels, AWG3)
    assert main(["info", str(src)]) == 0
    out = capsys.readouterr().out
    assert "colour space: the file's own RGB (chromaticities 0.684, 0.313" in out
    assert "relit through the RGB they define" in out


def test_each_part_is_relit_in_its_own_space(tmp_path):
    """Parts tagged ACEScg and Rec.2020 (OpenEXR shares chromaticities between parts; colorInteropID is per
    part, as the Color Interop Forum recommends): each relit with its own conversions, and tagged so."""
    src, out = tmp_path / "parts.exr", tmp_path / "out.exr"
    rng = np.random.default_rng(5)
    spaces = {"lin_ap1_scene": "ACEScg", "lin_rec2020_scene": "lin_rec2020"}
    specs, data = [], []
    for interop in spaces:
        spec = oiio.ImageSpec(5, 4, 3, "float")
        spec.attribute("name", interop)
        spec.attribute("colorInteropID", interop)
        specs.append(spec)
        data.append(rng.uniform(0, 1, (4, 5, 3)).astype(np.float32))
    writer = oiio.ImageOutput.create(str(src))
    assert writer.open(str(src), tuple(specs)) and writer.write_image(data[0]), writer.geterror()
    assert writer.open(str(src), specs[1], "AppendSubimage") and writer.write_image(data[1]) and writer.close()
    assert main(["apply", str(src), "-o", str(out), "--from", "D65", "--to", "A"]) == 0
    inp = oiio.ImageInput.open(str(out))
    for index, (interop, name) in enumerate(spaces.items()):
        assert inp.seek_subimage(index, 0) and inp.spec().getattribute("colorInteropID") == interop
        matrix = relight.plan_relight("D65", "A", space="lin_rec709", input_space=name).matrix
        np.testing.assert_allclose(
            inp.read_image(index, 0, 0, 3, "float"), data[index] @ matrix.T, rtol=1e-5, atol=1e-6
        )
    inp.close()
