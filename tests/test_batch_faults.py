"""Faults under a batch, with real processes: a worker killed mid-frame, the parent killed, a worker killed idle.

`relight apply --jobs 2` runs on relight.batch.pool.WorkerPool: a worker that dies costs only the frame it held
(reported on one line, the others finish, the summary is printed, exit 1, a rerun redoes that frame), and
the workers die with their parent (a `kill -9` of the parent leaves no process behind).
"""

import contextlib
import json
import os
import re
import signal
import subprocess
import sys
import time
import warnings

import numpy as np
import OpenImageIO as oiio
import pytest

from relight import cli
from relight.batch import frames
from relight.batch.manifest import MANIFEST_NAME
from relight.files.pipeline import Planner, relight_file
from relight.request import RelightRequest

psutil = pytest.importorskip("psutil")

FROM, TO = "D65", "A"
FRAMES = range(1001, 1013)  # 12 frames
SIZE = 512  # large enough that a worker spends most of its time inside a frame
TEMPORARY = re.compile(r"\.plate\.(\d+)\.[0-9a-f]{8}\.tmp\.exr")  # relight.files.io's temporary beside an output
RELIGHT = "import sys\nfrom relight.cli import main\nsys.exit(main(sys.argv[1:]))\n"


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


@pytest.fixture(scope="module")
def shot(tmp_path_factory):
    """12 half RGBA frames, and their relight by relight_file in this process (the reference)."""
    root = tmp_path_factory.mktemp("faults")
    rng = np.random.default_rng(5)
    (root / "in").mkdir()
    for f in FRAMES:
        write_exr(root / "in" / f"plate.{f}.exr", rng.random((SIZE, SIZE, 4), dtype=np.float32) * 4)
    todo, _ = frames.tasks([str(root / "in" / "plate.####.exr")], f"{root / 'ref'}/")
    planner = Planner(RelightRequest(FROM, TO))
    for task in todo:
        relight_file(task, planner, make_folders=True)
    return root


def args(shot, out, *more):
    return ["apply", str(shot / "in" / "plate.####.exr"), "-o", f"{out}/", "--from", FROM, "--to", TO, *map(str, more)]


def start(shot, out, *more):
    return subprocess.Popen(
        [sys.executable, "-c", RELIGHT, *args(shot, out, *more)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its own process group: the clean-up below takes whatever is left
    )


@contextlib.contextmanager
def cleanup(proc):
    try:
        yield
    finally:
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(proc.pid, signal.SIGKILL)
        if proc.poll() is None:
            proc.kill()
        proc.communicate()


def main(*argv, capsys):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        code = cli.main([str(a) for a in argv])
    return code, [line for line in capsys.readouterr().err.splitlines() if line.strip()]


def done_frames(out):
    path = out / MANIFEST_NAME
    lines = []
    for line in path.read_text().splitlines() if path.exists() else ():
        with contextlib.suppress(ValueError):
            lines.append(json.loads(line))
    return sorted(r["frame"] for r in lines if "output" in r)


def temporaries(out):
    return [name for name in os.listdir(out) if ".tmp" in name] if out.exists() else []


def same_as_reference(shot, out, frames=FRAMES):
    for f in frames:
        np.testing.assert_array_equal(pixels(out / f"plate.{f}.exr"), pixels(shot / "ref" / f"plate.{f}.exr"))


def alive(process) -> bool:
    try:
        return process.is_running() and process.status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


def frame_being_written(worker, out) -> int | None:
    """The frame whose temporary output ``worker`` holds open now, if any (the worker is stopped meanwhile,
    so that what this finds is still true when the caller acts on it)."""
    try:
        for f in worker.open_files():
            folder, name = os.path.split(f.path)
            m = TEMPORARY.fullmatch(name)
            if m and folder == str(out):
                return int(m[1])
    except (psutil.NoSuchProcess, psutil.AccessDenied):
        pass
    return None


def kill_a_worker_mid_frame(proc, out, timeout=60) -> int:
    """SIGKILL one of the batch's workers while it writes a frame; returns that frame."""
    deadline = time.monotonic() + timeout
    parent = psutil.Process(proc.pid)
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        for worker in parent.children():
            try:
                worker.suspend()  # SIGSTOP: it cannot finish the frame between the look and the kill
            except psutil.NoSuchProcess:
                continue
            frame = frame_being_written(worker, out)
            if frame is not None:
                worker.kill()
                return frame
            with contextlib.suppress(psutil.NoSuchProcess):
                worker.resume()
        time.sleep(0.005)
    raise AssertionError("no worker was seen writing a frame")


def test_a_worker_killed_mid_frame_costs_only_that_frame(shot, tmp_path, capsys):
    out = tmp_path / "out"
    proc = start(shot, out, "--jobs", 2)
    with cleanup(proc):
        lost = kill_a_worker_mid_frame(proc, out)
        _, stderr = proc.communicate(timeout=120)
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert proc.returncode == 1, stderr
    errors = [line for line in lines if line.startswith("relight: error:")]
    assert len(errors) == 1, stderr
    assert f"plate.{lost}.exr" in errors[0] and "worker" in errors[0] and "SIGKILL" in errors[0], errors[0]
    assert "Traceback" not in stderr
    assert "12 frames: 11 done, 1 failed, 0 skipped in" in lines[-1], stderr
    others = [f for f in FRAMES if f != lost]
    assert sorted(int(p.split(".")[1]) for p in os.listdir(out) if p.endswith(".exr")) == others
    same_as_reference(shot, out, others)
    assert done_frames(out) == others  # the manifest has the rest
    assert not temporaries(out)  # the killed frame's temporary file is removed
    # the same command again redoes only the lost frame
    code, err = main(*args(shot, out), capsys=capsys)
    assert code == 0, err
    assert "1 done, 0 failed, 0 skipped, 11 skipped (done)" in err[-1]
    wrote = [line for line in err if " wrote " in line]
    assert len(wrote) == 1 and f"plate.{lost}.exr" in wrote[0], err
    same_as_reference(shot, out)
    assert done_frames(out) == sorted([*others, lost])


def test_kill_9_of_the_parent_leaves_no_process_behind(shot, tmp_path, capsys):
    out = tmp_path / "out"
    proc = start(shot, out, "--jobs", 2)
    with cleanup(proc):
        deadline = time.monotonic() + 60
        parent = psutil.Process(proc.pid)
        while len(done_frames(out)) < 2 or len(parent.children()) < 2:  # mid-batch, the workers busy
            assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
            time.sleep(0.01)
        children = parent.children(recursive=True)
        os.kill(proc.pid, signal.SIGKILL)  # the parent only, not its process group
        proc.wait(timeout=10)
        killed = time.monotonic()
        while any(alive(c) for c in children) and time.monotonic() - killed < 10:
            time.sleep(0.05)
        left = [(c.pid, c.cmdline()) for c in children if alive(c)]
        assert not left, f"alive 10 s after the parent's kill -9: {left}"
    assert len(done_frames(out)) < len(FRAMES)
    code, err = main(*args(shot, out), capsys=capsys)  # the same command: it finishes the batch
    assert code == 0, err
    assert re.search(r"12 frames: \d+ done, 0 failed, 0 skipped, \d+ skipped \(done\)", err[-1]), err
    same_as_reference(shot, out)
    assert done_frames(out) == list(FRAMES) and not temporaries(out)


def test_fail_fast_under_the_pool_writes_no_frame_it_counts_not_run(tmp_path, capsys):
    rng = np.random.default_rng(9)
    (tmp_path / "in").mkdir()
    for f in FRAMES:
        write_exr(tmp_path / "in" / f"plate.{f}.exr", rng.random((32, 32, 4), dtype=np.float32))
    (tmp_path / "in" / "plate.1003.exr").write_bytes(b"not an image")
    out = tmp_path / "out"
    code, err = main(*args(tmp_path, out, "--jobs", 2, "--fail-fast"), capsys=capsys)
    assert code == 1
    m = re.search(r"12 frames: (\d+) done, 1 failed, 0 skipped(?:, (\d+) not run \(--fail-fast\))? in", err[-1])
    assert m, err
    done, not_run = int(m[1]), int(m[2] or 0)
    assert done + 1 + not_run == 12 and not_run > 0
    written = [p for p in os.listdir(out) if p.endswith(".exr")]
    assert len(written) == done == len(done_frames(out)) and not temporaries(out)


def _pid(_=None):
    return os.getpid()


def _nap(seconds, mark=None):
    if mark is not None:
        open(mark, "w").close()
    time.sleep(seconds)
    return os.getpid()


def test_the_pool_survives_a_worker_killed_while_idle_and_cancels_exactly(tmp_path):
    from relight.batch.pool import WorkerPool
    from relight.errors import WorkerDied

    pool = WorkerPool(2, threads=1)
    try:
        assert pool.submit(_pid).result(timeout=60)
        deadline = time.monotonic() + 60
        while len(pool.pids()) < 2 and time.monotonic() < deadline:
            time.sleep(0.01)
        os.kill(pool.pids()[0], signal.SIGKILL)  # idle: Pebble alone gives up for good on this
        time.sleep(0.5)
        assert pool.submit(_pid).result(timeout=60)  # the next job still runs
        jobs = [pool.submit(_nap, 0.5) for _ in range(6)]
        time.sleep(0.2)
        cancelled = [job.cancel() for job in jobs]
        assert cancelled == [False, False, True, True, True, True]  # the two taken run, the four queued do not
        assert all(isinstance(job.result(timeout=60), int) for job in jobs[:2])
        busy = pool.submit(_nap, 30, tmp_path / "started")
        while not (tmp_path / "started").exists():
            time.sleep(0.01)
        for pid in pool.pids():
            os.kill(pid, signal.SIGKILL)
        with pytest.raises(WorkerDied, match="SIGKILL"):
            busy.result(timeout=60)
    finally:
        pool.stop()


def _mark(path):
    open(path, "w").close()


def test_started_workers_run_their_initializer_before_any_job(tmp_path):
    """``start()`` spawns the workers at once (Pebble waits for the first job): a batch's workers import while
    its parent plans."""
    from relight.batch.pool import WorkerPool

    pool = WorkerPool(2, threads=1, initializer=_mark, initargs=(str(tmp_path / "started"),))
    try:
        pool.start()
        deadline = time.monotonic() + 60
        while not (tmp_path / "started").exists() and time.monotonic() < deadline:
            time.sleep(0.01)
        assert (tmp_path / "started").exists() and len(pool.pids()) == 2  # no job was submitted
        assert isinstance(pool.submit(_pid).result(timeout=60), int)
    finally:
        pool.stop()


def _fail_once(marker):
    if not os.path.exists(marker):
        open(marker, "w").close()
        raise RuntimeError("this worker dies as it starts")  # exit code 1 before it takes any job


def _fail_always():
    raise RuntimeError("no worker starts")


def test_the_pool_hands_a_job_to_fresh_workers_when_none_could_take_it(tmp_path):
    from relight.batch.pool import WorkerPool
    from relight.errors import WorkerDied

    pool = WorkerPool(1, threads=1, initializer=_fail_once, initargs=(str(tmp_path / "failed"),))
    try:  # the first worker dies before it takes the job: Pebble gives up, a fresh pool runs it
        assert isinstance(pool.submit(_pid).result(timeout=60), int)
    finally:
        pool.stop()
    pool = WorkerPool(1, threads=1, initializer=_fail_always)
    try:  # ... but not for ever
        with pytest.raises(WorkerDied, match="died before one could take the job"):
            pool.submit(_pid).result(timeout=60)
    finally:
        pool.stop()
