"""The service's side of the worker pool: admission control, the per-request deadline, the workers' state.

The processes are :class:`relight.pool.WorkerPool`'s (the one crash-tolerant pool of relight): ``jobs``
spawned workers, each with ``cores / jobs`` threads and the service's memory limit, initialised by
:func:`relight_server.jobs.init_worker`. A worker that dies (a decoder's crash, the OOM killer, ``kill``)
fails only the job it held and is replaced; a job past its request's deadline has its worker stopped
and replaced. Here, on top of it:

- admission: at most ``jobs + queue`` requests hold a place (uploading, waiting or running); beyond, 503
  with ``Retry-After`` at once;
- the deadline: a job gets what is left of its request's time, waiting included;
- the state that ``/healthz`` and ``/metrics`` report: workers alive, jobs running and queued, restarts.
"""

from __future__ import annotations

import asyncio
import time

from relight.errors import ServiceFault, WorkerDied
from relight.pool import JobTimeout, WorkerPool, cores

from . import jobs
from .limits import Limits
from .problems import Problem

READY_TIMEOUT_S = 180.0  # the workers' start and warm-up (imports, numba compiles) on a slow machine


class Workers:
    """``limits.jobs`` worker processes behind admission control; see the module's docstring."""

    def __init__(self, limits: Limits, threads: int | None = None, warm: bool = True):
        self.limits = limits
        self.threads = threads or max(1, cores() // limits.jobs)
        self.warm = warm
        self.admitted = 0  # requests holding a place: uploading, waiting or running
        self.submitted = 0  # jobs handed to the pool and not done
        self._pool: WorkerPool | None = None
        self._pids: list[int] = []
        self._seen: set[int] = set()  # every worker pid seen: restarts = those beyond the first generation
        self._first: int = 0

    # lifecycle

    def _new_pool(self) -> WorkerPool:
        return WorkerPool(
            self.limits.jobs,
            threads=self.threads,
            memory_mb=self.limits.worker_memory_mb,
            initializer=jobs.init_worker,
            initargs=(self.limits, self.warm),
        )

    async def start(self) -> None:
        """Start the workers and wait until each is initialised and warm."""
        self._pool = self._new_pool()
        deadline = time.monotonic() + READY_TIMEOUT_S
        ready: set[int] = set()
        while len(ready) < self.limits.jobs and time.monotonic() < deadline:
            # a job is answered only by a warm worker; a round per worker until each has answered one
            pings = [asyncio.wrap_future(self._pool.submit(jobs.ready)) for _ in range(self.limits.jobs)]
            ready.update(await asyncio.wait_for(asyncio.gather(*pings), max(1.0, deadline - time.monotonic())))
            ready &= set(self._pool.pids())
        self._poll()
        self._first = len(self._seen)

    async def close(self) -> None:
        pool, self._pool = self._pool, None
        if pool is not None:
            await asyncio.get_running_loop().run_in_executor(None, pool.stop)

    # state, for /healthz and /metrics

    def _poll(self) -> list[int]:
        try:
            pids = self._pool.pids() if self._pool is not None else []
        except RuntimeError:  # the process table changed while it was read: the last known state
            return self._pids
        self._seen.update(pids)
        self._pids = pids
        return pids

    def pids(self) -> list[int]:
        return self._poll()

    def alive(self) -> int:
        return len(self._poll())

    @property
    def restarts(self) -> int:
        """Workers started to replace others (dead, or stopped past their time)."""
        return max(0, len(self._seen) - self._first)

    @property
    def running(self) -> int:
        return min(self.submitted, self.limits.jobs)

    @property
    def queued(self) -> int:
        return max(0, self.admitted - self.running)

    # admission

    def admit(self) -> _Admission:
        """A place for one request, or 503 (``overloaded``) when ``jobs + queue`` are taken."""
        if self.admitted >= self.limits.jobs + self.limits.queue:
            raise Problem(
                "overloaded",
                f"{self.admitted} requests are running or queued (limit {self.limits.jobs} running "
                f"+ {self.limits.queue} queued); retry after {self.limits.retry_after_s} s",
                headers=self._retry(),
            )
        self.admitted += 1
        return _Admission(self)

    def _retry(self) -> dict:
        return {"Retry-After": str(self.limits.retry_after_s)}

    async def run(self, fn, *args, deadline: float):
        """``fn(*args)`` in a worker before ``deadline`` (``time.monotonic()``): its result, or its typed
        error; a :class:`Problem` ``timeout`` past the deadline, :class:`ServiceFault` when the worker died."""
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            raise self._timeout()
        job = self._pool.submit(fn, *args, timeout=remaining)
        self.submitted += 1
        try:
            return await asyncio.wait_for(asyncio.shield(asyncio.wrap_future(job)), remaining)
        except (asyncio.TimeoutError, TimeoutError):
            job.kill()  # waiting: never started; running: its worker is stopped and replaced
            raise self._timeout() from None
        except asyncio.CancelledError:  # the request was abandoned (the server stops, the client left)
            job.kill()
            raise
        except JobTimeout:
            raise self._timeout() from None
        except WorkerDied as exc:
            raise ServiceFault(
                f"{exc}; the file may be beyond what a worker's memory allows, or the worker was killed. "
                "It has been replaced: retry"
            ) from None
        finally:
            self.submitted -= 1
            self._poll()

    def _timeout(self) -> Problem:
        return Problem(
            "timeout",
            f"the request did not finish within the time limit ({self.limits.timeout_s:g} s); its job was stopped",
            headers=self._retry(),
        )


class _Admission:
    def __init__(self, workers: Workers):
        self.workers = workers
        self.done = False

    def release(self) -> None:
        if not self.done:
            self.done = True
            self.workers.admitted -= 1

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.release()
