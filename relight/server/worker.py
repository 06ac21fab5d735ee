"""Image jobs in worker processes: untrusted files are decoded where a crash or a blow-up harms only a worker.

Each worker is a spawned process (not forked: the parent runs threads) with an address-space limit
(``RLIMIT_AS``), OpenImageIO's ``try_all_readers`` off and its ``limits:*`` set, and a share of the cores.
It answers one job at a time over a pipe. The parent side, :class:`Pool`, keeps ``jobs`` workers, takes at
most ``jobs + queue`` requests at once (503 beyond), gives each job the rest of its request's time, and
kills and replaces a worker that runs past it, dies (a segfault in a decoder, the OOM killer, ``kill``) or
is found dead while idle. Each worker is its own process with its own pipe, so one death breaks no other
job (unlike a stdlib ``ProcessPoolExecutor``, which is broken for good once one of its workers dies).

Jobs get paths the parent chose (a private folder, random names); uploaded data never names a file.
"""

from __future__ import annotations

import asyncio
import multiprocessing
import os
import sys
import threading
import time
import traceback
from collections import OrderedDict
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict

from .limits import Limits
from .problems import Problem

# --- the worker process -----------------------------------------------------------------------------

_PLANNERS: OrderedDict = OrderedDict()  # Settings -> Planner, most recent last
_PLANNER_CACHE = 32
_LIMITS: Limits | None = None


def _init(limits: Limits, threads: int) -> None:
    """Before anything heavy is imported: threads, memory limit, OpenImageIO's reader policy and limits."""
    global _LIMITS
    _LIMITS = limits
    for name in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[name] = str(threads)
    try:
        import resource

        cap = limits.worker_memory_mb * 1024 * 1024
        resource.setrlimit(resource.RLIMIT_AS, (cap, cap))
        resource.setrlimit(resource.RLIMIT_CORE, (0, 0))  # no core dumps of crashed decoders
    except (ImportError, ValueError, OSError):  # not on this platform; the worker is still its own process
        pass
    import OpenImageIO as oiio

    oiio.attribute("threads", threads)
    oiio.attribute("exr_threads", threads)
    oiio.attribute("try_all_readers", 0)  # the reader is the one the (magic-chosen) extension names
    oiio.attribute("limits:resolution", limits.max_resolution)
    oiio.attribute("limits:channels", limits.max_channels)
    oiio.attribute("limits:imagesize_MB", max(1, limits.worker_memory_mb // 2))


def _scrub(text: str, *paths) -> str:
    for path in paths:
        if path:
            text = text.replace(os.path.dirname(str(path)) + os.sep, "").replace(str(path), "upload")
    return " ".join(text.split())


def _planner(settings):
    from relight.batch import Planner

    planner = _PLANNERS.pop(settings, None) or Planner(settings)
    _PLANNERS[settings] = planner
    while len(_PLANNERS) > _PLANNER_CACHE:
        _PLANNERS.popitem(last=False)
    return planner


def check_header(path: str, expected_format: str, limits: Limits) -> tuple[str, list]:
    """The file's format and specs from its header alone; Problem if it breaks a limit or the allow-list."""
    from relight.io import ImageError, read_header

    try:
        format_name, specs = read_header(path)
    except ImageError as exc:
        text = str(exc)
        if "exceeds" in text or "limit" in text.lower():
            raise Problem("too-large", f"the image header is beyond the limits: {_scrub(text, path)}") from None
        raise Problem("unreadable-image", _scrub(text, path)) from None
    if format_name not in limits.formats or format_name != expected_format:
        raise Problem(
            "unsupported-format",
            f"the file's reader is {format_name!r}, expected {expected_format!r} "
            f"(allowed: {', '.join(limits.formats)})",
        )
    if not specs:
        raise Problem("unreadable-image", "the file holds no image")
    if len(specs) > limits.max_parts:
        raise Problem("too-large", f"{len(specs)} parts and MIP levels; the limit is {limits.max_parts}")
    for i, spec in enumerate(specs):
        w, h, n = spec.width, spec.height, spec.nchannels
        if w < 1 or h < 1 or n < 1:
            raise Problem("unreadable-image", f"part {i} is empty ({w}x{h}, {n} channels)")
        if max(w, h, spec.full_width, spec.full_height) > limits.max_resolution:
            raise Problem("too-large", f"part {i} is {w}x{h}; the limit is {limits.max_resolution} on each side")
        if w * h > limits.max_pixels:
            raise Problem("too-large", f"part {i} has {w * h} pixels ({w}x{h}); the limit is {limits.max_pixels}")
        if n > limits.max_channels:
            raise Problem("too-large", f"part {i} has {n} channels; the limit is {limits.max_channels}")
        if spec.deep:
            raise Problem("unreadable-image", f"part {i} is deep data, which relight does not relight")
    return format_name, specs


def _convert_pixel_type(path: str, pixel_type: str) -> None:
    """Rewrite ``path`` with every half/float/double channel stored as ``pixel_type``; integers kept."""
    import OpenImageIO as oiio

    from relight.io import read_image, write_image

    image = read_image(path, require_colour=False)
    for part in image.parts:
        spec = part.spec
        formats = part.formats
        if all(f in ("half", "float", "double") for f in formats):
            spec.set_format(oiio.TypeDesc(pixel_type))
        else:
            new = [pixel_type if f in ("half", "float", "double") else f for f in formats]
            spec.channelformats = tuple(oiio.TypeDesc(f) for f in new)
    write_image(path, image, overwrite=True)


def relight_job(src: str, dst: str, expected_format: str, settings, pixel_type: str | None) -> dict:
    """Check the header, relight ``src`` into ``dst`` as ``relight apply`` would, optionally convert."""
    from relight.batch import relight_file
    from relight.frames import SettingsError, Task

    check_header(src, expected_format, _LIMITS)
    planner = _planner(settings)
    known = len(planner.created)
    try:
        relight_file(Task(0, src, dst), planner)
        if pixel_type:
            _convert_pixel_type(dst, pixel_type)
    except SettingsError as exc:
        raise Problem("unknown-name" if "unknown" in str(exc) else "bad-parameter", _scrub(str(exc), src)) from None
    warnings = [w for _, r in planner.created[known:] for w in r.warnings]
    return {"warnings": warnings}


def export_job(spec_fields: dict, archive: bool, lmt: bool, folder: str) -> dict:
    """One relight as CLF (the working-space one, or the ACES LMT), or the .ocioz archive of its config."""
    from pathlib import Path

    from relight import ocio

    spec = ocio.RelightSpec(**spec_fields)
    try:
        ex = ocio.build([spec])
        if archive:
            ocio.write(ex, folder, archive=True)
            data = (Path(folder) / ocio.ARCHIVE_FILE).read_bytes()
            name = ocio.ARCHIVE_FILE
        else:
            look = ex.looks[0]
            name = look.lmt_clf if lmt else look.clf
            if name not in ex.groups:
                raise Problem("not-exportable", "this config has no ACES interchange role: no LMT variant")
            data = ocio.write_clf(ex, name, folder).read_bytes()
    except ValueError as exc:
        text = str(exc).splitlines()[0]
        kind = "not-exportable" if "no exact OCIO transform" in text else "unknown-name"
        kind = kind if "unknown" in text or kind == "not-exportable" else "bad-parameter"
        raise Problem(kind, text) from None
    return {"data": data, "name": name, "look": ex.looks[0].name}


def _warm_up() -> None:
    """Import and compile what a first job needs (colour-science, OCIO, numba kernels) on a 4x4 image."""
    import tempfile

    import numpy as np

    from relight.batch import Settings, relight_file
    from relight.frames import Task
    from relight.io import Image, Part, write_image

    try:
        import OpenImageIO as oiio

        with tempfile.TemporaryDirectory(prefix="relight-warm-") as tmp:
            src, dst = os.path.join(tmp, "in.exr"), os.path.join(tmp, "out.exr")
            spec = oiio.ImageSpec(4, 4, 3, "half")
            write_image(src, Image(src, "openexr", [Part(spec, np.full((4, 4, 3), 0.5, np.float32))]))
            relight_file(Task(0, src, dst), _planner(Settings("D65", "A")))
    except Exception:  # a warm-up that fails only makes the first job slower
        pass


def _main(conn, limits: Limits, threads: int) -> None:
    """The worker process: initialise, warm up, then answer jobs until the pipe closes."""
    _init(limits, threads)
    _warm_up()
    conn.send(("ready", os.getpid()))
    while True:
        try:
            message = conn.recv()
        except (EOFError, OSError, KeyboardInterrupt):
            return
        kind, args = message
        try:
            conn.send(("started",))  # the parent retries a job that never got here on another worker
        except (OSError, ValueError):
            return
        try:
            fn = {"relight": relight_job, "export": export_job}[kind]
            reply = ("ok", fn(*args))
        except Problem as exc:
            reply = ("problem", exc.kind, exc.detail)
        except MemoryError:
            reply = ("problem", "too-large", f"the job ran out of the worker's {limits.worker_memory_mb} MiB")
        except Exception as exc:
            from relight.io import ImageError

            paths = [a for a in args if isinstance(a, str) and os.sep in a]
            if isinstance(exc, ImageError):
                reply = ("problem", "unreadable-image", _scrub(str(exc), *paths))
            else:
                detail = _scrub(f"{type(exc).__name__}: {exc}", *paths)
                reply = ("problem", "internal", detail, traceback.format_exc())
        try:
            conn.send(reply)
        except (OSError, ValueError):
            return


# --- the parent side --------------------------------------------------------------------------------


class WorkerDied(Exception):
    """The worker died while it ran the job."""


class WorkerGone(WorkerDied):
    """The worker was dead before it took the job: the job can go to another worker."""


class _Worker:
    def __init__(self, context, limits: Limits, threads: int):
        self.conn, child = context.Pipe()
        self.process = context.Process(target=_main, args=(child, limits, threads), daemon=True, name="relight-worker")
        self.process.start()
        child.close()
        self.ready = False
        self.jobs = 0

    @property
    def pid(self) -> int | None:
        return self.process.pid

    def alive(self) -> bool:
        return self.process.is_alive()

    def wait_ready(self, timeout: float) -> bool:
        """Consume the worker's ``ready``; False when it did not come in time or the worker died."""
        if self.ready:
            return True
        try:
            if not self.conn.poll(timeout):
                return False
            message = self.conn.recv()
        except (EOFError, OSError):
            return False
        self.ready = message[0] == "ready"
        return self.ready

    def call(self, message, timeout: float):
        """Send one job and wait for its reply; TimeoutError past ``timeout``, WorkerDied if it dies."""
        deadline = time.monotonic() + timeout
        if not self.wait_ready(max(0.0, timeout)):
            if not self.alive():
                raise WorkerDied(f"the worker process exited (code {self.process.exitcode}) before it was ready")
            raise TimeoutError
        # TimeoutError is an OSError: it is raised outside the blocks that turn OSError into a dead worker
        try:
            self.conn.send(message)
            ack = self.conn.recv() if self.conn.poll(max(0.0, deadline - time.monotonic())) else None
        except (EOFError, OSError):
            self.process.join(1)
            raise WorkerGone(f"the worker process had exited (code {self.process.exitcode})") from None
        if ack is None:
            raise TimeoutError
        if ack[0] != "started":
            raise WorkerDied(f"the worker answered {ack[0]!r} instead of taking the job")
        try:
            reply = self.conn.recv() if self.conn.poll(max(0.0, deadline - time.monotonic())) else None
        except (EOFError, OSError):
            self.process.join(1)
            raise WorkerDied(f"the worker process died (exit code {self.process.exitcode})") from None
        if reply is None:
            raise TimeoutError
        self.jobs += 1
        return reply

    def kill(self) -> None:
        try:
            self.process.kill()
            self.process.join(5)
        except (OSError, ValueError, AssertionError):
            pass
        self.conn.close()


class Pool:
    """``limits.jobs`` worker processes, admission control and replacement of dead or stuck workers."""

    def __init__(self, limits: Limits, threads: int | None = None):
        self.limits = limits
        try:
            cores = len(os.sched_getaffinity(0))
        except AttributeError:
            cores = os.cpu_count() or 1
        self.threads = threads or max(1, cores // limits.jobs)
        self.context = multiprocessing.get_context("spawn")
        self.admitted = 0  # requests holding a place: running or waiting
        self.running = 0
        self.restarts = 0
        self.rejected = 0
        self._idle: asyncio.Queue | None = None
        self._workers: list[_Worker] = []
        self._lock = threading.Lock()
        self._calls = ThreadPoolExecutor(max_workers=limits.jobs, thread_name_prefix="relight-call")

    # lifecycle

    def _spawn(self) -> _Worker:
        worker = _Worker(self.context, self.limits, self.threads)
        with self._lock:
            self._workers.append(worker)
        return worker

    async def start(self, ready_timeout: float = 120.0) -> None:
        self._idle = asyncio.Queue()
        workers = [self._spawn() for _ in range(self.limits.jobs)]
        loop = asyncio.get_running_loop()
        await asyncio.gather(*(loop.run_in_executor(self._calls, w.wait_ready, ready_timeout) for w in workers))
        for w in workers:
            self._idle.put_nowait(w)

    async def close(self) -> None:
        with self._lock:
            workers, self._workers = self._workers, []
        for w in workers:
            w.kill()
        self._calls.shutdown(wait=False, cancel_futures=True)

    def _replace(self, worker: _Worker) -> _Worker:
        worker.kill()
        with self._lock:
            if worker in self._workers:
                self._workers.remove(worker)
            self.restarts += 1
        return self._spawn()

    # state, for /healthz and /metrics

    def pids(self) -> list[int]:
        with self._lock:
            return [w.pid for w in self._workers if w.pid]

    def alive(self) -> int:
        with self._lock:
            return sum(1 for w in self._workers if w.alive())

    # admission

    def admit(self) -> _Admission:
        if self.admitted >= self.limits.jobs + self.limits.queue:
            self.rejected += 1
            raise Problem(
                "overloaded",
                f"{self.admitted} requests are running or queued (limit {self.limits.jobs} running "
                f"+ {self.limits.queue} queued); retry after {self.limits.retry_after_s} s",
                headers={"Retry-After": str(self.limits.retry_after_s)},
            )
        self.admitted += 1
        return _Admission(self)

    async def run(self, message, deadline: float):
        """Run one job before ``deadline`` (time.monotonic()); its reply, or a Problem."""
        retry = {"Retry-After": str(self.limits.retry_after_s)}
        remaining = deadline - time.monotonic()
        try:
            worker = await asyncio.wait_for(self._idle.get(), max(0.001, remaining))
        except (asyncio.TimeoutError, TimeoutError):
            raise Problem("timeout", "no worker became free within the time limit", headers=retry) from None
        loop = asyncio.get_running_loop()
        self.running += 1
        try:
            if not worker.alive():  # died while idle (killed from outside)
                worker = self._replace(worker)
            try:
                for attempt in range(3):
                    remaining = max(0.0, deadline - time.monotonic())
                    try:
                        reply = await loop.run_in_executor(self._calls, worker.call, message, remaining)
                        break
                    except WorkerGone:  # the job never reached it: give it to a fresh worker
                        worker = self._replace(worker)
                        if attempt == 2:
                            raise
            except TimeoutError:
                worker = self._replace(worker)
                raise Problem(
                    "timeout",
                    f"the job did not finish within the time limit ({self.limits.timeout_s:g} s); it was stopped",
                    headers=retry,
                ) from None
            except WorkerDied as exc:
                worker = self._replace(worker)
                raise Problem(
                    "unreadable-image",
                    f"decoding or relighting this file crashed its worker process ({exc}); "
                    "the file is corrupt or beyond what the worker's memory allows",
                ) from None
        finally:
            self.running -= 1
            self._idle.put_nowait(worker)
        if reply[0] == "ok":
            return reply[1]
        if reply[1] == "internal" and len(reply) > 3:
            print(f"relight serve: worker error: {reply[2]}\n{reply[3]}", file=sys.stderr)
        raise Problem(reply[1], reply[2])

    def describe(self) -> dict:
        return {"limits": asdict(self.limits), "threads_per_worker": self.threads}


class _Admission:
    def __init__(self, pool: Pool):
        self.pool = pool
        self.done = False

    def release(self) -> None:
        if not self.done:
            self.done = True
            self.pool.admitted -= 1

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.release()
