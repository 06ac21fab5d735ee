"""Baking a per-pixel method (spectral:smits1999) into a LUT: exported, applied by OCIO, oiiotool and
colour-clf-io, and compared with the relight itself (what ``relight apply`` runs) on HDR values."""

from __future__ import annotations

import shutil
import subprocess

import numpy as np
import pytest

ocio = pytest.importorskip("PyOpenColorIO")
oiio = pytest.importorskip("OpenImageIO")

import relight  # noqa: E402
from relight import ocio as rocio  # noqa: E402
from relight.cli import main  # noqa: E402
from relight.ocio import bake as rbake  # noqa: E402
from relight.request import RelightRequest  # noqa: E402

STUDIO = ocio.Config.CreateFromBuiltinConfig(rocio.BASE_CONFIG)
SMITS = dict(source="D65", target="FL11", space="ACEScg", method="spectral:smits1999")


def hdr_samples(lo, hi, n=4000, seed=11) -> np.ndarray:
    """Colours of every hue and saturation at magnitudes log-uniform in [lo, hi] (not the bake's own samples)."""
    rng = np.random.default_rng(seed)
    c = rng.uniform(0, 1, (n, 3)) ** 2  # more saturated colours than the bake's measure draws
    c /= np.maximum(c.max(axis=1, keepdims=True), 1e-6)
    return (c * np.exp(rng.uniform(np.log(lo), np.log(hi), (n, 1)))).astype(np.float32)


def errors(got, ref) -> np.ndarray:
    ref = np.asarray(ref, np.float64)
    return np.abs(np.asarray(got, np.float64) - ref).max(axis=-1) / np.abs(ref).max(axis=-1)


def apply_cpu(processor, x):
    flat = np.ascontiguousarray(x, np.float32).reshape(-1, 3).copy()
    processor.getDefaultCPUProcessor().apply(ocio.PackedImageDesc(flat, flat.shape[0], 1, 3))
    return flat.reshape(x.shape)


@pytest.fixture(scope="module")
def baked(tmp_path_factory):
    out = tmp_path_factory.mktemp("bake") / "out"
    argv = ["ocio", "export", "--from", "D65", "--to", "FL11", "--space", "ACEScg", "--method", "spectral:smits1999"]
    assert main([*argv, "--bake", "--name", "smits", "--clf-flavour", "academy", "-o", str(out)]) == 0
    plan = relight.engine.plan_request(RelightRequest(**SMITS), config=STUDIO)
    return out, plan


def test_the_bake_prints_its_error_and_holds_the_relight_on_hdr_values(baked, capsys):
    out, plan = baked
    cfg = ocio.Config.CreateFromFile(str(out / "config.ocio"))
    look = ocio.LookTransform(src="ACEScg", dst="ACEScg", looks="smits")
    description = cfg.getLook("smits").getDescription()
    assert "baked: cone layout, 2³ LUT; error against relight apply 0.00390625..64: max" in description
    for lo, hi in ((1 / 256, 64.0), (64.0, 65504.0)):  # the HDR range and beyond, up to half-float's largest
        x = hdr_samples(lo, hi)
        err = errors(apply_cpu(cfg.getProcessor(look), x), plan.apply(x.astype(np.float64)))
        assert err.max() <= 1e-5, f"{lo:g}..{hi:g}: {err.max():.3g}"
    # the ACES LMT variant on ACES2065-1 pixels (of colours inside ACEScg: the layout's domain, see bake.py)
    aces = relight.engine.plan_request(RelightRequest(**SMITS, input_space="ACES2065-1"), config=STUDIO)
    x = apply_cpu(STUDIO.getProcessor("ACEScg", "ACES2065-1"), hdr_samples(1 / 256, 64.0, seed=12))
    lmt = ocio.FileTransform(src=str(out / "smits_lmt.clf"), interpolation=ocio.INTERP_TETRAHEDRAL)
    assert errors(apply_cpu(STUDIO.getProcessor(lmt), x), aces.apply(x.astype(np.float64))).max() <= 1e-5


def test_the_baked_clf_reads_in_colour_clf_io_and_in_oiiotool(baked, tmp_path):
    out, plan = baked
    clf_io = pytest.importorskip("colour_clf_io")
    processing = pytest.importorskip("colour_clf_io.processing")
    process = processing.CLFProcessList(clf_io.read_clf_from_file(str(out / "smits.clf")))
    x = hdr_samples(1 / 256, 64.0, n=200, seed=13)
    got = np.array([process.apply(v.astype(np.float64)) for v in x])  # its Matrix takes one colour at a time
    assert errors(got, plan.apply(x.astype(np.float64))).max() <= 1e-5
    if not shutil.which("oiiotool"):
        pytest.skip("oiiotool is not on PATH")
    img = hdr_samples(1 / 256, 64.0, n=1024, seed=14).reshape(32, 32, 3)
    buf = oiio.ImageBuf(oiio.ImageSpec(32, 32, 3, "float"))
    buf.set_pixels(oiio.ROI(), img)
    buf.write(str(tmp_path / "in.exr"))
    conf = ["oiiotool", "--colorconfig", str(out / "config.ocio"), str(tmp_path / "in.exr")]
    for how in (["--ociolook:from=ACEScg:to=ACEScg", "smits"], ["--ociofiletransform", "smits.clf"]):
        subprocess.run([*conf, *how, "-o", str(tmp_path / "o.exr")], check=True, capture_output=True)
        got = oiio.ImageBuf(str(tmp_path / "o.exr")).get_pixels(oiio.FLOAT)[..., :3]
        assert errors(got, plan.apply(img.astype(np.float64))).max() <= 1e-5, how


def test_the_log_layout_bakes_any_per_pixel_plan_within_its_measured_error():
    plan = relight.engine.plan_request(RelightRequest(**SMITS), config=STUDIO)
    log = rbake.bake(plan, layout="log", size=33)
    assert log.layout == "log" and log.size == 33
    x = hdr_samples(1 / 256, 64.0, seed=15)
    cpu = ocio.Config.CreateRaw().getProcessor(ocio.GroupTransform(list(log.transforms)))
    err = errors(apply_cpu(cpu, x), plan.apply(x.astype(np.float64)))
    assert 1e-4 < log.max_error < 0.1 and err.max() <= 2 * log.max_error  # the printed bound holds
    assert rbake.bake(plan).layout == "cone"  # auto keeps the better one
    with pytest.raises(relight.errors.UsageError, match=r"2\.\.129"):
        rbake.bake(plan, layout="log", size=300)
