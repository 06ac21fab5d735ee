"""32-bit integer channels beside half and float ones, kept exactly in every part (relight.files.exr).

The files are written with the OpenEXR bindings (OpenImageIO cannot write such an ID above 2**24: it
converts through float32); the outputs are read back with the bindings (the IDs, in their own type) and
with OpenImageIO (the colour), and compared with the relight matrix applied here, per pixel.
"""

from __future__ import annotations

import warnings

import numpy as np
import OpenEXR
import OpenImageIO as oiio

import relight
from relight import cli

FROM, TO = "0.4,0.9,1.0", "1.0,0.9,0.1"
# IDs a float32 round trip changes (2**24 + 1, odd values near 2**32) and the edges of uint32.
EDGE_IDS = np.array([0, 1, 2**24 - 1, 2**24, 2**24 + 1, 2**31 + 12345, 2**32 - 2, 2**32 - 1], dtype=np.uint32)


def main(*args, capsys):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no Python warning may reach the user
        code = cli.main([str(a) for a in args])
    return code, [line for line in capsys.readouterr().err.splitlines() if line.strip()]


def ids(rng, shape):
    values = rng.integers(2**24, 2**32, size=shape, dtype=np.uint64).astype(np.uint32)
    values.flat[: EDGE_IDS.size] = EDGE_IDS
    return values


def tile(size=16):
    description = OpenEXR.TileDescription()
    description.xSize = description.ySize = size
    description.mode = OpenEXR.ONE_LEVEL
    return description


def two_parts(path, rng):
    """Part "beauty": scanline ZIP, RGBA half, Z float, objectId uint32. Part "aov": tiled PIZ, an offset data
    window, diffuse.RGB float and a crypto-style uint32 hash. Returns {part name: {channel: array}}."""
    h, w = 21, 34
    beauty = {c: (rng.random((h, w)) * 4).astype(np.float16) for c in "RGBA"}
    beauty["Z"] = rng.random((h, w), dtype=np.float32) * 100
    beauty["objectId"] = ids(rng, (h, w))
    aov = {f"diffuse.{c}": (rng.random((h, w)) * 2).astype(np.float32) for c in "RGB"}
    aov["hash"] = ids(rng, (h, w))
    window = (np.array([5, -3], dtype=np.int32), np.array([5 + w - 1, -3 + h - 1], dtype=np.int32))
    headers = [
        {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage, "renderer": "test-render 1.0"},
        {
            "compression": OpenEXR.PIZ_COMPRESSION,
            "type": OpenEXR.tiledimage,
            "tiles": tile(),
            "dataWindow": window,  # the display window is shared by the parts of a file
        },
    ]
    # (a copy of each dict: the bindings replace its arrays by Channel objects)
    parts = [OpenEXR.Part(headers[0], dict(beauty), "beauty"), OpenEXR.Part(headers[1], dict(aov), "aov")]
    OpenEXR.File(parts).write(str(path))
    return {"beauty": beauty, "aov": aov}


def read_bindings(path):
    exr = OpenEXR.File(str(path), separate_channels=True)
    return {p.name(): ({k: c.pixels for k, c in p.channels.items()}, p.header) for p in exr.parts}


def relit(channels, names, matrix):
    """The relight computed here: float32 RGB times the matrix, rounded to each channel's type."""
    rgb = np.stack([channels[n].astype(np.float32) for n in names], axis=-1)
    out = rgb @ matrix.T.astype(np.float32)
    return [out[..., k].astype(channels[n].dtype) for k, n in enumerate(names)]


def test_ids_above_2_24_beside_half_and_float_are_kept_in_every_part(tmp_path, rng, capsys):
    src, dst = tmp_path / "ids.exr", tmp_path / "relit.exr"
    written = two_parts(src, rng)
    assert oiio.ImageInput.open(str(src)).spec().channelformats  # OpenImageIO sees the mixed types too

    code, err = main("apply", src, "-o", dst, "--from", FROM, "--to", TO, capsys=capsys)
    assert code == 0 and err == []

    matrix = relight.plan_relight(FROM, TO, input_space="lin_rec709").matrix
    got = read_bindings(dst)
    assert list(got) == ["beauty", "aov"]
    for part, names, ulp in (("beauty", "RGB", 2**-10), ("aov", [f"diffuse.{c}" for c in "RGB"], 2**-22)):
        channels, header = got[part]
        for name, expected in zip(names, relit(written[part], list(names), matrix), strict=True):
            assert channels[name].dtype == expected.dtype
            np.testing.assert_allclose(channels[name], expected, rtol=ulp, atol=1e-6)
            assert not np.array_equal(channels[name], written[part][name])  # relit, not copied
        for name in written[part].keys() - set(names):  # IDs, Z, alpha: bit for bit, in their own type
            assert channels[name].dtype == written[part][name].dtype
            assert channels[name].tobytes() == written[part][name].tobytes(), name
        assert header["colorInteropID"] == "lin_rec709_scene" and header["relight:method"] == "bilinear"
    assert got["beauty"][1]["renderer"] == "test-render 1.0"
    assert got["aov"][1]["type"] == OpenEXR.tiledimage and got["aov"][1]["compression"] == OpenEXR.PIZ_COMPRESSION
    np.testing.assert_array_equal(got["aov"][1]["dataWindow"][0], [5, -3])
    # OpenImageIO reads the result as an ordinary two-part file
    inp = oiio.ImageInput.open(str(dst))
    assert inp.seek_subimage(1, 0) and inp.spec().tile_width == 16
    inp.close()


def test_the_exact_path_relights_as_the_openimageio_path_does(tmp_path, rng, capsys):
    """IDs below 2**24 go either way: the bindings' output equals OpenImageIO's whole-image path's."""
    from relight.files import exr
    from relight.files.io import read_header, read_image, write_image
    from relight.files.pipeline import apply_to_channels

    src = tmp_path / "small_ids.exr"
    h, w = 12, 40
    channels = {c: (rng.random((h, w)) * 8).astype(np.float16) for c in "RGB"}
    channels["id"] = rng.integers(0, 2**24, size=(h, w), dtype=np.uint32)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    OpenEXR.File(header, dict(channels)).write(str(src))
    assert exr.handles(*read_header(src))

    code, _ = main("apply", src, "-o", tmp_path / "exact.exr", "--from", FROM, "--to", TO, capsys=capsys)
    assert code == 0
    # the same relight through OpenImageIO (exact here: every ID is below 2**24)
    image = read_image(src)
    apply_to_channels(image.parts[0].pixels, [0, 1, 2], relight.plan_relight(FROM, TO, input_space="lin_rec709").matrix)
    write_image(tmp_path / "oiio.exr", image)
    (a, _), (b, _) = (next(iter(read_bindings(tmp_path / name).values())) for name in ("exact.exr", "oiio.exr"))
    for name in "RGB":
        assert a[name].tobytes() == b[name].tobytes(), name
    assert a["id"].tobytes() == b["id"].tobytes() == channels["id"].tobytes()


def test_a_mip_mapped_file_with_ids_above_2_24_is_refused_whole(tmp_path, capsys):
    """The bindings write no MIP levels and OpenImageIO no exact ID above 2**24 beside half: one line, no file."""
    src, dst = tmp_path / "tex.exr", tmp_path / "out.exr"
    spec = oiio.ImageSpec(32, 32, 4, "half")
    spec.channelnames = ("R", "G", "B", "id")
    spec.channelformats = (oiio.HALF,) * 3 + (oiio.UINT32,)
    spec.tile_width = spec.tile_height = 16
    spec.attribute("textureformat", "Plain Texture")
    out, size, mode = oiio.ImageOutput.create(str(src)), 32, "Create"
    while size:  # six MIP levels, 32x32 to 1x1
        level = oiio.ImageSpec(spec)
        level.width = level.height = level.full_width = level.full_height = size
        pixels = np.full((size, size, 4), 0.5, np.float32)
        pixels[..., 3] = 1.0  # a float written to a uint channel is normalised: the ID 2**32 - 1
        assert out.open(str(src), level, mode) and out.write_image(pixels), out.geterror()
        size, mode = size // 2, "AppendMIPLevel"
    out.close()
    del out  # OpenImageIO finishes a MIP-mapped file when its writer goes
    assert oiio.ImageInput.open(str(src)).read_image(0, 0, 3, 4, "uint").max() == 2**32 - 1

    code, err = main("apply", src, "-o", dst, "--from", FROM, "--to", TO, capsys=capsys)
    assert code == 1 and len(err) == 1
    assert str(src) in err[0] and "2**24" in err[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tex.exr"]
