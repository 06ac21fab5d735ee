"""``relight info`` reads headers only: parts and MIP levels told apart, no pixel decoded.

The memory check runs ``relight info`` in a process of its own on an 8K float RGBA EXR (written by the
OpenEXR bindings, uncompressed so that the fixture is quick to make: 506 MiB decoded) and on a tiny
one, and compares the peak resident memory each process reports (``resource.getrusage``'s
``ru_maxrss``): reading the headers costs the same for both. (Decoding the 8K file, as ``relight info``
did before, took 1.1 GB.)
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import OpenEXR
import OpenImageIO as oiio

from relight.cli import main

PEAK = r"""
import json, resource, sys
from relight.cli import main
code = main(["info", sys.argv[1]])
print(json.dumps({"code": code, "peak_kib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss}))
"""


def info_peak(path) -> int:
    """Peak resident memory of ``relight info PATH`` in a process of its own, in bytes."""
    res = subprocess.run([sys.executable, "-c", PEAK, str(path)], capture_output=True, text=True, timeout=120)
    result = json.loads(res.stdout.splitlines()[-1])
    assert result["code"] == 0, res.stderr
    return result["peak_kib"] * 1024


def test_info_on_an_8k_float_exr_decodes_no_pixel(tmp_path):
    w, h = 7680, 4320
    big, small = tmp_path / "8k.exr", tmp_path / "small.exr"
    for path, (width, height) in ((big, (w, h)), (small, (8, 8))):
        header = {"compression": OpenEXR.NO_COMPRESSION, "type": OpenEXR.scanlineimage}
        with OpenEXR.File(header, {"RGBA": np.zeros((height, width, 4), np.float32)}) as f:
            f.write(str(path))
    decoded = w * h * 4 * 4
    extra = info_peak(big) - info_peak(small)
    big.unlink()  # half a gigabyte: not left for the rest of the run
    assert extra < decoded / 50, (
        f"relight info took {extra / 2**20:.0f} MiB more for {decoded / 2**20:.0f} MiB of pixels"
    )


def test_parts_and_mip_levels_are_told_apart(tmp_path, capsys):
    texture, parts = tmp_path / "tex.exr", tmp_path / "parts.exr"
    spec = oiio.ImageSpec(16, 16, 3, "half")
    spec.attribute("textureformat", "Plain Texture")
    spec.tile_width = spec.tile_height = 16
    out = oiio.ImageOutput.create(str(texture))
    for size in (16, 8, 4, 2, 1):
        level = oiio.ImageSpec(spec)
        level.width = level.height = level.full_width = level.full_height = size
        assert out.open(str(texture), level, "AppendMIPLevel" if size < 16 else "Create"), out.geterror()
        assert out.write_image(np.full((size, size, 3), 0.5, np.float32))
    assert out.close()
    del out  # OpenImageIO finishes a MIP-mapped EXR when its writer goes
    beauty, depth = oiio.ImageSpec(16, 8, 3, "half"), oiio.ImageSpec(16, 8, 1, "float")
    beauty.attribute("name", "beauty")
    depth.channelnames = ("Z",)
    depth.attribute("name", "depth")
    out = oiio.ImageOutput.create(str(parts))
    assert out.open(str(parts), (beauty, depth)) and out.write_image(np.ones((8, 16, 3), np.float32))
    assert out.open(str(parts), depth, "AppendSubimage") and out.write_image(np.ones((8, 16, 1), np.float32))
    assert out.close()

    assert main(["info", str(texture)]) == 0 and main(["info", str(parts)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == f"{texture}: openexr, 1 part(s), 1 with MIP levels"
    assert lines[1] == "part 0: 16x16, tiled 16x16, zip, 5 MIP levels (16x16 to 1x1)"
    assert f"{parts}: openexr, 2 part(s)" in lines
    assert "part 0 'beauty': 16x8, scanline, zip" in lines and "part 1 'depth': 16x8, scanline, zip" in lines
    assert "  nothing relit: no R, G, B channels" in lines
