"""``relight apply`` (one file, several files, a frame sequence) and ``relight info``."""

from __future__ import annotations

import os
import sys

from ..errors import RelightError, UsageError, WriteError, safe_text


def request_of(args):
    """The relight the arguments ask for, checked: an unknown light, space or method is a UsageError here,
    before any file is touched."""
    from ..request import RelightRequest

    return RelightRequest(
        source=args.source,
        target=args.target,
        space=args.space,
        method=args.method,
        input_space=args.input_space,
        coefficients=args.coefficients,
        alpha=args.alpha,
        blend=args.blend,
        config=args.config,
        layers=args.layers,
        skip_layers=args.skip_layers or (),
        allow_loss=args.allow_loss or (),
        negative=args.negative,
        compression=_compression(args),
        chart=getattr(args, "chart", None),  # the first input's chart, for chart-fit (cli/light.py)
    ).checked()


def _compression(args):
    from ..files.headers import check_compression

    return check_compression(getattr(args, "compression", None))


def check_output_names(todo, overwrite: bool, named: bool) -> None:
    """Usage errors found from the names alone, before any file is read: an output that is its input
    (without --overwrite), and, for outputs the user ``named`` (a file or a pattern, not a folder that
    takes each input's name), an extension no image format has."""
    from relight.files.commit import check_not_the_input
    from relight.files.io import output_format

    for task in todo:
        check_not_the_input(task.source, task.output, overwrite)
    for task in {os.path.splitext(t.output)[1].lower(): t for t in todo}.values() if named else ():
        try:
            output_format(task.output)
        except WriteError as exc:  # the name is wrong whatever the file: a usage error
            raise UsageError(str(exc)) from None


def stale_temporaries(todo) -> list:
    """The outputs whose temporary files a killed run may have left: each output, and a link's target."""
    import dataclasses

    targets = [dataclasses.replace(t, output=os.path.realpath(t.output)) for t in todo if os.path.islink(t.output)]
    return [*todo, *targets]


def cmd_apply(args) -> int:
    """Relight one file, several files into a folder, or a frame sequence; see relight/batch/runner.py.

    Every error is a :class:`relight.errors.RelightError` that :func:`relight.cli.main` reports: a bad
    option, pattern or name and an existing output are usage errors (exit 2, before any file is written),
    a file that fails is exit 1 (one file: its error; a batch: one line per frame, then the summary).
    """
    from relight.batch import frames, runner
    from relight.batch.executors import error_line
    from relight.batch.manifest import Manifest, remove_stale_temporaries, resume
    from relight.batch.pool import cores
    from relight.cli.light import light_for_apply
    from relight.files.pipeline import Planner, relight_file
    from relight.light import is_plate_light

    if args.jobs < 0:
        raise UsageError(f"--jobs must be 0 (one per core) or more, got {args.jobs}")
    if args.overwrite and args.skip_existing:
        raise UsageError("--overwrite and --skip-existing exclude each other")
    if args.no_fsync:  # relight.files.commit.durable(); in the environment, so that pool workers inherit it
        os.environ["RELIGHT_NO_FSYNC"] = "1"
    if is_plate_light(args.source):  # --from chart, region:..., estimate: measured on the first input
        args.source = light_for_apply(args, request_of)
    request = request_of(args)
    planner = Planner(request)
    manifest, done, ours = None, [], set()
    expansion = frames.expand(args.inputs, args.output, args.frames)
    todo, is_batch = expansion.tasks, expansion.batch
    into_folder = args.output.endswith(("/", os.sep)) or os.path.isdir(args.output)
    check_output_names(todo, args.overwrite, named=not into_folder)
    if is_batch and not args.no_manifest and any(t.frame is not None for t in todo):  # a frame sequence
        manifest = Manifest.for_tasks(todo)
        todo, done, ours = resume(todo, planner, manifest)
    todo, skipped = runner.check_outputs(
        todo, overwrite=args.overwrite, skip_existing=args.skip_existing, batch=is_batch, ours=ours
    )
    make_folders = is_batch or args.output.endswith(("/", os.sep))
    remove_stale_temporaries(stale_temporaries(todo))  # left by a run killed mid-write (kill -9)

    if not is_batch:  # one file: its error is the command's error
        if not todo:
            return 0  # --skip-existing and the output exists
        try:
            written = relight_file(todo[0], planner, overwrite=args.overwrite, make_folders=make_folders)
        except RelightError:
            raise
        except OSError as exc:  # creating the output's folder (the file itself is relight.files.io's WriteError)
            raise WriteError(error_line(exc, todo[0])) from exc
        for _, recipe in planner.created:
            if args.verbose:
                print(recipe.description, file=sys.stderr)
            for note in recipe.warnings:
                print(f"relight: warning: {note}", file=sys.stderr)
        for note in written.notes:
            print(f"relight: warning: {safe_text(note)}", file=sys.stderr)
        return 0

    jobs = args.jobs or cores()
    progress = runner.BatchProgress(len(todo) + len(skipped) + len(done), quiet=args.quiet)
    try:
        options = runner.BatchOptions(
            jobs=jobs,
            scheduler=args.scheduler,
            overwrite=args.overwrite,
            fail_fast=args.fail_fast,
            make_folders=make_folders,
            replace=frozenset(ours),
            debug=args.debug,
            verbose=args.verbose,
        )
        summary = runner.run(
            todo, request, options, skipped=skipped, done=done, manifest=manifest, planner=planner, progress=progress
        )
    except runner.Interrupted as exc:
        import signal

        if exc.summary:
            exc.summary.found = expansion.found_text()
        progress.finish(exc.summary.line() if exc.summary else None)
        print(f"relight: interrupted ({signal.Signals(exc.signum).name})", file=sys.stderr)
        return 128 + exc.signum
    except Exception:  # a usage error found by the batch, a scheduler that cannot be reached (ServiceFault)
        progress.clear()  # a progress line on the terminal; the error is one line of its own
        raise
    summary.found = expansion.found_text()
    progress.finish(summary.line())
    return 1 if summary.failed else 0


def cmd_info(args) -> int:
    """Every part (EXR subimage) with its MIP levels, channels, colour space and the layer policy's decision
    for each layer, from the headers alone: no pixel is decoded, so a large, deep or damaged-pixel file
    is described as cheaply as a small one."""
    from types import SimpleNamespace

    from relight.files.io import read_layout
    from relight.files.layers import describe
    from relight.files.pipeline import layers_of
    from relight.request import parse_patterns

    flags = SimpleNamespace(
        layers=parse_patterns(args.layers) if args.layers is not None else None,
        skip_layers=parse_patterns(args.skip_layers),
    )
    from ..errors import InputError

    try:
        fmt, subimages = read_layout(args.input)  # an InputError names the file
    except InputError as exc:  # a valid EXR header OpenImageIO does not take (luminance/chroma, ...)
        if not _info_from_bindings(args.input, exc):
            raise
        return 0
    mipmapped = sum(len(sub.levels) > 1 for sub in subimages)
    levels = f", {mipmapped} with MIP levels" if mipmapped else ""
    print(f"{safe_text(args.input)}: {fmt}, {len(subimages)} part(s){levels}")
    for sub in subimages:
        spec = sub.spec
        name = spec.getattribute("name")
        title = f"part {sub.index}" + (f" {safe_text(name)!r}" if name else "")
        print(f"{title}: {spec.width}x{spec.height}, {_layout(spec, sub.levels)}")
        types = sorted(set(_formats(spec)))
        print(f"  channels: {', '.join(safe_text(n) for n in spec.channelnames)} ({', '.join(types)})")
        print(f"  colour space: {_space_line(spec, fmt, args)}")
        layers = layers_of(spec, flags)
        lines = describe(spec, layers) if layers else ["nothing relit: no R, G, B channels"]
        for line in lines:
            print(f"  {safe_text(line)}")
    return 0


def _info_from_bindings(path, why) -> bool:
    """``relight info`` from the OpenEXR bindings' reading of the headers (no pixel decoded), for an EXR
    OpenImageIO refuses; False when the bindings cannot read its header either."""
    import OpenEXR

    from ..files.luminance_chroma import is_luminance_chroma, quiet_library

    try:
        with quiet_library():
            parts = OpenEXR.File(str(path), separate_channels=True, header_only=True).parts
    except Exception:  # the bindings' errors: a damaged header; the caller's error says so
        return False
    yc = is_luminance_chroma(path)
    print(f"{safe_text(path)}: openexr (read by the OpenEXR bindings), {len(parts)} part(s)")
    for k, part in enumerate(parts):
        h = part.header
        (x0, y0), (x1, y1) = h["dataWindow"]
        name = f" {safe_text(h['name'])!r}" if "name" in h else ""
        kind = str(h.get("type", "")).rpartition(".")[2] or "scanlineimage"
        compression = str(h.get("compression", "")).rpartition(".")[2].removesuffix("_COMPRESSION").lower()
        compression = "none" if compression == "no" else compression
        print(f"part {k}{name}: {x1 - x0 + 1}x{y1 - y0 + 1}, {kind}, {compression}")
        channels = [
            f"{safe_text(c.name)}" + (f" (sampled {c.xSampling}x{c.ySampling})" if c.xSampling > 1 else "")
            for c in h["channels"]
        ]
        print(f"  channels: {', '.join(channels)}")
        chroma = h.get("chromaticities")
        space = ", ".join(f"{v:g}" for v in chroma) if chroma is not None else "none (OpenEXR's default: Rec.709, D65)"
        print(f"  chromaticities: {space}")
        if yc:
            print("  luminance/chroma: decoded to RGB with these chromaticities, relit, written as RGB")
        else:
            print(f"  not relit: {safe_text(str(why).partition(': ')[2])}")
    return True


def _space_line(spec, fmt, args) -> str:
    """The part's colour space and why, as the config given (or the default one) names it; a space the
    config has no match for is said, not raised: info describes any valid header."""
    from relight.colorimetry.spaces import load_config
    from relight.files.pipeline import input_space, space_in_config

    from ..errors import RelightError

    space, reason = input_space(spec, fmt, args.input_space)
    if reason != "--input-space":
        try:
            space, reason = space_in_config(space, reason, spec, fmt, load_config(args.config), args.input)
        except RelightError as exc:
            reason += f"; {str(exc).partition(': ')[2]}"
    return f"{safe_text(space)} ({safe_text(reason)})"


def _formats(spec):
    from relight.files.metadata import channel_formats

    return channel_formats(spec)


def _layout(spec, levels) -> str:
    """'scanline, zip' / 'tiled 64x64, piz, 5 MIP levels (1024x1024 to 1x1)' / 'deep scanline, ...'."""
    kind = f"tiled {spec.tile_width}x{spec.tile_height}" if spec.tile_width else "scanline"
    text = f"{'deep ' if spec.deep else ''}{kind}, {safe_text(spec.getattribute('compression') or 'none')}"
    if len(levels) > 1:
        (w0, h0), (w1, h1) = levels[0], levels[-1]
        text += f", {len(levels)} MIP levels ({w0}x{h0} to {w1}x{h1})"
    return text
