"""The ``negative=`` policy for the relit pixels' negative channels: keep (default, bit for bit the operators'
own output), clamp, soft-clip; in the engine and on `relight apply`, on the bundled photograph."""

import hashlib
import subprocess
import sys
from importlib import resources

import numpy as np
import OpenImageIO as oiio
import pytest

import relight
from relight.errors import UsageError
from relight.request import RelightRequest

SKY, YELLOW = (0.4, 0.9, 1.0), (1.0, 0.9, 0.1)  # the paper's section 7.2 relight


@pytest.fixture(scope="module")
def photo():
    path = resources.files("relight").joinpath("data/examples/MtTamWest.exr")
    return str(path), oiio.ImageBuf(str(path)).get_pixels(oiio.FLOAT)[..., :3]


def test_keep_is_the_default_and_bit_for_bit(photo):
    _, px = photo
    a = relight.relight(px, SKY, YELLOW)
    b = relight.relight(px, SKY, YELLOW, negative="keep")
    assert a.tobytes() == b.tobytes()
    assert ((px >= 0).all(-1) & (a < 0).any(-1)).mean() > 0.04  # the bilinear relight does give negatives


@pytest.mark.parametrize("policy", ["clamp", "soft-clip"])
def test_policies_leave_no_negative_and_keep_the_rest(photo, policy):
    _, px = photo
    before = px.copy()
    keep = relight.relight(px, SKY, YELLOW)
    out = relight.relight(px, SKY, YELLOW, negative=policy)
    np.testing.assert_array_equal(px, before)  # the input is never changed
    assert out.dtype == px.dtype and out.min() >= 0
    if policy == "clamp":
        untouched = (keep >= 0).all(-1)
    else:  # at or above the knee, a fraction of the pixel's luminance
        from relight import engine
        from relight.colorimetry.spaces import working_space

        y = keep @ working_space("lin_rec709").rgb_to_xyz[1].astype(keep.dtype)
        untouched = (keep >= engine.SOFT_CLIP_KNEE * 1.001 * np.maximum(y, 0)[..., None]).all(-1)
    np.testing.assert_allclose(out[untouched], keep[untouched], rtol=1e-6)
    if policy == "clamp":
        np.testing.assert_array_equal(out, np.maximum(keep, 0))
    else:  # smooth and exposure invariant: a relight of 4c is 4x that of c
        np.testing.assert_allclose(relight.relight(4 * px, SKY, YELLOW, negative=policy), 4 * out, rtol=1e-5, atol=1e-7)


def test_an_unknown_policy_is_refused():
    with pytest.raises(UsageError, match="negative must be one of"):
        RelightRequest(SKY, YELLOW, negative="wrap").checked()


def test_apply_flag_on_a_real_file(photo, tmp_path, capsys):
    from relight.cli import main

    path, _ = photo
    digest = hashlib.blake2b(open(path, "rb").read()).hexdigest()
    outs = {}
    for policy in ("keep", "clamp"):
        out = tmp_path / f"{policy}.exr"
        argv = [path, "-o", str(out), "--from", "0.4,0.9,1.0", "--to", "1.0,0.9,0.1", "--negative", policy]
        assert main(["apply", *argv]) == 0
        outs[policy] = oiio.ImageBuf(str(out)).get_pixels(oiio.FLOAT)[..., :3]
    assert (outs["keep"] < 0).any() and outs["clamp"].min() >= 0
    # keep's half frame is relit in half with one rounding, clamp's in float32 then rounded to half
    # (docs/benchmarks.md): they agree to one half ulp, and the clamp leaves no negative
    want = np.maximum(outs["keep"], 0)
    ulp = np.spacing(np.maximum(np.abs(outs["clamp"]), np.abs(want)).astype(np.float16)).astype(np.float32)
    assert (np.abs(outs["clamp"] - want) <= ulp).all()
    assert np.mean(outs["clamp"] != want) < 1e-3
    argv = [path, "-o", str(tmp_path / "x.exr"), "--from", "D65", "--to", "A", "--negative", "wrap"]
    res = subprocess.run([sys.executable, "-m", "relight.cli", "apply", *argv], capture_output=True, text=True)
    assert res.returncode == 2 and "--negative" in res.stderr and not (tmp_path / "x.exr").exists()
    assert hashlib.blake2b(open(path, "rb").read()).hexdigest() == digest
