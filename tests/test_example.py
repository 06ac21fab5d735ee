"""`relight example`: the paper's section 7.2 relight of the bundled photograph, and its sheet."""

from importlib.resources import as_file

import numpy as np
import OpenImageIO as oiio
import pytest

import relight
from relight import example
from relight.cli import build_parser, main
from relight.errors import OutputExists, UsageError
from relight.files.io import detected_space, read_image


def run_example(*argv):
    """``relight example ARGV``: the CLI's table and command, its errors raised (not printed)."""
    args = build_parser().parse_args(["example", *map(str, argv)])
    return args.run(args)


@pytest.fixture(scope="module")
def outputs(tmp_path_factory):
    out = tmp_path_factory.mktemp("example") / "out"
    assert run_example("-o", out, "--panel-width", 120) == 0
    return out


def test_bundled_file_is_a_package_resource():
    ref = example.example_file()
    assert ref.is_file()
    with as_file(ref) as path:
        image = read_image(path)
        assert path.stat().st_size < 1_500_000
    part = image.parts[0]
    assert part.channel_names == ("R", "G", "B")
    assert set(part.formats) == {"half"}
    assert part.spec.getattribute("compression") == "piz"
    assert detected_space(part.spec, image.format_name)[0] == "lin_rec709"
    assert (ref.parent / "COPYING").is_file() and (ref.parent / "README.md").is_file()


def test_writes_both_files(outputs):
    assert (outputs / example.EXR_NAME).is_file()
    assert (outputs / example.SHEET_NAME).is_file()


def test_exr_is_the_bilinear_relight(outputs):
    with as_file(example.example_file()) as path:
        original = read_image(path).parts[0]
    relit = read_image(outputs / example.EXR_NAME).parts[0]
    assert relit.channel_names == original.channel_names and set(relit.formats) == {"half"}
    assert relit.spec.getattribute("relight:method") == "bilinear"
    plan = relight.plan_relight(example.SOURCE, example.TARGET, space="lin_rec709", method="bilinear")
    expected = plan.apply(np.ascontiguousarray(original.pixels)).astype(np.float16).astype(np.float32)
    np.testing.assert_allclose(relit.pixels, expected, rtol=1e-3, atol=1e-6)  # half rounding
    assert np.abs(relit.pixels - original.pixels).max() > 0.1  # and it did change


def test_sheet_is_five_panels_wide(outputs):
    with as_file(example.example_file()) as path:
        spec = read_image(path).parts[0].spec
    sheet = oiio.ImageInput.open(str(outputs / example.SHEET_NAME))
    try:
        s = sheet.spec()
        assert sheet.format_name() == "png" and str(s.format) == "uint8" and s.nchannels == 3
    finally:
        sheet.close()
    panel_h = round(spec.height * 120 / spec.width)
    assert (s.width, s.height) == (5 * 120 + 4 * example.GAP, example.LABEL_HEIGHT + panel_h)


def test_refuses_to_overwrite(outputs):
    before = (outputs / example.EXR_NAME).stat().st_mtime_ns
    with pytest.raises(UsageError, match="already exists"):
        run_example("-o", outputs)
    assert (outputs / example.EXR_NAME).stat().st_mtime_ns == before


def test_refuses_existing_sheet_alone(tmp_path):
    (tmp_path / example.SHEET_NAME).write_bytes(b"keep")
    with pytest.raises(UsageError, match="already exists"):
        run_example("-o", tmp_path)
    assert not (tmp_path / example.EXR_NAME).exists()
    assert (tmp_path / example.SHEET_NAME).read_bytes() == b"keep"


def test_overwrite_replaces(tmp_path):
    (tmp_path / example.SHEET_NAME).write_bytes(b"old")
    result = example.run(tmp_path, overwrite=True, panel_width=64)  # the front's plain function
    assert (tmp_path / example.SHEET_NAME).read_bytes()[:4] == b"\x89PNG"
    assert result["exr"] == tmp_path / example.EXR_NAME and result["sheet"] == tmp_path / example.SHEET_NAME
    assert 0 < result["mean"] <= result["p95"] <= result["max"]
    with pytest.raises(OutputExists, match="already exists"):
        example.run(tmp_path, panel_width=64)


def test_the_command_prints_what_it_wrote_and_maps_errors_to_exit_codes(tmp_path, capsys):
    assert main(["example", "-o", str(tmp_path), "--panel-width", "32"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == f"wrote {tmp_path / example.EXR_NAME} (bilinear, 0.4,0.9,1 -> 1,0.9,0.1, lin_rec709)"
    assert out[1].startswith(f"wrote {tmp_path / example.SHEET_NAME}: original | classical | bilinear | CAT16")
    assert main(["example", "-o", str(tmp_path)]) == 2
    err = capsys.readouterr().err.splitlines()
    assert err == [f"relight: error: {tmp_path / example.EXR_NAME}: already exists; pass --overwrite to replace it"]


def test_bad_panel_width(tmp_path):
    with pytest.raises(UsageError, match="panel-width"):
        run_example("-o", tmp_path, "--panel-width", 3)
