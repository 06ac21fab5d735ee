"""The back-ends of one file's relight (:func:`relight.files.pipeline.relight_file` chooses): the OpenEXR
bindings (deep parts, exact 32-bit integers, and half and float frames whole where they cost less),
streamed bands of a single-part scanline EXR, or the whole image through OpenImageIO and the output policy."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

#: Peak memory of a frame held whole by the OpenEXR bindings, per byte of it decoded as float32: the
#: largest measured, x1.25 (``python benchmarks/bench_server.py --memory-model``: 0.59-1.02, uncompressed
#: half and float frames, 2K and 4K).
WHOLE_MEMORY = 1.3


@dataclass(frozen=True)
class Write:
    """What every back-end needs to write one file: the task, the checked output path (a link's target when
    overwriting), the losses allowed, attributes to add (``compression``), the checksum callback."""

    task: object  # relight.files.task.Task
    output: Path
    overwrite: bool
    allow: tuple
    extra: dict
    on_written: object = None


def through_bindings(w: Write, specs, work) -> object:
    """Every part through the OpenEXR bindings (:func:`relight.files.exr.relight_file`); ``work`` per part:
    (recipe, the channel triples it relights), or None for a part copied as it is."""
    from relight.files import exr

    first = next(job[0] for job in work if job)
    tags = [job[0].interop if job else None for job in work]
    note = exr.relight_file(w.task.source, w.output, specs, work, overwrite=w.overwrite, tags=tags,
                            attributes={**first.attributes, **w.extra}, allow=w.allow,
                            on_written=w.on_written)  # fmt: skip
    return dataclasses.replace(first, notes=(note,)) if note else first


def streamed(w: Write, specs, recipe, groups) -> object:
    """A single-part scanline EXR relit by one matrix: whole through the bindings where that costs
    less (:func:`whole_frame`), else band by band (:func:`relight.files.stream.stream_image`)."""
    from relight.files.metadata import channel_formats
    from relight.files.outputs import Overflow, verdict
    from relight.files.stream import stream_image

    if whole_frame(specs[0], groups, recipe):  # the OpenEXR bindings: less CPU
        return through_bindings(w, specs, [(recipe, groups)])
    formats = channel_formats(specs[0])
    halves = [any(formats[i] == "half" for i in idx) for idx in groups]  # only a half channel can overflow
    watch = Overflow() if any(halves) else None
    notes = []
    in_half = set(formats) == {"half"}  # bands read as half, relit in half (one rounding, as above)

    def relight_band(band):
        for idx, half in zip(groups, halves, strict=True):
            if in_half:
                _relight_half_band(band, idx, recipe, watch)
            else:
                recipe.apply(band, idx, watch if half else None)

    def before_commit():  # the whole file is counted: refused now, nothing is left behind
        notes.append(verdict(watch.losses() if watch else [], w.allow, w.task.output))

    stream_image(  # the link's target: stream_image writes to the path it is given
        w.task.source,
        w.output,
        relight_band,
        overwrite=w.overwrite,
        pixel_type="half" if in_half else "float",
        color_interop_id=recipe.interop,
        attributes={**recipe.attributes, **w.extra},
        finish=before_commit,
        on_written=w.on_written,
    )
    return dataclasses.replace(recipe, notes=tuple(notes)) if notes[0] else recipe


def whole(w: Write, planner, out_format: str, layers_of) -> object:
    """The whole image read, each part relit in its own colour space, converted for the output's format
    (:func:`relight.files.outputs.convert`: refused when it would lose data unless allowed) and written."""
    from relight.files.io import read_image, write_image
    from relight.files.outputs import convert

    image = read_image(w.task.source, require_colour=False)
    first, tags, spaces = None, [], []
    for part in image.parts:
        groups = [layer.channels for layer in layers_of(part.spec) if layer.relit]
        if not groups:  # data only: copied as it is, its colour metadata (colorInteropID "data") kept
            tags.append(None)
            spaces.append(None)
            continue
        space, reason = planner.space_of(part.spec, image.format_name, w.task.source)
        recipe = planner.recipe(space, reason, part.pixels.shape[:2], w.task.source)
        first = first or recipe
        for idx in groups:
            recipe.apply(part.pixels, idx)
        tags.append(recipe.interop)
        spaces.append(space)
    done = convert(image, out_format, tags=tags, spaces=spaces, path=w.task.output, allow=w.allow,
                   config=planner.config)  # fmt: skip
    # write_image writes through a link itself, with the writer the link's own name asks for
    write_image(w.task.output, done.image, overwrite=w.overwrite, color_interop_id=done.tags,
                attributes={**first.attributes, **w.extra}, on_written=w.on_written)  # fmt: skip
    return dataclasses.replace(first, notes=(done.note,)) if done.note else first


def whole_frame(spec, groups, recipe) -> bool:
    """Whether a streamable EXR part goes whole through the OpenEXR bindings (:func:`relight.files.exr.relight_file`)
    rather than band by band through OpenImageIO: one matrix relights it, its relit channels are half or
    float, either it is uncompressed or this process gives a frame one thread, and held whole it fits in
    half this process's address-space limit (a service worker's: :func:`fits_whole`).

    Measured (docs/benchmarks.md, "Where a frame's time goes"): the bindings read and write a 4K frame with
    a third to a half of OpenImageIO's CPU time, but their ZIP and PIZ codecs run on one thread, where
    OpenImageIO's use every thread it has; so with threads to spare a compressed frame streams. The cost is
    memory: the bindings hold the frame whole (in its own type), where a stream holds two bands."""
    import OpenImageIO as oiio

    from relight.files.metadata import channel_formats

    formats = channel_formats(spec)
    if (
        recipe.matrix is None
        or not recipe.any_shape
        or any(formats[i] not in ("half", "float") for idx in groups for i in idx)
    ):
        return False
    one_thread = oiio.get_int_attribute("exr_threads") == 1
    return (one_thread or str(spec.getattribute("compression") or "none") == "none") and fits_whole(spec)


def fits_whole(spec) -> bool:
    """Whether a part held whole (:data:`WHOLE_MEMORY` times its pixels as float32) takes at most half this
    process's address-space limit, the service's budget for a job; with no limit, yes. A frame that does
    not fit streams, in two bands."""
    import resource

    limit = resource.getrlimit(resource.RLIMIT_AS)[0]
    return limit == resource.RLIM_INFINITY or spec.width * spec.height * spec.nchannels * 4 * WHOLE_MEMORY <= limit / 2


def _relight_half_band(band, idx, recipe, watch) -> None:
    """One streamed band's colour channels, read as half, relit in half (:mod:`relight.maths.half_product`)."""
    from relight.maths.half_product import relight_half_channels

    over = relight_half_channels(*(band[..., i] for i in idx), recipe.matrix)
    if watch is not None:
        watch.pixels += over
        watch.total += band.shape[0] * band.shape[1]
