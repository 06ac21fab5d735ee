"""What runs in the service's worker processes: untrusted files are decoded where a crash harms only a worker.

The workers are :class:`relight.batch.pool.WorkerPool`'s (spawned, an address-space limit, a share of the
cores, dying with the server). :func:`init_worker` is their initializer: a heartbeat thread (the server
replaces an idle worker that stops writing it), OpenImageIO's ``try_all_readers`` off (the reader is the
one the magic-chosen extension names) and its ``limits:*`` set to the service's, then a warm-up so the
first request does not pay the imports and compiles.

Before any pixel is decoded, :func:`check_header` holds the whole file to the limits, all parts and MIP
levels together (pixels, and the memory the relight will take, :func:`working_memory`), for every format.

Each job runs in a slot (:func:`in_slot`): a cancel flag and a CPU-seconds counter in memory shared with the
server. The server raises the flag when the job's client goes away; the job stops at its next band
(:func:`cancel_point`: between the bands of a relight, :class:`CancellableRecipe`, and of a reduced read),
so the worker is not killed for it and serves the next job at once. It is killed only at the time limit.

Jobs get paths the server chose (a private folder, random names); uploaded data never names a file.
Every error a job raises is a :class:`relight.errors.RelightError` whose type says what went wrong
(its ``kind`` is the problem type); messages are safe text with the private paths taken out.
"""

from __future__ import annotations

import contextlib
import functools
import os
import re
import sys
import time
import traceback

from relight.errors import (
    InputError,
    LimitExceeded,
    NotExportable,
    RelightError,
    UnsupportedInput,
    UsageError,
    safe_text,
)
from relight.files.backends import WHOLE_MEMORY, whole_frame
from relight.request import RelightRequest

from .limits import Limits

#: Planners kept per worker (one per distinct request; each holds its planned matrices): an LRU.
PLANNER_CACHE = 32

#: A job's peak memory per byte of its pixels decoded as float32 (all parts and MIP levels), by how the file
#: is relit: a single-part scanline EXR streamed band by band (a bounded band, about 27 MiB), or held whole
#: in its own type by the OpenEXR bindings (:func:`relight.files.backends.whole_frame`: uncompressed, or a
#: worker of one thread, when it fits); a whole image read and relit by one matrix; a whole image relit
#: through its encoding (sRGB PNG/JPEG: linearised, relit, encoded back) or per pixel. The largest measured
#: peak RSS over decoded bytes x1.25, from ``python benchmarks/bench_server.py --memory-model`` (2048x2048
#: and 4096x4096 frames: EXR streamed 0.10-0.44, whole 0.59-1.02; TIFF, HDR 2.00; per pixel, smits1999 on
#: EXR 4.0; PNG 6.25-8.00, JPEG 8.00).
WORKING_MEMORY = {"streamed": 0.55, "whole": WHOLE_MEMORY, "matrix": 2.5, "encoded": 10.0}

_LIMITS: Limits | None = None
#: The shared slots (multiprocessing RawArrays from the server, one entry per job running at once): cancel
#: flags, and the CPU seconds each slot's last job took; and the slot of the job running here.
_CANCEL = None
_CPU = None
_SLOT: int | None = None
#: Rows a relight applies at once between two looks at the cancel flag, when it is not streamed.
CANCEL_ROWS = 64


class JobCancelled(RelightError):
    """The job's client went away and the server asked it to stop (never shown to a client)."""

    kind = "client-closed"


def in_slot(slot: int, fn, *args):
    """Run ``fn(*args)`` as the job of ``slot``: :func:`cancel_point` reads its flag; its CPU seconds (this
    process's, all threads) are left in the slot for the server's fair share."""
    global _SLOT
    _SLOT = slot
    start = time.process_time()
    try:
        cancel_point()
        return fn(*args)
    finally:
        if _CPU is not None:
            _CPU[slot] = time.process_time() - start
        _SLOT = None


def cancel_point() -> None:
    """:class:`JobCancelled` if the server asked this job to stop; a no-op outside a slot."""
    if _SLOT is not None and _CANCEL is not None and _CANCEL[_SLOT]:
        raise JobCancelled("the client went away; the job stopped")


_OIIO_LIMITS = ("limits:resolution", "limits:channels", "limits:imagesize_MB")


def _oiio_limits(limits: Limits) -> dict:
    return {
        "limits:resolution": limits.max_resolution,
        "limits:channels": limits.max_channels,
        "limits:imagesize_MB": imagesize_mb(limits),
    }


def imagesize_mb(limits: Limits) -> int:
    """OpenImageIO's ``limits:imagesize_MB`` in the workers: half of a worker's address space."""
    return max(1, limits.worker_memory_mb // 2)


def init_worker(
    limits: Limits, warm: bool = True, heartbeats: str | None = None, every_s: float = 1.0, slots=None
) -> None:
    """The pool's initializer (after its thread and memory settings): the heartbeat (a file named by this
    worker's pid in ``heartbeats``, touched every ``every_s``), the shared ``slots`` (cancel flags, CPU
    seconds), OpenImageIO's reader policy and limits, then the warm-up."""
    global _LIMITS, _CANCEL, _CPU
    _LIMITS = limits
    if slots is not None:
        _CANCEL, _CPU = slots
    if heartbeats:
        import threading

        path = os.path.join(heartbeats, str(os.getpid()))
        threading.Thread(target=_beat, args=(path, every_s), daemon=True, name="relight-heartbeat").start()
    import OpenImageIO as oiio

    oiio.attribute("try_all_readers", 0)
    for name, value in _oiio_limits(limits).items():
        oiio.attribute(name, value)
    if warm:
        _warm_up()


def ready() -> int:
    """A no-op job: answered once a worker is initialised and warm; its pid."""
    return os.getpid()


def _beat(path: str, every_s: float) -> None:
    import time

    while True:
        try:
            with open(path, "a"):
                os.utime(path)
        except OSError:  # the server's folder is gone: it is stopping
            pass
        time.sleep(every_s)


# --- errors -----------------------------------------------------------------------------------------


def _scrub(text: object, *paths) -> str:
    """``text`` as safe text without the private paths: each of ``paths`` is "upload", and anything else
    under their folders (or a path cut short by a message's length limit) is dropped."""
    text = safe_text(text, limit=100_000)
    for path in paths:
        if path:
            path = str(path)
            text = text.replace(path, "upload")
            private = os.path.dirname(os.path.dirname(path))  # the server's private root
            if private and private != os.sep:
                text = re.sub(re.escape(private) + r"[^\s()'\":]*", "upload", text)  # (its names hold no colon)
                # a message cut short (by a length limit) inside the path
                text = re.sub(r"[^\s()'\"]+…", functools.partial(_cut_path, private), text)
    return safe_text(text)


def _cut_path(private: str, match) -> str:
    return "upload…" if private.startswith(match.group()[:-1]) else match.group()


def _retyped(exc: RelightError, text: str) -> RelightError:
    """``exc``'s type with the message ``text`` (``exc`` itself if that type takes other arguments)."""
    try:
        return type(exc)(text)
    except Exception:
        return exc


def _typed(job):
    """Every error of ``job`` as a typed :class:`RelightError` with a scrubbed message; bugs logged."""

    @functools.wraps(job)
    def wrapper(*args, **kwargs):
        paths = [a for a in args if isinstance(a, str) and os.sep in a]
        try:
            return job(*args, **kwargs)
        except RelightError as exc:
            raise _retyped(exc, _scrub(exc, *paths)) from None
        except MemoryError:
            raise LimitExceeded(
                f"the job ran out of the worker's memory ({_LIMITS.worker_memory_mb if _LIMITS else '?'} MiB)"
            ) from None
        except Exception as exc:  # a bug: the traceback goes to the server's log, the client gets "internal"
            print(f"relight-server: worker error in {job.__name__}:", file=sys.stderr)
            traceback.print_exc()
            raise RelightError(f"{type(exc).__name__}: {_scrub(exc, *paths)} (a bug; see the server log)") from None

    return wrapper


# --- the relight job --------------------------------------------------------------------------------


@contextlib.contextmanager
def _header_limits_off():
    """OpenImageIO's size limits off while only a header is read, so that the service's own checks of the
    header (:func:`check_header`) say which limit a file breaks; back on before any pixel is decoded.
    OpenImageIO still refuses a header that claims far more than its file could hold (corrupt)."""
    import OpenImageIO as oiio

    saved = {name: oiio.get_int_attribute(name) for name in _OIIO_LIMITS}
    for name in _OIIO_LIMITS:
        oiio.attribute(name, 0)
    try:
        yield
    finally:
        for name, value in saved.items():
            oiio.attribute(name, value)


def check_header(path: str, expected_format: str, limits: Limits) -> tuple[str, list]:
    """The file's format and specs from its header alone; a typed error if it breaks a limit or the
    allow-list (:class:`LimitExceeded`, :class:`UnsupportedInput`, :class:`InputError`). The pixel limit
    is for the whole file: every part and MIP level together."""
    from relight.files.io import read_header

    with _header_limits_off():
        format_name, specs = read_header(path)
    if format_name not in limits.formats or format_name != expected_format:
        raise UnsupportedInput(
            f"the file's reader is {format_name!r}, expected {expected_format!r} (allowed: {', '.join(limits.formats)})"
        )
    if not specs:
        raise InputError("the file holds no image")
    if len(specs) > limits.max_parts:
        raise LimitExceeded(f"{len(specs)} parts and MIP levels; the limit is {limits.max_parts}")
    for i, spec in enumerate(specs):
        w, h, n = spec.width, spec.height, spec.nchannels
        if w < 1 or h < 1 or n < 1:
            raise InputError(f"part {i} is empty ({w}x{h}, {n} channels)")
        if max(w, h) > limits.max_resolution:
            raise LimitExceeded(f"part {i} is {w}x{h}; the limit is {limits.max_resolution} on each side")
        if max(spec.full_width, spec.full_height) > limits.max_resolution:
            raise LimitExceeded(
                f"part {i}'s display window is {spec.full_width}x{spec.full_height}; "
                f"the limit is {limits.max_resolution} on each side"
            )
        if n > limits.max_channels:
            raise LimitExceeded(f"part {i} has {n} channels; the limit is {limits.max_channels}")
        if spec.deep:
            raise UnsupportedInput(f"part {i} is deep data, which relight does not relight")
    pixels = sum(s.width * s.height for s in specs)
    if pixels > limits.max_pixels:
        where = f"{len(specs)} parts and MIP levels" if len(specs) > 1 else f"{specs[0].width}x{specs[0].height}"
        raise LimitExceeded(f"the file has {pixels} pixels ({where}); the limit is {limits.max_pixels}")
    check_decode_budget(os.path.getsize(path), specs, limits)
    return format_name, specs


def check_decode_budget(file_bytes: int, specs, limits: Limits) -> None:
    """:class:`LimitExceeded` when the file would decode to more float32 pixels than its size allows
    (:meth:`Limits.decode_budget`): a few hundred KB of compressed zeros that claim 67 MP are refused
    from the header, not decoded for seconds."""
    need, budget = decoded_bytes(specs), limits.decode_budget(file_bytes)
    if need > budget:
        raise LimitExceeded(
            f"the file's {file_bytes} bytes would decode to {need >> 20} MiB of float32 pixels "
            f"({need / max(1, file_bytes):.0f}x); "
            f"the limit is {limits.max_decode_ratio:g}x its size beyond {limits.decode_free_mb:g} MiB"
        )


def decoded_bytes(specs) -> int:
    """The file's pixels decoded as float32, every part and MIP level."""
    return sum(s.width * s.height * s.nchannels * 4 for s in specs)


def working_memory(format_name: str, specs, recipe) -> tuple[int, str]:
    """The estimated peak memory of relighting this file (bytes) and how it is relit (a key of
    :data:`WORKING_MEMORY`); ``recipe`` is the plan of its first colour part, or None."""
    from relight.files.stream import streamable

    if recipe is not None and recipe.matrix is not None:
        how = "matrix"
        if streamable(format_name, specs):  # every channel half or float: whole_frame asks only the rest
            how = "whole" if whole_frame(specs[0], (), recipe) else "streamed"
    else:
        how = "encoded" if recipe is not None else "matrix"
    return int(decoded_bytes(specs) * WORKING_MEMORY[how]), how


def check_memory(path: str, format_name: str, specs, planner, limits: Limits) -> None:
    """:class:`LimitExceeded` when relighting the file would take more than :func:`imagesize_mb`, from
    its header and its plan (planned from the header; nothing decoded)."""
    import numpy as np

    from relight.files.pipeline import recipe_for

    with _header_limits_off():
        recipe = recipe_for(path, planner)
    if recipe is not None and recipe.matrix is not None and not np.isfinite(recipe.matrix).all():
        raise UsageError("the planned relight matrix is not finite: check the lights")  # never Inf/NaN pixels
    need, how = working_memory(format_name, specs, recipe)
    budget = imagesize_mb(limits) << 20
    if need > budget:
        ways = {
            "streamed": "streamed",
            "whole": "read whole",
            "matrix": "read whole",
            "encoded": "relit through its encoding",
        }
        raise LimitExceeded(
            f"relighting the file would take about {need >> 20} MiB ({decoded_bytes(specs) >> 20} MiB of pixels "
            f"as float32 in {len(specs)} part(s) and MIP level(s), {ways[how]}); a worker allows {budget >> 20} MiB"
        )


@functools.lru_cache(maxsize=1)
def _cancellable():
    """The planner and recipe types of the workers: recipes that look at the cancel flag between bands."""
    import dataclasses

    from relight.files.pipeline import Planner, Recipe

    class CancellableRecipe(Recipe):
        """A recipe applied :data:`CANCEL_ROWS` rows at a time, with a :func:`cancel_point` before each (a
        streamed band is one call). An image-map light (never in the service) is applied whole."""

        def apply(self, pixels, channels, watch=None) -> None:
            rows = getattr(pixels, "shape", (0,))[0]
            if not self.any_shape or getattr(pixels, "ndim", 0) != 3 or rows <= CANCEL_ROWS:
                cancel_point()
                return super().apply(pixels, channels, watch)
            for y in range(0, rows, CANCEL_ROWS):
                cancel_point()
                super().apply(pixels[y : y + CANCEL_ROWS], channels, watch)

        def checkpoint(self) -> None:
            cancel_point()

    class CancellablePlanner(Planner):
        def recipe(self, *args, **kwargs):
            recipe = super().recipe(*args, **kwargs)
            fields = {f.name: getattr(recipe, f.name) for f in dataclasses.fields(recipe)}
            return CancellableRecipe(**fields)

    return CancellablePlanner


@functools.lru_cache(maxsize=PLANNER_CACHE)
def _planner(request: RelightRequest):
    """The planner of a request: its matrices are planned once per input space and reused (an LRU); its
    recipes stop at a band when the job is cancelled."""
    return _cancellable()(request)


def _convert_pixel_type(path: str, pixel_type: str) -> None:
    """Rewrite ``path`` with every half/float/double channel stored as ``pixel_type``; integers kept."""
    import OpenImageIO as oiio

    from relight.files.io import read_image, write_image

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


@_typed
def relight_job(src: str, dst: str, expected_format: str, request: RelightRequest, pixel_type: str | None) -> dict:
    """Check the header, relight ``src`` into ``dst`` as ``relight apply`` would, optionally convert."""
    from relight.files.pipeline import relight_file
    from relight.files.task import Task

    format_name, specs = check_header(src, expected_format, _LIMITS)
    planner = _planner(request)
    check_memory(src, format_name, specs, planner, _LIMITS)
    recipe = relight_file(Task(0, src, dst), planner)
    if pixel_type:
        _convert_pixel_type(dst, pixel_type)
    said = [*recipe.warnings, *recipe.notes] if recipe is not None else []
    return {"warnings": [_scrub(str(w).replace(dst, "the output"), src, dst) for w in said]}  # no private path


# --- the OCIO export job ----------------------------------------------------------------------------


@_typed
def export_job(request: RelightRequest, name: str | None, archive: bool, lmt: bool, folder: str) -> dict:
    """One relight as CLF (the working-space one, or the ACES LMT), or the .ocioz archive of its config.

    :func:`relight.ocio.build` raises only typed errors: :class:`NotExportable` for a relight that is not
    one matrix, :class:`UsageError` for a bad name."""
    from pathlib import Path

    from relight import ocio

    if name is not None and name.startswith("."):  # "..", ".x": hidden files, and no portable archive
        raise UsageError(f"name {name!r}: a look's name may not start with a dot")
    export = ocio.build([ocio.Look(request, name)])
    look = export.looks[0]
    if archive:
        written = ocio.write(export, folder, archive=True)
        path = Path(folder) / ocio.ARCHIVE_FILE
        if path not in written:  # OCIO could not archive this config: the warning says why
            reasons = [w for w in export.warnings if ocio.ARCHIVE_FILE in w] or ["OCIO could not archive it"]
            raise NotExportable("; ".join(reasons))
        data, file_name = path.read_bytes(), ocio.ARCHIVE_FILE
    else:
        file_name = look.lmt_clf if lmt else look.clf
        if file_name not in export.groups:
            raise NotExportable("this config has no ACES interchange role: no LMT variant")
        data = ocio.write_clf(export, file_name, folder).read_bytes()
    return {"data": data, "name": file_name, "look": look.name}


# --- warm-up ----------------------------------------------------------------------------------------


def _warm_up() -> None:
    """Import and compile what a first job needs (colour-science, OCIO, numba kernels) on a 4x4 image."""
    import tempfile

    import numpy as np
    import OpenImageIO as oiio

    from relight.files.io import Image, Part, write_image
    from relight.files.pipeline import relight_file
    from relight.files.task import Task

    try:
        with tempfile.TemporaryDirectory(prefix="relight-warm-") as tmp:
            src, dst = os.path.join(tmp, "in.exr"), os.path.join(tmp, "out.exr")
            spec = oiio.ImageSpec(4, 4, 3, "half")
            write_image(src, Image(src, "openexr", [Part(spec, np.full((4, 4, 3), 0.5, np.float32))]))
            relight_file(Task(0, src, dst), _planner(RelightRequest("D65", "A").checked(files=False)))
    except Exception:  # a warm-up that fails only makes the first job slower
        pass
