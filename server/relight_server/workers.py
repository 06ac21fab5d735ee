"""The service's side of the worker pool: admission control, the per-request deadline, the workers' health.

The processes are :class:`relight.batch.pool.WorkerPool`'s (the one crash-tolerant pool of relight): ``jobs``
spawned workers, each with ``cores / jobs`` threads and the service's memory limit, initialised by
:func:`relight_server.jobs.init_worker`. A worker that dies (a decoder's crash, the OOM killer, ``kill``)
fails only the job it held and is replaced; a job past its request's deadline has its worker stopped
and replaced. Here, on top of it:

- two places per request. :meth:`Workers.admit` holds one of ``uploads`` places from the request's first
  byte to its answer (503 at once beyond). :meth:`Workers.run` takes one of ``jobs + queue`` places only
  once the body has arrived (503 with ``Retry-After`` beyond): a slow upload holds no job's place;
- the deadline: a job gets what is left of its request's time, waiting included;
- a fair share per client (:mod:`relight_server.share`): its upload places, job places and CPU seconds
  (429 beyond), and the workers' turns go round the clients;
- the client: when it closes its connection, its job is cancelled: a waiting job never starts; a running
  one is asked to stop (its slot's cancel flag, :func:`relight_server.jobs.cancel_point`) and stops at its
  next band, its worker kept. A worker is stopped and replaced only when a job outlives its time limit;
- health: every ``health_interval_s`` each worker is checked: one that is stopped (SIGSTOP, a frozen
  cgroup), or that is idle and has not written its heartbeat for :data:`SILENT_INTERVALS` intervals, is
  killed, and the pool starts its replacement at once (a ping job), not when the next request waits;
- the state that ``/healthz`` and ``/metrics`` report: workers alive, jobs running and queued, restarts.
"""

from __future__ import annotations

import asyncio
import multiprocessing
import os
import signal
import sys
import time

from relight.batch.pool import JobTimeout, WorkerPool, cores
from relight.errors import ServiceFault, WorkerDied

from . import jobs
from .access import current_client
from .connections import client_gone
from .limits import Limits
from .problems import Problem
from .share import FairShare

READY_TIMEOUT_S = 180.0  # the workers' start and warm-up (imports, numba compiles) on a slow machine
#: Health checks an idle worker may miss its heartbeat for before it counts as hung.
SILENT_INTERVALS = 3
#: A worker's heartbeat is written this often (seconds); at most the health interval.
HEARTBEAT_S = 1.0


class Workers:
    """``limits.jobs`` worker processes behind admission control; see the module's docstring."""

    def __init__(self, limits: Limits, threads: int | None = None, warm: bool = True, heartbeats: str | None = None):
        self.limits = limits
        self.threads = threads or max(1, cores() // limits.jobs)
        self.warm = warm
        self.heartbeats = heartbeats  # the folder where each worker touches a file named by its pid
        self.held = 0  # requests holding one of the `uploads` places: from their first byte to their answer
        self.admitted = 0  # requests with a job's place: queued or running
        self.submitted = 0  # jobs handed to the pool and not done
        self.unhealthy = 0  # workers killed because they were stopped, or idle and silent
        self.cancelled = 0  # running jobs asked to stop because their client went away
        self.share = FairShare(limits, limits.jobs, limits.client_cpu_share * limits.jobs * self.threads)
        # one slot per job running at once, shared with the workers: a cancel flag and the CPU seconds taken
        spawn = multiprocessing.get_context("spawn")
        self._cancel = spawn.RawArray("b", limits.jobs)
        self._cpu = spawn.RawArray("d", limits.jobs)
        self._free_slots = list(range(limits.jobs))
        self._pool: WorkerPool | None = None
        self._pids: list[int] = []
        self._seen: set[int] = set()  # every worker pid seen: restarts = those beyond the first generation
        self._first: int = 0
        self._watch: asyncio.Task | None = None

    # lifecycle

    def _new_pool(self) -> WorkerPool:
        return WorkerPool(
            self.limits.jobs,
            threads=self.threads,
            memory_mb=self.limits.worker_memory_mb,
            initializer=jobs.init_worker,
            initargs=(
                self.limits,
                self.warm,
                self.heartbeats,
                min(HEARTBEAT_S, self.limits.health_interval_s),
                (self._cancel, self._cpu),
            ),
        )

    async def start(self) -> None:
        """Start the workers, wait until each is initialised and warm, then watch their health."""
        self._pool = self._new_pool()
        await self._fill()
        self._first = len(self._seen)
        self._watch = asyncio.get_running_loop().create_task(self._watch_health())

    async def _fill(self) -> None:
        """Wait until ``jobs`` workers are alive and warm (pings start the pool's replacements)."""
        deadline = time.monotonic() + READY_TIMEOUT_S
        ready: set[int] = set()
        while len(ready) < self.limits.jobs and time.monotonic() < deadline:
            # a job is answered only by a warm worker; a round per worker until each has answered one
            pings = [asyncio.wrap_future(self._pool.submit(jobs.ready)) for _ in range(self.limits.jobs)]
            results = await asyncio.wait_for(
                asyncio.gather(*pings, return_exceptions=True), max(1.0, deadline - time.monotonic())
            )
            ready.update(r for r in results if isinstance(r, int))
            ready &= set(self._pool.pids())
        self._poll()

    async def close(self) -> None:
        if self._watch is not None:
            self._watch.cancel()
        pool, self._pool = self._pool, None
        if pool is not None:
            await asyncio.get_running_loop().run_in_executor(None, pool.stop)

    # health

    async def _watch_health(self) -> None:
        filling: asyncio.Task | None = None
        try:
            while True:
                await asyncio.sleep(self.limits.health_interval_s)
                try:
                    if self.check_health() and (filling is None or filling.done()):
                        # the replacements start now, not when a request waits; the checks go on meanwhile
                        filling = asyncio.get_running_loop().create_task(self._fill())
                except Exception as exc:  # a check that fails must not end the watch
                    print(f"relight-server: worker health check failed: {type(exc).__name__}: {exc}", file=sys.stderr)
        finally:
            if filling is not None:
                filling.cancel()

    def check_health(self) -> list[int]:
        """Kill the workers that are stopped, or idle and silent past :data:`SILENT_INTERVALS` health
        intervals; their pids (the pool replaces them)."""
        import psutil

        silent_after = SILENT_INTERVALS * self.limits.health_interval_s
        idle = self.submitted == 0
        killed = []
        now = time.time()
        for pid in self.pids():
            try:
                process = psutil.Process(pid)
                stopped = process.status() in (psutil.STATUS_STOPPED, psutil.STATUS_TRACING_STOP)
                beat = self._heartbeat(pid)
                silent = idle and beat is not None and now - beat > silent_after
                if stopped or silent:
                    os.kill(pid, signal.SIGKILL)
            except (psutil.Error, ProcessLookupError):  # gone already: the pool replaces it
                continue
            if stopped or silent:
                killed.append(pid)
                self.unhealthy += 1
                how = "stopped" if stopped else f"idle without a heartbeat for {now - beat:.0f} s"
                print(f"relight-server: worker {pid} was {how}: killed, and replaced", file=sys.stderr, flush=True)
        self._forget_heartbeats()
        return killed

    def _heartbeat(self, pid: int) -> float | None:
        """When worker ``pid`` last wrote its heartbeat; None before its first (it is still starting)."""
        if not self.heartbeats:
            return None
        try:
            return os.stat(os.path.join(self.heartbeats, str(pid))).st_mtime
        except OSError:
            return None

    def _forget_heartbeats(self) -> None:
        if not self.heartbeats:
            return
        alive = {str(p) for p in self._pids}
        for name in os.listdir(self.heartbeats):
            if name not in alive:
                try:
                    os.unlink(os.path.join(self.heartbeats, name))
                except OSError:
                    pass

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
        """One of the ``uploads`` places, held from the request's first byte to its answer, or 503
        (``overloaded``) when they are taken, 429 past the client's share. The job's place is taken later,
        by :meth:`run`."""
        client = current_client()
        if self.held >= self.limits.uploads:
            raise Problem(
                "overloaded",
                f"{self.held} requests are uploading, queued or running (limit {self.limits.uploads}); "
                f"retry after {self.limits.retry_after_s} s",
                headers=self._retry(),
            )
        self.share.hold(client)
        self.held += 1
        return _Admission(self, client)

    def _retry(self) -> dict:
        return {"Retry-After": str(self.limits.retry_after_s)}

    async def run(self, fn, *args, deadline: float):
        """``fn(*args)`` in a worker before ``deadline`` (``time.monotonic()``), once one of ``jobs + queue``
        places is free (else 503 ``overloaded`` at once; 429 past the client's share) and it is the client's
        turn: its result, or its typed error; a :class:`Problem` ``timeout`` past the deadline,
        ``client-closed`` when the client went away (the job is cancelled), :class:`ServiceFault` when the
        worker died."""
        client = current_client()
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            raise self._timeout()
        if self.admitted >= self.limits.jobs + self.limits.queue:
            raise Problem(
                "overloaded",
                f"{self.admitted} requests are running or queued (limit {self.limits.jobs} running "
                f"+ {self.limits.queue} queued); retry after {self.limits.retry_after_s} s",
                headers=self._retry(),
            )
        self.share.admit(client)
        self.admitted += 1
        gone = asyncio.ensure_future(client_gone())
        slot = job = started = None
        try:
            turn = asyncio.ensure_future(self.share.turn(client, remaining))
            await asyncio.wait({turn, gone}, return_when=asyncio.FIRST_COMPLETED)
            if not turn.done():  # the client went while its job waited: it never starts
                turn.cancel()
                await asyncio.gather(turn, return_exceptions=True)
                raise Problem("client-closed", "the client closed the connection; its job was cancelled")
            try:
                turn.result()
            except asyncio.TimeoutError:
                raise self._timeout() from None
            slot = self._free_slots.pop()
            self._cancel[slot], self._cpu[slot] = 0, 0.0
            started = time.monotonic()
            job = self._pool.submit(jobs.in_slot, slot, fn, *args, timeout=max(0.001, deadline - started))
            self.submitted += 1
            answer = asyncio.wrap_future(job)
            done, _ = await asyncio.wait(
                {answer, gone}, timeout=deadline - time.monotonic(), return_when=asyncio.FIRST_COMPLETED
            )
            if answer in done:
                return answer.result()
            if gone in done:
                await self._stop(job, answer, slot, deadline)
                raise Problem("client-closed", "the client closed the connection; its job was cancelled")
            job.kill()  # past the time limit: its worker is stopped and replaced
            raise self._timeout()
        except asyncio.CancelledError:  # the request was abandoned (the server stops)
            if job is not None:
                job.kill()
            raise
        except JobTimeout:
            raise self._timeout() from None
        except WorkerDied as exc:
            raise ServiceFault(
                f"{exc}; the file may be beyond what a worker's memory allows, or the worker was killed "
                "or found hung. It has been replaced: retry"
            ) from None
        finally:
            gone.cancel()
            self.admitted -= 1
            cpu = 0.0
            if job is not None:
                self.submitted -= 1
                cpu = self._cpu[slot] if job.done() else 0.0  # what the worker measured
                if not cpu:  # killed, or died: its whole time, every thread
                    cpu = (time.monotonic() - started) * self.threads
            if slot is not None:
                self._free_slots.append(slot)
                self.share.end_turn()
            self.share.done(client, cpu)
            self._poll()

    async def _stop(self, job, answer, slot: int, deadline: float) -> None:
        """Ask the running ``job`` to stop at its next band and wait for it, its worker kept; killed only at
        the deadline."""
        self._cancel[slot] = 1
        self.cancelled += 1
        try:
            await asyncio.wait_for(asyncio.shield(answer), max(0.0, deadline - time.monotonic()))
        except asyncio.TimeoutError:
            job.kill()
        except Exception:  # its JobCancelled, or whatever it ended with: nobody is waiting for the answer
            pass

    def _timeout(self) -> Problem:
        return Problem(
            "timeout",
            f"the request did not finish within the time limit ({self.limits.timeout_s:g} s); its job was stopped",
            headers=self._retry(),
        )


class _Admission:
    def __init__(self, workers: Workers, client: str):
        self.workers = workers
        self.client = client
        self.done = False

    def release(self) -> None:
        if not self.done:
            self.done = True
            self.workers.held -= 1
            self.workers.share.release(self.client)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.release()
