"""Output names that go wrong, in ``relight apply``: each is one line naming the output, nothing partial left.

An extension without a writer, a write that fails (the error names the output, never the hidden
temporary file), the output being the input, a missing folder, ``kill -9`` in the middle of a single-file
write (the rerun of the same command removes the temporary file it left), and ``--overwrite`` through a
symbolic link (the link stays, its target gets the new file). Inputs are written by OpenImageIO.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np
import OpenImageIO as oiio
import pytest

from relight.cli import main

LIGHTS = ["--from", "D65", "--to", "A"]


def write_exr(path, *, tiled=False, size=(16, 12)):
    w, h = size
    spec = oiio.ImageSpec(w, h, 4, "half")
    spec.channelnames = ("R", "G", "B", "A")
    if tiled:
        spec.tile_width = spec.tile_height = 16
    pixels = np.random.default_rng(w).uniform(0, 2, (h, w, 4)).astype(np.float32)
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), spec) and out.write_image(pixels) and out.close()
    return path


def apply(capsys, *args):
    code = main(["apply", *map(str, args)])
    return code, capsys.readouterr().err.splitlines()


def names(folder):
    return sorted(p.name for p in folder.iterdir())


def test_an_extension_without_a_writer_is_one_line(tmp_path):
    src = write_exr(tmp_path / "in.exr")
    cmd = [sys.executable, "-m", "relight.cli", "apply", str(src), "-o", str(tmp_path / "o.exr.partial"), *LIGHTS]
    res = subprocess.run(cmd, capture_output=True, text=True)
    assert res.returncode == 2 and len(res.stderr.splitlines()) == 1, res.stderr  # no OpenImageIO dump at exit
    assert res.stderr.startswith(f"relight: error: {tmp_path / 'o.exr.partial'}: no image format has the extension")
    assert names(tmp_path) == ["in.exr"]


@pytest.mark.parametrize("tiled", [False, True], ids=["streamed", "whole"])
def test_a_failed_write_names_the_output_not_the_temporary(tmp_path, capsys, tiled):
    """A name of 249 characters is a valid output, but the hidden temporary beside it would not be."""
    src = write_exr(tmp_path / "in.exr", tiled=tiled)
    out = tmp_path / ("x" * 245 + ".exr")
    code, err = apply(capsys, src, "-o", out, *LIGHTS)
    assert code == 1 and len(err) == 1, err
    assert err[0].startswith(f"relight: error: {out}: ") and "File name too long" in err[0]
    assert ".tmp" not in err[0]
    assert names(tmp_path) == ["in.exr"]


def test_the_output_being_the_input_says_so(tmp_path, capsys):
    src = write_exr(tmp_path / "in.exr")
    before = src.read_bytes()
    (tmp_path / "alias.exr").symlink_to("in.exr")
    for output in (src, tmp_path / "alias.exr"):
        code, err = apply(capsys, src, "-o", output, *LIGHTS)
        assert code == 2 and err == [
            f"relight: error: {output}: the output is the input; pass --overwrite to relight it in place"
        ]
    assert src.read_bytes() == before
    assert apply(capsys, src, "-o", src, *LIGHTS, "--overwrite") == (0, [])
    assert src.read_bytes() != before


def test_a_missing_output_folder_is_named(tmp_path, capsys):
    src = write_exr(tmp_path / "in.exr")
    code, err = apply(capsys, src, "-o", tmp_path / "nowhere" / "out.exr", *LIGHTS)
    assert code == 1 and err == [
        f"relight: error: {tmp_path / 'nowhere' / 'out.exr'}: cannot write: no such folder {tmp_path / 'nowhere'}"
    ]


@pytest.mark.parametrize("tiled", [False, True], ids=["streamed", "whole"])
def test_overwrite_writes_through_a_symbolic_link(tmp_path, capsys, tiled):
    src = write_exr(tmp_path / "in.exr", tiled=tiled)
    (tmp_path / "store").mkdir()
    target = tmp_path / "store" / "plate.exr"
    target.write_bytes(b"the old version")
    link = tmp_path / "plate.exr"
    link.symlink_to("store/plate.exr")
    code, err = apply(capsys, src, "-o", link, *LIGHTS)
    assert code == 2 and "already exists" in err[0] and target.read_bytes() == b"the old version"
    inode = target.stat().st_ino
    assert apply(capsys, src, "-o", link, *LIGHTS, "--overwrite") == (0, [])
    assert link.is_symlink() and os.readlink(link) == "store/plate.exr"
    assert target.stat().st_ino != inode  # a new file renamed into place, not the old one rewritten
    assert oiio.ImageInput.open(str(target)).spec().channelnames == ("R", "G", "B", "A")
    assert names(tmp_path / "store") == ["plate.exr"] and names(tmp_path) == ["in.exr", "plate.exr", "store"]


SLOW_WRITE = r"""
import sys, time
import relight.files.pipeline as pipeline

relight_channels = pipeline.apply_to_channels

def slowly(*args, **kwargs):  # every band of the streamed write takes a while: time to kill it mid-write
    time.sleep(0.05)
    return relight_channels(*args, **kwargs)

pipeline.apply_to_channels = slowly
from relight.cli import main
sys.exit(main(sys.argv[1:]))
"""


def test_kill_9_mid_write_then_the_rerun_removes_the_temporary(tmp_path, capsys):
    src = write_exr(tmp_path / "in.exr", size=(64, 640))  # 10 bands of 64 rows
    out = tmp_path / "out.exr"
    args = ["apply", str(src), "-o", str(out), *LIGHTS]
    proc = subprocess.Popen([sys.executable, "-c", SLOW_WRITE, *args], stderr=subprocess.PIPE)
    deadline = time.monotonic() + 60
    while not [n for n in names(tmp_path) if n.startswith(".out.")]:
        assert proc.poll() is None and time.monotonic() < deadline, "the write did not start"
        time.sleep(0.005)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    left = [n for n in names(tmp_path) if n != "in.exr"]
    assert len(left) == 1 and left[0].startswith(".out.") and left[0].endswith(".tmp.exr")  # what kill -9 leaves
    assert apply(capsys, *args[1:]) == (0, [])  # the same command again
    assert names(tmp_path) == ["in.exr", "out.exr"]


@pytest.mark.parametrize("durable", [True, False], ids=["synced", "no-fsync"])
def test_on_written_sees_the_finished_file_before_the_rename_and_its_error_leaves_nothing(
    tmp_path, monkeypatch, durable
):
    """commit's ``on_written`` (the manifest's checksum) runs on the complete temporary file while another
    thread syncs it; an error it raises fails the commit: no output, no temporary file."""
    import threading

    from relight.files import commit

    monkeypatch.setenv("RELIGHT_NO_FSYNC", "" if durable else "1")
    synced = []
    real = commit._fsync

    def recorded(path, **kwargs):
        synced.append((path, threading.current_thread().name))
        return real(path, **kwargs)

    monkeypatch.setattr(commit, "_fsync", recorded)
    out, seen = tmp_path / "o.bin", []

    def on_written(tmp):
        seen.append((tmp.read_bytes(), out.exists()))

    commit.commit(out, False, lambda tmp: tmp.write_bytes(b"frame"), on_written=on_written)
    assert seen == [(b"frame", False)] and out.read_bytes() == b"frame"
    files = [(p.name.startswith(".o."), name) for p, name in synced if p != tmp_path]
    assert files == ([(True, "relight-fsync")] if durable else [])  # the file synced on a thread of its own

    def fails(tmp):
        raise OSError(5, "Input/output error")

    from relight.errors import WriteError

    with pytest.raises(WriteError, match=r"p\.bin: Input/output error"):  # named as the output, as any write error
        commit.commit(tmp_path / "p.bin", False, lambda tmp: tmp.write_bytes(b"frame"), on_written=fails)
    assert names(tmp_path) == ["o.bin"]
