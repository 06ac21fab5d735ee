"""Resumable batches (the manifest), and the same frames through the local pool and a Dask LocalCluster."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
import warnings

import numpy as np
import OpenImageIO as oiio
import pytest

from relight import cli
from relight.batch.manifest import MANIFEST_NAME
from relight.files.pipeline import Planner
from relight.request import RelightRequest

FROM, TO = "D65", "A"
FRAMES = range(1001, 1031)  # 30 frames
MANIFEST = MANIFEST_NAME

# A `relight` whose writes are slow (a sleep after the temporary file is written, before it is renamed), so
# that a kill lands mid-batch and mid-write. Spawned pool workers import this file too (as __mp_main__).
SLOW_CLI = """\
import os, sys, time
import relight.files.commit as rcommit

_real = rcommit._fsync


def _slow(path, **kwargs):
    if not kwargs.get("directory"):
        time.sleep(float(os.environ.get("RELIGHT_TEST_SLOW", "0.1")))
    return _real(path, **kwargs)


rcommit._fsync = _slow

if __name__ == "__main__":
    from relight.cli import main

    sys.exit(main(sys.argv[1:]))
"""


def write_exr(path, pixels):
    h, w, n = pixels.shape
    spec = oiio.ImageSpec(w, h, n, "half")
    spec.channelnames = ("R", "G", "B", "A")
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), spec) and out.write_image(np.ascontiguousarray(pixels, np.float32)) and out.close()


def pixels(path):
    inp = oiio.ImageInput.open(str(path))
    assert inp is not None, oiio.geterror()
    try:
        return inp.read_image("float")
    finally:
        inp.close()


def main(*args, capsys=None):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        code = cli.main([str(a) for a in args])
    err = capsys.readouterr().err if capsys is not None else ""
    return code, [line for line in err.splitlines() if line.strip()]


def manifest_lines(folder):
    path = folder / MANIFEST
    if not path.exists():
        return []
    lines = []
    for line in path.read_text().splitlines():
        try:
            lines.append(json.loads(line))
        except ValueError:
            pass
    return lines


def done_frames(lines):
    return [r["frame"] for r in lines if "output" in r]


def temporaries(folder):
    return [p for p in os.listdir(folder) if ".tmp" in p]


@pytest.fixture(scope="module")
def shot(tmp_path_factory):
    """30 64x64 half RGBA frames, and the outputs of a single-process run without a manifest."""
    root = tmp_path_factory.mktemp("shot")
    rng = np.random.default_rng(11)
    (root / "in").mkdir()
    for f in FRAMES:
        write_exr(root / "in" / f"plate.{f}.exr", rng.random((64, 64, 4), dtype=np.float32) * 4)
    code, _ = main("apply", root / "in" / "plate.####.exr", "-o", f"{root / 'ref'}/", "--from", FROM, "--to", TO,
                   "--no-manifest", "-q")  # fmt: skip
    assert code == 0 and not (root / "ref" / MANIFEST).exists()
    return root


@pytest.fixture
def plates(shot, tmp_path):
    """A copy of the input frames this test may change."""
    shutil.copytree(shot / "in", tmp_path / "in")
    return tmp_path / "in"


def same_as_reference(shot, out, frames=FRAMES):
    for f in frames:
        np.testing.assert_array_equal(pixels(out / f"plate.{f}.exr"), pixels(shot / "ref" / f"plate.{f}.exr"))


def apply(inp, out, *more, capsys=None):
    return main("apply", inp / "plate.####.exr", "-o", f"{out}/", "--from", FROM, "--to", TO, *more, capsys=capsys)


# --- the same frames under every executor --------------------------------------------------------


@pytest.mark.parametrize("how", ["pool", "dask"])
def test_30_frames_through_the_pool_and_dask_match_one_process(shot, tmp_path, how, capsys):
    if how == "dask":
        pytest.importorskip("distributed")
    more = ["--jobs", 2] + (["--scheduler", "dask"] if how == "dask" else [])
    code, err = apply(shot / "in", tmp_path / "out", *more, capsys=capsys)
    assert code == 0, err
    assert "30 done, 0 failed, 0 skipped in" in err[-1]
    same_as_reference(shot, tmp_path / "out")
    lines = manifest_lines(tmp_path / "out")
    assert sorted(done_frames(lines)) == list(FRAMES)
    assert sum("started" in r for r in lines) == 30
    # a rerun, under the other executor too, does nothing
    code, err = apply(shot / "in", tmp_path / "out", capsys=capsys)
    assert code == 0 and "0 done, 0 failed, 0 skipped, 30 skipped (done)" in err[-1]


def test_an_existing_dask_scheduler_by_address(shot, tmp_path, capsys):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=1, threads_per_worker=1, host="127.0.0.1", dashboard_address=None, processes=True
    ) as cluster:
        code, err = apply(shot / "in", tmp_path / "out", "--scheduler", cluster.scheduler_address, capsys=capsys)
    assert code == 0, err
    assert "30 done, 0 failed" in err[-1]
    same_as_reference(shot, tmp_path / "out")


def test_no_dask_is_one_line(shot, tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed raises ImportError
    code, err = apply(shot / "in", tmp_path / "out", "--scheduler", "dask", capsys=capsys)
    assert code == 2 and len(err) == 1 and "pip install 'relight[dask]'" in err[0]


# --- resume --------------------------------------------------------------------------------------


def start_slow(tmp_path, inp, out, *more, slow="0.1"):
    script = tmp_path / "slow_relight.py"
    script.write_text(SLOW_CLI)
    args = ["apply", inp / "plate.####.exr", "-o", f"{out}/", "--from", FROM, "--to", TO, *more]
    env = dict(os.environ, RELIGHT_TEST_SLOW=slow)
    return subprocess.Popen(
        [sys.executable, str(script), *map(str, args)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        start_new_session=True,  # its own process group: kill -9 takes the pool's workers too
    )


def wait_for_done(out, count, proc, timeout=60):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if len(done_frames(manifest_lines(out))) >= count:
            return
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.02)
    raise AssertionError("the batch did not get far enough")


@pytest.mark.parametrize("jobs", [1, 2])
def test_resume_after_kill_9_redoes_only_what_was_not_done(shot, tmp_path, jobs, capsys):
    out = tmp_path / "out"
    proc = start_slow(tmp_path, shot / "in", out, "--jobs", jobs)
    wait_for_done(out, 6, proc)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    before = manifest_lines(out)
    done_before = set(done_frames(before))
    assert 6 <= len(done_before) < 30
    code, err = apply(shot / "in", out, capsys=capsys)
    assert code == 0, err
    after = manifest_lines(out)[len(before) :]
    redone = done_frames(after)
    assert sorted(redone) == sorted(set(FRAMES) - done_before)  # each once, none of those done before the kill
    assert f"{len(redone)} done, 0 failed, 0 skipped, {len(done_before)} skipped (done)" in err[-1]
    same_as_reference(shot, out)
    assert not temporaries(out)  # what the kill left mid-write is gone


def test_checksums_are_xxh3_and_an_earlier_versions_blake2b_is_still_read(tmp_path):
    import hashlib

    import xxhash

    from relight.batch import manifest

    f = tmp_path / "plate.exr"
    f.write_bytes(bytes(range(256)) * 4096)
    rec = manifest.file_checksum(f)
    assert rec == {
        "size": 2**20,
        "mtime_ns": f.stat().st_mtime_ns,
        "xxh3_128": xxhash.xxh3_128(f.read_bytes()).hexdigest(),
    }
    touched = {**rec, "mtime_ns": rec["mtime_ns"] - 1}  # the same bytes, another mtime: the hash decides
    earlier = {"size": rec["size"], "mtime_ns": rec["mtime_ns"] - 1}
    earlier["blake2b"] = hashlib.blake2b(f.read_bytes(), digest_size=16).hexdigest()
    assert manifest.same_file(f, touched) and manifest.same_file(f, earlier)
    f.write_bytes(bytes(range(255, -1, -1)) * 4096)  # same size, other bytes
    assert not manifest.same_file(f, touched) and not manifest.same_file(f, earlier)


def _frame(path, kind, rng):
    """One input of a kind each writer of relight handles: a scanline EXR (streamed), a tiled one (read and
    written whole by OpenImageIO), one with exact 32-bit IDs (the OpenEXR bindings), a deep one."""
    import OpenEXR

    if kind == "ids":
        channels = {c: rng.random((8, 8), dtype=np.float32) for c in "RGB"}
        channels["id"] = rng.integers(2**24, 2**32, size=(8, 8), dtype=np.uint64).astype(np.uint32)
        OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION}, channels).write(str(path))
        return
    spec = oiio.ImageSpec(8, 8, 3, "half")
    if kind == "deep":
        spec.deep = True
        deep = oiio.DeepData()
        deep.init(spec)
        for pixel in range(64):
            deep.set_samples(pixel, pixel % 3)
            for sample in range(pixel % 3):
                for c in range(3):
                    deep.set_deep_value(pixel, c, sample, float(rng.random() * 4))
        out = oiio.ImageOutput.create(str(path))
        assert out.open(str(path), spec) and out.write_deep_image(deep) and out.close()
        return
    if kind == "tiled":
        spec.tile_width = spec.tile_height = 16
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), spec) and out.write_image(rng.random((8, 8, 3), dtype=np.float32)) and out.close()


@pytest.mark.parametrize("jobs", [1, 2])
@pytest.mark.parametrize("kind", ["streamed", "tiled", "ids", "deep"])
def test_the_manifest_records_the_checksums_of_each_input_and_output_as_written(tmp_path, kind, jobs, capsys):
    """The checksums are taken beside the relight (the input's on a thread, the output's while it is synced),
    through every writer: each must be the file's own."""
    from relight.batch.manifest import file_checksum

    rng = np.random.default_rng(7)
    (tmp_path / "in").mkdir()
    for f in (1001, 1002):
        _frame(tmp_path / "in" / f"plate.{f}.exr", kind, rng)
    out = tmp_path / "out"
    assert apply(tmp_path / "in", out, "-q", "--jobs", jobs, capsys=capsys)[0] == 0
    records = [r for r in manifest_lines(out) if "output" in r]
    assert sorted(r["frame"] for r in records) == [1001, 1002]
    for r in records:
        assert r["input_checksum"] == file_checksum(tmp_path / "in" / f"plate.{r['frame']}.exr")
        assert r["output_checksum"] == file_checksum(out / r["output"])
    code, err = apply(tmp_path / "in", out, capsys=capsys)  # and a rerun finds both done
    assert code == 0 and "0 done, 0 failed, 0 skipped, 2 skipped (done)" in err[-1], err


@pytest.mark.parametrize("kind", ["streamed", "tiled", "ids", "deep"])
def test_every_writer_shows_its_finished_file_while_it_is_synced(tmp_path, kind):
    """relight_file's ``on_written`` (where the output's checksum overlaps the fsync) is called once by each
    writer, with a temporary file that is byte for byte the output it becomes."""
    from relight.files.pipeline import relight_file
    from relight.files.task import Task

    _frame(tmp_path / "in.exr", kind, np.random.default_rng(3))
    seen = []
    task = Task(0, str(tmp_path / "in.exr"), str(tmp_path / "out.exr"))
    relight_file(task, Planner(RelightRequest(FROM, TO)), on_written=lambda tmp: seen.append(tmp.read_bytes()))
    assert len(seen) == 1 and seen[0] == (tmp_path / "out.exr").read_bytes()


def test_a_changed_input_or_parameters_are_redone(shot, plates, tmp_path, capsys):
    out = tmp_path / "out"
    assert apply(plates, out, "-q", capsys=capsys)[0] == 0
    # one frame's pixels change; another is only touched (same bytes, new mtime); a third output is deleted
    write_exr(plates / "plate.1003.exr", np.full((64, 64, 4), 0.5, np.float32))
    os.utime(plates / "plate.1004.exr", ns=(time.time_ns(), time.time_ns()))
    (out / "plate.1005.exr").unlink()
    code, err = apply(plates, out, capsys=capsys)
    assert code == 0 and "2 done, 0 failed, 0 skipped, 28 skipped (done)" in err[-1], err
    assert any("wrote" in line and "plate.1003.exr" in line for line in err)
    np.testing.assert_allclose(pixels(out / "plate.1003.exr")[..., 3], 0.5)
    same_as_reference(shot, out, [1004, 1005])
    # an output changed behind the manifest's back is redone
    write_exr(out / "plate.1006.exr", np.zeros((64, 64, 4), np.float32))
    code, err = apply(plates, out, capsys=capsys)
    assert code == 0 and "1 done" in err[-1]
    same_as_reference(shot, out, [1006])
    # other parameters: every frame again, without --overwrite (the outputs are the manifest's own)
    code, err = apply(plates, out, "--to", "3200K", capsys=capsys)
    assert code == 0 and "30 done, 0 failed, 0 skipped in" in err[-1], err
    code, err = apply(plates, out, "--to", "3200K", capsys=capsys)
    assert "30 skipped (done)" in err[-1]
    # --no-manifest keeps the old rules: existing outputs are refused
    code, err = apply(plates, out, "--no-manifest", capsys=capsys)
    assert code == 2 and "already exists" in err[-1]
    # outputs the manifest does not know are not replaced without --overwrite
    (out / MANIFEST).unlink()
    code, err = apply(plates, out, capsys=capsys)
    assert code == 2 and "already exists" in err[-1]
    code, err = apply(plates, out, "--skip-existing", capsys=capsys)
    assert code == 0 and "0 done, 0 failed, 30 skipped in" in err[-1]


@pytest.mark.parametrize("jobs", [1, 2])
def test_a_corrupt_frame_is_reported_the_others_finish_and_a_rerun_retries_it(shot, plates, tmp_path, jobs, capsys):
    data = (plates / "plate.1010.exr").read_bytes()
    (plates / "plate.1010.exr").write_bytes(data[: len(data) // 2])
    out = tmp_path / "out"
    code, err = apply(plates, out, "--jobs", jobs, capsys=capsys)
    assert code == 1
    errors = [line for line in err if line.startswith("relight: error:")]
    assert len(errors) == 1 and "plate.1010.exr" in errors[0]
    assert "29 done, 1 failed, 0 skipped in" in err[-1]
    assert sorted(done_frames(manifest_lines(out))) == [f for f in FRAMES if f != 1010]
    (plates / "plate.1010.exr").write_bytes(data)  # repaired
    code, err = apply(plates, out, capsys=capsys)
    assert code == 0 and "1 done, 0 failed, 0 skipped, 29 skipped (done)" in err[-1]
    same_as_reference(shot, out)


@pytest.mark.parametrize("jobs", [1, 2])
def test_sigterm_stops_the_batch_and_leaves_no_partial_file(shot, tmp_path, jobs):
    out = tmp_path / "out"
    proc = start_slow(tmp_path, shot / "in", out, "--jobs", jobs, slow="0.3")
    wait_for_done(out, 3, proc)
    time.sleep(0.1)  # mid-write: the temporary files of the frames in flight exist
    proc.send_signal(signal.SIGTERM)
    _, stderr = proc.communicate(timeout=30)
    assert proc.returncode == 128 + signal.SIGTERM, stderr
    assert "relight: interrupted (SIGTERM)" in stderr and "not run (interrupted)" in stderr
    assert not temporaries(out)
    written = sorted(int(p.split(".")[1]) for p in os.listdir(out) if p.endswith(".exr"))
    recorded = done_frames(manifest_lines(out))
    assert 3 <= len(recorded) < 30 and set(recorded) <= set(written)
    same_as_reference(shot, out, written)  # whatever is there is whole
