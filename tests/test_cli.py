import json
import subprocess
import sys

import numpy as np
import pytest

import relight


def run(*args):
    return subprocess.run([sys.executable, "-m", "relight.cli", *args], capture_output=True, text=True, timeout=120)


def test_coefficients_report_shows_matrices_and_checks():
    res = run("coefficients", "--space", "lin_rec709")
    assert res.returncode == 0, res.stderr
    for label in ("K_r", "K_g", "K_b", "symmetry residual", "coherence residual", "det K_r"):
        assert label in res.stdout
    k = relight.coefficients("lin_rec709")
    assert f"{k.K[0, 0, 0]: .10f}" in res.stdout


def test_json_output_round_trips_with_transfer():
    res = run("coefficients", "--space", "iso_rgb_rr5227", "--alpha", "0,0,1", "--json")
    assert res.returncode == 0, res.stderr
    k = relight.Coefficients.from_json(res.stdout)
    np.testing.assert_allclose(k.K, relight.coefficients("iso_rgb_rr5227").with_transfer((0, 0, 1)).K)
    assert json.loads(res.stdout)["provenance"]["transfer_alpha"] == [0, 0, 1]


def test_compare_prints_every_entry_and_the_max_difference():
    res = run("coefficients", "--space", "lin_rec709", "--compare", "iso_rgb_rr5227")
    assert res.returncode == 0, res.stderr
    assert res.stdout.count("| k^") == 28 and "max |difference|" in res.stdout


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (("--space", "lin_nowhere"), "ACEScg"),
        (("--cmfs", "1977"), "1964"),
        (("--space", "ACEScct"), "not a scene-linear"),
        (("--alpha", "1,2"), "three numbers"),
        (("--config", "/nonexistent.ocio"), "not found"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(args, expected):
    res = run("coefficients", *args)
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert expected in lines[-1] and "Traceback" not in res.stderr
    assert len(lines) == 1 or lines[0].startswith("usage:")  # argparse adds its usage lines


def test_a_relight_error_is_one_line_and_debug_adds_the_traceback(tmp_path):
    argv = ("apply", str(tmp_path / "none.exr"), "-o", str(tmp_path / "o.exr"), "--from", "D65", "--to", "A")
    res = run(*argv)
    assert res.returncode == 1 and res.stderr == f"relight: error: {tmp_path / 'none.exr'}: no such file\n"
    res = run("--debug", *argv)
    assert res.returncode == 1 and "Traceback" in res.stderr and "relight.errors.InputError" in res.stderr
    assert res.stderr.splitlines()[-1] == f"relight: error: {tmp_path / 'none.exr'}: no such file"


def test_unknown_names_are_usage_errors_before_any_file_is_read(tmp_path):
    # the input does not exist: the request is checked first, so the error is the light's (exit 2), not the file's
    res = run("apply", str(tmp_path / "none.exr"), "-o", str(tmp_path / "o"), "--from", "D65", "--to", "nowhere")
    assert res.returncode == 2 and len(res.stderr.splitlines()) == 1 and "unknown illuminant" in res.stderr
    assert list(tmp_path.iterdir()) == []


def test_serve_passes_every_argument_to_the_service_command():
    import importlib.util

    res = run("serve", "--help")
    if importlib.util.find_spec("relight_server") is None:
        assert res.returncode == 2
        assert res.stderr == "relight: error: relight serve needs the relight-server package: pip install ./server\n"
    else:
        assert res.returncode == 0 and "--max-body-mb" in res.stdout and "--port" in res.stdout


def test_serve_without_the_service_says_how_to_install_it():
    code = (
        "import sys\n"
        "sys.modules['relight_server'] = None  # not importable: as if not installed\n"
        "from relight.cli import main\n"
        "sys.exit(main(['serve', '--port', '0']))\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert res.returncode == 2, res.stderr
    assert res.stderr == "relight: error: relight serve needs the relight-server package: pip install ./server\n"
