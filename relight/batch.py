"""Relight many files: several inputs or a frame sequence, planned once, run in one process or a pool.

A batch is a list of :class:`Task` (input file, output file), made by :func:`tasks` from the command
line's inputs, ``--frames`` and ``-o``. Frame patterns are ``shot.####.exr`` (the frame number,
zero-padded to the number of ``#``) or printf-style ``shot.%04d.exr``. The relight is planned once per
input colour space and image size by a :class:`Planner` and reused for every frame: the lights are
resolved and the matrix computed once, not per file. With ``jobs > 1`` a pool of processes relights the
frames; each worker gets the parent's plan (a 3x3 matrix, when the relight is one) and a share of the
cores for its numba and OpenImageIO threads.

Nothing heavy is imported at module level: ``relight --help`` must stay instant.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import os
import sys
import time
import traceback
from concurrent.futures import Executor, Future
from dataclasses import dataclass, field
from pathlib import Path

from .frames import SettingsError, Task
from .progress import Progress

__all__ = ["Job", "Manifest", "Planner", "Result", "Settings", "Summary", "process_frame", "relight_file", "run"]


# --- planning -----------------------------------------------------------------------------------

DEFAULT_FILE_SPACES = {"png": "srgb_tx", "jpeg": "srgb_tx", "bmp": "srgb_tx", "targa": "srgb_tx"}
DEFAULT_LINEAR_SPACE = "lin_rec709"  # OpenEXR's default chromaticities; also for HDR and float TIFF


def input_space(spec, format_name: str, given: str | None = None) -> tuple[str, str]:
    """The pixels' colour space and why: ``given`` (--input-space), else the metadata, else a default."""
    from .io import detected_space

    if given:
        return given, "--input-space"
    name, reason = detected_space(spec, format_name)
    if name:
        return name, reason
    default = DEFAULT_FILE_SPACES.get(format_name, DEFAULT_LINEAR_SPACE)
    return default, f"{reason}; default for {format_name} files"


@dataclass(frozen=True)
class Settings:
    """What the command line says about the relight itself; the same for every frame, and picklable."""

    source: str
    target: str
    space: str = "lin_rec709"
    method: str = "bilinear"
    input_space: str | None = None
    coefficients: str | None = None
    alpha: tuple | None = None
    blend: float | None = None
    config: str | None = None


@dataclass
class Recipe:
    """A planned relight for one input space (and image size, for image-map lights), ready to apply."""

    matrix: object  # numpy (3, 3), or None when the relight is not one matrix
    interop: str | None  # colorInteropID of the output pixels (those of the input space)
    attributes: dict
    warnings: tuple[str, ...]
    description: str
    plan: object = None  # the RelightPlan; not sent to worker processes when the matrix is enough
    any_shape: bool = True  # no image-map light: the same for every image size

    def apply(self, pixels, channels) -> None:
        """Relight ``pixels[..., channels]`` of an (H, W, C) part in place."""
        if self.matrix is not None:
            from .operators import apply_matrix_to_channels

            apply_matrix_to_channels(pixels, channels, self.matrix)
        else:
            pixels[..., channels] = self.plan.apply(pixels[..., channels])

    def portable(self) -> Recipe | None:
        """A copy that can go to another process, or None."""
        return dataclasses.replace(self, plan=None) if self.matrix is not None else None


class Planner:
    """Plans the relight once per (input space, image size) and keeps it for the next frames."""

    def __init__(self, settings: Settings, recipes: dict | None = None):
        self.settings = settings
        self.recipes: dict = dict(recipes or {})
        self._config = None
        self.created: list[tuple[tuple, Recipe]] = []  # planned here, in order (for -v and warnings)

    @property
    def config(self):
        if self._config is None:
            from .spaces import load_config

            try:
                self._config = load_config(self.settings.config)
            except ValueError as exc:
                raise SettingsError(str(exc)) from None
        return self._config

    def space_of(self, spec, format_name: str, path) -> tuple[str, str]:
        return input_space(spec, format_name, self.settings.input_space)

    def recipe(self, space: str, reason: str, shape, path=None) -> Recipe:
        shape = tuple(shape)
        for key in ((space, shape), (space, None)):
            if key in self.recipes:
                return self.recipes[key]
        if reason != "--input-space" and self.config.getColorSpace(space) is None:
            from .io import ImageError

            raise ImageError(
                f"{path}: colour space {space!r} ({reason}) is unknown to the OCIO config; pass --input-space"
            )
        recipe = self._plan(space, reason, shape)
        key = (space, None if recipe.any_shape else shape)
        self.recipes[key] = recipe
        self.created.append((key, recipe))
        return recipe

    def _plan(self, space, reason, shape) -> Recipe:
        from .engine import plan_relight

        s = self.settings
        try:
            plan = plan_relight(
                s.source,
                s.target,
                space=s.space,
                method=s.method,
                input_space=space,
                coefficients=s.coefficients,
                alpha=s.alpha,
                blend=s.blend,
                config=self.config,
                shape=shape,
            )
        except ValueError as exc:
            raise SettingsError(str(exc)) from None
        cs = self.config.getColorSpace(space)
        interop = cs.getInteropID() if cs is not None and hasattr(cs, "getInteropID") else None
        attributes = {
            "relight:method": plan.method,
            "relight:from": f"{plan.source.name} {list(map(float, plan.source.rgb))}",
            "relight:to": f"{plan.target.name} {list(map(float, plan.target.rgb))}",
            "relight:space": plan.space.name,
        }
        return Recipe(
            matrix=plan.matrix,
            interop=interop or None,
            attributes=attributes,
            warnings=tuple(plan.plan.warnings),
            description=f"input space: {space} ({reason})\n{plan.describe()}",
            plan=plan,
            any_shape=plan.source.map is None and plan.target.map is None,
        )


def probe(path: str, planner: Planner) -> None:
    """Plan for ``path`` from its header alone (no pixels read), so that workers get the plan ready."""
    import OpenImageIO as oiio

    from .io import colour_channel_groups

    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        oiio.geterror()
        return
    try:
        spec = oiio.ImageSpec(inp.spec())
        space, reason = planner.space_of(spec, inp.format_name(), path)
        subimage = 0
        while inp.seek_subimage(subimage, 0):
            part = inp.spec()
            if colour_channel_groups(part):
                planner.recipe(space, reason, (part.height, part.width), path)
            subimage += 1
    finally:
        inp.close()


# --- one file -----------------------------------------------------------------------------------


def relight_file(task: Task, planner: Planner, *, overwrite: bool = False, make_folders: bool = False) -> Recipe:
    """Read ``task.source``, relight every colour group of every part, write ``task.output`` atomically.

    Returns the recipe of the first colour part (what the manifest's parameter digest is made from).

    A single-part scanline EXR relit by one matrix is streamed band by band (:func:`relight.io.stream_image`);
    anything else is read whole, relit part by part, and written back.
    """
    from .io import colour_channel_groups, read_header, read_image, stream_image, streamable, write_image

    format_name, specs = read_header(task.source)
    if make_folders:
        Path(task.output).parent.mkdir(parents=True, exist_ok=True)
    if streamable(format_name, specs) and colour_channel_groups(specs[0]):
        space, reason = planner.space_of(specs[0], format_name, task.source)
        recipe = planner.recipe(space, reason, (specs[0].height, specs[0].width), task.source)
        if recipe.matrix is not None:
            groups = [idx for _, idx in colour_channel_groups(specs[0])]

            def relight_band(band):
                for idx in groups:
                    recipe.apply(band, idx)

            stream_image(
                task.source,
                task.output,
                relight_band,
                overwrite=overwrite,
                color_interop_id=recipe.interop,
                attributes=recipe.attributes,
            )
            return recipe
    image = read_image(task.source)
    space, reason = planner.space_of(image.parts[0].spec, image.format_name, task.source)
    first = None
    for part in image.parts:
        groups = colour_channel_groups(part.spec)
        if not groups:
            continue
        recipe = planner.recipe(space, reason, part.pixels.shape[:2], task.source)
        first = first or recipe
        for _, idx in groups:
            recipe.apply(part.pixels, idx)
    write_image(task.output, image, overwrite=overwrite, color_interop_id=first.interop, attributes=first.attributes)
    return first


@dataclass
class Result:
    task: Task
    ok: bool
    message: str = ""
    traceback: str = ""
    seconds: float = 0.0
    warnings: tuple[str, ...] = ()
    skipped: bool = False
    record: dict | None = None  # a frame done: its manifest line
    done_before: bool = False  # skipped because the manifest has it done (else: because its output exists)


def error_line(exc: BaseException, task: Task) -> str:
    """One line for a frame's failure, naming the file."""
    from .io import ImageError

    text = " ".join(str(exc).split())
    if isinstance(exc, (ImageError, FileExistsError, SettingsError)):
        return text
    if isinstance(exc, OSError):
        return f"{exc.filename or task.output}: {exc.strerror or text}"
    return f"{task.source}: {type(exc).__name__}: {text}"


# --- the manifest -------------------------------------------------------------------------------

MANIFEST_NAME = ".relight-manifest.jsonl"


def _blake2b(path) -> str:
    h = hashlib.blake2b(digest_size=16)
    buf = bytearray(1 << 20)
    view = memoryview(buf)
    with open(path, "rb", buffering=0) as f:
        while n := f.readinto(buf):
            h.update(view[:n])
    return h.hexdigest()


def file_checksum(path) -> dict:
    """Size, mtime (ns) and a BLAKE2b-128 of the file's bytes."""
    st = os.stat(path)
    return {"size": st.st_size, "mtime_ns": st.st_mtime_ns, "blake2b": _blake2b(path)}


def same_file(path, recorded: dict | None) -> bool:
    """Whether ``path`` still has the recorded checksum: the same size, and the same mtime or else the same hash
    (a file touched but not changed is still the same)."""
    if not recorded:
        return False
    try:
        st = os.stat(path)
    except OSError:
        return False
    if st.st_size != recorded.get("size"):
        return False
    if st.st_mtime_ns == recorded.get("mtime_ns"):
        return True
    return recorded.get("blake2b") is not None and _blake2b(path) == recorded["blake2b"]


def params_digest(settings: Settings, recipe: Recipe | None) -> str:
    """A digest of what the relight of one frame depends on: the settings and the planned relight (its matrix,
    exactly, or the plan's description when it is not one matrix), and the output's colour metadata."""
    what: dict = {"settings": dataclasses.asdict(settings)}
    if recipe is not None:
        if recipe.matrix is not None:
            import numpy as np

            what["matrix"] = [float(v).hex() for v in np.asarray(recipe.matrix, dtype=np.float64).ravel()]
        else:
            what["plan"] = recipe.description
        what["interop"] = recipe.interop
        what["attributes"] = recipe.attributes
    text = json.dumps(what, sort_keys=True, default=str)
    return hashlib.blake2b(text.encode(), digest_size=16).hexdigest()


def recipe_for(path, planner: Planner) -> Recipe | None:
    """The recipe :func:`relight_file` would use for ``path``'s first colour part, from its header."""
    from .io import colour_channel_groups, read_header

    format_name, specs = read_header(path)
    space, reason = planner.space_of(specs[0], format_name, path)
    for spec in specs:
        if colour_channel_groups(spec):
            return planner.recipe(space, reason, (spec.height, spec.width), path)
    return None


class Manifest:
    """``.relight-manifest.jsonl`` in the output folder, append-only.

    One line ``{"started": OUTPUT}`` per frame handed to a worker, and one line per frame done, appended
    only once its output is renamed into place: its input (path and checksum), the parameters' digest, its
    output (path relative to the manifest's folder, and checksum), the frame number and the seconds it
    took. The last line for an output wins; a line torn by a kill is ignored. Only the process that runs
    the batch writes it (each line with one ``write`` on an ``O_APPEND`` descriptor).
    """

    def __init__(self, path):
        self.path = Path(path)
        self.folder = self.path.parent
        self.records: dict[str, dict] = {}
        self.started: set[str] = set()
        self._fd: int | None = None
        try:
            text = self.path.read_text(encoding="utf-8", errors="replace")
        except FileNotFoundError:
            text = ""
        for line in text.splitlines():
            try:
                record = json.loads(line)
            except ValueError:
                continue  # torn by a kill mid-write
            if not isinstance(record, dict):
                continue
            if isinstance(record.get("started"), str):
                self.started.add(record["started"])
            elif isinstance(record.get("output"), str):
                self.records[record["output"]] = record

    @classmethod
    def for_tasks(cls, todo: list[Task]) -> Manifest:
        return cls(os.path.join(os.path.dirname(os.path.abspath(todo[0].output)), MANIFEST_NAME))

    def key(self, output) -> str:
        return os.path.relpath(os.path.abspath(output), self.folder)

    def record(self, output) -> dict | None:
        return self.records.get(self.key(output))

    def ours(self, output) -> bool:
        """Whether this manifest's batches wrote, or started to write, ``output``."""
        key = self.key(output)
        return key in self.records or key in self.started

    def is_done(self, task: Task, digest: str) -> bool:
        record = self.record(task.output)
        return (
            record is not None
            and record.get("params") == digest
            and same_file(task.source, record.get("input_checksum"))
            and same_file(task.output, record.get("output_checksum"))
        )

    def append(self, record: dict) -> None:
        if self._fd is None:
            self.folder.mkdir(parents=True, exist_ok=True)
            self._fd = os.open(self.path, os.O_RDWR | os.O_APPEND | os.O_CREAT, 0o644)
            size = os.fstat(self._fd).st_size
            if size and os.pread(self._fd, 1, size - 1) != b"\n":
                os.write(self._fd, b"\n")  # after a torn line
        os.write(self._fd, (json.dumps(record, sort_keys=True) + "\n").encode())
        if "started" in record:
            self.started.add(record["started"])
        else:
            self.records[record["output"]] = record

    def start(self, task: Task) -> None:
        self.append({"started": self.key(task.output)})

    def done(self, result: Result) -> None:
        record = dict(result.record, output=self.key(result.task.output))
        self.append(record)

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


def resume(todo: list[Task], planner: Planner, manifest: Manifest) -> tuple[list[Task], list[Task], set[str]]:
    """Split off the frames the manifest has done with these parameters, unchanged input and the output still
    in place. Returns (to do, done, the outputs to do that this manifest's batches wrote or started: they may
    be replaced without ``--overwrite``)."""
    remaining, done = [], []
    for task in todo:
        record = manifest.record(task.output)
        if record is not None and os.path.lexists(task.output):
            try:
                digest = params_digest(planner.settings, recipe_for(task.source, planner))
            except SettingsError:
                raise
            except Exception:  # unreadable now: redo it (and report why)
                digest = None
            if digest is not None and manifest.is_done(task, digest):
                done.append(task)
                continue
        remaining.append(task)
    ours = {t.output for t in remaining if manifest.ours(t.output)}
    return remaining, done, ours


def remove_stale_temporaries(todo: list[Task]) -> list[str]:
    """Delete the temporary files a killed run (kill -9) left beside these outputs (see relight.io._commit)."""
    import re

    by_folder: dict[str, set[str]] = {}
    for t in todo:
        folder, name = os.path.split(os.path.abspath(t.output))
        by_folder.setdefault(folder, set()).add(name)
    removed = []
    for folder, names in by_folder.items():
        try:
            entries = os.listdir(folder)
        except OSError:
            continue
        for entry in entries:
            m = re.fullmatch(r"\.(.*)\.[0-9a-f]{8}\.tmp(\.[^.]*)?", entry)
            if m and f"{m[1]}{m[2] or ''}" in names:
                path = os.path.join(folder, entry)
                try:
                    os.unlink(path)
                    removed.append(path)
                except OSError:
                    pass
    return removed


# --- one frame, under any executor ---------------------------------------------------------------


@dataclass(frozen=True)
class Job:
    """Everything one frame needs, picklable: what a pool's or a Dask worker gets."""

    task: Task
    settings: Settings
    recipes: dict  # the parent's portable recipes, so that the worker plans nothing it already has
    overwrite: bool = False
    make_folders: bool = False
    record: bool = False  # checksum the input and output for the manifest
    threads: int | None = None  # numba and OpenImageIO threads for this worker (None: leave them)
    in_process: bool = False  # a SettingsError stops the batch (raised) instead of failing the frame


_WORKER: dict = {"planners": {}, "threads": None, "stopping": False, "in_frame": False}


def _planner(job: Job) -> Planner:
    planners = _WORKER["planners"]
    planner = planners.get(job.settings)
    if planner is None:
        if len(planners) > 8:
            planners.clear()
        planner = planners[job.settings] = Planner(job.settings, job.recipes)
    return planner


def process_frame(job: Job, planner: Planner | None = None) -> Result:
    """Relight one frame; the one function every executor runs (in process, in a pool's worker, on Dask).

    Failures come back as a failed :class:`Result` (a :class:`SettingsError` is raised when ``job.in_process``).
    """
    task = job.task
    if _WORKER["stopping"]:
        return Result(task, False, f"{task.source}: not run (interrupted)")
    if job.threads and _WORKER["threads"] != job.threads:
        set_threads(job.threads)
    planner = planner or _planner(job)
    start = time.perf_counter()
    known = len(planner.created)
    _WORKER["in_frame"] = True
    try:
        recipe = relight_file(task, planner, overwrite=job.overwrite, make_folders=job.make_folders)
        record = None
        if job.record:
            record = {
                "frame": task.frame,
                "input": os.path.abspath(task.source),
                "input_checksum": file_checksum(task.source),
                "params": params_digest(job.settings, recipe),
                "output_checksum": file_checksum(task.output),
                "seconds": round(time.perf_counter() - start, 4),
            }
    except SettingsError:
        if job.in_process:
            raise
        return Result(task, False, error_line(sys.exc_info()[1], task), traceback.format_exc())
    except Exception as exc:
        return Result(task, False, error_line(exc, task), traceback.format_exc(), time.perf_counter() - start)
    finally:
        _WORKER["in_frame"] = False
    warnings = tuple(w for _, r in planner.created[known:] for w in r.warnings)
    return Result(task, True, seconds=time.perf_counter() - start, warnings=warnings, record=record)


def cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def thread_environment(threads: int) -> dict:
    names = ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
    return dict.fromkeys(names, str(threads))


def set_threads(threads: int) -> None:
    """Give this process ``threads`` threads for numba and OpenImageIO (best before numba is loaded)."""
    os.environ.update(thread_environment(threads))
    if "numba" in sys.modules:  # only if the start method copied a parent that had loaded it
        import numba

        numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    import OpenImageIO as oiio

    oiio.attribute("threads", threads)
    oiio.attribute("exr_threads", threads)
    _WORKER["threads"] = threads


def _stop_worker(signum, frame) -> None:
    """SIGTERM or SIGINT in a pool's worker: abandon the frame in flight (its temporary file is removed as the
    exception unwinds) and run no other."""
    first = not _WORKER["stopping"]
    _WORKER["stopping"] = True
    if first and _WORKER["in_frame"]:
        raise KeyboardInterrupt


def _init_worker(threads: int) -> None:
    import signal

    signal.signal(signal.SIGTERM, _stop_worker)
    signal.signal(signal.SIGINT, _stop_worker)
    set_threads(threads)


# --- executors ----------------------------------------------------------------------------------


class SerialExecutor(Executor):
    """Runs each call in this process when it is submitted (``--jobs 1``); exceptions other than
    :class:`Exception` (an interrupt) propagate from :meth:`submit`."""

    def submit(self, fn, /, *args, **kwargs):
        future = Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except Exception as exc:
            future.set_exception(exc)
        return future


class SchedulerError(RuntimeError):
    """The Dask scheduler could not be started or reached."""


def _dask_client(scheduler: str, jobs: int, threads: int):
    try:
        import distributed
    except ImportError:
        raise SettingsError(
            f"--scheduler {scheduler} needs Dask distributed, which is not installed: pip install 'relight[dask]'"
        ) from None
    import logging

    try:
        if scheduler == "dask":
            cluster = distributed.LocalCluster(
                n_workers=jobs,
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                scheduler_port=0,
                dashboard_address=None,
                silence_logs=logging.ERROR,
                env=thread_environment(threads),
            )
            return distributed.Client(cluster), cluster
        return distributed.Client(scheduler, timeout="10s"), None
    except (OSError, TimeoutError) as exc:
        raise SchedulerError(f"--scheduler {scheduler}: {type(exc).__name__}: {exc}") from None


# --- the batch ----------------------------------------------------------------------------------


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
        return f"{text} in {self.seconds:.2f} s ({rate:.2f} frames/s)"


class BatchProgress(Progress):
    """:class:`relight.progress.Progress`, saying why a frame was skipped."""

    def update(self, result) -> None:
        if result.ok and result.skipped and result.done_before and not self.bar and not self.quiet:
            self.count += 1
            self._write(f"relight: [{self.count}/{self.total}] skipped {result.task.output} (done)\n")
            return
        super().update(result)


def check_outputs(todo: list[Task], *, overwrite: bool, skip_existing: bool, batch: bool, ours=frozenset()):
    """Split off the tasks whose output exists: skipped with ``skip_existing``, refused without
    ``overwrite`` (before anything is written), kept otherwise. Outputs in ``ours`` (the manifest's own,
    unfinished or out of date) are always kept, to be replaced."""
    existing = [t for t in todo if os.path.lexists(t.output) and t.output not in ours]
    if not existing or overwrite:
        return todo, []
    if skip_existing:
        names = {t.index for t in existing}
        return [t for t in todo if t.index not in names], existing
    more = f" (and {len(existing) - 1} more outputs)" if len(existing) > 1 else ""
    hint = " or --skip-existing to skip" if batch else ""
    raise FileExistsError(f"{existing[0].output}: already exists{more}; pass --overwrite to replace it{hint}")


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


def run(
    todo: list[Task],
    settings: Settings,
    *,
    jobs: int = 1,
    scheduler: str | None = None,
    overwrite: bool = False,
    fail_fast: bool = False,
    make_folders: bool = False,
    skipped: list[Task] = (),
    done: list[Task] = (),
    manifest: Manifest | None = None,
    replace=frozenset(),
    planner: Planner | None = None,
    progress: Progress | None = None,
    debug: bool = False,
    verbose: bool = False,
) -> Summary:
    """Relight every task; failures are reported and the others go on (``fail_fast`` stops at the first).

    ``jobs == 1`` and no ``scheduler``: in this process; ``jobs > 1``: a pool of processes; ``scheduler``
    ``"dask"``: a local Dask cluster of ``jobs`` workers, else the address of a Dask scheduler. Every one runs
    :func:`process_frame`. ``skipped`` (outputs that exist) and ``done`` (by the manifest) are counted
    skipped. With a ``manifest``, each frame done is appended to it. ``replace``: outputs that may be
    replaced without ``overwrite``.

    A :class:`SettingsError` met while planning in this process stops the batch (it is raised). Ctrl-C or
    SIGTERM raise :class:`Interrupted`, with the summary so far; the frames in flight are lost, not half-written.
    """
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
                progress.message(f"relight: warning: {w}")
        progress.update(result)
        if not result.ok and debug and result.traceback:
            progress.message(result.traceback.rstrip())

    def planned_here(known: int) -> None:
        for _, recipe in planner.created[known:]:
            if verbose:
                progress.message(recipe.description)

    for task in done:
        report(Result(task, True, skipped=True, done_before=True))
    for task in skipped:
        report(Result(task, True, skipped=True))

    try:
        with _sigterm_interrupts():
            if todo:
                _execute(todo, planner, jobs, scheduler, overwrite, make_folders, fail_fast, manifest, replace,
                         report, planned_here, summary)  # fmt: skip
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


def _execute(todo, planner, jobs, scheduler, overwrite, make_folders, fail_fast, manifest, replace, report,
             planned_here, summary) -> None:  # fmt: skip
    import functools
    from collections import deque
    from concurrent.futures import FIRST_COMPLETED, wait

    jobs = max(1, jobs if scheduler else min(jobs, len(todo)))
    in_process = jobs == 1 and scheduler is None
    if not in_process:
        # Plan here, from the first readable header, so that no worker has to (a worker meeting another
        # colour space or size plans it itself, once).
        for task in todo[:8]:
            known = len(planner.created)
            try:
                probe(task.source, planner)
            except SettingsError:
                raise
            except Exception:  # an unreadable file: its worker will say why
                continue
            planned_here(known)
            if planner.recipes:
                break
    recipes = {key: r.portable() for key, r in planner.recipes.items() if r.portable() is not None}
    threads = max(1, cores() // jobs)
    fn = process_frame
    client = cluster = pool = None
    if in_process:
        executor = SerialExecutor()
        fn = functools.partial(process_frame, planner=planner)
        window = 1
    elif scheduler is None:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        # spawn, not fork: the parent may have started OpenImageIO's or numba's threads, which fork would break
        pool = executor = ProcessPoolExecutor(
            jobs, mp_context=multiprocessing.get_context("spawn"), initializer=_init_worker, initargs=(threads,)
        )
        window = 2 * jobs
    else:
        client, cluster = _dask_client(scheduler, jobs, threads)
        executor = client.get_executor(pure=False)
        window = 2 * max(jobs, sum(client.nthreads().values()))
        if cluster is None:
            threads = None  # an existing cluster's workers keep their own settings

    queue = deque(todo)
    running: dict = {}
    stopped = False
    try:
        while queue or running:
            while queue and len(running) < window:
                task = queue.popleft()
                job = Job(
                    task,
                    planner.settings,
                    recipes,
                    overwrite=overwrite or task.output in replace,
                    make_folders=make_folders,
                    record=manifest is not None,
                    threads=None if in_process else threads,
                    in_process=in_process,
                )
                if manifest is not None:
                    manifest.start(task)
                known = len(planner.created)
                running[executor.submit(fn, job)] = task
                if in_process:
                    planned_here(known)
            finished, _ = wait(running, return_when=FIRST_COMPLETED)
            for future in finished:
                task = running.pop(future)
                if future.cancelled():
                    continue
                try:
                    result = future.result()
                except SettingsError:
                    raise
                except Exception as exc:  # the worker died (killed, out of memory)
                    result = Result(
                        task, False, f"{task.source}: the worker process failed: {type(exc).__name__}: {exc}"
                    )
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
        if pool is not None:
            _stop_pool(pool)
        raise
    finally:
        if client is not None:
            try:
                executor.shutdown(wait=False)
                client.close()
                if cluster is not None:
                    cluster.close()
            except Exception:
                pass
    if pool is not None:
        pool.shutdown(wait=True)


def _stop_pool(pool) -> None:
    """Stop a process pool at once: its workers abandon the frames in flight (removing their temporary files)."""
    import signal

    processes = list(getattr(pool, "_processes", {}).values())
    for p in processes:
        with contextlib.suppress(OSError):
            os.kill(p.pid, signal.SIGTERM)
    pool.shutdown(wait=False, cancel_futures=True)
    deadline = time.monotonic() + 10
    for p in processes:
        p.join(max(0.0, deadline - time.monotonic()))
        if p.is_alive():
            p.kill()
