"""The paper's validation figures as plain functions: :func:`render` (direct lighting of a scene with
shadows, fig. 4) and :func:`radiosity` (progressive radiosity, fig. 5).

Each writes an EXR of the chosen method and, with ``sheet``, the comparison PNG (classical | bilinear |
spectral | ΔE00 maps), and returns the ΔE00 statistics of classical and bilinear against the spectral
reference. Phase lines and progress bars go to stderr unless ``quiet``. Nothing heavy is imported here:
moderngl, colour and OpenImageIO load when a function runs.
"""

from __future__ import annotations

import os
import time

from ..errors import OutputExists, RelightError, UnknownName, UsageError

METHODS = ("classical", "bilinear", "spectral")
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


def _check(scene: str, method: str, light, output, sheet, overwrite: bool) -> None:
    for what, value, known in (("scene", scene, SCENES), ("method", method, METHODS), ("light", light, LIGHTS)):
        if value is not None and value not in known:
            raise UsageError(f"{what} must be one of {', '.join(known)}, got {value!r}")
    check_output(output, ".exr", overwrite)
    if sheet:
        check_output(sheet, ".png", overwrite)


def _log_and_bar(quiet: bool):
    """Phase lines on stderr and a progress bar factory ``bar(total, label)``, both silent when ``quiet``."""
    from ..progress import Bar
    from . import sheet

    log = (lambda message: None) if quiet else sheet.progress
    return log, lambda total, label, unit="": Bar(total, label, quiet=quiet, unit=unit)


def render(
    output,
    *,
    scene: str = "cornell",
    light: str = "white",
    method: str = "bilinear",
    space: str = "lin_rec709",
    alpha=None,
    bands: int = 76,
    sheet=None,
    width: int = 400,
    height: int = 400,
    light_samples: int = 4,
    overwrite: bool = False,
    quiet: bool = False,
) -> dict:
    """Direct lighting of ``scene`` under ``light`` by every method; writes ``method``'s image to
    ``output`` (EXR) and, with ``sheet``, the comparison PNG. Returns ``{method: {mean, p95, max}}``."""
    from . import direct, spectra
    from . import sheet as sheets
    from .scene import scene as load_scene

    _check(scene, method, light, output, sheet, overwrite)
    K = coefficients(space, alpha)
    sc = load_scene(scene)
    log, bar = _log_and_bar(quiet)
    log(f"rendering {scene} under {light} light at {width}x{height}")
    progress = bar(len(direct.METHODS), "render", "methods")
    t = time.perf_counter()
    try:
        out = direct.render(
            sc,
            light,
            K=K,
            size=(width, height),
            n_bands=bands,
            light_samples=light_samples,
            progress=progress.advance,
        )
    except RelightError:
        raise
    except ValueError as exc:  # bands, sizes, samples out of range
        raise UsageError(exc) from None
    finally:
        progress.finish()
    log(f"rendered {', '.join(direct.METHODS)} ({bands} bands) in {time.perf_counter() - t:.1f} s")
    images = {m: out[m]["rgb"] for m in direct.METHODS}
    ref = out["spectral"]
    mask = (ref["material"] >= 0) & (ref["emission"] == 0)
    cm = spectra.colorimetry(space if space != "iso_rgb_rr5227" else "lin_rec709")
    maps, stats = sheets.compare(images, "spectral", mask, cm)
    sheets.write_exr(
        output,
        images[method],
        {"scene": scene, "light": light, "method": method, "coefficients": K.name},
        overwrite=overwrite,
    )
    if sheet:
        white = sheets.reference_white(images["spectral"], mask, cm)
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
    sheet=None,
    width: int = 400,
    height: int = 400,
    mesh: float | None = None,
    tol: float = 1.0,
    threshold: float = 1e-4,
    form_factors: str = "hemicube",
    overwrite: bool = False,
    quiet: bool = False,
) -> dict:
    """Progressive radiosity of ``scene``: the spectral reference (``bands`` bands), classical and
    bilinear; writes ``method``'s image seen from the camera to ``output`` (EXR) and, with ``sheet``, the
    comparison PNG. Returns ``{method: {mean, p95, max}}`` for classical and bilinear."""
    from ..radiosity import study
    from . import sheet as sheets

    _check(scene, method, light, output, sheet, overwrite)
    if form_factors not in ("hemicube", "analytic"):
        raise UsageError(f"form_factors must be hemicube or analytic, got {form_factors!r}")
    K = coefficients(space, alpha)
    log, bar = _log_and_bar(quiet)
    setup = study.Setup(
        scene, size=mesh, tol=tol, light=light, threshold=threshold, method=form_factors, log=log, bar=bar
    )

    def solved(name, run):
        b, t = bar(None, f"solving {name}"), time.perf_counter()
        try:
            B, sol = run(b.set)
        finally:
            b.finish()
        log(f"solved {name}: {sol.shots} shots in {time.perf_counter() - t:.1f} s")
        return B

    ref = solved(f"spectral reference ({bands} bands)", lambda p: setup.spectral(bands, progress=p))
    solutions = {m: solved(m, lambda p, m=m: setup.rgb(m, K, progress=p)) for m in ("classical", "bilinear")}
    stats = {m: setup.stats(setup.delta_e(B, ref)) for m, B in solutions.items()}
    solutions["spectral"] = ref
    images = {m: patch_image(setup, B, (width, height)) for m, B in solutions.items()}
    sheets.write_exr(
        output, images[method], {"scene": scene, "method": method, "coefficients": K.name}, overwrite=overwrite
    )
    if sheet:
        mask = images["spectral"].sum(axis=-1) > 0
        maps, _ = sheets.compare(images, "spectral", mask, setup.cm)
        white = sheets.reference_white(images["spectral"], mask, setup.cm)
        sheets.write_sheet(sheet, images, maps, 1.0 / white, overwrite=overwrite)
    return stats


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
