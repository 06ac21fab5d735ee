"""What runs in the service's worker processes: untrusted files are decoded where a crash harms only a worker.

The workers are :class:`relight.pool.WorkerPool`'s (spawned, an address-space limit, a share of the
cores, dying with the server). :func:`init_worker` is their initializer: OpenImageIO's
``try_all_readers`` off (the reader is the one the magic-chosen extension names) and its ``limits:*``
set to the service's, then a warm-up so the first request does not pay the imports and compiles.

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
import traceback

from relight.errors import (
    InputError,
    LimitExceeded,
    NotExportable,
    RelightError,
    UnsupportedInput,
    safe_text,
)
from relight.request import RelightRequest

from .limits import Limits

#: Planners kept per worker (one per distinct request; each holds its planned matrices): an LRU.
PLANNER_CACHE = 32

_LIMITS: Limits | None = None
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


def init_worker(limits: Limits, warm: bool = True) -> None:
    """The pool's initializer (after its thread and memory settings): OpenImageIO's reader policy and
    limits, then the warm-up."""
    global _LIMITS
    _LIMITS = limits
    import OpenImageIO as oiio

    oiio.attribute("try_all_readers", 0)
    for name, value in _oiio_limits(limits).items():
        oiio.attribute(name, value)
    if warm:
        _warm_up()


def ready() -> int:
    """A no-op job: answered once a worker is initialised and warm; its pid."""
    return os.getpid()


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
                text = re.sub(re.escape(private) + r"[^\s()'\"]*", "upload", text)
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
    allow-list (:class:`LimitExceeded`, :class:`UnsupportedInput`, :class:`InputError`)."""
    from relight.io import read_header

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
    budget = imagesize_mb(limits)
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
        if w * h > limits.max_pixels:
            raise LimitExceeded(f"part {i} has {w * h} pixels ({w}x{h}); the limit is {limits.max_pixels}")
        if n > limits.max_channels:
            raise LimitExceeded(f"part {i} has {n} channels; the limit is {limits.max_channels}")
        if w * h * n * 4 > budget * 1024 * 1024:  # decoded as float32
            raise LimitExceeded(f"part {i} needs {w * h * n * 4 >> 20} MiB decoded; the limit is {budget} MiB")
        if spec.deep:
            raise UnsupportedInput(f"part {i} is deep data, which relight does not relight")
    return format_name, specs


@functools.lru_cache(maxsize=PLANNER_CACHE)
def _planner(request: RelightRequest):
    """The planner of a request: its matrices are planned once per input space and reused (an LRU)."""
    from relight.pipeline import Planner

    return Planner(request)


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


@_typed
def relight_job(src: str, dst: str, expected_format: str, request: RelightRequest, pixel_type: str | None) -> dict:
    """Check the header, relight ``src`` into ``dst`` as ``relight apply`` would, optionally convert."""
    from relight.frames import Task
    from relight.pipeline import relight_file

    check_header(src, expected_format, _LIMITS)
    recipe = relight_file(Task(0, src, dst), _planner(request))
    if pixel_type:
        _convert_pixel_type(dst, pixel_type)
    return {"warnings": list(recipe.warnings) if recipe is not None else []}


# --- the OCIO export job ----------------------------------------------------------------------------


@_typed
def export_job(request: RelightRequest, name: str | None, archive: bool, lmt: bool, folder: str) -> dict:
    """One relight as CLF (the working-space one, or the ACES LMT), or the .ocioz archive of its config.

    :func:`relight.ocio.build` raises only typed errors: :class:`NotExportable` for a relight that is not
    one matrix, :class:`UsageError` for a bad name."""
    from pathlib import Path

    from relight import ocio

    export = ocio.build([ocio.Look(request, name)])
    look = export.looks[0]
    if archive:
        ocio.write(export, folder, archive=True)
        data, file_name = (Path(folder) / ocio.ARCHIVE_FILE).read_bytes(), ocio.ARCHIVE_FILE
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

    from relight.frames import Task
    from relight.io import Image, Part, write_image
    from relight.pipeline import relight_file

    try:
        with tempfile.TemporaryDirectory(prefix="relight-warm-") as tmp:
            src, dst = os.path.join(tmp, "in.exr"), os.path.join(tmp, "out.exr")
            spec = oiio.ImageSpec(4, 4, 3, "half")
            write_image(src, Image(src, "openexr", [Part(spec, np.full((4, 4, 3), 0.5, np.float32))]))
            relight_file(Task(0, src, dst), _planner(RelightRequest("D65", "A").checked(files=False)))
    except Exception:  # a warm-up that fails only makes the first job slower
        pass
