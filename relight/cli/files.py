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
    ).checked()


def cmd_apply(args) -> int:
    """Relight one file, several files into a folder, or a frame sequence; see relight/batch.py.

    Every error is a :class:`relight.errors.RelightError` that :func:`relight.cli.main` reports: a bad
    option, pattern or name and an existing output are usage errors (exit 2, before any file is written),
    a file that fails is exit 1 (one file: its error; a batch: one line per frame, then the summary).
    """
    from .. import batch, frames

    if args.jobs < 0:
        raise UsageError(f"--jobs must be 0 (one per core) or more, got {args.jobs}")
    if args.overwrite and args.skip_existing:
        raise UsageError("--overwrite and --skip-existing exclude each other")
    request = request_of(args)
    planner = batch.Planner(request)
    manifest, done, ours = None, [], set()
    todo, is_batch = frames.tasks(args.inputs, args.output, args.frames)
    if is_batch and not args.no_manifest and any(t.frame is not None for t in todo):  # a frame sequence
        manifest = batch.Manifest.for_tasks(todo)
        todo, done, ours = batch.resume(todo, planner, manifest)
    todo, skipped = batch.check_outputs(
        todo, overwrite=args.overwrite, skip_existing=args.skip_existing, batch=is_batch, ours=ours
    )
    make_folders = is_batch or args.output.endswith(("/", os.sep))

    if not is_batch:  # one file: its error is the command's error
        if not todo:
            return 0  # --skip-existing and the output exists
        try:
            batch.relight_file(todo[0], planner, overwrite=args.overwrite, make_folders=make_folders)
        except RelightError:
            raise
        except OSError as exc:  # creating the output's folder (the file itself is relight.io's WriteError)
            raise WriteError(batch.error_line(exc, todo[0])) from exc
        for _, recipe in planner.created:
            if args.verbose:
                print(recipe.description, file=sys.stderr)
            for note in recipe.warnings:
                print(f"relight: warning: {note}", file=sys.stderr)
        return 0

    if manifest is not None:
        batch.remove_stale_temporaries(todo)  # left by a run killed mid-write
    jobs = args.jobs or batch.cores()
    progress = batch.BatchProgress(len(todo) + len(skipped) + len(done), quiet=args.quiet)
    try:
        summary = batch.run(
            todo,
            request,
            jobs=jobs,
            scheduler=args.scheduler,
            overwrite=args.overwrite,
            fail_fast=args.fail_fast,
            make_folders=make_folders,
            skipped=skipped,
            done=done,
            manifest=manifest,
            replace=ours,
            planner=planner,
            progress=progress,
            debug=args.debug,
            verbose=args.verbose,
        )
    except batch.Interrupted as exc:
        import signal

        progress.finish(exc.summary.line() if exc.summary else None)
        print(f"relight: interrupted ({signal.Signals(exc.signum).name})", file=sys.stderr)
        return 128 + exc.signum
    except Exception:  # a usage error found by the batch, a scheduler that cannot be reached (ServiceFault)
        progress.clear()  # a progress line on the terminal; the error is one line of its own
        raise
    progress.finish(summary.line())
    return 1 if summary.failed else 0


def cmd_info(args) -> int:
    from .. import batch
    from ..io import colour_channel_groups, read_image

    image = read_image(args.input, require_colour=False)  # an InputError names the file
    space, reason = batch.input_space(image.parts[0].spec, image.format_name, args.input_space)
    print(f"{safe_text(image.path)}: {image.format_name}, {len(image.parts)} part(s)")
    print(f"colour space: {safe_text(space)} ({safe_text(reason)})")
    for i, part in enumerate(image.parts):
        h, w = part.pixels.shape[:2]
        groups = [safe_text(prefix) or "RGB" for prefix, _ in colour_channel_groups(part.spec)]
        channels = ", ".join(safe_text(name) for name in part.channel_names)
        print(f"part {i}: {w}x{h}, channels {channels} ({', '.join(sorted(set(part.formats)))})")
        print(f"  relit: {', '.join(groups) or 'nothing (no R, G, B channels)'}")
    return 0
