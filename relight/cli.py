"""The ``relight`` command. Each subcommand imports what it needs when it runs, so ``--help`` is instant."""

from __future__ import annotations

import argparse
import os
import sys
import traceback


class UsageError(Exception):
    """Bad input from the user: printed as one line, exit code 2."""


class Failure(Exception):
    """The job could not be done (an unreadable file, a failed write): one line, exit code 1."""


def rgb_triple(text: str) -> tuple[float, float, float]:
    """argparse type for ``r,g,b``; the fronts in their own modules use it too."""
    try:
        values = tuple(float(v) for v in text.replace(" ", "").split(","))
    except ValueError:
        values = ()
    if len(values) != 3:
        raise argparse.ArgumentTypeError(f"expected three numbers r,g,b, got {text!r}")
    return values


def _load_coefficients(args):
    import relight

    try:
        k = relight.coefficients(args.space, cmfs=args.cmfs, white=args.white, config=args.config)
        if args.alpha is not None:
            k = k.with_transfer(args.alpha)
        if args.blend is not None:
            k = k.blend(args.blend)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    return k


def cmd_coefficients(args) -> int:
    k = _load_coefficients(args)
    if args.json:
        print(k.to_json(indent=2))
    elif args.compare:
        import relight

        try:
            other = relight.coefficients(args.compare, cmfs=args.cmfs, white=args.white, config=args.config)
        except ValueError as exc:
            raise UsageError(str(exc)) from None
        print(comparison_table(k, other))
    else:
        print(k)
    return 0


def comparison_table(a, b) -> str:
    """A markdown table of every k^c_{e,d} of ``a`` beside ``b``, with the largest difference."""
    import numpy as np

    rows = [f"| k^c_(e,d) | {a.name} | {b.name} | difference |", "|---|---:|---:|---:|"]
    for e in range(3):
        for c in range(3):
            for d in range(3):
                x, y = a.K[e, c, d], b.K[e, c, d]
                rows.append(f"| k^{'rgb'[c]}_({'rgb'[e]},{'rgb'[d]}) | {x:.6f} | {y:.6f} | {x - y:+.6f} |")
    diff = np.abs(a.K - b.K)
    e, c, d = np.unravel_index(diff.argmax(), diff.shape)
    rows.append("")
    rows.append(
        f"max |difference| = {diff.max():.6f} at k^{'rgb'[c]}_({'rgb'[e]},{'rgb'[d]}); mean = {diff.mean():.6f}"
    )
    return "\n".join(rows)


# --- relight apply / info / methods / illuminants ---------------------------------------------------


def input_space_of(image, args) -> tuple[str, str]:
    """The pixels' colour space: --input-space, else the file's metadata, else a documented default."""
    from .batch import input_space

    return input_space(image.parts[0].spec, image.format_name, getattr(args, "input_space", None))


def cmd_apply(args) -> int:
    """Relight one file, several files into a folder, or a frame sequence; see relight/batch.py."""
    from . import batch, frames
    from .io import ImageError

    if args.jobs < 0:
        raise UsageError(f"--jobs must be 0 (one per core) or more, got {args.jobs}")
    if args.overwrite and args.skip_existing:
        raise UsageError("--overwrite and --skip-existing exclude each other")
    settings = batch.Settings(
        source=args.source,
        target=args.target,
        space=args.space,
        method=args.method,
        input_space=args.input_space,
        coefficients=args.coefficients,
        alpha=args.alpha,
        blend=args.blend,
        config=args.config,
    )
    planner = batch.Planner(settings)
    manifest, done, ours = None, [], set()
    try:
        todo, is_batch = frames.tasks(args.inputs, args.output, args.frames)
        if is_batch and not args.no_manifest and any(t.frame is not None for t in todo):  # a frame sequence
            manifest = batch.Manifest.for_tasks(todo)
            todo, done, ours = batch.resume(todo, planner, manifest)
        todo, skipped = batch.check_outputs(
            todo, overwrite=args.overwrite, skip_existing=args.skip_existing, batch=is_batch, ours=ours
        )
    except (frames.SettingsError, FileExistsError) as exc:
        raise UsageError(str(exc)) from exc
    make_folders = is_batch or args.output.endswith(("/", os.sep))

    if not is_batch:  # one file: its error is the command's error
        if not todo:
            return 0  # --skip-existing and the output exists
        try:
            batch.relight_file(todo[0], planner, overwrite=args.overwrite, make_folders=make_folders)
        except (frames.SettingsError, FileExistsError) as exc:
            raise UsageError(str(exc)) from exc
        except (ImageError, OSError) as exc:  # unreadable input, failed write (disk full, permissions)
            raise Failure(batch.error_line(exc, todo[0])) from exc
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
            settings,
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
    except frames.SettingsError as exc:
        progress.clear()  # a progress line on the terminal; the error is one line of its own
        raise UsageError(str(exc)) from exc
    except batch.SchedulerError as exc:
        progress.clear()
        raise Failure(str(exc)) from exc
    except batch.Interrupted as exc:
        import signal

        progress.finish(exc.summary.line() if exc.summary else None)
        print(f"relight: interrupted ({signal.Signals(exc.signum).name})", file=sys.stderr)
        return 128 + exc.signum
    progress.finish(summary.line())
    return 1 if summary.failed else 0


def cmd_info(args) -> int:
    from .io import ImageError, colour_channel_groups, read_image

    try:
        image = read_image(args.input, require_colour=False)
    except ImageError as exc:
        raise Failure(str(exc)) from None
    space, reason = input_space_of(image, args)
    print(f"{image.path}: {image.format_name}, {len(image.parts)} part(s)")
    print(f"colour space: {space} ({reason})")
    for i, part in enumerate(image.parts):
        h, w = part.pixels.shape[:2]
        groups = [prefix or "RGB" for prefix, _ in colour_channel_groups(part.spec)]
        print(f"part {i}: {w}x{h}, channels {', '.join(part.channel_names)} ({', '.join(sorted(set(part.formats)))})")
        print(f"  relit: {', '.join(groups) or 'nothing (no R, G, B channels)'}")
    return 0


def cmd_methods(args) -> int:
    from .methods import methods

    for m in methods():
        print(f"{m.name:<20} needs {m.needs:<5} {m.summary}")
    return 0


def cmd_illuminants(args) -> int:
    from .illuminants import names

    print("\n".join(names()))
    print("also: r,g,b in the working space, a CCT such as 3200K, an SPD CSV file, or an image map", file=sys.stderr)
    return 0


DEBUG_HELP = "show the traceback of an error"


class Parser(argparse.ArgumentParser):
    """argparse with one-line usage errors (exit code 2)."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see `{self.prog} --help`)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="relight",
        description="Colour reflection and relighting with bilinear colour operators.",
        epilog="exit status: 0 ok, 1 failure (a file could not be read or written), 2 usage error",
    )
    parser.add_argument("--debug", action="store_true", help=DEBUG_HELP)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)

    p = sub.add_parser("coefficients", help="print the 27 bilinear coefficients of a working space")
    p.add_argument(
        "--space",
        default="lin_rec709",
        help="working space of the OCIO config, or a preset (iso_rgb_rr5227, classical); default lin_rec709",
    )
    p.add_argument("--cmfs", default="1931", help="CIE observer: 1931 (2°, default), 1964 (10°), 2015 (2°)")
    p.add_argument(
        "--white",
        default="D65",
        help="white whose SPD weights the inner products: D65 "
        "(default; the white of the config's spaces) or E (the paper's unweighted form)",
    )
    p.add_argument("--config", help="an OCIO config file (default: OCIO's built-in studio config)")
    control = p.add_mutually_exclusive_group()
    control.add_argument("--alpha", type=rgb_triple, help="energy transferred to r,g,b (section 6), e.g. 0,0,1")
    control.add_argument("--blend", type=float, help="0 = classical product, 1 = these coefficients")
    out = p.add_mutually_exclusive_group()
    out.add_argument("--json", action="store_true", help="print the coefficients as JSON")
    out.add_argument("--compare", metavar="OTHER", help="entry-by-entry table against another space or preset")
    p.set_defaults(run=cmd_coefficients)

    p = sub.add_parser(
        "apply",
        help="relight image files from one illuminant to another",
        description="Relight one file, several files into a folder, or a frame sequence (shot.####.exr).",
        epilog="exit status: 0 ok, 1 a file failed, 2 a usage error. Patterns: shot.####.exr or shot.%%04d.exr "
        "(the frame number, zero-padded to the number of #); without --frames a pattern means the frames on disk.",
    )
    p.add_argument("inputs", nargs="+", metavar="input", help="image file (EXR, HDR, TIFF, PNG, JPEG) or frame pattern")
    p.add_argument(
        "-o",
        "--output",
        required=True,
        help="output file; with several inputs a folder (ending in /) or an output frame pattern",
    )
    p.add_argument("--frames", help="frames of an input pattern: 1001-1100, 1001-1100x2, 1,5,7-9")
    p.add_argument("--from", dest="source", required=True, help="old illuminant: r,g,b, a name, 3200K, SPD CSV, map")
    p.add_argument("--to", dest="target", required=True, help="new illuminant, same forms as --from")
    p.add_argument("--space", default="lin_rec709", help="working space (default lin_rec709)")
    p.add_argument("--input-space", help="the file's colour space (default: from its metadata)")
    p.add_argument("--method", default="bilinear", help="see `relight methods` (default bilinear)")
    p.add_argument("--coefficients", help="bilinear coefficients preset, e.g. iso_rgb_rr5227 (default: computed)")
    p.add_argument("--config", help="an OCIO config file (default: OCIO's built-in studio config)")
    control = p.add_mutually_exclusive_group()
    control.add_argument("--alpha", type=rgb_triple, help="bilinear: energy transferred to r,g,b (section 6)")
    control.add_argument("--blend", type=float, help="bilinear: 0 = classical, 1 = native coefficients")
    p.add_argument("--overwrite", action="store_true", help="replace existing output files")
    p.add_argument("--skip-existing", action="store_true", help="leave frames whose output exists (counted skipped)")
    p.add_argument("-j", "--jobs", type=int, default=1, help="frames relit in parallel processes (0: one per core)")
    p.add_argument("--fail-fast", action="store_true", help="stop a batch at the first failed frame")
    p.add_argument(
        "--scheduler",
        metavar="dask|ADDRESS",
        help="run the frames on Dask: 'dask' starts a local cluster of --jobs workers, tcp://HOST:8786 uses a "
        "running scheduler (needs relight[dask])",
    )
    p.add_argument(
        "--no-manifest",
        action="store_true",
        help="keep no .relight-manifest.jsonl in a batch's output folder (by default a rerun skips the "
        "frames it has done with the same parameters and unchanged input)",
    )
    p.add_argument("-q", "--quiet", action="store_true", help="no progress, only errors and the summary")
    p.add_argument("-v", "--verbose", action="store_true", help="say what was detected and planned")
    p.set_defaults(run=cmd_apply)

    p = sub.add_parser("info", help="show an image's parts, channels and detected colour space")
    p.add_argument("input")
    p.add_argument("--input-space", help=argparse.SUPPRESS)
    p.set_defaults(run=cmd_info)

    sub.add_parser("methods", help="list the relight methods and what each needs").set_defaults(run=cmd_methods)
    sub.add_parser("illuminants", help="list the illuminant names").set_defaults(run=cmd_illuminants)

    # Fronts with their own modules register themselves; argparse only, their work loads when run.
    from . import example, ocio_commands
    from .bench import commands as bench_commands
    from .render import commands as render_commands
    from .server import commands as server_commands

    for front in (example, ocio_commands, render_commands, bench_commands, server_commands):
        front.add_parsers(sub)

    for command in sub.choices.values():  # --debug before or after the subcommand
        command.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help=DEBUG_HELP)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    debug = getattr(args, "debug", False)
    try:
        return args.run(args)
    except (UsageError, Failure) as exc:
        if debug:
            traceback.print_exc()
        print(f"relight: error: {exc}", file=sys.stderr)
        return 2 if isinstance(exc, UsageError) else 1
    except KeyboardInterrupt:
        if debug:
            traceback.print_exc()
        print("relight: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0
    except Exception as exc:  # a bug, or a failure nobody turned into a message: still one line
        if debug:
            traceback.print_exc()
        detail = " ".join(str(exc).split())
        print(f"relight: error: {type(exc).__name__}: {detail} (--debug shows the traceback)", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
