"""``relight example``: the paper's section 7.2 relight on a bundled HDR photograph.

The photograph is ``relight/data/examples/MtTamWest.exr``: the OpenEXR project's sample image
``ScanLines/MtTamWest.exr`` (view from Mount Tamalpais, California; Copyright 2002 Industrial Light &
Magic, BSD-3-Clause, see ``COPYING`` beside it), downscaled 2x2 to 607x366, RGB half, PIZ, with its
Rec.709/D65 chromaticities written out. It is relit from a blue sky (0.4, 0.9, 1.0) to a yellow light
(1.0, 0.9, 0.1) in linear Rec.709 with the bilinear method (coefficients computed for ``lin_rec709``),
exactly as ``relight apply`` does, and a comparison sheet is written beside it:

    original | classical | bilinear | CAT16 | ΔE00 between bilinear and classical

Display: every panel gets the same fixed exposure (:data:`EXPOSURE`), is clipped to [0, 1] and
encoded to sRGB through OCIO (file space -> ``srgb_tx``). ΔE00 is computed in CIELAB with D65 white
at that exposure (display white = L* 100) and shown as a black-red-yellow-white ramp that
saturates at :data:`DE_TOP`.
"""

from __future__ import annotations

from pathlib import Path

EXAMPLE = "MtTamWest.exr"
SOURCE = (0.4, 0.9, 1.0)  # blue sky (paper, section 7.2)
TARGET = (1.0, 0.9, 0.1)  # yellow
SPACE = "lin_rec709"
EXPOSURE = 1.0  # linear gain before the clip: the sky (about 0.4 to 0.9) stays below 1
DE_TOP = 10.0  # ΔE00 at which the difference ramp turns white
GAP = 4  # pixels between panels
LABEL_HEIGHT = 22  # the label row above the panels
EXR_NAME = "example_bilinear.exr"
SHEET_NAME = "example_sheet.png"
DEFAULT_DIR = "relight-example"


def example_file():
    """The bundled photograph, as an :mod:`importlib.resources` traversable (works when installed)."""
    from importlib.resources import files

    return files("relight") / "data" / "examples" / EXAMPLE


def triple_text(rgb) -> str:
    """``0.4,0.9,1``: an r,g,b triple as ``relight apply`` takes it."""
    return ",".join(f"{v:g}" for v in rgb)


def run(output=DEFAULT_DIR, *, overwrite: bool = False, panel_width: int | None = None) -> dict:
    """Relight the bundled photograph into ``output``/:data:`EXR_NAME` and write the comparison sheet
    ``output``/:data:`SHEET_NAME`. Returns ``{"exr", "sheet"}`` (paths) and the sheet's ΔE00 statistics
    (``mean``, ``p95``, ``max``).

    Raises :class:`relight.errors.UsageError` for a bad folder or panel width, and
    :class:`~relight.errors.OutputExists` for an output there already (unless ``overwrite``).
    """
    from importlib.resources import as_file

    from .errors import OutputExists, UsageError

    out_dir = Path(output)
    if out_dir.exists() and not out_dir.is_dir():
        raise UsageError(f"{out_dir}: not a folder")
    if panel_width is not None and not 16 <= panel_width <= 4096:
        raise UsageError(f"--panel-width must be between 16 and 4096 pixels, got {panel_width}")
    exr, sheet = out_dir / EXR_NAME, out_dir / SHEET_NAME
    if not overwrite:
        for path in (exr, sheet):
            if path.exists():
                raise OutputExists(f"{path}: already exists; pass --overwrite to replace it")
    out_dir.mkdir(parents=True, exist_ok=True)
    with as_file(example_file()) as src:
        relight_file(src, exr, overwrite=overwrite)
        stats = write_comparison(src, exr, sheet, panel_width=panel_width, overwrite=overwrite)
    return {"exr": exr, "sheet": sheet, **stats}


def request():
    """The relight of the example, as ``relight apply`` gets it: ``--from 0.4,0.9,1 --to 1,0.9,0.1
    --space lin_rec709 --method bilinear``."""
    from .request import RelightRequest

    return RelightRequest(triple_text(SOURCE), triple_text(TARGET), space=SPACE, method="bilinear").checked()


def relight_file(src, dst, *, overwrite: bool) -> None:
    """``relight apply SRC -o DST --from 0.4,0.9,1.0 --to 1.0,0.9,0.1``: the batch's one-file pipeline."""
    import sys

    from relight.files.pipeline import Planner
    from relight.files.pipeline import relight_file as relight_one
    from relight.files.task import Task

    planner = Planner(request())
    relight_one(Task(0, str(src), str(dst)), planner, overwrite=overwrite)
    for _, recipe in planner.created:
        for note in recipe.warnings:
            print(f"relight: warning: {note}", file=sys.stderr)


def _rgb(path) -> tuple[object, str]:
    """The first part's R, G, B (float32) and the file's colour space."""
    import numpy as np

    from relight.files.io import colour_channel_groups, detected_space, read_image

    image = read_image(path)
    part = image.parts[0]
    _, idx = colour_channel_groups(part.spec)[0]
    space, _ = detected_space(part.spec, image.format_name)
    return np.ascontiguousarray(part.pixels[..., idx], dtype=np.float32), space or SPACE


def _resize(rgb, width: int):
    import numpy as np
    import OpenImageIO as oiio

    h, w = rgb.shape[:2]
    if width == w:
        return rgb
    height = max(1, round(h * width / w))
    buf = oiio.ImageBuf(np.ascontiguousarray(rgb))
    small = oiio.ImageBufAlgo.resize(buf, roi=oiio.ROI(0, width, 0, height, 0, 1, 0, 3))
    return small.get_pixels(oiio.FLOAT).reshape(height, width, 3)


def display(rgb, space: str, config=None):
    """Scene-linear ``rgb`` in ``space`` -> sRGB-encoded [0, 1]: ``EXPOSURE``, clip, OCIO to srgb_tx."""
    import numpy as np
    import PyOpenColorIO as ocio

    from relight.colorimetry.spaces import load_config

    x = np.clip(np.asarray(rgb, dtype=np.float32) * EXPOSURE, 0.0, 1.0)
    flat = np.ascontiguousarray(x).reshape(-1, 3)
    cpu = load_config(config).getProcessor(space, "srgb_tx").getDefaultCPUProcessor()
    cpu.apply(ocio.PackedImageDesc(flat, flat.shape[0], 1, 3))
    return np.clip(flat.reshape(x.shape), 0.0, 1.0)


def delta_e00(a, b, space: str):
    """ΔE00 between two linear images in ``space``, in CIELAB with D65 white at ``EXPOSURE``."""
    import colour
    import numpy as np

    from relight.colorimetry.spaces import working_space

    m = working_space(space).rgb_to_xyz * EXPOSURE
    d65 = colour.CCS_ILLUMINANTS["CIE 1931 2 Degree Standard Observer"]["D65"]
    lab = [colour.XYZ_to_Lab(np.asarray(x, dtype=np.float64) @ m.T, d65) for x in (a, b)]
    return colour.delta_E(lab[0], lab[1], method="CIE 2000")


def write_comparison(src, relit, sheet, *, panel_width: int | None = None, overwrite: bool = False) -> dict:
    """Write the sheet (original | classical | bilinear | CAT16 | ΔE00) for ``src`` and its bilinear
    relight ``relit``; returns the ΔE00 statistics at the sheet's resolution."""
    import numpy as np

    from .engine import plan_relight

    original, space = _rgb(src)
    bilinear, _ = _rgb(relit)
    width = panel_width or original.shape[1]
    original, bilinear = _resize(original, width), _resize(bilinear, width)
    classical = plan_relight(SOURCE, TARGET, space=SPACE, method="classical", input_space=space).apply(original)
    cat = plan_relight(SOURCE, TARGET, space=SPACE, method="cat:cat16", input_space=space).apply(original)
    de = delta_e00(bilinear, classical, space)
    panels = [
        (f"original (sky {triple_text(SOURCE)})", display(original, space)),
        (f"classical (to {triple_text(TARGET)})", display(classical, space)),
        ("bilinear (Granier-Damez)", display(bilinear, space)),
        ("CAT16", display(cat, space)),
        (f"dE00 bilinear-classical 0..{DE_TOP:g}", heat(de, DE_TOP)),
    ]
    write_sheet(sheet, panels, overwrite=overwrite)
    return {"mean": float(de.mean()), "p95": float(np.percentile(de, 95)), "max": float(de.max())}


def heat(de, top: float):
    """ΔE00 as a black -> red -> yellow -> white ramp, saturating at ``top``."""
    import numpy as np

    t = np.clip(np.asarray(de) / top, 0, 1)[..., None]
    return np.clip(np.concatenate([3 * t, 3 * t - 1, 3 * t - 2], axis=-1), 0, 1)


def write_sheet(path, panels, *, overwrite: bool = False) -> None:
    """Panels (label, display-encoded (h, w, 3) in [0, 1]) side by side under a label row, as an 8-bit
    sRGB PNG written through OpenImageIO by :func:`relight.files.io.write_image` (atomic; an existing file is
    refused unless ``overwrite``)."""
    import numpy as np
    import OpenImageIO as oiio

    from relight.files.io import Image, Part, write_image

    h, w = panels[0][1].shape[:2]
    n = len(panels)
    sheet = np.full((LABEL_HEIGHT + h, n * w + (n - 1) * GAP, 3), 0.12, dtype=np.float32)
    for i, (_, img) in enumerate(panels):
        sheet[LABEL_HEIGHT:, i * (w + GAP) : i * (w + GAP) + w] = img
    buf = oiio.ImageBuf(sheet)
    size = 14 if w >= 200 else 10
    for i, (label, _) in enumerate(panels):
        # Clip the text to its own panel.
        roi = oiio.ROI(i * (w + GAP), i * (w + GAP) + w, 0, LABEL_HEIGHT, 0, 1, 0, 3)
        label_buf = oiio.ImageBuf(np.ascontiguousarray(sheet[:LABEL_HEIGHT, roi.xbegin : roi.xend]))
        oiio.ImageBufAlgo.render_text(label_buf, 4, LABEL_HEIGHT - 7, label, size, textcolor=(1.0, 1.0, 1.0))
        oiio.ImageBufAlgo.paste(buf, roi.xbegin, 0, 0, 0, label_buf)
    pixels = buf.get_pixels(oiio.FLOAT)
    spec = oiio.ImageSpec(pixels.shape[1], pixels.shape[0], 3, "uint8")
    spec.attribute("relight:columns", " | ".join(label for label, _ in panels))
    spec.attribute("relight:display", f"exposure {EXPOSURE:g}, clip [0, 1], OCIO to srgb_tx")
    spec.attribute("oiio:ColorSpace", "srgb_tx")
    write_image(path, Image(Path(path), "png", [Part(spec, np.ascontiguousarray(pixels))]), overwrite=overwrite)
