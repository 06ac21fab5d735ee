"""A full disk: every write fails within seconds, says "No space left on device", and leaves nothing.

The disk is a 2 MiB tmpfs mounted for the test (skipped, with the reason, where mounting is not allowed).
Outputs larger than it, for every way relight writes: the streamed scanline path, OpenImageIO's tiled and
MIP-mapped writes (whose ``write_image`` alone hangs forever on a full disk), and the OpenEXR bindings'
exact path; first refused before writing (the input is already larger than the free space), then with
inputs small enough to pass that check so that the writers themselves meet the full disk.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import OpenEXR
import OpenImageIO as oiio
import pytest

from relight import cli
from relight.files import exr
from relight.files import io as rio
from relight.files import stream as rstream

BOUND_S = 120  # a hang guard, not a measurement: a write that cannot complete fails (it never hangs)
FULL = "No space left on device"
FROM, TO = "D65", "A"


@pytest.fixture
def disk(tmp_path):
    """A 2 MiB tmpfs, unmounted after the test."""
    folder = tmp_path / "disk"
    folder.mkdir()
    mount = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(folder)], capture_output=True, text=True
    )
    if mount.returncode:
        pytest.skip(f"cannot mount a tmpfs here (needs root or CAP_SYS_ADMIN): {mount.stderr.strip()}")
    try:
        yield folder
    finally:
        subprocess.run(["umount", "-l", str(folder)], check=True)


def write_oiio(path, pixels, *, kind: str, compression: str = "none"):
    """A float RGB EXR: "scanline", "tiled" (64x64 tiles) or "mip" (tiled, MIP-mapped by make_texture)."""
    h, w, _ = pixels.shape
    spec = oiio.ImageSpec(w, h, 3, oiio.FLOAT)
    spec.attribute("compression", compression)
    if kind != "scanline":
        spec.tile_width = spec.tile_height = 64
    buf = oiio.ImageBuf(spec)
    buf.set_pixels(oiio.ROI(0, w, 0, h, 0, 1, 0, 3), pixels)
    if kind == "mip":
        assert oiio.ImageBufAlgo.make_texture(oiio.MakeTxTexture, buf, str(path), spec), oiio.geterror()
    else:
        if kind == "tiled":
            buf.set_write_tiles(64, 64)
        assert buf.write(str(path)), buf.geterror()
    _, specs = rio.read_header(path)
    assert (specs[0].tile_width == 64) == (kind != "scanline") and (len(specs) > 1) == (kind == "mip")


def ids_file(path, rng, size=512, compression=OpenEXR.NO_COMPRESSION, noise=True):
    channels = {c: rng.random((size, size), dtype=np.float32) if noise else np.full((size, size), 0.5, np.float32)
                for c in "RGB"}  # fmt: skip
    channels["id"] = rng.integers(2**24, 2**32, size=(size, size), dtype=np.uint64).astype(np.uint32)
    if not noise:
        channels["id"][:] = 2**31 + 1
    OpenEXR.File({"compression": compression, "type": OpenEXR.scanlineimage}, channels).write(str(path))


@pytest.mark.parametrize("kind", ["scanline", "tiled", "mip", "exact-ids"])
def test_relight_apply_to_a_full_disk_fails_at_once(disk, tmp_path, rng, capsys, kind):
    src = tmp_path / f"{kind}.exr"
    if kind == "exact-ids":
        ids_file(src, rng)
    else:
        write_oiio(src, rng.random((512, 512, 3), dtype=np.float32), kind=kind)
    assert src.stat().st_size > 2 * 2**20
    started = time.monotonic()
    code = cli.main(["apply", str(src), "-o", str(disk / "out.exr"), "--from", FROM, "--to", TO])
    assert time.monotonic() - started < BOUND_S
    lines = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and len(lines) == 1, lines
    assert lines[0].startswith(f"relight: error: {disk / 'out.exr'}: {FULL}: ")  # then free and needed MiB
    assert list(disk.iterdir()) == []


def noise(band):
    band[...] = np.random.default_rng(1).random(band.shape, dtype=np.float32)  # incompressible


@pytest.mark.parametrize("kind", ["scanline", "tiled", "mip"])
def test_openimageio_writers_meet_the_full_disk_and_say_so(disk, tmp_path, kind):
    """The input (a flat ZIP file, a few KiB) passes the free-space check; the noise relit into it does not fit."""
    src, dst = tmp_path / f"{kind}.exr", disk / "out.exr"
    write_oiio(src, np.full((512, 512, 3), 0.25, np.float32), kind=kind, compression="zip")
    assert src.stat().st_size < 2**20
    started = time.monotonic()
    with pytest.raises(rio.WriteError) as info:
        if kind == "scanline":
            rstream.stream_image(src, dst, noise)
        else:
            image = rio.read_image(src)
            assert (len(image.parts) > 1) == (kind == "mip")
            for part in image.parts:
                noise(part.pixels)
            rio.write_image(dst, image)
    assert time.monotonic() - started < BOUND_S
    assert str(info.value) == f"{dst}: {FULL}"
    assert list(disk.iterdir()) == []


def test_the_openexr_bindings_meet_the_full_disk_and_say_so(disk, tmp_path, rng):
    src, dst = tmp_path / "ids.exr", disk / "out.exr"
    ids_file(src, rng, compression=OpenEXR.ZIP_COMPRESSION, noise=False)
    assert src.stat().st_size < 2**20 and exr.handles(*rio.read_header(src))

    class Noise:  # a relight that makes the colour incompressible
        any_shape = True

        def apply(self, pixels, channels, watch=None):
            noise(pixels)

    specs = rio.read_header(src)[1]
    with pytest.raises(rio.WriteError) as info:
        exr.relight_file(src, dst, specs, [(Noise(), [[0, 1, 2]])])
    assert str(info.value) == f"{dst}: {FULL}"
    assert list(disk.iterdir()) == []


def test_the_deep_writer_meets_the_full_disk_and_says_so(disk, tmp_path):
    """A deep file of flat colour (a few KiB in ZIPS) relit into noise: OpenImageIO's deep writer meets the
    full disk."""
    src, dst = tmp_path / "deep.exr", disk / "out.exr"
    h, w, n = 400, 400, 3
    one = {c: np.full(n, 0.5, np.float16) for c in "RGBA"} | {"Z": np.arange(n, dtype=np.float32)}
    channels = {c: np.empty((h, w), dtype=object) for c in one}
    for c, samples in one.items():
        channels[c].reshape(-1)[:] = [samples] * (h * w)
    header = {"compression": OpenEXR.ZIPS_COMPRESSION, "type": OpenEXR.deepscanline}
    OpenEXR.File(header, channels).write(str(src))
    assert src.stat().st_size < 2**20 and exr.handles(*rio.read_header(src))

    class Noise:  # a relight that makes the colour incompressible
        any_shape = True

        def apply(self, pixels, channels, watch=None):
            noise(pixels)

    specs = rio.read_header(src)[1]
    started = time.monotonic()
    with pytest.raises(rio.WriteError) as info:
        exr.relight_file(src, dst, specs, [(Noise(), [[0, 1, 2]])])
    assert time.monotonic() - started < BOUND_S
    assert str(info.value) == f"{dst}: {FULL}"
    assert list(disk.iterdir()) == []


HANGING_WRITE = """
import sys, time
from pathlib import Path
import numpy as np, OpenImageIO as oiio
from relight.files import commit as rcommit
from relight.files import io as rio

def write(tmp):  # OpenImageIO 3.2's tiled write_image: on a full disk it never returns
    spec = oiio.ImageSpec(1024, 1024, 3, oiio.FLOAT)
    spec.tile_width = spec.tile_height = 64
    spec.attribute("compression", "none")
    out = oiio.ImageOutput.create(str(tmp))
    out.open(str(tmp), spec)
    out.write_image(np.random.default_rng(0).random((1024, 1024, 3), dtype=np.float32))
    out.close()

started = time.monotonic()
try:
    rcommit.commit(Path(sys.argv[1]), False, write, stall=2)
except rio.WriteError as exc:
    print(f"{time.monotonic() - started:.1f} {exc}")
"""


def test_a_writer_that_hangs_is_given_up(disk):
    """The watchdog, against the real hang: the write fails after the stall bound, the process exits."""
    dst = disk / "out.exr"
    res = subprocess.run(
        [sys.executable, "-c", HANGING_WRITE, str(dst)], capture_output=True, text=True, timeout=BOUND_S
    )
    seconds, message = res.stdout.strip().split(" ", 1)
    assert res.returncode == 0 and float(seconds) >= 2  # given up after the stall bound, not before
    assert message == f"{dst}: {FULL} (nothing written for 2 s)"
    assert list(disk.iterdir()) == []


def test_outputs_are_synced_before_their_rename_unless_no_fsync(tmp_path, capsys, monkeypatch):
    """Durable by default: the temporary file is fsynced, renamed, then its folder; --no-fsync syncs nothing
    (scratch outputs) and writes the same bytes."""
    src = tmp_path / "in.exr"
    write_oiio(src, np.full((32, 48, 3), 0.25, np.float32), kind="scanline", compression="zip")
    real, synced = os.fsync, []

    def fsync(fd):
        synced.append(Path(os.readlink(f"/proc/self/fd/{fd}")))
        return real(fd)

    monkeypatch.setattr(os, "fsync", fsync)
    monkeypatch.setenv("RELIGHT_NO_FSYNC", "0")  # restored after the test: --no-fsync sets it for the process
    assert cli.main(["apply", str(src), "-o", str(tmp_path / "durable.exr"), "--from", FROM, "--to", TO]) == 0
    assert len(synced) == 2 and synced[1] == tmp_path
    assert synced[0].parent == tmp_path and synced[0].name.startswith(".durable.") and ".tmp" in synced[0].name
    synced.clear()
    argv = ["apply", str(src), "-o", str(tmp_path / "scratch.exr"), "--from", FROM, "--to", TO, "--no-fsync"]
    assert cli.main(argv) == 0 and synced == []
    assert (tmp_path / "scratch.exr").read_bytes() == (tmp_path / "durable.exr").read_bytes()
    assert capsys.readouterr().err == ""
