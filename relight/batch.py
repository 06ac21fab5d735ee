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

import dataclasses
import os
import sys
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

from .frames import SettingsError, Task
from .progress import Progress

__all__ = ["Planner", "Result", "Settings", "Summary", "relight_file", "run"]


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


def relight_file(task: Task, planner: Planner, *, overwrite: bool = False, make_folders: bool = False) -> None:
    """Read ``task.source``, relight every colour group of every part, write ``task.output`` atomically.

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
            return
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


@dataclass
class Result:
    task: Task
    ok: bool
    message: str = ""
    traceback: str = ""
    seconds: float = 0.0
    warnings: tuple[str, ...] = ()
    skipped: bool = False


def error_line(exc: BaseException, task: Task) -> str:
    """One line for a frame's failure, naming the file."""
    from .io import ImageError

    text = " ".join(str(exc).split())
    if isinstance(exc, (ImageError, FileExistsError, SettingsError)):
        return text
    if isinstance(exc, OSError):
        return f"{exc.filename or task.output}: {exc.strerror or text}"
    return f"{task.source}: {type(exc).__name__}: {text}"


def _attempt(task: Task, planner: Planner, overwrite: bool, make_folders: bool, raise_settings: bool) -> Result:
    start = time.perf_counter()
    known = len(planner.created)
    try:
        relight_file(task, planner, overwrite=overwrite, make_folders=make_folders)
    except SettingsError:
        if raise_settings:
            raise
        return Result(task, False, error_line(sys.exc_info()[1], task), traceback.format_exc())
    except Exception as exc:
        return Result(task, False, error_line(exc, task), traceback.format_exc(), time.perf_counter() - start)
    warnings = tuple(w for _, r in planner.created[known:] for w in r.warnings)
    return Result(task, True, seconds=time.perf_counter() - start, warnings=warnings)


# --- worker processes ---------------------------------------------------------------------------

_WORKER: dict = {}


def cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def _init_worker(threads: int, settings: Settings, recipes: dict) -> None:
    """Give this worker its share of the cores, before numba or OpenImageIO start their thread pools."""
    os.environ["NUMBA_NUM_THREADS"] = str(threads)
    for name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[name] = str(threads)
    if "numba" in sys.modules:  # only if the start method copied a parent that had loaded it
        import numba

        numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    import OpenImageIO as oiio

    oiio.attribute("threads", threads)
    oiio.attribute("exr_threads", threads)
    _WORKER["planner"] = Planner(settings, recipes)


def _work(task: Task, overwrite: bool, make_folders: bool) -> Result:
    return _attempt(task, _WORKER["planner"], overwrite, make_folders, raise_settings=False)


# --- the batch ----------------------------------------------------------------------------------


@dataclass
class Summary:
    total: int
    done: int = 0
    failed: int = 0
    skipped: int = 0
    not_run: int = 0
    seconds: float = 0.0
    results: list = field(default_factory=list)

    def line(self) -> str:
        rate = self.done / self.seconds if self.seconds > 0 else 0.0
        text = (
            f"relight: {self.total} frame{'s' * (self.total != 1)}: {self.done} done, {self.failed} failed, "
            f"{self.skipped} skipped"
        )
        if self.not_run:
            text += f", {self.not_run} not run (--fail-fast)"
        return f"{text} in {self.seconds:.2f} s ({rate:.2f} frames/s)"


def check_outputs(todo: list[Task], *, overwrite: bool, skip_existing: bool, batch: bool):
    """Split off the tasks whose output exists: skipped with ``skip_existing``, refused without
    ``overwrite`` (before anything is written), kept otherwise."""
    existing = [t for t in todo if os.path.lexists(t.output)]
    if not existing or overwrite:
        return todo, []
    if skip_existing:
        names = {t.index for t in existing}
        return [t for t in todo if t.index not in names], existing
    more = f" (and {len(existing) - 1} more outputs)" if len(existing) > 1 else ""
    hint = " or --skip-existing to skip" if batch else ""
    raise FileExistsError(f"{existing[0].output}: already exists{more}; pass --overwrite to replace it{hint}")


def run(
    todo: list[Task],
    settings: Settings,
    *,
    jobs: int = 1,
    overwrite: bool = False,
    fail_fast: bool = False,
    make_folders: bool = False,
    skipped: list[Task] = (),
    progress: Progress | None = None,
    debug: bool = False,
    verbose: bool = False,
) -> Summary:
    """Relight every task; failures are reported and the others go on (``fail_fast`` stops at the first).

    A :class:`SettingsError` met while planning in this process stops the batch (it is raised).
    """
    total = len(todo) + len(skipped)
    progress = progress or Progress(total, quiet=True, bar=False)
    summary = Summary(total)
    start = time.perf_counter()
    planner = Planner(settings)
    reported: set[str] = set()

    def report(result: Result) -> None:
        summary.results.append(result)
        if result.skipped:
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

    for task in skipped:
        report(Result(task, True, skipped=True))

    jobs = max(1, min(jobs, len(todo)))
    if jobs == 1:
        for k, task in enumerate(todo):
            known = len(planner.created)
            result = _attempt(task, planner, overwrite, make_folders, raise_settings=True)
            planned_here(known)
            report(result)
            if not result.ok and fail_fast:
                summary.not_run = len(todo) - k - 1
                break
    else:
        _pool(todo, planner, jobs, overwrite, make_folders, fail_fast, report, planned_here, summary)
    summary.seconds = time.perf_counter() - start
    return summary


def _pool(todo, planner, jobs, overwrite, make_folders, fail_fast, report, planned_here, summary) -> None:
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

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
    # spawn, not fork: the parent may have started OpenImageIO's or numba's threads, which fork would break
    context = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(
        jobs, mp_context=context, initializer=_init_worker, initargs=(threads, planner.settings, recipes)
    )
    try:
        owner = {pool.submit(_work, task, overwrite, make_folders): task for task in todo}
        pending = set(owner)
        stop = False
        while pending:
            finished, pending = wait(pending, return_when=FIRST_COMPLETED)
            for future in finished:
                if future.cancelled():
                    continue
                try:
                    result = future.result()
                except Exception as exc:  # the worker died (killed, out of memory)
                    task = owner[future]
                    result = Result(
                        task, False, f"{task.source}: the worker process failed: {type(exc).__name__}: {exc}"
                    )
                report(result)
                if not result.ok and fail_fast and not stop:
                    stop = True
                    summary.not_run = sum(1 for f in pending if f.cancel())
                    pending = {f for f in pending if not f.cancelled()}
    except BaseException:
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown(wait=True)
