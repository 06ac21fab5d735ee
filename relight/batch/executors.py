"""Where a batch's frames run: the one per-frame function, and the executors that run it.

:func:`process_frame` relights one frame described by a picklable :class:`Job` and answers a
:class:`Result`; every executor runs it: :class:`InProcess` (``--jobs 1``: in this process, when the frame is
submitted), :class:`LocalPool` (``--jobs N``: :class:`relight.batch.pool.WorkerPool`, where a worker that dies
costs only its frame, and workers die with their parent) and :class:`DaskCluster` (``--scheduler dask``, a
local Dask cluster, or ``tcp://HOST:8786``, a running scheduler). :func:`open_executor` picks one.

A failed frame is a failed :class:`Result` whose message is :func:`error_line`: one line naming the file,
made from the error's type (never from the words of its message).

Nothing heavy is imported at module level: ``relight --help`` must stay instant.
"""

from __future__ import annotations

import os
import sys
import time
import traceback
from concurrent.futures import Future
from dataclasses import dataclass

from relight.batch.manifest import checksum_soon, file_checksum, params_digest
from relight.errors import (
    OutputExists,
    RelightError,
    ServiceFault,
    UsageError,
    WorkerDied,
    describe,
    safe_text,
)
from relight.files.pipeline import Planner, relight_file
from relight.files.task import Task
from relight.request import RelightRequest

__all__ = [
    "DaskCluster",
    "InProcess",
    "Job",
    "LocalPool",
    "Result",
    "SchedulerError",
    "error_line",
    "open_executor",
    "process_frame",
]


@dataclass
class Result:
    """What became of one frame."""

    task: Task
    ok: bool
    message: str = ""
    traceback: str = ""
    seconds: float = 0.0
    warnings: tuple[str, ...] = ()
    skipped: bool = False
    record: dict | None = None  # a frame done: its manifest line
    done_before: bool = False  # skipped because the manifest has it done (else: because its output exists)
    lost: bool = False  # the executor lost the frame (its worker died): it may have left a temporary file


def _name(value) -> str:
    return safe_text(os.fsdecode(value) if isinstance(value, (bytes, os.PathLike)) else value)


def error_line(exc: BaseException, task: Task) -> str:
    """One line for a frame's failure, naming the file; by the error's type:

    - a worker that died or a job past its time (:class:`relight.errors.ServiceFault`): about the machine,
      so the line names the frame's input;
    - relight's own errors (:class:`relight.errors.RelightError`: an unreadable input, a failed write, an
      existing output) and ``FileExistsError``: their message, which names the file;
    - another ``OSError`` (no space left, no permission): the file it names (else the output) and its reason;
    - anything else (a bug): the input, the type and the message.
    """
    if isinstance(exc, ServiceFault):
        return f"{_name(task.source)}: {describe(exc)}"
    if isinstance(exc, (RelightError, FileExistsError)):
        return safe_text(exc)
    if isinstance(exc, OSError):
        name = exc.filename if exc.filename is not None else task.output
        return f"{_name(name)}: {safe_text(exc.strerror or exc)}"
    return f"{_name(task.source)}: {describe(exc)}"


# --- one frame, under any executor ---------------------------------------------------------------


@dataclass(frozen=True)
class Job:
    """Everything one frame needs, picklable: what a pool's or a Dask worker gets."""

    task: Task
    settings: RelightRequest
    recipes: dict  # the parent's portable recipes, so that the worker plans nothing it already has
    overwrite: bool = False
    make_folders: bool = False
    record: bool = False  # checksum the input and output for the manifest
    threads: int | None = None  # numba and OpenImageIO threads for this worker (None: leave them)
    in_process: bool = False  # a UsageError stops the batch (raised) instead of failing the frame


_WORKER: dict = {"planners": {}, "threads": None}  # per worker process: planners by request, threads set


def _planner(job: Job) -> Planner:
    planners = _WORKER["planners"]
    planner = planners.get(job.settings)
    if planner is None:
        if len(planners) >= 8:  # a long-lived worker keeps a few requests' plans, not all it has seen
            planners.clear()
        planner = planners[job.settings] = Planner(job.settings, job.recipes)
    return planner


def set_threads(threads: int) -> None:
    """Give this process ``threads`` threads for numba and OpenImageIO (a Dask worker; the pool's workers are
    set up by :class:`relight.batch.pool.WorkerPool`)."""
    from relight.batch.pool import thread_environment

    os.environ.update(thread_environment(threads))
    if "numba" in sys.modules:  # only if something loaded it before the first frame
        import numba

        numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    import OpenImageIO as oiio

    oiio.attribute("threads", threads)
    oiio.attribute("exr_threads", threads)
    _WORKER["threads"] = threads


def compile_kernels() -> None:
    """Relight half frames with the compiled kernel from now on (:func:`relight.maths.half_product.use_compiled`,
    loaded at the first half frame: float frames never load numba): for a process that relights many
    frames, which pays numba's start (0.6 s, and a compile into the user cache the first time) once."""
    from relight.maths import half_product

    half_product.use_compiled(True, when_used=True)


def prepare_worker(compiled: bool = False) -> None:
    """A pool worker's start, before its first frame: what every frame imports, and (``compiled``) the
    compiled kernel for its half frames."""
    import OpenEXR  # noqa: F401  (imported once, here, rather than in the first frame)

    from relight.files import (
        stream,  # noqa: F401
    )

    if compiled:
        compile_kernels()


def process_frame(job: Job, planner: Planner | None = None) -> Result:
    """Relight one frame; the one function every executor runs (in process, in a pool's worker, on Dask).

    Failures come back as a failed :class:`Result` (a :class:`relight.errors.UsageError` other than an output
    that appeared meanwhile is raised when ``job.in_process``: the batch stops). An interrupt
    (``KeyboardInterrupt``, the pool's SIGTERM) unwinds the frame, removing its temporary file, and propagates.
    """
    task = job.task
    if job.threads and _WORKER["threads"] != job.threads:
        set_threads(job.threads)
    planner = planner or _planner(job)
    start = time.perf_counter()
    known = len(planner.created)
    try:
        record, written = None, {}
        # The manifest's checksums overlap the frame: the input's is read while the frame is relit, the
        # output's while it is synced (on a 4K frame they cost as much as the fsync, a tenth of the frame).
        input_checksum = checksum_soon(task.source) if job.record else None
        recipe = relight_file(
            task,
            planner,
            overwrite=job.overwrite,
            make_folders=job.make_folders,
            on_written=(lambda tmp: written.update(file_checksum(tmp))) if job.record else None,
        )
        if job.record:
            record = {
                "frame": task.frame,
                "input": os.path.abspath(task.source),
                "input_checksum": input_checksum(),
                "params": params_digest(job.settings, recipe),
                "output_checksum": written or file_checksum(task.output),  # a writer that showed no file
                "seconds": round(time.perf_counter() - start, 4),
            }
    except UsageError as exc:
        if job.in_process and not isinstance(exc, OutputExists):  # wrong for every frame: the batch stops
            raise
        return Result(task, False, error_line(exc, task), traceback.format_exc(), time.perf_counter() - start)
    except Exception as exc:
        return Result(task, False, error_line(exc, task), traceback.format_exc(), time.perf_counter() - start)
    warnings = tuple(w for _, r in planner.created[known:] for w in r.warnings) + tuple(recipe.notes if recipe else ())
    return Result(task, True, seconds=time.perf_counter() - start, warnings=warnings, record=record)


def outcome(future: Future, task: Task) -> Result:
    """The :class:`Result` of a finished, not cancelled, future of :func:`process_frame`: its own, or a failed
    one when the executor lost the frame (a worker that died). A :class:`UsageError` is raised."""
    try:
        return future.result()
    except UsageError:
        raise
    except Exception as exc:  # process_frame answers every error of its own: this is the executor's
        lost = exc if isinstance(exc, ServiceFault) else WorkerDied(f"the worker failed: {describe(exc)}")
        return Result(task, False, error_line(lost, task), "".join(traceback.format_exception(exc)), lost=True)


# --- executors ----------------------------------------------------------------------------------


class InProcess:
    """``--jobs 1``: each frame runs in this process when it is submitted; an interrupt propagates from
    :meth:`submit`."""

    in_process = True
    window = 1  # frames submitted ahead
    job_threads = None  # threads for the Job: this process keeps its own

    def __init__(self, planner: Planner):
        self.planner = planner

    def submit(self, job: Job) -> Future:
        future = Future()
        try:
            future.set_result(process_frame(job, self.planner))
        except Exception as exc:
            future.set_exception(exc)
        return future

    def stop(self) -> None:
        pass

    def close(self) -> None:
        pass


class LocalPool:
    """``--jobs N``: :class:`relight.batch.pool.WorkerPool` of ``jobs`` processes, ``threads`` threads each."""

    in_process = False
    job_threads = None  # the pool sets its workers' threads

    def __init__(self, jobs: int, threads: int, compiled: bool = False):
        # each worker imports once, then takes frame after frame
        from relight.batch.pool import WorkerPool  # multiprocessing: only for --jobs, not a one-file apply

        self.pool = WorkerPool(jobs, threads=threads, initializer=prepare_worker, initargs=(compiled,))
        self.pool.start()  # now, not at the first frame: the workers' imports overlap the parent's planning
        self.window = 2 * jobs

    def submit(self, job: Job) -> Future:
        return self.pool.submit(process_frame, job)

    def pids(self) -> list[int]:
        return self.pool.pids()

    def stop(self) -> None:
        """Now: frames not started are cancelled, the workers abandon theirs (removing their temporary files)."""
        self.pool.stop()

    def close(self) -> None:
        self.pool.close()


class SchedulerError(ServiceFault, RuntimeError):
    """The Dask scheduler could not be started or reached (exit code 1)."""


class DaskCluster:
    """``--scheduler dask``: a local Dask cluster of ``jobs`` worker processes (one thread each, loopback only,
    no dashboard); ``--scheduler tcp://HOST:8786``: a running scheduler, whose workers keep their settings."""

    in_process = False

    def __init__(self, scheduler: str, jobs: int, threads: int):
        try:
            import distributed
        except ImportError:
            raise UsageError(
                f"--scheduler {scheduler} needs Dask distributed, which is not installed: pip install 'relight[dask]'"
            ) from None
        import logging

        from relight.batch.pool import thread_environment

        self.cluster = None
        try:
            if scheduler == "dask":
                self.cluster = distributed.LocalCluster(
                    n_workers=jobs,
                    threads_per_worker=1,
                    processes=True,
                    host="127.0.0.1",
                    scheduler_port=0,
                    dashboard_address=None,
                    silence_logs=logging.ERROR,
                    env=thread_environment(threads),
                )
                self.client = distributed.Client(self.cluster)
            else:
                self.client = distributed.Client(scheduler, timeout="10s")
        except (OSError, TimeoutError) as exc:
            if self.cluster is not None:
                self.cluster.close()
            raise SchedulerError(f"--scheduler {scheduler}: {describe(exc)}") from None
        self.executor = self.client.get_executor(pure=False)
        self.window = 2 * max(jobs, sum(self.client.nthreads().values()))
        self.job_threads = threads if self.cluster is not None else None

    def submit(self, job: Job) -> Future:
        return self.executor.submit(process_frame, job)

    def stop(self) -> None:
        self.close()

    def close(self) -> None:
        try:
            self.executor.shutdown(wait=False)
            self.client.close()
            if self.cluster is not None:
                self.cluster.close()
        except Exception:  # a scheduler gone already
            pass


#: Frames per process from which a batch uses the compiled half kernel: numba's start (0.66 s of CPU and
#: 130 MiB resident here, from its cache) against the numpy form's extra 0.16 s of CPU per 4K half frame
#: (docs/benchmarks.md, Run 10, "Where a frame's time goes"): even at 5 4K frames, at about 17 2K ones.
COMPILE_FROM_FRAMES = 8


def open_executor(jobs: int, scheduler: str | None, threads: int, planner: Planner, frames: int = 1):
    """The executor for ``--jobs`` and ``--scheduler``: in process for one job and no scheduler, else the local
    pool, else Dask. ``frames``: how many the batch has (a one-file relight never loads numba)."""
    if scheduler is not None:
        return DaskCluster(scheduler, jobs, threads)
    if jobs == 1:
        if frames >= COMPILE_FROM_FRAMES:
            compile_kernels()  # numba's start is paid once for the batch's frames
        return InProcess(planner)
    return LocalPool(jobs, threads, compiled=frames >= COMPILE_FROM_FRAMES * jobs)
