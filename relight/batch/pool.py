"""One crash-tolerant pool of worker processes, for ``relight apply --jobs N`` and ``relight serve``.

Built on Pebble's ``ProcessPool`` (a well-kept library that does what the standard library's
``ProcessPoolExecutor`` does not: a worker that dies fails only the job it held, and is replaced; a job
past its time limit has its worker stopped and replaced). relight adds what both of its users need:

- errors by type: a dead worker is :class:`relight.errors.WorkerDied` (with the signal or exit code),
  a job past its time is :class:`JobTimeout`; an exception raised by the job itself comes back as it was;
- jobs wait in the pool's own queue until a worker is free, so :meth:`Future.cancel` of a waiting job is
  exact (it never reaches a worker), and a worker killed while idle (which makes Pebble give up for good)
  costs nothing: the pool starts fresh workers and hands them the jobs none had taken;
- workers die with their parent: each watches its parent process and exits within
  :data:`ORPHAN_CHECK_S` once it is gone (``kill -9`` of the parent leaves no worker writing files);
- per-worker threads for numba and OpenImageIO (a share of the cores, so N workers do not oversubscribe
  the machine), and optionally an address-space limit (``RLIMIT_AS``) for untrusted files;
- SIGTERM (what :meth:`WorkerPool.stop` sends) makes a worker abandon its job by unwinding it, so a
  half-written output's temporary file is removed before the worker exits; SIGINT is left to the parent.

Workers are spawned, never forked: the parent may run OpenImageIO's or numba's threads, which fork breaks.
"""

from __future__ import annotations

import os
import signal
import threading
from concurrent.futures import CancelledError, Future

from relight.errors import ServiceFault, WorkerDied

__all__ = ["JobTimeout", "WorkerPool", "cores", "thread_environment"]

#: Seconds between a worker's checks that its parent is still alive.
ORPHAN_CHECK_S = 0.5


class JobTimeout(ServiceFault):
    """A job ran past its time limit; its worker was stopped and replaced."""


def cores() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def _spawn():
    """multiprocessing's spawn context (imported here: a one-file apply, which asks only cores(), need not)."""
    import multiprocessing

    return multiprocessing.get_context("spawn")


def thread_environment(threads: int) -> dict:
    """Environment variables that give numba and the BLAS libraries ``threads`` threads."""
    names = ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
    return dict.fromkeys(names, str(threads))


# --- inside a worker --------------------------------------------------------------------------------

_STATE = {"in_job": False}


class _Terminated(BaseException):
    """SIGTERM in a job: unwinds it (its ``finally`` blocks run), then the worker exits."""


def _on_sigterm(signum, frame) -> None:
    if _STATE["in_job"]:
        _STATE["in_job"] = False  # a second SIGTERM while unwinding must not interrupt the clean-up
        raise _Terminated
    os._exit(128 + signum)


def _watch_parent(parent: int) -> None:
    import time

    while os.getppid() == parent:
        time.sleep(ORPHAN_CHECK_S)
    os._exit(1)  # the parent is gone: nobody would collect this worker's results


def _init_worker(parent: int, threads: int | None, memory_mb: int | None, initializer, initargs) -> None:
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True, name="relight-orphan-check").start()
    if os.getppid() != parent:  # the parent died while this worker started
        os._exit(1)
    signal.signal(signal.SIGTERM, _on_sigterm)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the whole process group: the parent decides
    if memory_mb:
        import resource

        cap = int(memory_mb) * 1024 * 1024
        try:
            resource.setrlimit(resource.RLIMIT_AS, (cap, cap))
            resource.setrlimit(resource.RLIMIT_CORE, (0, 0))  # no core dumps of crashed decoders
        except (ValueError, OSError):  # a hard limit below ours: keep the lower one
            pass
    if threads:
        os.environ.update(thread_environment(threads))
        import OpenImageIO as oiio

        oiio.attribute("threads", threads)
        oiio.attribute("exr_threads", threads)
    if initializer is not None:
        initializer(*initargs)


def _run_job(fn, args, kwargs):
    _STATE["in_job"] = True
    try:
        return fn(*args, **kwargs)
    except _Terminated:
        os._exit(128 + signal.SIGTERM)
    finally:
        _STATE["in_job"] = False


# --- the parent side --------------------------------------------------------------------------------

#: How many times a job is handed to a fresh set of workers when the workers die before one takes it.
REDISPATCH_LIMIT = 3


class _Job(Future):
    """The future of one job, with the pool's error types. :meth:`cancel` cancels only a job still in the
    pool's queue (like the standard library's executors: a job handed to a worker runs); :meth:`kill` stops
    it wherever it is."""

    def __init__(self, lock, fn, args, kwargs, timeout):
        super().__init__()
        self.lock = lock  # the pool's
        self.call = (fn, args, kwargs, timeout)
        self.inner: Future | None = None  # Pebble's future, once the job is handed to the workers
        self.pebble = None  # the Pebble pool it was handed to
        self.tries = 0
        self.notified = False  # set_running_or_notify_cancel called (once, under the lock)

    def cancel(self) -> bool:
        if not super().cancel():
            return False
        with self.lock:  # waiters (concurrent.futures.wait) see it done now, not when the queue gets to it
            if not self.notified:
                self.notified = True
                self.set_running_or_notify_cancel()
        return True

    def kill(self) -> None:
        inner = self.inner
        if inner is not None:
            inner.cancel()  # Pebble stops the worker of a running job
        elif not self.cancel():  # back in the queue after Pebble gave up
            _settle(self, error=WorkerDied("the job was cancelled before a worker took it"))


def _settle(job: _Job, result=None, error: BaseException | None = None) -> None:
    """Resolve ``job`` unless it is resolved already (a stop and a worker's answer may cross)."""
    from concurrent.futures import InvalidStateError

    try:
        if error is not None:
            job.set_exception(error)
        else:
            job.set_result(result)
    except InvalidStateError:
        pass


def _translate(exc: BaseException) -> BaseException:
    from pebble import ProcessExpired

    if isinstance(exc, ProcessExpired):
        code = exc.exitcode
        how = f"was killed by {signal.Signals(-code).name}" if code and code < 0 else f"exited (code {code})"
        return WorkerDied(f"the worker process {how} while it ran the job")
    if isinstance(exc, TimeoutError):
        return JobTimeout("the job ran past its time limit; its worker was stopped")
    return exc


def _dispose(pebble) -> None:
    try:
        pebble.stop()
        pebble.join()
    except Exception:  # already stopped, or broken beyond stopping: its workers exit with their parent's check
        pass


class WorkerPool:
    """``workers`` spawned processes running jobs; see the module's docstring.

    ``threads``: numba/OpenImageIO threads per worker (default: the cores shared out). ``memory_mb``: an
    address-space limit per worker. ``initializer(*initargs)`` runs in each worker once it is set up
    (imports and warm-up belong there). ``max_tasks``: jobs per worker before it is replaced (0: no limit).

    Jobs wait in this pool's queue until a worker is free, and only then go to Pebble: so a cancelled job
    never reaches a worker, and at most ``workers`` jobs are ever in Pebble's hands. Pebble gives up for
    good when a worker dies while no job is running (an idle worker killed); this pool then starts a fresh
    Pebble pool and hands it the jobs that no worker had taken.
    """

    def __init__(
        self,
        workers: int,
        *,
        threads: int | None = None,
        memory_mb: int | None = None,
        initializer=None,
        initargs: tuple = (),
        max_tasks: int = 0,
    ):
        from collections import deque

        self.workers = max(1, int(workers))
        self.threads = threads or max(1, cores() // self.workers)
        self._options = dict(
            max_workers=self.workers,
            max_tasks=max_tasks,
            initializer=_init_worker,
            initargs=(os.getpid(), self.threads, memory_mb, initializer, tuple(initargs)),
            context=_spawn(),
        )
        self._lock = threading.RLock()
        self._pebble = self._new_pebble()
        self._queue: deque[_Job] = deque()  # submitted, not yet handed to a worker
        self._handed = 0  # handed to Pebble and not answered yet
        self._jobs: set[_Job] = set()  # not done yet
        self._stopped = False
        self._closing = False

    def _new_pebble(self):
        from pebble import ProcessPool

        return ProcessPool(**self._options)

    def start(self) -> None:
        """Start the workers now (Pebble starts them at the first job otherwise)."""
        with self._lock:
            if not self._stopped:
                self._pebble.active  # noqa: B018  (Pebble's property starts the pool)

    def submit(self, fn, /, *args, timeout: float | None = None, **kwargs) -> Future:
        """Run ``fn(*args, **kwargs)`` in a worker; ``timeout`` seconds from when a worker takes it."""
        job = _Job(self._lock, fn, args, kwargs, timeout)
        with self._lock:
            if self._stopped or self._closing:
                raise RuntimeError("the worker pool is closed")
            self._jobs.add(job)
            self._queue.append(job)
        job.add_done_callback(self._forget)
        self._dispatch()
        return job

    def _forget(self, job: _Job) -> None:
        with self._lock:
            self._jobs.discard(job)

    def _dispatch(self) -> None:
        """Hand queued jobs to Pebble while a worker is free for each."""
        while True:
            with self._lock:
                if self._stopped or not self._queue or self._handed >= self.workers:
                    return
                job = self._queue.popleft()
                if job.done():
                    continue  # cancelled while queued
                if not job.running():  # (a running one is back in the queue after Pebble gave up)
                    if job.notified:
                        continue
                    job.notified = True
                    if not job.set_running_or_notify_cancel():
                        continue
                self._handed += 1
                pebble = self._pebble
            fn, args, kwargs, timeout = job.call
            try:
                try:
                    inner = pebble.schedule(_run_job, args=(fn, args, kwargs), timeout=timeout)
                except RuntimeError:  # Pebble gave up (a worker died idle): start afresh
                    pebble = self._restart(pebble)
                    inner = pebble.schedule(_run_job, args=(fn, args, kwargs), timeout=timeout)
            except BaseException as exc:
                with self._lock:
                    self._handed -= 1
                _settle(job, error=exc)
                continue
            job.inner, job.pebble = inner, pebble
            job.tries += 1
            inner.add_done_callback(lambda f, job=job: self._answered(job, f))

    def _restart(self, broken):
        """A fresh Pebble pool in place of ``broken`` (once, whoever asks first); the broken one is stopped
        on a thread of its own (this may run on one of its threads)."""
        with self._lock:
            if self._pebble is broken and not self._stopped:
                self._pebble = self._new_pebble()
                threading.Thread(target=_dispose, args=(broken,), daemon=True, name="relight-pool-dispose").start()
            return self._pebble

    def _answered(self, job: _Job, inner: Future) -> None:
        from concurrent.futures.process import BrokenProcessPool

        with self._lock:
            self._handed -= 1
        try:
            result = inner.result()
        except CancelledError:
            _settle(job, error=WorkerDied("the job was cancelled and its worker stopped"))
        except BrokenProcessPool:
            # Pebble aborts the jobs it holds when it gives up, which it does only when no worker has a job
            # running: this one was not taken, so it goes to a fresh set of workers.
            self._restart(job.pebble)
            with self._lock:
                again = not self._stopped and job.tries < REDISPATCH_LIMIT
                if again:
                    job.inner = None
                    self._queue.appendleft(job)
            if not again:
                _settle(job, error=WorkerDied("the worker processes died before one could take the job"))
        except BaseException as exc:
            _settle(job, error=_translate(exc))
        else:
            _settle(job, result)
        self._dispatch()

    def pids(self) -> list[int]:
        """The worker processes alive now."""
        import multiprocessing

        from pebble.pool.process import WORKERS_NAME

        return [p.pid for p in multiprocessing.active_children() if p.name == WORKERS_NAME and p.pid]

    def close(self) -> None:
        """Finish the jobs submitted, then stop the workers."""
        from concurrent.futures import wait

        with self._lock:
            self._closing = True
            jobs = list(self._jobs)
        wait(jobs)
        with self._lock:
            pebble = self._pebble
        pebble.close()
        pebble.join()

    def stop(self) -> None:
        """Stop now: jobs not started are cancelled, workers abandon theirs (removing temporaries)."""
        with self._lock:
            self._stopped = True
            queued = list(self._queue)
            self._queue.clear()
            pebble = self._pebble
        for job in queued:
            if not job.cancel():  # taken once, and back in the queue
                _settle(job, error=WorkerDied("the pool was stopped before the job finished"))
        pebble.stop()
        pebble.join()
        with self._lock:
            jobs = list(self._jobs)
        for job in jobs:  # Pebble may leave the futures of stopped jobs unresolved
            _settle(job, error=WorkerDied("the pool was stopped before the job finished"))

    def __enter__(self) -> WorkerPool:
        return self

    def __exit__(self, kind, exc, tb) -> None:
        if kind is None:
            self.close()
        else:
            self.stop()
