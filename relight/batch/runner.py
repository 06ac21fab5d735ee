"""Relight many files: several inputs or a frame sequence, planned once, run in one process, a pool or Dask.

A batch is a list of :class:`relight.files.task.Task` (input file, output file), made by
:func:`relight.batch.frames.tasks` from the command line's inputs, ``--frames`` and ``-o``. :func:`run` relights
them and answers a :class:`Summary`; the relight is planned once per input colour space and image size by a
:class:`relight.files.pipeline.Planner` and reused for every frame. This module is the run and its summary:
what each frame became, the manifest kept as frames finish, ``--fail-fast``, and interrupts (Ctrl-C,
SIGTERM). The parts live in their own modules:

- :mod:`relight.files.pipeline`: one file's relight (``relight_file``, ``Planner``, ``input_space``);
- :mod:`relight.batch.manifest`: the resume manifest (``Manifest``, ``resume``, ``remove_stale_temporaries``);
- :mod:`relight.batch.executors`: the per-frame function and where it runs (``process_frame``, ``Job``,
  ``Result``, ``error_line``; in process, :class:`relight.batch.pool.WorkerPool`, Dask).

Nothing heavy is imported at module level: ``relight --help`` must stay instant.
"""

from __future__ import annotations

import contextlib
import os
import time
from dataclasses import dataclass, field

from relight.batch.manifest import (
    Manifest,
    remove_stale_temporaries,
)
from relight.batch.progress import Progress
from relight.errors import OutputExists, UsageError, safe_text
from relight.files.pipeline import Planner, probe
from relight.files.task import Task
from relight.request import RelightRequest


class Interrupted(KeyboardInterrupt):
    """Ctrl-C or SIGTERM stopped the batch; ``summary`` says what was done."""

    def __init__(self, signum: int, summary: Summary | None = None):
        super().__init__(signum)
        self.signum = signum
        self.summary = summary


@dataclass
class Summary:
    total: int
    done: int = 0
    failed: int = 0
    skipped: int = 0
    done_before: int = 0  # skipped: done by an earlier run (the manifest)
    not_run: int = 0
    interrupted: bool = False
    seconds: float = 0.0
    results: list = field(default_factory=list)
    found: str | None = None  # what the frame patterns found on disk (relight.batch.frames.Expansion.found_text)

    def line(self) -> str:
        rate = self.done / self.seconds if self.seconds > 0 else 0.0
        text = (
            f"relight: {self.total} frame{'s' * (self.total != 1)}: {self.done} done, {self.failed} failed, "
            f"{self.skipped} skipped"
        )
        if self.done_before:
            text += f", {self.done_before} skipped (done)"
        if self.not_run:
            text += f", {self.not_run} not run ({'interrupted' if self.interrupted else '--fail-fast'})"
        elif self.interrupted:
            text += " (interrupted)"
        text = f"{text} in {self.seconds:.2f} s ({rate:.2f} frames/s)"
        return f"{text}; {self.found}" if self.found else text


class BatchProgress(Progress):
    """:class:`relight.batch.progress.Progress`, saying why a frame was skipped."""

    def update(self, result) -> None:
        if result.ok and result.skipped and result.done_before and not self.bar and not self.quiet:
            self.count += 1
            self._write(f"relight: [{self.count}/{self.total}] skipped {result.task.output} (done)\n")
            return
        super().update(result)


def check_outputs(todo: list[Task], *, overwrite: bool, skip_existing: bool, batch: bool, ours=frozenset()):
    """Split off the tasks whose output exists: skipped with ``skip_existing``, refused without
    ``overwrite`` (:class:`relight.errors.OutputExists`, before anything is written), kept otherwise.
    Outputs in ``ours`` (the manifest's own, unfinished or out of date) are always kept, to be replaced."""
    existing = [t for t in todo if os.path.lexists(t.output) and t.output not in ours]
    if not existing or overwrite:
        return todo, []
    if skip_existing:
        names = {t.index for t in existing}
        return [t for t in todo if t.index not in names], existing
    more = f" (and {len(existing) - 1} more outputs)" if len(existing) > 1 else ""
    hint = " or --skip-existing to skip" if batch else ""
    raise OutputExists(f"{existing[0].output}: already exists{more}; pass --overwrite to replace it{hint}")


@contextlib.contextmanager
def _sigterm_interrupts():
    """SIGTERM stops the batch the way Ctrl-C does (in the main thread; elsewhere nothing changes)."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        raise Interrupted(signum)

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


@dataclass(frozen=True)
class BatchOptions:
    """How a batch runs: ``jobs`` frames at a time (``scheduler``: a Dask cluster instead), ``overwrite``
    outputs (``replace``: outputs that may be replaced without it), ``fail_fast``, ``make_folders``, and what
    it says (``debug``: tracebacks, ``verbose``: each plan)."""

    jobs: int = 1
    scheduler: str | None = None
    overwrite: bool = False
    fail_fast: bool = False
    make_folders: bool = False
    replace: frozenset = frozenset()
    debug: bool = False
    verbose: bool = False


def run(
    todo: list[Task],
    settings: RelightRequest,
    options: BatchOptions = BatchOptions(),  # frozen: one shared default is safe
    *,
    skipped: list[Task] = (),
    done: list[Task] = (),
    manifest: Manifest | None = None,
    planner: Planner | None = None,
    progress: Progress | None = None,
) -> Summary:
    """Relight every task; failures are reported and the others go on (``fail_fast`` stops at the first).

    ``options.jobs == 1`` and no ``scheduler``: in this process; ``jobs > 1``: a :class:`relight.batch.pool.WorkerPool`
    of processes (a worker that dies fails only its frame); ``scheduler`` ``"dask"``: a local Dask cluster of
    ``jobs`` workers, else the address of a Dask scheduler. Every one runs
    :func:`relight.batch.executors.process_frame`. ``skipped`` (outputs that exist) and ``done`` (by the manifest)
    are counted skipped. With a ``manifest``, each frame done is appended to it.

    A :class:`relight.errors.UsageError` met while planning in this process stops the batch (it is raised).
    Ctrl-C or SIGTERM raise :class:`Interrupted`, with the summary so far; the frames in flight are lost,
    not half-written.
    """
    from relight.batch.executors import Result

    total = len(todo) + len(skipped) + len(done)
    progress = progress or Progress(total, quiet=True, bar=False)
    summary = Summary(total)
    start = time.perf_counter()
    planner = planner or Planner(settings)
    reported: set[str] = set()

    def report(result: Result) -> None:
        summary.results.append(result)
        if result.skipped:
            if result.done_before:
                summary.done_before += 1
            else:
                summary.skipped += 1
        elif result.ok:
            summary.done += 1
        else:
            summary.failed += 1
        for w in result.warnings:
            if w not in reported:
                reported.add(w)
                progress.message(f"relight: warning: {safe_text(w)}")
        progress.update(result)
        if not result.ok and options.debug and result.traceback:
            progress.message(result.traceback.rstrip())

    def planned_here(known: int) -> None:
        for _, recipe in planner.created[known:]:
            if options.verbose:
                progress.message(recipe.description)

    for task in done:
        report(Result(task, True, skipped=True, done_before=True))
    for task in skipped:
        report(Result(task, True, skipped=True))

    try:
        with _sigterm_interrupts():
            if todo:
                _execute(todo, planner, options, manifest, report, planned_here, summary)
    except KeyboardInterrupt as exc:
        import signal

        summary.interrupted = True
        summary.not_run = total - len(summary.results)
        summary.seconds = time.perf_counter() - start
        signum = exc.signum if isinstance(exc, Interrupted) else signal.SIGINT
        raise Interrupted(signum, summary) from None
    finally:
        if manifest is not None:
            manifest.close()
    summary.seconds = time.perf_counter() - start
    return summary


def _plan_ahead(todo: list[Task], planner: Planner, planned_here) -> None:
    """Plan here, from the first readable header, so that no worker has to (a worker meeting another colour
    space or size plans it itself, once)."""
    for task in todo[:8]:
        known = len(planner.created)
        try:
            probe(task.source, planner)
        except UsageError:
            raise
        except Exception:  # an unreadable file: its worker will say why
            continue
        planned_here(known)
        if planner.recipes:
            break


def _execute(todo, planner, options: BatchOptions, manifest, report, planned_here, summary) -> None:
    from collections import deque
    from concurrent.futures import FIRST_COMPLETED, wait

    from relight.batch.executors import Job, open_executor, outcome
    from relight.batch.pool import cores

    jobs, scheduler, fail_fast = options.jobs, options.scheduler, options.fail_fast
    jobs = max(1, jobs if scheduler else min(jobs, len(todo)))
    # the executor first: a pool's workers start (and import) while this process plans
    executor = open_executor(jobs, scheduler, max(1, cores() // jobs), planner, frames=len(todo))
    queue = deque(todo)
    running: dict = {}
    stopped = False
    try:
        if jobs > 1 or scheduler is not None:
            _plan_ahead(todo, planner, planned_here)
        recipes = {key: r.portable() for key, r in planner.recipes.items() if r.portable() is not None}
        while queue or running:
            while queue and len(running) < executor.window:
                task = queue.popleft()
                job = Job(
                    task,
                    planner.settings,
                    recipes,
                    overwrite=options.overwrite or task.output in options.replace,
                    make_folders=options.make_folders,
                    record=manifest is not None,
                    threads=executor.job_threads,
                    in_process=executor.in_process,
                )
                if manifest is not None:
                    manifest.start(task)
                known = len(planner.created)
                running[executor.submit(job)] = task
                if executor.in_process:
                    planned_here(known)
            finished, _ = wait(running, return_when=FIRST_COMPLETED)
            for future in finished:
                task = running.pop(future)
                if future.cancelled():
                    continue
                result = outcome(future, task)
                if result.lost:  # its worker died, maybe mid-write: what it left is nobody's now
                    remove_stale_temporaries([task])
                if result.ok and result.record is not None and manifest is not None:
                    manifest.done(result)
                report(result)
                if not result.ok and fail_fast and not stopped:
                    stopped = True
                    summary.not_run = len(queue) + sum(1 for f in running if f.cancel())
                    queue.clear()
                    running = {f: t for f, t in running.items() if not f.cancelled()}
    except BaseException:
        for future in running:
            future.cancel()
        executor.stop()
        raise
    executor.close()
