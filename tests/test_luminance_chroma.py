"""Luminance/chroma EXRs (OpenEXR's RgbaYca: Y, RY, BY sampled 2x2; issue 26): decoded to RGB with the file's
chromaticities as OpenEXR's ImfRgbaYca does, relit and written as RGB; ``relight info`` reads their header.

Neither the OpenEXR bindings nor OpenImageIO write sub-sampled channels, so the test writes the file
itself (a plain uncompressed scanline EXR, byte for byte as the OpenEXR file layout gives it) and reads
it back with the OpenEXR bindings, which must see exactly the planes written.
"""

from __future__ import annotations

import struct

import numpy as np
import pytest

OpenEXR = pytest.importorskip("OpenEXR")

from relight.cli import main as cli_main  # noqa: E402
from relight.files.luminance_chroma import luminance_weights  # noqa: E402

AP0 = (0.7347, 0.2653, 0.0, 1.0, 0.0001, -0.077, 0.32168, 0.33767)


def _attr(name, kind, data):
    return name.encode() + b"\0" + kind.encode() + b"\0" + struct.pack("<i", len(data)) + data


def write_yc(path, planes: dict, chromaticities=None):
    """A scanline, uncompressed EXR of ``planes`` ({name: (array, sampling)}), channels in name order."""
    names = sorted(planes)
    h, w = planes["Y"][0].shape
    chlist = b"".join(n.encode() + b"\0" + struct.pack("<iB3xii", 1, 0, planes[n][1], planes[n][1]) for n in names)
    box = struct.pack("<iiii", 0, 0, w - 1, h - 1)
    attrs = [
        _attr("channels", "chlist", chlist + b"\0"),
        _attr("compression", "compression", b"\0"),
        _attr("dataWindow", "box2i", box),
        _attr("displayWindow", "box2i", box),
        _attr("lineOrder", "lineOrder", b"\0"),
        _attr("pixelAspectRatio", "float", struct.pack("<f", 1)),
        _attr("screenWindowCenter", "v2f", struct.pack("<ff", 0, 0)),
        _attr("screenWindowWidth", "float", struct.pack("<f", 1)),
    ]
    if chromaticities is not None:
        attrs.append(_attr("chromaticities", "chromaticities", struct.pack("<8f", *chromaticities)))
    head = b"\x76\x2f\x31\x01" + struct.pack("<i", 2) + b"".join(attrs) + b"\0"
    chunks = []
    for y in range(h):
        data = b"".join(planes[n][0][y // planes[n][1]].astype("<f2").tobytes() for n in names if y % planes[n][1] == 0)
        chunks.append(struct.pack("<ii", y, len(data)) + data)
    offsets, at = [], len(head) + 8 * h
    for chunk in chunks:
        offsets.append(at)
        at += len(chunk)
    path.write_bytes(head + struct.pack(f"<{h}Q", *offsets) + b"".join(chunks))


def encode_yc(rgb: np.ndarray, chromaticities) -> dict:
    """OpenEXR's RGBtoYCA: Y = yw . rgb, RY = (R - Y) / Y, BY = (B - Y) / Y; chroma kept at even pixels."""
    yw = luminance_weights(chromaticities)
    y = rgb @ yw
    ry, by = (rgb[..., 0] - y) / y, (rgb[..., 2] - y) / y
    return {"Y": (y.astype(np.float16), 1), "RY": (ry[::2, ::2].astype(np.float16), 2),
            "BY": (by[::2, ::2].astype(np.float16), 2)}  # fmt: skip


def smooth_rgb(h=16, w=24):
    """Colour constant over the image and a luminance ramp: chroma that the 2x2 sampling keeps exactly."""
    ramp = np.linspace(0.2, 3.0, h * w).reshape(h, w, 1)
    return ramp * np.array([0.9, 0.5, 0.3])


def run(*argv, capsys):
    code = cli_main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out, [line for line in captured.err.splitlines() if line]


@pytest.mark.parametrize("chroma", [None, AP0], ids=["rec709", "ap0"])
def test_yc_file_is_relit_as_its_rgb_is(tmp_path, capsys, chroma):
    rgb = smooth_rgb()
    planes = encode_yc(rgb, chroma or (0.64, 0.33, 0.30, 0.60, 0.15, 0.06, 0.3127, 0.3290))
    src = tmp_path / "yc.exr"
    write_yc(src, planes, chroma)
    seen = OpenEXR.File(str(src), separate_channels=True).channels()  # the bindings read what was written
    assert seen["RY"].pixels.shape == (8, 12) and seen["RY"].xSampling == 2
    np.testing.assert_array_equal(seen["Y"].pixels, planes["Y"][0])
    # the same colours as an RGB file (what RgbaInputFile would give), relit the same way
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    if chroma is not None:
        header["chromaticities"] = chroma
    rgb_src = tmp_path / "rgb.exr"
    OpenEXR.File(header, {c: rgb[..., i].astype(np.float16) for i, c in enumerate("RGB")}).write(str(rgb_src))
    code, _, err = run("apply", src, "-o", tmp_path / "o.exr", "--from", "D65", "--to", "A", capsys=capsys)
    assert code == 0 and any("luminance/chroma" in line for line in err), err
    assert run("apply", rgb_src, "-o", tmp_path / "r.exr", "--from", "D65", "--to", "A", capsys=capsys)[0] == 0
    got = OpenEXR.File(str(tmp_path / "o.exr"), separate_channels=True).channels()
    want = OpenEXR.File(str(tmp_path / "r.exr"), separate_channels=True).channels()
    assert set(got) == {"R", "G", "B"}
    for c in "RGB":  # within the half steps of Y, RY, BY and of the outputs
        np.testing.assert_allclose(got[c].pixels.astype(np.float32), want[c].pixels.astype(np.float32), rtol=4e-3)
    if chroma is not None:
        np.testing.assert_allclose(dict(OpenEXR.File(str(tmp_path / "o.exr")).header())["chromaticities"], chroma,
                                   atol=1e-6)  # fmt: skip


def test_luminance_only_file_is_grey(tmp_path, capsys):
    src = tmp_path / "y.exr"
    write_yc(src, {"Y": (np.full((4, 6), 0.5, np.float16), 1)})
    code, _, err = run("apply", src, "-o", tmp_path / "o.exr", "--from", "D65", "--to", "D65", capsys=capsys)
    assert code == 0, err
    got = OpenEXR.File(str(tmp_path / "o.exr"), separate_channels=True).channels()
    for c in "RGB":
        np.testing.assert_allclose(got[c].pixels.astype(np.float32), 0.5, rtol=2e-3)


def test_info_reads_a_yc_header(tmp_path, capsys):
    src = tmp_path / "yc.exr"
    write_yc(src, encode_yc(smooth_rgb(), (0.64, 0.33, 0.30, 0.60, 0.15, 0.06, 0.3127, 0.3290)))
    code, out, err = run("info", src, capsys=capsys)
    assert code == 0, err
    assert "24x16, scanlineimage, none" in out and "RY (sampled 2x2)" in out and "luminance/chroma" in out
