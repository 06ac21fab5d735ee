import subprocess
import sys

import numpy as np
import OpenImageIO as oiio
import pytest

import relight

SAMPLE = "ScanLines_Carrots.exr"  # ACES2065-1 chromaticities, RGBA half


def run(*args):
    return subprocess.run([sys.executable, "-m", "relight.cli", *args], capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def sample(tmp_path_factory):
    from pathlib import Path

    src = Path(__file__).resolve().parents[2] / "shared" / "data" / "openexr-images" / SAMPLE
    return src


def read(path):
    buf = oiio.ImageBuf(str(path))
    return buf.get_pixels(oiio.FLOAT), buf.spec()


def test_apply_relights_colour_and_keeps_alpha_bit_for_bit(sample, tmp_path):
    out = tmp_path / "out.exr"
    res = run("apply", str(sample), "-o", str(out), "--from", "0.4,0.9,1.0", "--to", "1.0,0.9,0.1")
    assert res.returncode == 0, res.stderr
    before, spec_in = read(sample)
    after, spec_out = read(out)
    np.testing.assert_array_equal(after[..., 3], before[..., 3])
    assert spec_out.channelnames == spec_in.channelnames and spec_out.format == spec_in.format
    assert spec_out.getattribute("relight:method") == "bilinear"
    plan = relight.plan_relight((0.4, 0.9, 1.0), (1.0, 0.9, 0.1), input_space="ACES2065-1")
    expected = before[..., :3] @ plan.matrix.T.astype(np.float32)
    half = expected.astype(np.float16).astype(np.float32)
    np.testing.assert_allclose(after[..., :3], half, rtol=2e-3, atol=1e-3)


@pytest.mark.parametrize(
    ("option", "value", "expected"),
    [
        ("--to", "nowhere", "unknown illuminant"),
        ("--method", "magic", "unknown method"),
        ("--space", "lin_x", "unknown colour space"),
    ],
)
def test_bad_parameters_are_one_line_errors(sample, tmp_path, option, value, expected):
    out = tmp_path / "out.exr"
    options = {"--from": "D65", "--to": "A", option: value}
    res = run("apply", str(sample), "-o", str(out), *[x for kv in options.items() for x in kv])
    assert res.returncode == 2, res.stderr
    assert expected in res.stderr and len(res.stderr.strip().splitlines()) == 1
    assert not out.exists()


def test_missing_input_and_existing_output(sample, tmp_path):
    res = run("apply", str(tmp_path / "none.exr"), "-o", str(tmp_path / "o.exr"), "--from", "D65", "--to", "A")
    assert res.returncode == 1 and "none.exr" in res.stderr
    before = sample.read_bytes()
    res = run("apply", str(sample), "-o", str(sample), "--from", "D65", "--to", "A")
    assert res.returncode == 2 and "the output is the input" in res.stderr
    assert sample.read_bytes() == before


def test_info_and_listings(sample):
    res = run("info", str(sample))
    assert res.returncode == 0 and "ACES2065-1" in res.stdout and "R, G, B, A" in res.stdout
    res = run("methods")
    assert res.returncode == 0 and "bilinear" in res.stdout and "cat:cat16" in res.stdout
    res = run("illuminants")
    assert res.returncode == 0 and "D65" in res.stdout.split()
