"""Outputs (relight.files.outputs) and non-finite values: no data is lost without a word.

Inputs are written by OpenImageIO. A scene-linear HDR EXR into PNG or JPEG is refused unless
``--allow-loss`` names each loss; with it, the colour is encoded through OCIO and checked against
colour-science's sRGB encoding of the relit linear values, and the loss is named on one line with the
share of pixels it touched. NaN and Inf are compared as raw bits.
"""

from __future__ import annotations

import warnings

import colour
import numpy as np
import OpenImageIO as oiio
import pytest

import relight
from relight.cli import main

LIGHTS = ["--from", "D65", "--to", "A"]


def write(path, pixels, fmt="half", names=("R", "G", "B", "A"), tiled=False):
    h, w, n = pixels.shape
    spec = oiio.ImageSpec(w, h, n, fmt)
    spec.channelnames = names[:n]
    if tiled:
        spec.tile_width = spec.tile_height = 16
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), spec) and out.write_image(pixels) and out.close(), out.geterror()


def read(path, fmt="float", straight=False):
    """Pixels as OpenImageIO reads them (``straight``: alpha as stored, not premultiplied on reading)."""
    config = oiio.ImageSpec()
    if straight:
        config.attribute("oiio:UnassociatedAlpha", 1)
    inp = oiio.ImageInput.open(str(path), config)
    assert inp is not None, oiio.geterror()
    spec, pixels = oiio.ImageSpec(inp.spec()), inp.read_image(fmt)
    inp.close()
    return spec, pixels


def apply(capsys, *args):
    """``relight apply ARGS`` in this process: exit code and stderr lines; a Python warning fails the test."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        code = main(["apply", *map(str, args)])
    return code, capsys.readouterr().err.splitlines()


@pytest.fixture
def hdr(tmp_path):
    """A scene-linear RGBA half EXR: most values in [0, 1], a few highlights up to 8, a third of the pixels
    not opaque (alpha in (0.25, 1))."""
    y, x = np.mgrid[0:24, 0:32] / np.array([23.0, 31.0])[:, None, None]
    pixels = np.stack([0.8 * x, 0.8 * y, 0.4 * (x + y), np.ones_like(x)], axis=-1).astype(np.float32)
    pixels[:4, :8, :3] = (6.0, 3.0, 1.5)  # a highlight: smooth, since JPEG blurs colour between pixels
    pixels[8:16, :, 3] = np.linspace(0.25, 0.95, 32)
    path = tmp_path / "hdr.exr"
    write(path, pixels)
    return path, pixels.astype(np.float16).astype(np.float32)


def relit_linear(pixels):
    return pixels[..., :3] @ relight.plan_relight("D65", "A", space="lin_rec709").matrix.T


def test_hdr_into_jpeg_is_refused_without_the_flag(hdr, tmp_path, capsys):
    src, _ = hdr
    code, err = apply(capsys, src, "-o", tmp_path / "out.jpg", *LIGHTS)
    assert code == 1 and len(err) == 1, err  # relight.errors.LossRefused: this file fails, not the request
    assert "would lose data: alpha dropped (33.3% of pixels not opaque)" in err[0]
    assert "of pixels clipped to [0, 1]" in err[0] and "quantised to 8 bits" in err[0]
    assert "--allow-loss alpha,clip,quantise" in err[0]
    code, err = apply(capsys, src, "-o", tmp_path / "out.jpg", *LIGHTS, "--allow-loss", "alpha,clip")
    assert code == 1 and "--allow-loss quantise to accept" in err[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["hdr.exr"]  # nothing written, no temporary


def test_hdr_into_jpeg_with_the_flag_is_encoded_and_the_loss_named(hdr, tmp_path, capsys):
    src, pixels = hdr
    out = tmp_path / "out.jpg"
    code, err = apply(capsys, src, "-o", out, *LIGHTS, "--allow-loss", "all")
    assert code == 0 and len(err) == 1 and err[0].startswith(f"relight: warning: {out}: lossy output"), err
    assert "alpha dropped (33.3% of pixels not opaque)" in err[0] and "quantised to 8 bits" in err[0]
    linear = relit_linear(pixels)
    clipped = 100 * np.mean(((linear < 0) | (linear > 1)).any(axis=-1))
    assert f"{clipped:.3g}% of pixels clipped to [0, 1]" in err[0]
    spec, got = read(out)
    assert (
        spec.nchannels == 3 and spec.format == "uint8" and spec.getattribute("oiio:ColorSpace") == "srgb_rec709_scene"
    )
    expected = colour.cctf_encoding(np.clip(linear, 0, 1), function="sRGB")  # colour over black: alpha dropped
    error = np.abs(got - expected)  # JPEG's own error, largest at the highlight's edge; linear values would be far off
    assert error.mean() < 2 / 255 and np.percentile(error, 95) < 6 / 255


def test_hdr_into_png_is_encoded_with_straight_alpha_in_16_bits(hdr, tmp_path, capsys):
    src, pixels = hdr
    out = tmp_path / "out.png"
    code, err = apply(capsys, src, "-o", out, *LIGHTS)
    assert code == 1 and "alpha" not in err[0] and "--allow-loss clip,quantise" in err[0]
    code, err = apply(capsys, src, "-o", out, *LIGHTS, "--allow-loss", "clip,quantise")
    assert code == 0 and "quantised to 16 bits" in err[0], err
    spec, got = read(out, straight=True)
    assert spec.format == "uint16" and spec.nchannels == 4
    alpha = pixels[..., 3:]
    straight = relit_linear(pixels) / alpha  # EXR colour is premultiplied; PNG's is not
    expected = colour.cctf_encoding(np.clip(straight, 0, 1), function="sRGB")
    np.testing.assert_allclose(got[..., :3], expected, atol=1.5 / 65535)
    np.testing.assert_allclose(got[..., 3:], alpha, atol=0.5 / 65535)


def test_an_integer_file_relit_beyond_its_range_is_refused_then_named(tmp_path, capsys):
    """An sRGB PNG whose whites a yellower light takes above 1: the same format, clipped all the same."""
    src = tmp_path / "in.png"
    pixels = np.full((8, 8, 3), 0.4, np.float32)
    pixels[:2] = 1.0  # 25% white
    write(src, pixels, fmt="uint8")
    code, err = apply(capsys, src, "-o", tmp_path / "out.png", *LIGHTS)
    assert code == 1 and "25% of pixels clipped to [0, 1]" in err[0] and "--allow-loss clip " in err[0]
    code, err = apply(capsys, src, "-o", tmp_path / "out.png", *LIGHTS, "--allow-loss", "clip")
    assert code == 0 and "25% of pixels clipped" in err[0]
    dark = tmp_path / "dark.png"
    write(dark, np.full((8, 8, 3), 0.4, np.float32), fmt="uint8")
    assert apply(capsys, dark, "-o", tmp_path / "dark_out.png", *LIGHTS) == (0, [])  # nothing lost, nothing said


def test_exr_into_tiff_keeps_every_value_and_names_the_channel_names_tiff_loses(tmp_path, capsys):
    src, out = tmp_path / "in.exr", tmp_path / "out.tif"
    pixels = np.random.default_rng(3).uniform(-1, 50, (8, 8, 4)).astype(np.float32)
    write(src, pixels)
    assert apply(capsys, src, "-o", out, *LIGHTS) == (0, [])
    _, before = read(src)
    spec, after = read(out)
    assert spec.format in ("half", "float") and after[..., 3].tobytes() == before[..., 3].tobytes()
    np.testing.assert_allclose(after[..., :3], relit_linear(before).astype(np.float16), rtol=1e-3)
    with_z = tmp_path / "z.exr"
    write(with_z, np.ones((8, 8, 5), np.float32), names=("R", "G", "B", "A", "Z"))
    code, err = apply(capsys, with_z, "-o", tmp_path / "z.tif", *LIGHTS)
    assert code == 1 and "names of channels Z lost" in err[0]


@pytest.mark.parametrize("tiled", [False, True], ids=["streamed", "whole"])
def test_nan_and_inf_are_kept_bit_for_bit(tmp_path, capsys, tiled):
    """classical: a diagonal matrix, each channel scaled alone, NaN and Inf (payloads too) kept; the
    finite channels of those pixels relit. bilinear: a full matrix, the pixel's colour kept whole."""
    pixels = np.full((6, 8, 4), 0.5, np.float16)
    pixels[0, 0, 0], pixels[0, 1, 1], pixels[0, 2, 2], pixels[1, 0, :2] = np.inf, np.nan, -np.inf, (np.nan, np.inf)
    bits = pixels.view(np.uint16)
    bits[2, 0, 0], bits[2, 1, 1] = 0x7E01, 0xFC01  # NaNs with payloads
    src = tmp_path / "nonfinite.exr"
    write(src, pixels.astype(np.float32), tiled=tiled)
    _, stored = read(src, "half")
    stored = stored.view(np.uint16)
    assert stored[2, 0, 0] == 0x7E01  # the fixture holds what we meant
    bad = ~np.isfinite(stored.view(np.float16)[..., :3])
    for method, diagonal in (("classical", True), ("bilinear", False)):
        out = tmp_path / f"{method}.exr"
        assert apply(capsys, src, "-o", out, *LIGHTS, "--method", method) == (0, [])
        _, got = read(out, "half")
        got = got.view(np.uint16)
        assert (got[..., :3][bad] == stored[..., :3][bad]).all()  # every NaN and Inf as it was
        pixel_bad = bad.any(axis=-1)
        finite_of_bad = (~bad) & pixel_bad[..., None]
        assert (got[..., :3][finite_of_bad] != stored[..., :3][finite_of_bad]).any() == diagonal
        assert (got[..., :3][~pixel_bad] != stored[..., :3][~pixel_bad]).all()  # the rest relit
        assert (got[..., 3] == stored[..., 3]).all()


def test_allow_loss_kinds_are_checked():
    from relight.request import LOSS_KINDS, parse_allow_loss

    assert parse_allow_loss(["clip", "quantize,alpha"]) == ("alpha", "clip", "quantise")
    assert parse_allow_loss("all") == LOSS_KINDS
    with pytest.raises(relight.errors.UsageError, match="unknown kind 'blur'"):
        parse_allow_loss("clip,blur")


def test_an_rgba_png_is_relit_as_straight_colour(tmp_path, capsys):
    """PNG colour is straight: each value is decoded, relit and encoded as it is, alpha copied (README, Alpha)."""
    src, out = tmp_path / "in.png", tmp_path / "out.png"
    y, x = np.mgrid[0:8, 0:8] / 7.0
    pixels = np.stack([0.1 + 0.3 * x, 0.2 + 0.3 * y, 0.3 + 0.2 * x * y, 0.25 + 0.5 * y], axis=-1).astype(np.float32)
    h, w, _ = pixels.shape
    spec = oiio.ImageSpec(w, h, 4, "uint8")
    spec.attribute("oiio:UnassociatedAlpha", 1)  # the values above are straight: stored as they are
    writer = oiio.ImageOutput.create(str(src))
    assert writer.open(str(src), spec) and writer.write_image(pixels) and writer.close()
    _, stored = read(src, straight=True)
    assert apply(capsys, src, "-o", out, *LIGHTS) == (0, [])
    _, got = read(out, straight=True)
    linear = colour.cctf_decoding(stored[..., :3].astype(np.float64), function="sRGB")
    expected = colour.cctf_encoding(relit_linear(linear), function="sRGB")
    np.testing.assert_allclose(got[..., :3], expected, atol=0.6 / 255)
    assert got[..., 3].tobytes() == stored[..., 3].tobytes()


def test_a_batch_names_each_frames_loss(hdr, tmp_path, capsys):
    src, _ = hdr
    for frame in (1, 2):
        (tmp_path / f"shot.{frame:04d}.exr").write_bytes(src.read_bytes())
    pattern, out = tmp_path / "shot.####.exr", tmp_path / "out" / "shot.####.jpg"
    code, err = apply(capsys, pattern, "-o", out, *LIGHTS, "--allow-loss", "all", "-q")
    assert code == 0, err
    notes = [line for line in err if "lossy output" in line]
    assert len(notes) == 2 and all("alpha dropped (33.3% of pixels not opaque)" in n for n in notes)
    assert sorted(p.name for p in (tmp_path / "out").iterdir() if not p.name.startswith(".")) == [
        "shot.0001.jpg",
        "shot.0002.jpg",
    ]


def test_rgbe_holds_no_negative_values(tmp_path, capsys):
    """An HDR (RGBE) file relit into a colour its working space gives negative components to."""
    src = tmp_path / "in.hdr"
    write(src, np.tile(np.array([0.02, 0.05, 0.9], np.float32), (4, 4, 1)), fmt="float", names=("R", "G", "B"))
    code, err = apply(capsys, src, "-o", tmp_path / "out.hdr", "--from", "D65", "--to", "1,0.05,0.05")
    assert code == 1 and "100% of pixels clipped at 0 (RGBE)" in err[0], err


@pytest.mark.parametrize("jobs", [1, 2])
def test_a_lossy_frame_fails_only_itself(tmp_path, capsys, jobs):
    """Three sRGB PNG frames, the second with whites a yellower light takes above 1: that frame is refused
    (clip) and named, the other two are written, the summary counts one failure, the exit is 1."""
    for frame in (1, 2, 3):
        pixels = np.full((8, 8, 3), 0.4, np.float32)
        if frame == 2:
            pixels[:2] = 1.0
        write(tmp_path / f"shot.{frame:04d}.png", pixels, fmt="uint8")
    out = tmp_path / "out"
    code, err = apply(capsys, tmp_path / "shot.####.png", "-o", out / "shot.####.png", *LIGHTS, "--jobs", jobs)
    assert code == 1, err
    refused = [line for line in err if "would lose data" in line]
    assert len(refused) == 1 and "shot.0002.png" in refused[0] and "25% of pixels clipped" in refused[0], err
    assert "3 frames: 2 done, 1 failed" in err[-1], err
    assert sorted(p.name for p in out.iterdir() if p.suffix == ".png") == ["shot.0001.png", "shot.0003.png"]
    assert not [p for p in out.iterdir() if ".tmp" in p.name]


def _half_file(path, layout, pixels):
    """A half RGB EXR of ``pixels``: scanline (streamed), tiled (read whole) or with a uint32 id channel
    above 2**24 (through the OpenEXR bindings)."""
    if layout == "ids":
        import OpenEXR

        channels = {c: pixels[..., k].astype(np.float16) for k, c in enumerate("RGB")}
        channels["id"] = np.full(pixels.shape[:2], 2**31 + 7, np.uint32)
        OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION}, channels).write(str(path))
    else:
        write(path, pixels, names=("R", "G", "B"), tiled=layout == "tiled")


@pytest.mark.parametrize("layout", ["streamed", "tiled", "ids"])
def test_half_values_relit_past_65504_are_an_overflow(tmp_path, capsys, layout):
    """60000 in a half file is exact; a red gain of 1.2 makes it 72000, which half stores as Inf: refused
    (nothing written), then with --allow-loss overflow written as Inf and named with its share. 40000
    becomes 48000 (no loss); Inf and NaN in the input stay as they were and count for nothing."""
    pixels = np.full((8, 8, 3), 0.5, np.float32)
    pixels[0, :2, 0] = 60000.0  # 2 of 64 pixels overflow: 3.12%
    pixels[1, 0, 0] = 40000.0
    pixels[2, 0, :] = (np.inf, np.nan, -np.inf)
    src, out = tmp_path / "in.exr", tmp_path / "out.exr"
    _half_file(src, layout, pixels)
    gain = ["--from", "1,1,1", "--to", "1.2,1,1", "--method", "classical", "--space", "lin_rec709"]
    code, err = apply(capsys, src, "-o", out, *gain)
    assert code == 1 and len(err) == 1, err
    assert "3.12% of pixels above half's largest value 65504, written as Inf" in err[0], err
    assert "--allow-loss overflow to accept it" in err[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.exr"]  # nothing written, no temporary

    code, err = apply(capsys, src, "-o", out, *gain, "--allow-loss", "overflow")
    assert code == 0 and len(err) == 1 and "lossy output (--allow-loss): 3.12% of pixels above" in err[0], err
    _, got = read(out)
    assert np.isposinf(got[0, :2, 0]).all() and got[1, 0, 0] == 48000.0
    assert np.isposinf(got[2, 0, 0]) and np.isnan(got[2, 0, 1]) and np.isneginf(got[2, 0, 2])
    np.testing.assert_allclose(got[3:, :, 0], 0.6, rtol=1e-3)


@pytest.mark.parametrize("compression", ["zip", "none"])  # streamed, and held whole by the OpenEXR bindings
def test_a_float_layer_past_65504_is_no_overflow_beside_a_half_one(tmp_path, capsys, compression):
    """Only a half channel can overflow: float RGB relit to 72000 beside a half ``diffuse`` layer is no loss,
    whichever way the file is relit."""
    pixels = np.full((8, 8, 6), 0.5, np.float32)
    pixels[0, :2, 0] = 60000.0
    spec = oiio.ImageSpec(8, 8, 6, "float")
    spec.channelnames = ("R", "G", "B", "diffuse.R", "diffuse.G", "diffuse.B")
    spec.channelformats = (oiio.FLOAT,) * 3 + (oiio.HALF,) * 3
    spec.attribute("compression", compression)
    src, out = tmp_path / "in.exr", tmp_path / "out.exr"
    o = oiio.ImageOutput.create(str(src))
    assert o.open(str(src), spec) and o.write_image(pixels) and o.close()
    gain = ["--from", "1,1,1", "--to", "1.2,1,1", "--method", "classical", "--space", "lin_rec709"]
    assert apply(capsys, src, "-o", out, *gain) == (0, [])
    _, got = read(out)
    assert got[0, 0, 0] == 72000.0 and got[3, 3, 3] == np.float32(np.float16(0.6))


@pytest.mark.parametrize("layout", ["streamed", "tiled"])
def test_non_finite_inputs_are_no_overflow(tmp_path, capsys, layout):
    """A half file holding Inf and NaN and values up to 65504, relit by gains below 1: nothing is lost."""
    pixels = np.full((8, 8, 3), 65504.0, np.float32)
    pixels[0, 0, :] = (np.inf, np.nan, -np.inf)
    src = tmp_path / "in.exr"
    _half_file(src, layout, pixels)
    gain = ["--from", "1,1,1", "--to", "0.9,1,0.8", "--method", "classical", "--space", "lin_rec709"]
    assert apply(capsys, src, "-o", tmp_path / "out.exr", *gain) == (0, [])
