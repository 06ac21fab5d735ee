"""Deep EXRs relit per sample (relight.files.exr): scanline and tiled files written with OpenImageIO's deep API,
relit by ``relight apply``, read back with OpenImageIO's deep API and checked sample by sample against the
relight matrix applied here in float64; sample counts, alpha, Z, ZBack and IDs bit for bit."""

from __future__ import annotations

import warnings

import numpy as np
import OpenImageIO as oiio
import pytest

import relight
from relight import cli

FROM, TO = "D65", "A"
NAMES = ("R", "G", "B", "A", "Z", "ZBack", "id")
TYPES = ("half", "half", "half", "half", "float", "float", "uint")


def deep_file(path, rng, *, tiled: bool, width=23, height=17):
    """Between 0 and 4 samples a pixel (some pixels empty), random colour, IDs above 2**24.
    Returns (counts, {channel: list of per-pixel sample arrays}) as written."""
    spec = oiio.ImageSpec(width, height, len(NAMES), oiio.HALF)
    spec.channelnames = NAMES
    spec.channelformats = tuple(oiio.TypeDesc(t) for t in TYPES)
    spec.deep = True
    spec.attribute("compression", "zips")
    spec.attribute("renderer", "deep-test")
    if tiled:
        spec.tile_width = spec.tile_height = 16
    deep = oiio.DeepData()
    deep.init(spec)
    counts = rng.integers(0, 5, size=width * height)
    written = {name: [] for name in NAMES}
    for pixel, n in enumerate(counts):
        deep.set_samples(pixel, int(n))
        z = np.sort(rng.random(n) * 100).astype(np.float32)
        values = {
            "R": (rng.random(n) * 4).astype(np.float16),
            "G": (rng.random(n) * 4).astype(np.float16),
            "B": (rng.random(n) * 4).astype(np.float16),
            "A": rng.random(n).astype(np.float16),
            "Z": z,
            "ZBack": z + np.float32(0.5),
            "id": rng.integers(2**24 + 1, 2**32, size=n, dtype=np.uint64).astype(np.uint32),
        }
        for c, name in enumerate(NAMES):
            written[name].append(values[name])
            for s, v in enumerate(values[name]):
                if name == "id":
                    deep.set_deep_value_uint(pixel, c, s, int(v))
                else:
                    deep.set_deep_value(pixel, c, s, float(v))
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), spec) and out.write_deep_image(deep), out.geterror()
    out.close()
    return counts, written


def read_deep(path):
    inp = oiio.ImageInput.open(str(path))
    spec = oiio.ImageSpec(inp.spec())
    deep = inp.read_native_deep_image(0, 0)
    inp.close()
    index = {name: c for c, name in enumerate(spec.channelnames)}
    counts = np.array([deep.samples(p) for p in range(spec.width * spec.height)])
    values = {}
    for name, c in index.items():
        get = deep.deep_value_uint if name == "id" else deep.deep_value
        values[name] = [[get(p, c, s) for s in range(n)] for p, n in enumerate(counts)]
    return spec, counts, values


@pytest.mark.parametrize("tiled", [False, True], ids=["scanline", "tiled"])
def test_every_sample_is_relit_and_every_other_channel_kept(tmp_path, rng, capsys, tiled):
    src, dst = tmp_path / "deep.exr", tmp_path / "relit.exr"
    counts, written = deep_file(src, rng, tiled=tiled)

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        code = cli.main(["apply", str(src), "-o", str(dst), "--from", FROM, "--to", TO])
    assert code == 0, capsys.readouterr().err

    spec, got_counts, got = read_deep(dst)
    assert spec.deep and (spec.tile_width == 16) == tiled and spec.getattribute("compression") == "zips"
    assert tuple(spec.channelnames) == NAMES and tuple(map(str, spec.channelformats)) == TYPES
    assert spec.getattribute("renderer") == "deep-test" and spec.getattribute("relight:method") == "bilinear"
    np.testing.assert_array_equal(got_counts, counts)
    for name in ("A", "Z", "ZBack", "id"):  # bit for bit: as read through the same API as written
        dtype = written[name][0].dtype
        for p in np.flatnonzero(counts):
            assert np.asarray(got[name][p], dtype).tobytes() == written[name][p].tobytes(), (name, p)

    matrix = relight.plan_relight(FROM, TO, input_space="lin_rec709").matrix  # float64
    relit = samples = 0
    for p in np.flatnonzero(counts):
        before = np.stack([written[c][p].astype(np.float64) for c in "RGB"], axis=-1)
        expected = (before @ matrix.T).astype(np.float16).astype(np.float64)
        after = np.stack([np.asarray(got[c][p], np.float64) for c in "RGB"], axis=-1)
        np.testing.assert_allclose(after, expected, rtol=2**-10, atol=2**-24)  # one half ulp
        relit += int(np.any(after != before))
        samples += len(before)
    assert samples == counts.sum() > 0 and relit == np.count_nonzero(counts)  # every pixel with samples changed


def test_a_deep_file_and_an_image_map_light_is_one_line(tmp_path, rng, capsys):
    src, light = tmp_path / "deep.exr", tmp_path / "light.exr"
    deep_file(src, rng, tiled=False, width=8, height=6)
    buf = oiio.ImageBuf(oiio.ImageSpec(8, 6, 3, oiio.FLOAT))
    oiio.ImageBufAlgo.fill(buf, (0.5, 0.6, 0.7))
    assert buf.write(str(light))
    code = cli.main(["apply", str(src), "-o", str(tmp_path / "out.exr"), "--from", FROM, "--to", str(light)])
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert code == 1 and len(err) == 1 and "image-map light" in err[0] and str(src) in err[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["deep.exr", "light.exr"]


def test_a_file_mixing_a_deep_part_and_a_flat_part_with_exact_ids(tmp_path, rng, capsys):
    """Written with the OpenEXR bindings (OpenImageIO writes no such file): the deep part relit per sample,
    the flat part's IDs above 2**24 bit for bit."""
    import OpenEXR

    src, dst = tmp_path / "mixed.exr", tmp_path / "relit.exr"
    h, w = 9, 13
    counts = rng.integers(0, 4, size=(h, w))

    def per_pixel(dtype, scale=1.0):
        pixels = np.empty((h, w), dtype=object)
        for y, x in np.ndindex(h, w):
            pixels[y, x] = (rng.random(counts[y, x]) * scale).astype(dtype) if counts[y, x] else None
        return pixels

    deep = {"R": per_pixel(np.float16, 4), "G": per_pixel(np.float16, 4), "B": per_pixel(np.float16, 4),
            "A": per_pixel(np.float16), "Z": per_pixel(np.float32, 100)}  # fmt: skip
    flat = {c: (rng.random((h, w)) * 4).astype(np.float16) for c in "RGB"}
    flat["id"] = rng.integers(2**24 + 1, 2**32, size=(h, w), dtype=np.uint64).astype(np.uint32)
    parts = [
        OpenEXR.Part({"type": OpenEXR.deepscanline, "compression": OpenEXR.ZIPS_COMPRESSION}, dict(deep), "deep"),
        OpenEXR.Part({"type": OpenEXR.scanlineimage, "compression": OpenEXR.ZIP_COMPRESSION}, dict(flat), "flat"),
    ]
    OpenEXR.File(parts).write(str(src))

    code = cli.main(["apply", str(src), "-o", str(dst), "--from", FROM, "--to", TO])
    assert code == 0, capsys.readouterr().err

    got = OpenEXR.File(str(dst), separate_channels=True).parts
    matrix = relight.plan_relight(FROM, TO, input_space="lin_rec709").matrix
    relit_deep = {k: c.pixels for k, c in got[0].channels.items()}
    for y, x in np.ndindex(h, w):
        if not counts[y, x]:
            assert all(relit_deep[c][y, x] is None or relit_deep[c][y, x].size == 0 for c in "RGBAZ")
            continue
        before = np.stack([deep[c][y, x].astype(np.float64) for c in "RGB"], axis=-1)
        expected = (before @ matrix.T).astype(np.float16)
        for k, c in enumerate("RGB"):
            np.testing.assert_allclose(relit_deep[c][y, x], expected[:, k], rtol=2**-10, atol=2**-24)
        for c in "AZ":
            assert relit_deep[c][y, x].tobytes() == deep[c][y, x].tobytes()
    relit_flat = {k: c.pixels for k, c in got[1].channels.items()}
    assert relit_flat["id"].dtype == np.uint32 and relit_flat["id"].tobytes() == flat["id"].tobytes()
    expected = np.stack([flat[c].astype(np.float32) for c in "RGB"], axis=-1) @ matrix.T.astype(np.float32)
    np.testing.assert_allclose(relit_flat["R"], expected[..., 0].astype(np.float16), rtol=2**-10, atol=1e-6)


def test_a_sample_relit_past_half_range_is_an_overflow(tmp_path, capsys):
    """One sample of 60000 in a half deep file, relit with a red gain of 1.2 (72000: Inf in half): refused
    with its share and nothing written; with --allow-loss overflow written as Inf, the other samples relit."""
    spec = oiio.ImageSpec(4, 4, 4, oiio.HALF)
    spec.channelnames = ("R", "G", "B", "Z")
    spec.channelformats = tuple(oiio.TypeDesc(t) for t in ("half", "half", "half", "float"))
    spec.deep = True
    deep = oiio.DeepData()
    deep.init(spec)
    for pixel in range(16):
        deep.set_samples(pixel, 1)
        for c, v in enumerate((60000.0 if pixel == 5 else 0.5, 0.5, 0.5, float(pixel))):
            deep.set_deep_value(pixel, c, 0, v)
    src, dst = tmp_path / "deep.exr", tmp_path / "relit.exr"
    out = oiio.ImageOutput.create(str(src))
    assert out.open(str(src), spec) and out.write_deep_image(deep), out.geterror()
    out.close()
    gain = ["--from", "1,1,1", "--to", "1.2,1,1", "--method", "classical", "--space", "lin_rec709"]
    assert cli.main(["apply", str(src), "-o", str(dst), *gain]) == 1
    err = capsys.readouterr().err
    assert "6.25% of pixels above half's largest value 65504, written as Inf" in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["deep.exr"]  # nothing written, no temporary
    assert cli.main(["apply", str(src), "-o", str(dst), *gain, "--allow-loss", "overflow"]) == 0
    assert "lossy output (--allow-loss)" in capsys.readouterr().err
    _, counts, got = read_deep(dst)
    assert (counts == 1).all() and np.isposinf(got["R"][5][0])
    assert [got["R"][p][0] for p in range(16) if p != 5] == pytest.approx([0.6] * 15, rel=1e-3)
    assert [got["Z"][p][0] for p in range(16)] == [float(p) for p in range(16)]
