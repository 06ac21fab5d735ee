"""The ``relight render`` and ``relight radiosity`` subcommands; ``add_parsers(subparsers)`` registers them.

Each writes an EXR of the chosen method and, with ``--sheet``, the comparison PNG (classical |
bilinear | spectral | ΔE00 maps), and prints the ΔE00 statistics against the spectral reference.
"""

from __future__ import annotations

import argparse
import time

from ..cli import UsageError, rgb_triple


def _coefficients(args):
    import relight

    try:
        K = relight.coefficients(args.space)
        return K.with_transfer(args.alpha) if args.alpha is not None else K
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def _check_output(path: str, ext: str, overwrite: bool):
    """Refuse a bad output before the (long) render, not after it."""
    import os

    if os.path.exists(path) and not overwrite:
        raise UsageError(f"{path}: already exists; pass --overwrite to replace it")
    if not path.lower().endswith(ext):
        raise UsageError(f"output must be a {ext} file, got {path!r}")
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise UsageError(f"output folder does not exist: {folder}")


def _log(args):
    """Phase lines on stderr, none with --quiet."""
    from . import sheet

    return (lambda message: None) if args.quiet else sheet.progress


def _bar(args):
    """A progress bar factory ``bar(total, label)`` (None: a fraction) on stderr, silent with --quiet."""
    from ..progress import Bar

    return lambda total, label, unit="": Bar(total, label, quiet=args.quiet, unit=unit)


def _print_stats(stats: dict):
    for name, s in stats.items():
        print(f"{name:>10s} vs spectral: dE00 mean {s['mean']:.3f}  p95 {s['p95']:.3f}  max {s['max']:.3f}")


def cmd_render(args) -> int:
    from . import direct, sheet, spectra
    from .scene import scene

    _check_output(args.output, ".exr", args.overwrite)
    if args.sheet:
        _check_output(args.sheet, ".png", args.overwrite)
    K = _coefficients(args)
    sc = scene(args.scene)
    log = _log(args)
    log(f"rendering {args.scene} under {args.light} light at {args.width}x{args.height}")
    bar = _bar(args)(len(direct.METHODS), "render", "methods")
    t = time.perf_counter()
    try:
        out = direct.render(
            sc,
            args.light,
            K=K,
            size=(args.width, args.height),
            n_bands=args.bands,
            light_samples=args.light_samples,
            progress=bar.advance,
        )
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    finally:
        bar.finish()
    log(f"rendered {', '.join(direct.METHODS)} ({args.bands} bands) in {time.perf_counter() - t:.1f} s")
    images = {m: out[m]["rgb"] for m in direct.METHODS}
    ref = out["spectral"]
    mask = (ref["material"] >= 0) & (ref["emission"] == 0)
    cm = spectra.colorimetry(args.space if args.space != "iso_rgb_rr5227" else "lin_rec709")
    maps, stats = sheet.compare(images, "spectral", mask, cm)
    sheet.write_exr(
        args.output,
        images[args.method],
        {"scene": args.scene, "light": args.light, "method": args.method, "coefficients": K.name},
        overwrite=args.overwrite,
    )
    if args.sheet:
        sheet.write_sheet(
            args.sheet,
            images,
            maps,
            1.0 / sheet.reference_white(images["spectral"], mask, cm),
            overwrite=args.overwrite,
        )
    _print_stats(stats)
    log(f"wrote {args.output}")
    return 0


def cmd_radiosity(args) -> int:
    from ..radiosity import study
    from . import sheet

    _check_output(args.output, ".exr", args.overwrite)
    if args.sheet:
        _check_output(args.sheet, ".png", args.overwrite)
    K = _coefficients(args)
    log, bar = _log(args), _bar(args)
    setup = study.Setup(
        args.scene,
        size=args.mesh,
        tol=args.tol,
        light=args.light,
        threshold=args.threshold,
        method=args.form_factors,
        log=log,
        bar=bar,
    )

    def solved(name, run):
        b, t = bar(None, f"solving {name}"), time.perf_counter()
        try:
            B, sol = run(b.set)
        finally:
            b.finish()
        log(f"solved {name}: {sol.shots} shots in {time.perf_counter() - t:.1f} s")
        return B

    ref = solved(f"spectral reference ({args.bands} bands)", lambda p: setup.spectral(args.bands, progress=p))
    solutions = {m: solved(m, lambda p, m=m: setup.rgb(m, K, progress=p)) for m in ("classical", "bilinear")}
    stats = {m: setup.stats(setup.delta_e(B, ref)) for m, B in solutions.items()}
    solutions["spectral"] = ref
    images = {m: patch_image(setup, B, (args.width, args.height)) for m, B in solutions.items()}
    sheet.write_exr(
        args.output,
        images[args.method],
        {"scene": args.scene, "method": args.method, "coefficients": K.name},
        overwrite=args.overwrite,
    )
    if args.sheet:
        mask = images["spectral"].sum(axis=-1) > 0
        maps, _ = sheet.compare(images, "spectral", mask, setup.cm)
        sheet.write_sheet(
            args.sheet,
            images,
            maps,
            1.0 / sheet.reference_white(images["spectral"], mask, setup.cm),
            overwrite=args.overwrite,
        )
    _print_stats(stats)
    log(f"wrote {args.output}")
    return 0


def patch_image(setup, B, size):
    """A radiosity solution seen from the scene's camera, one flat colour per patch."""
    import numpy as np

    from .camera import gl_matrix
    from .context import context, program
    from .direct import camera_matrix, triangles

    ctx = context()
    quads = [q for q in setup.patches.quads if q.visible]
    keep = np.array([q.visible for q in setup.patches.quads])
    prog = program("flat")
    vbo = ctx.buffer(triangles(quads, B[keep]).tobytes())
    vao = ctx.vertex_array(prog, [(vbo, "3f 3f", "in_pos", "in_colour")])
    w, h = size
    tex = ctx.texture((w, h), 4, dtype="f4")
    fbo = ctx.framebuffer([tex], ctx.depth_renderbuffer((w, h)))
    fbo.use()
    fbo.clear(0.0, 0.0, 0.0, 0.0)
    ctx.enable(ctx.DEPTH_TEST)
    prog["mvp"].write(gl_matrix(camera_matrix(setup.scene, w / h)))
    vao.render()
    img = np.frombuffer(tex.read(), "f4").reshape(h, w, 4)[::-1, :, :3].copy()
    for obj in (vao, vbo, fbo, tex):
        obj.release()
    return img


def _common(p, default_scene):
    p.add_argument("scene", nargs="?", default=default_scene, choices=("cornell", "lounge"))
    p.add_argument("-o", "--output", required=True, help="EXR to write (the chosen method's image)")
    p.add_argument("--overwrite", action="store_true", help="replace existing output files")
    p.add_argument("--method", default="bilinear", choices=("classical", "bilinear", "spectral"))
    p.add_argument("--space", default="lin_rec709", help="working space or preset of the coefficients")
    p.add_argument("--alpha", type=rgb_triple, help="transfer to r,g,b (section 6), e.g. 0,0,1 for fig. 6")
    p.add_argument("--bands", type=int, default=76, help="spectral bands of the reference (1..76, default 76)")
    p.add_argument("--sheet", help="also write the classical | bilinear | spectral | dE00 sheet to this PNG")
    p.add_argument("--width", type=int, default=400)
    p.add_argument("--height", type=int, default=400)
    p.add_argument("-q", "--quiet", action="store_true", help="no progress, only the statistics and errors")


def add_parsers(subparsers) -> None:
    """Register ``render`` and ``radiosity`` on an ``argparse`` subparsers object."""
    p = subparsers.add_parser("render", help="direct lighting of the Cornell box with shadows (paper fig. 4)")
    _common(p, "cornell")
    p.add_argument("--light", default="white", choices=("white", "cyan", "cornell"))
    p.add_argument("--light-samples", type=int, default=4, help="area-light samples per side (default 4)")
    p.set_defaults(run=cmd_render)

    p = subparsers.add_parser("radiosity", help="progressive radiosity, classical vs bilinear vs spectral (fig. 5)")
    _common(p, "lounge")
    p.add_argument("--light", default=None, choices=("white", "cyan", "cornell"))
    p.add_argument("--mesh", type=float, help="initial patch size in scene units (cornell mm, lounge m)")
    p.add_argument("--tol", type=float, default=1.0, help="subdivision tolerance on direct irradiance (default 1)")
    p.add_argument("--threshold", type=float, default=1e-4, help="stop when unshot power < this x emitted")
    p.add_argument("--form-factors", default="hemicube", choices=("hemicube", "analytic"))
    p.set_defaults(run=cmd_radiosity)


def parser() -> argparse.ArgumentParser:
    """A stand-alone parser with just these two subcommands (for tests, until cli.py wires them in)."""
    p = argparse.ArgumentParser(prog="relight")
    add_parsers(p.add_subparsers(dest="command", required=True))
    return p
