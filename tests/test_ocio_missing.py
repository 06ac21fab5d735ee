"""Configs as they are found in studios (issue 26): one LUT file missing (a LUT share not mounted), and a
Blender-style config whose Filmic view names a look it lacks; ``relight ocio spaces`` and ``relight ocio
export`` (whole and ``--fragment``) against OCIO's own checks (``Config.validate``, ociocheck)."""

from __future__ import annotations

import shutil
import subprocess

import numpy as np
import pytest

ocio = pytest.importorskip("PyOpenColorIO")

from relight.cli import main as cli_main  # noqa: E402

CONFIG = """ocio_profile_version: 2
search_path: luts
strictparsing: true
roles:
  scene_linear: Linear
  reference: Linear
  default: Linear
  aces_interchange: Linear ACES
  data: Non-Color
file_rules:
  - !<Rule> {{name: Default, colorspace: Linear}}
displays:
  sRGB:
    - !<View> {{name: Standard, colorspace: sRGB}}
    - !<View> {{name: Filmic, colorspace: Filmic Log{filmic_looks}}}
active_displays: [sRGB]
active_views: [Standard, Filmic]
colorspaces:
  - !<ColorSpace>
    name: Linear
    isdata: false
  - !<ColorSpace>
    name: Linear ACES
    isdata: false
    from_scene_reference: !<MatrixTransform> {{matrix: [0.4396, 0.3830, 0.1774, 0, 0.0898, 0.8134, 0.0968, 0,
      0.0175, 0.1115, 0.8709, 0, 0, 0, 0, 1]}}
  - !<ColorSpace>
    name: sRGB
    isdata: false
    to_scene_reference: !<FileTransform> {{src: srgb_to_linear.spi1d, interpolation: linear}}
  - !<ColorSpace>
    name: Filmic Log
    isdata: false
    to_scene_reference: !<FileTransform> {{src: filmic_to_linear.spi1d, interpolation: linear}}
  - !<ColorSpace>
    name: Non-Color
    isdata: true
"""


def write_lut(path, f):
    x = np.linspace(0, 1, 64)
    body = "\n".join(f"{v:.6f}" for v in f(x))
    path.write_text(f"Version 1\nFrom 0 1\nLength 64\nComponents 1\n{{\n{body}\n}}\n")


def make_config(folder, *, filmic_lut=True, filmic_looks=""):
    (folder / "luts").mkdir(parents=True)
    write_lut(folder / "luts" / "srgb_to_linear.spi1d", lambda x: x**2.2)
    if filmic_lut:
        write_lut(folder / "luts" / "filmic_to_linear.spi1d", lambda x: 0.18 * 2 ** (x * 12 - 6))
    path = folder / "config.ocio"
    path.write_text(CONFIG.format(filmic_looks=filmic_looks))
    return path


def run(*argv, capsys):
    code = cli_main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out, [line for line in captured.err.splitlines() if line]


def ociocheck(path) -> subprocess.CompletedProcess | None:
    if not shutil.which("ociocheck"):
        return None
    return subprocess.run(["ociocheck", "--iconfig", str(path)], capture_output=True, text=True)


def test_spaces_lists_what_resolves_and_names_the_missing_lut(tmp_path, capsys):
    path = make_config(tmp_path / "cfg", filmic_lut=False)
    checked = ociocheck(path)
    if checked is not None:  # OCIO's own tool loads it and lists every space
        assert "Linear ACES" in checked.stdout
    code, out, err = run("ocio", "spaces", "--config", path, capsys=capsys)
    assert code == 0, err
    assert "\nLinear\n" in out and "\nLinear ACES\n" in out and "RGB -> XYZ (D65)" in out
    line = next(line for line in out.splitlines() if line.startswith("missing file"))
    assert "'filmic_to_linear.spi1d'" in line and "colour space 'Filmic Log'" in line
    assert "display 'sRGB' view 'Filmic'" in line and "ExceptionMissingFile" not in out + "".join(err)


@pytest.mark.parametrize("fragment", [False, True], ids=["config", "fragment"])
def test_export_writes_what_does_not_need_the_missing_lut(tmp_path, capsys, fragment):
    path = make_config(tmp_path / "cfg", filmic_lut=False)
    out = tmp_path / "out"
    code, _, err = run("ocio", "export", "--config", path, "--from", "D65", "--to", "A", "--space", "Linear",
                       "-o", out, *(["--fragment"] if fragment else []), capsys=capsys)  # fmt: skip
    assert code == 0, err
    warning = next(line for line in err if "missing file 'filmic_to_linear.spi1d'" in line)
    assert "colour space 'Filmic Log'" in warning and ".relight-ocio-" not in "".join(err)
    if not fragment:
        written = ocio.Config.CreateFromFile(str(out / "config.ocio"))
        written.validate()
        assert {lk.getName() for lk in written.getLooks()} == {"D65_to_A_bilinear_Linear"}
        # the look works where its space needs no missing file
        look = ocio.LookTransform(src="Linear", dst="Linear", looks="D65_to_A_bilinear_Linear")
        written.getProcessor(look).getDefaultCPUProcessor()


def test_export_refuses_a_look_whose_space_needs_the_missing_lut(tmp_path, capsys):
    path = make_config(tmp_path / "cfg", filmic_lut=False)
    code, _, err = run("ocio", "export", "--config", path, "--from", "D65", "--to", "A", "--space", "Filmic Log",
                       "-o", tmp_path / "out", capsys=capsys)  # fmt: skip
    assert code == 2 and len(err) == 1 and "ExceptionMissingFile" not in err[0] and ".relight-ocio-" not in err[0]
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("fragment", [False, True], ids=["config", "fragment"])
def test_a_config_ocio_refuses_is_refused_whole_and_as_a_fragment(tmp_path, capsys, fragment):
    path = make_config(tmp_path / "cfg", filmic_looks=", looks: Very High Contrast")
    checked = ociocheck(path)
    if checked is not None:
        assert "Validation: failed" in checked.stdout + checked.stderr
    code, _, err = run("ocio", "export", "--config", path, "--from", "D65", "--to", "A", "--space", "Linear",
                       "-o", tmp_path / "out", *(["--fragment"] if fragment else []), capsys=capsys)  # fmt: skip
    assert code == 2 and len(err) == 1
    assert "the OCIO config to extend is not valid" in err[0] and "'Very High Contrast'" in err[0]
    assert not (tmp_path / "out").exists()


def test_a_valid_config_merged_from_a_fragment_passes_ociocheck(tmp_path, capsys):
    if not shutil.which("ociomergeconfigs") or not shutil.which("ociocheck"):
        pytest.skip("ociomergeconfigs and ociocheck (OCIO >= 2.5) are not on PATH")
    path = make_config(tmp_path / "cfg")
    out = tmp_path / "frag"
    code, _, err = run("ocio", "export", "--config", path, "--from", "D65", "--to", "A", "--space", "Linear",
                       "-o", out, "--fragment", capsys=capsys)  # fmt: skip
    assert code == 0, err
    merged = path.parent / "merged.ocio"
    subprocess.run(["ociomergeconfigs", str(out / "merge.ociom"), "--out", str(merged)], check=True,
                   capture_output=True)  # fmt: skip
    checked = ociocheck(merged)
    assert checked.returncode == 0 and "Validation: passed" in checked.stdout, checked.stdout + checked.stderr
