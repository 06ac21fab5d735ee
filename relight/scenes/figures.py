"""The paper's validation figures as plain functions: :func:`render` (direct lighting of a scene with
shadows, fig. 4) and :func:`radiosity` (progressive radiosity, fig. 5).

Each writes an EXR of the chosen method and, with ``sheet``, the comparison PNG (classical | bilinear |
spectral | ΔE00 maps), and returns the ΔE00 statistics (over lit pixels or patches, and per surface) of each
image against the full 76-sample spectral reference. ``method="adaptive"`` adds the representation that
:mod:`relight.scenes.chooser` picks for the scene within ``tolerance``; every colour is in the working
space ``space`` (inputs, coefficients and the ΔE00 conversion alike). Phase lines and progress bars go to
stderr unless ``quiet``. Nothing heavy is imported here: moderngl, colour and OpenImageIO load when a
function runs.
"""

from __future__ import annotations

import os
import time

from relight.errors import OutputExists, RelightError, UnknownName, UsageError

METHODS = ("classical", "bilinear", "spectral", "adaptive")
LIGHTS = ("white", "cyan", "cornell")
SCENES = ("cornell", "lounge")


def coefficients(space: str = "lin_rec709", alpha=None):
    """The bilinear coefficients of a working space or preset, with the section 6 transfer ``alpha``."""
    import relight

    try:
        K = relight.coefficients(space)
    except RelightError:
        raise
    except ValueError as exc:  # an unknown space or preset
        raise UnknownName(exc) from None
    try:
        return K.with_transfer(alpha) if alpha is not None else K
    except ValueError as exc:
        raise UsageError(exc) from None


def check_output(path, ext: str, overwrite: bool = False) -> None:
    """Refuse a bad output before the (long) render, not after it."""
    path = os.fspath(path)
    if os.path.exists(path) and not overwrite:
        raise OutputExists(f"{path}: already exists; pass --overwrite to replace it")
    if not path.lower().endswith(ext):
        raise UsageError(f"output must be a {ext} file, got {path!r}")
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise UsageError(f"output folder does not exist: {folder}")


def _check(scene: str, method: str, light, output, sheet, overwrite: bool, tolerance: float, bands: int) -> None:
    for what, value, known in (("scene", scene, SCENES), ("method", method, METHODS), ("light", light, LIGHTS)):
        if value is not None and value not in known:
            raise UsageError(f"{what} must be one of {', '.join(known)}, got {value!r}")
    if not (tolerance >= 0 and tolerance < float("inf")):
        raise UsageError(f"tolerance must be a finite number of dE00 >= 0, got {tolerance!r}")
    if not 1 <= bands <= 76:
        raise UsageError(f"band count must be in 1..76, got {bands}")
    check_output(output, ".exr", overwrite)
    if sheet:
        check_output(sheet, ".png", overwrite)


def _log_and_bar(quiet: bool):
    """Phase lines on stderr and a progress bar factory ``bar(total, label)``, both silent when ``quiet``."""
    from relight.batch.progress import Bar
    from relight.scenes.render import sheet

    log = (lambda message: None) if quiet else sheet.progress
    return log, lambda total, label, unit="": Bar(total, label, quiet=quiet, unit=unit)


def colour_space(space: str) -> str:
    """The working space the scene's colours are in: ``space``, or lin_rec709 for a coefficient preset
    (the paper's table and ``classical`` are not spaces of the config)."""
    from relight.maths.coefficients import is_preset

    return "lin_rec709" if is_preset(space) else space


def _models(sp, K, method: str, bands: int, choose):
    """{image name: Representation}: classical, bilinear, ``spectral`` (``bands`` bands; with fewer than
    76, the 76-sample ``reference`` too) and, for ``adaptive``, the chooser's pick."""
    from relight.scenes.render import representations as reps

    models = {"classical": reps.classical(sp), "bilinear": reps.bilinear(sp, K), "spectral": reps.full(sp)}
    choice = None
    if method == "adaptive":
        choice = choose()
        models["adaptive"] = choice.rep
    if bands != len(reps.spectra.GRID):  # the spectral image in fewer bands; the reference stays whole
        models["spectral"] = reps.bands(sp, bands)
        models["reference"] = reps.full(sp)
    return models, choice


def _label(name: str, rep) -> str:
    """How a solution is named in progress lines: "spectral reference (76 samples)", "spectral (4 bands)"."""
    from relight.scenes.render.representations import FULL

    if rep.name == FULL:
        return "spectral reference (76 samples)"
    if rep.family == "bands":
        return f"{name} ({rep.k} bands)"
    return name if rep.name == name else f"{name} ({rep.name})"


def _reference(models) -> str:
    return "reference" if "reference" in models else "spectral"


def _explain(log, choice, measured: dict, cost: str) -> None:
    for line in choice.describe():
        log(line)
    log(f"  measured against the full solution: dE00 max {measured['max']:.2f}, mean {measured['mean']:.2f}; {cost}")


def render(
    output,
    *,
    scene: str = "cornell",
    light: str = "white",
    method: str = "bilinear",
    space: str = "lin_rec709",
    alpha=None,
    bands: int = 76,
    tolerance: float = 1.0,
    sheet=None,
    width: int = 400,
    height: int = 400,
    light_samples: int = 4,
    overwrite: bool = False,
    quiet: bool = False,
    verbose: bool = False,
) -> dict:
    """Direct lighting of ``scene`` under ``light``: classical, bilinear and the 76-sample spectral
    reference, plus ``bands`` bands (``method="spectral"``) or the chooser's model within ``tolerance``
    ΔE00 (``method="adaptive"``); writes ``method``'s image to ``output`` (EXR) and, with ``sheet``, the
    comparison PNG. Returns ``{image: {mean, p95, max, surfaces, model}}`` against the reference, over the
    lit pixels (``surfaces``: {surface: {mean, max}}; ``model``: the representation's name). Everything is
    in the working space ``space``."""
    from relight.scenes import chooser
    from relight.scenes.render import direct
    from relight.scenes.render import representations as reps
    from relight.scenes.render import sheet as sheets
    from relight.scenes.render.scene import scene as load_scene

    _check(scene, method, light, output, sheet, overwrite, tolerance, bands)
    K = coefficients(space, alpha)
    sc = load_scene(scene)
    frames, seconds = {}, {}
    try:
        sp = reps.scene_spectra(sc, light, colour_space(space))
        renderer = direct.DirectRenderer(sc, (width, height), light_samples)

        def choose():  # from the classical image's G-buffer (G is the same for every representation)
            frames["classical"] = renderer.render(reps.classical(sp))
            return chooser.choose_direct(sc, sp, tolerance, K, frame=frames["classical"])

        models, choice = _models(sp, K, method, bands, choose)
    except RelightError:
        raise
    except ValueError as exc:  # bands, sizes, samples out of range
        raise UsageError(exc) from None
    log, bar = _log_and_bar(quiet)
    log(f"rendering {scene} under {light} light at {width}x{height} in {sp.cm.space}")
    progress = bar(len(models), "render", "images")
    t0 = time.perf_counter()
    try:
        for name, rep in models.items():
            if name in frames:  # rendered for the chooser
                progress.advance()
                continue
            if name == "adaptive":  # composed from the chooser's G-buffer: no second draw
                t = time.perf_counter()
                frames[name] = {
                    **frames["classical"],
                    "rgb": direct.compose(frames["classical"], rep, renderer.light_quad.emission),
                }
                seconds[name] = time.perf_counter() - t
                progress.advance()
                continue
            t = time.perf_counter()
            frames[name] = renderer.render(rep)
            seconds[name] = time.perf_counter() - t
            progress.advance()
    finally:
        progress.finish()
    log(f"rendered {', '.join(models)} in {time.perf_counter() - t0:.1f} s")
    images = {m: f["rgb"] for m, f in frames.items()}
    ref = _reference(models)
    mask = direct.lit(frames[ref])
    maps, stats = sheets.compare(images, ref, mask, sp.cm)
    for name in stats:
        stats[name]["surfaces"] = sheets.per_surface(maps[name], frames[ref]["surface"], mask, sc.surfaces)
        stats[name]["model"] = models[name].name
    if verbose and choice is not None:
        full = models[ref]
        cost = (
            f"render {1000 * seconds['adaptive']:.0f} ms against {1000 * seconds[ref]:.0f} ms for the full model "
            f"(GPU memory per material: {choice.rep.k if choice.rep.diagonal else choice.rep.k**2} floats against "
            f"{full.k})"
        )
        _explain(sheets.progress, choice, stats["adaptive"], cost)
    sheets.write_exr(
        output,
        images[method],
        {"scene": scene, "light": light, "method": method, "model": models[method].name, "coefficients": K.name},
        overwrite=overwrite,
    )
    if sheet:
        white = sheets.reference_white(images[ref], mask, sp.cm)
        sheets.write_sheet(sheet, images, maps, 1.0 / white, overwrite=overwrite)
    return stats


def radiosity(
    output,
    *,
    scene: str = "lounge",
    light: str | None = None,
    method: str = "bilinear",
    space: str = "lin_rec709",
    alpha=None,
    bands: int = 76,
    tolerance: float = 1.0,
    sheet=None,
    width: int = 400,
    height: int = 400,
    mesh: float | None = None,
    tol: float = 1.0,
    threshold: float = 1e-4,
    form_factors: str = "hemicube",
    overwrite: bool = False,
    quiet: bool = False,
    verbose: bool = False,
) -> dict:
    """Progressive radiosity of ``scene``: classical, bilinear, the 76-sample spectral reference and, as for
    :func:`render`, ``bands`` bands or the chooser's model (``method="adaptive"``, within ``tolerance``);
    writes ``method``'s image seen from the camera to ``output`` (EXR) and, with ``sheet``, the comparison
    PNG. Returns ``{solution: {mean, p95, max, surfaces, model}}`` per patch against the reference."""
    from relight.scenes import chooser
    from relight.scenes.radiosity import study
    from relight.scenes.render import sheet as sheets

    _check(scene, method, light, output, sheet, overwrite, tolerance, bands)
    if form_factors not in ("hemicube", "analytic"):
        raise UsageError(f"form_factors must be hemicube or analytic, got {form_factors!r}")
    K = coefficients(space, alpha)
    log, bar = _log_and_bar(quiet)
    try:
        setup = study.Setup(
            scene, size=mesh, tol=tol, light=light, threshold=threshold, method=form_factors,
            space=colour_space(space), log=log, bar=bar,
        )  # fmt: skip
        sp = setup.spectra
        fine = (setup.patches, setup.F)  # the coarse benches aggregate these form factors: none computed again
        models, choice = _models(
            sp, K, method, bands, lambda: chooser.choose_radiosity(setup.scene, sp, tolerance, K, fine=fine)
        )
    except RelightError:
        raise
    except ValueError as exc:
        raise UsageError(exc) from None
    ref = _reference(models)
    solutions, runs = {}, {}
    for name, rep in models.items():
        b, t = bar(None, f"solving {_label(name, rep)}"), time.perf_counter()
        try:
            B, sol = setup.solve(rep, progress=b.set)
        finally:
            b.finish()
        runs[name] = (time.perf_counter() - t, sol)
        log(f"solved {_label(name, rep)}: {sol.shots} shots in {runs[name][0]:.1f} s")
        solutions[name] = B
    stats = {}
    for name, B in solutions.items():
        if name != ref:
            de = setup.delta_e(B, solutions[ref])
            stats[name] = setup.stats(de) | {"surfaces": setup.per_surface(de), "model": models[name].name}
    balance = setup.balance(models[ref], runs[ref][1])
    log(
        f"energy balance ({ref}, luminance): {balance.absorbed / balance.emitted:.2%} absorbed, "
        f"{balance.unshot / balance.emitted:.3%} unshot, {balance.lost / balance.emitted:.2%} lost by the form factors"
    )
    if verbose and choice is not None:
        P, rep, full = len(setup.patches), choice.rep, models[ref]
        (t_rep, sol_rep), (t_full, sol_full) = runs["adaptive"], runs[ref]
        cost = (
            f"solve {t_rep:.2f} s ({sol_rep.shots} shots) against {t_full:.2f} s ({sol_full.shots}) for the full "
            "model; "
            f"memory {2 * P * rep.k * 8 / 1024:.0f} KiB of radiosity against {2 * P * full.k * 8 / 1024:.0f} KiB; "
            "1 solve of the scene"
        )
        _explain(sheets.progress, choice, stats["adaptive"], cost)
    images = {m: patch_image(setup, B, (width, height)) for m, B in solutions.items()}
    sheets.write_exr(
        output,
        images[method],
        {"scene": scene, "method": method, "model": models[method].name, "coefficients": K.name},
        overwrite=overwrite,
    )
    if sheet:
        mask = images[ref].sum(axis=-1) > 0
        maps, _ = sheets.compare(images, ref, mask, setup.cm)
        white = sheets.reference_white(images[ref], mask, setup.cm)
        sheets.write_sheet(sheet, images, maps, 1.0 / white, overwrite=overwrite)
    return stats


def patch_image(setup, B, size):
    """A radiosity solution seen from the scene's camera, one flat colour per patch."""
    import numpy as np

    from relight.scenes.render.camera import gl_matrix
    from relight.scenes.render.context import context, program
    from relight.scenes.render.direct import camera_matrix, triangles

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
