"""The web page's image work, run in the service's worker processes like :func:`relight_server.jobs.relight_job`.

Each job gets paths the server chose (the upload, an output in the request's private folder) and raises
only typed :class:`relight.errors.RelightError`\\ s (through the jobs module's wrapper, which also takes
the private paths out of messages). The header is checked against the service's limits before any pixel
is decoded (:func:`relight_server.jobs.check_header`).

- :func:`info_job`: what the header says (parts, channels, layers, the detected colour space).
Pixels are decoded at reduced resolution (:mod:`relight_server.reduced`: a MIP level, or bands averaged down
while they are read, the job's cancel flag looked at between bands), then resized by OpenImageIO.

- :func:`proxy_job`: one part's layer, downscaled to a long edge, as a float32 EXR that keeps the file's
  colour space: a client of /v1/preview sends it back instead of the whole frame (the page itself keeps
  the image on the service and draws on the GPU: gpu_data.py).
- :func:`preview_job`: a layer downscaled, relit as ``relight apply`` would (the same planner) and
  display-encoded (exposure, then the plain sRGB encoding or one of the config's views) into a PNG.
- :func:`delta_job`: the ΔE00 map between two previews, as the example sheet's ramp, and its statistics.
- :func:`plan_job`: the planned relight (matrices, lights, description) as JSON; for the bilinear method
  also its 27 coefficients, so that the page's GPU applies α and the blend without asking again.
"""

from __future__ import annotations

import numpy as np

from relight.errors import UnsupportedInput, UsageError
from relight.maths.operators import DEFAULT_THRESHOLD
from relight.request import RelightRequest

from . import jobs

#: The page's plain display (``view=srgb``): exposure, clip to [0, 1], sRGB encoding through OCIO, as the
#: comparison sheet of ``relight example``. Any other view is one of the config's default display's views.
PLAIN_VIEW = "srgb"
DISPLAY_LINEAR = "lin_rec709"  # the scene-linear space the exposure is applied in before the display
ORIGINAL = "original"  # a panel without relight


# --- reading ----------------------------------------------------------------------------------------


def _layers(spec) -> tuple[dict, dict]:
    """``({prefix: channels} of the colour layers, {prefix: reason} of the data layers)`` of a part, as
    ``relight apply`` decides them by default (:func:`relight.files.layers.decide`): a preview shows what a
    relight does, and a data layer (Cryptomatte, P, N, ids...) is copied, not relit."""
    from relight.files.io import colour_channel_groups
    from relight.files.layers import decide

    decided = {layer.channels: layer for layer in decide(spec)}
    colour, data = {}, {}
    for prefix, channels in colour_channel_groups(spec):
        layer = decided[tuple(channels)]
        if layer.relit:
            colour[prefix] = channels
        else:
            data[prefix] = layer.reason
    return colour, data


def _channels(spec, part: int, layer: str) -> list[int]:
    """The indices of the R, G, B of colour layer ``layer`` (``""``: the plain R, G, B) in part ``part``."""
    colour, data = _layers(spec)
    if layer in data:
        raise UsageError(f"layer {layer!r} is {data[layer]}: relight copies it unchanged, so it has no preview")
    if layer not in colour:
        names = ", ".join(repr(p) if p else "'' (R, G, B)" for p in colour) or "none"
        raise UsageError(f"layer {layer!r}: part {part}'s colour layers are {names}")
    return list(colour[layer])


def _reduced(src: str, expected_format: str, part: int, layer: str, long_edge: int):
    """``(rgb, spec, format)``: the layer at ``long_edge`` on its long edge, decoded at reduced resolution
    (:mod:`relight_server.reduced`: a MIP level, or bands averaged down while they are read) once the
    header is checked; stopped between bands when the job is cancelled."""
    from .reduced import read_layer

    format_name, _ = jobs.check_header(src, expected_format, jobs._LIMITS)
    read = read_layer(src, part, lambda spec: _channels(spec, part, layer), long_edge, check=jobs.cancel_point)
    size = preview_size(read.spec.width, read.spec.height, long_edge)  # the full frame's, not the reduced one's
    return downscale(read.rgb, long_edge, size), read.spec, format_name


def preview_size(width: int, height: int, long_edge: int) -> tuple[int, int]:
    """The size of a ``width`` x ``height`` image scaled so that its long edge is at most ``long_edge``."""
    if max(width, height) <= long_edge:
        return width, height
    scale = long_edge / max(width, height)
    return max(1, round(width * scale)), max(1, round(height * scale))


def downscale(rgb: np.ndarray, long_edge: int, size: tuple[int, int] | None = None) -> np.ndarray:
    """``rgb`` resized by OpenImageIO (its default filter) so that its long edge is at most ``long_edge``,
    or to ``size`` (width, height): that of the full-resolution image it was reduced from."""
    import OpenImageIO as oiio

    h, w = rgb.shape[:2]
    width, height = size or preview_size(w, h, long_edge)
    if (width, height) == (w, h):
        return rgb
    small = oiio.ImageBufAlgo.resize(oiio.ImageBuf(rgb), roi=oiio.ROI(0, width, 0, height, 0, 1, 0, 3))
    if small.has_error:
        raise UnsupportedInput(f"the preview could not be resized: {small.geterror()}")
    return small.get_pixels(oiio.FLOAT).reshape(height, width, 3)


def _space(spec, format_name: str, given: str | None) -> tuple[object, str]:
    """The part's colour space and why, by the policy of ``relight apply`` (pipeline.input_space): a name
    of the config, or the RGB the file's own chromaticities define (an object with ``rgb_to_xyz()``)."""
    from relight.files.pipeline import input_space

    return input_space(spec, format_name, given)


# --- relight and display ----------------------------------------------------------------------------


def _relit(rgb: np.ndarray, request: RelightRequest | None, space, reason: str) -> np.ndarray:
    """``rgb`` relit by ``request``'s recipe (the worker's cached planner, as relight_job), or as it is."""
    if request is None:
        return rgb
    out = rgb.copy()
    recipe = jobs._planner(request).recipe(space, reason, out.shape[:2], "upload")
    recipe.apply(out, [0, 1, 2])
    return out


def _config():
    from relight.colorimetry.spaces import load_config

    return load_config(None)


def views() -> tuple[str, list[str]]:
    """The default display of the built-in config and its views: what ``view=`` takes besides ``srgb``."""
    config = _config()
    display = config.getDefaultDisplay()
    return display, list(config.getViews(display))


def colour_spaces() -> list[str]:
    """The scene-referred colour spaces of the built-in config: what a file's pixels may be in."""
    import PyOpenColorIO as ocio

    config = _config()
    return [cs.getName() for cs in config.getColorSpaces() if cs.getReferenceSpaceType() == ocio.REFERENCE_SPACE_SCENE]


def default_space() -> str:
    """The built-in config's name of relight's default working space (``lin_rec709``)."""
    return _config().getColorSpace(DISPLAY_LINEAR).getName()


def _apply(processor, flat: np.ndarray) -> None:
    import PyOpenColorIO as ocio

    processor.getDefaultCPUProcessor().apply(ocio.PackedImageDesc(flat, flat.shape[0], 1, 3))


def _to_display_linear(rgb: np.ndarray, space, config) -> np.ndarray:
    """(N, 3) float32 scene-linear Rec.709 from pixels in ``space``: through OCIO for a name of the config
    (linearised if encoded), through its RGB -> XYZ matrix for a file's own chromaticities."""
    from relight.colorimetry.spaces import working_space

    flat = np.ascontiguousarray(rgb, dtype=np.float32).reshape(-1, 3).copy()
    if not isinstance(space, str):
        m = working_space(DISPLAY_LINEAR).xyz_to_rgb @ space.rgb_to_xyz()
        return (flat @ m.T.astype(np.float32)).astype(np.float32)
    if config.getColorSpace(space) is None:
        raise UnsupportedInput(f"colour space {space!r} is unknown to the OCIO config; pass input_space")
    if config.getColorSpace(space).getName() != config.getColorSpace(DISPLAY_LINEAR).getName():
        _apply(config.getProcessor(space, DISPLAY_LINEAR), flat)
    return flat


def display(rgb: np.ndarray, space, exposure: float, view: str) -> np.ndarray:
    """Pixels in ``space`` -> display-encoded (H, W, 3) in [0, 1]: ×2^exposure in scene-linear Rec.709,
    then ``srgb`` (clip, sRGB encoding) or the config's ``view`` of its default display."""
    import PyOpenColorIO as ocio

    config = _config()
    flat = _to_display_linear(rgb, space, config)
    flat *= np.float32(2.0**exposure)
    if view == PLAIN_VIEW:
        np.clip(flat, 0.0, 1.0, out=flat)
        _apply(config.getProcessor(DISPLAY_LINEAR, "srgb_tx"), flat)
    else:
        display_name, names = views()
        if view not in names:
            raise UsageError(f"view {view!r}: not srgb nor a view of {display_name!r} ({', '.join(names)})")
        transform = ocio.DisplayViewTransform(src=DISPLAY_LINEAR, display=display_name, view=view)
        _apply(config.getProcessor(transform), flat)
    np.nan_to_num(flat, copy=False, nan=0.0)
    return np.clip(flat, 0.0, 1.0).reshape(rgb.shape)


def write_png(path: str, pixels: np.ndarray) -> None:
    """An 8-bit RGB PNG (fast zlib level: the page's previews are short-lived)."""
    import OpenImageIO as oiio

    h, w = pixels.shape[:2]
    spec = oiio.ImageSpec(w, h, 3, "uint8")
    spec.attribute("png:compressionLevel", 1)
    out = oiio.ImageOutput.create(path)
    if out is None or not out.open(path, spec) or not out.write_image(np.ascontiguousarray(pixels, np.float32)):
        raise UnsupportedInput(f"the preview could not be written: {oiio.geterror()}")
    out.close()


def delta_e00(a: np.ndarray, b: np.ndarray, space, exposure: float) -> np.ndarray:
    """ΔE00 between two images in ``space``: CIELAB with D65 white at the display's exposure
    (scene-linear Rec.709 × 2^exposure, so display white is L* 100), as the example sheet's."""
    import colour

    from relight.colorimetry.spaces import working_space

    config = _config()
    m = working_space(DISPLAY_LINEAR).rgb_to_xyz * 2.0**exposure
    d65 = colour.CCS_ILLUMINANTS["CIE 1931 2 Degree Standard Observer"]["D65"]
    lab = [colour.XYZ_to_Lab(_to_display_linear(x, space, config).astype(np.float64) @ m.T, d65) for x in (a, b)]
    return np.nan_to_num(colour.delta_E(lab[0], lab[1], method="CIE 2000"), nan=0.0).reshape(a.shape[:2])


# --- jobs -------------------------------------------------------------------------------------------


@jobs._typed
def info_job(src: str, expected_format: str) -> dict:
    """The file's parts (width, height, channels, their types, colour and data layers) and its colour space."""
    from relight.files.metadata import channel_formats
    from relight.files.pipeline import input_space

    format_name, specs = jobs.check_header(src, expected_format, jobs._LIMITS)  # relight.files.io.read_header
    parts = []
    for i, spec in enumerate(specs):
        space, reason = input_space(spec, format_name)
        colour, data = _layers(spec)
        parts.append(
            {
                "index": i,
                "colour_space": str(space),
                "reason": reason,
                "name": str(spec.getattribute("name") or ""),
                "width": spec.width,
                "height": spec.height,
                "channels": [str(c) for c in spec.channelnames],
                "formats": list(channel_formats(spec)),
                "layers": list(colour),
                "data_layers": [{"layer": prefix, "reason": reason} for prefix, reason in data.items()],
                "tiled": bool(spec.tile_width),
                "compression": str(spec.getattribute("compression") or ""),
            }
        )
    first = parts[0]
    return {"format": format_name, "colour_space": first["colour_space"], "reason": first["reason"], "parts": parts}


@jobs._typed
def proxy_job(src: str, expected_format: str, dst: str, part: int, layer: str, long_edge: int) -> dict:
    """``layer`` of part ``part`` downscaled to ``long_edge``, as a float32 EXR (lossless zip) whose
    ``colorInteropID`` is the file's detected colour space, so that a preview of it is a preview of the file."""
    import OpenImageIO as oiio

    rgb, part_spec, format_name = _reduced(src, expected_format, part, layer, long_edge)
    space, _ = _space(part_spec, format_name, None)
    h, w = rgb.shape[:2]
    spec = oiio.ImageSpec(w, h, 3, "float")
    spec.channelnames = ("R", "G", "B")
    spec.attribute("compression", "zip")
    if isinstance(space, str):
        spec.attribute("colorInteropID", space)
    else:  # the file's own chromaticities: the proxy keeps them, and is detected the same way
        spec.attribute("chromaticities", oiio.TypeDesc("float[8]"), part_spec.getattribute("chromaticities"))
    out = oiio.ImageOutput.create(dst)
    if out is None or not out.open(dst, spec) or not out.write_image(rgb):
        raise UnsupportedInput(f"the proxy could not be written: {oiio.geterror()}")
    out.close()
    return {
        "width": w,
        "height": h,
        "source_width": part_spec.width,
        "source_height": part_spec.height,
        "colour_space": str(space),
    }


@jobs._typed
def preview_job(
    src: str,
    expected_format: str,
    dst: str,
    request: RelightRequest | None,
    input_space: str | None,
    part: int,
    layer: str,
    long_edge: int,
    exposure: float,
    view: str,
) -> dict:
    """The layer downscaled, relit by ``request`` (None: as it is) and display-encoded, as a PNG."""
    rgb, spec, format_name = _reduced(src, expected_format, part, layer, long_edge)
    space, reason = _space(spec, format_name, input_space)
    write_png(dst, display(_relit(rgb, request, space, reason), space, exposure, view))
    return {"width": rgb.shape[1], "height": rgb.shape[0], "colour_space": str(space)}


@jobs._typed
def delta_job(
    src: str,
    expected_format: str,
    dst: str,
    a: RelightRequest | None,
    b: RelightRequest | None,
    input_space: str | None,
    part: int,
    layer: str,
    long_edge: int,
    exposure: float,
    top: float,
) -> dict:
    """The ΔE00 between ``a`` and ``b`` (None: the original) on the downscaled layer, as the example
    sheet's black-red-yellow-white ramp saturating at ``top``; its mean, 95th percentile and maximum."""
    from relight.example import heat

    rgb, spec, format_name = _reduced(src, expected_format, part, layer, long_edge)
    space, reason = _space(spec, format_name, input_space)
    de = delta_e00(_relit(rgb, a, space, reason), _relit(rgb, b, space, reason), space, exposure)
    write_png(dst, heat(de, top))
    return {"mean": float(de.mean()), "p95": float(np.percentile(de, 95)), "max": float(de.max())}


@jobs._typed
def plan_job(request: RelightRequest, input_space: str | None) -> dict:
    """The relight ``request`` plans for pixels in ``input_space`` (default: the working space)."""
    import relight

    space = input_space or request.space
    recipe = jobs._planner(request).recipe(space, "--input-space", (1, 1), "upload")
    plan = recipe.plan
    out = {
        "method": plan.method,
        "summary": plan.plan.description,
        "working_space": plan.space.name,
        "input_space": space,
        "from": {"name": plan.source.name, "rgb": [float(v) for v in plan.source.rgb]},
        "to": {"name": plan.target.name, "rgb": [float(v) for v in plan.target.rgb]},
        "matrix": _listed(plan.plan.matrix),
        "pixel_matrix": _listed(recipe.matrix),
        "warnings": list(recipe.warnings),
        "description": recipe.description,
    }
    if plan.method == "bilinear":
        k = relight.coefficients(request.coefficients or request.space)
        out["coefficients"] = k.name
        out["native_alpha"] = [float(v) for v in 1.0 - k.diagonal]
        # what the page's GPU needs to evaluate ⊘ and ⊗ itself, with any α or blend (section 6): the 27
        # coefficients before the control, ⊘'s threshold, and the pixels' way into the working space and back
        out["K"] = [[[float(v) for v in row] for row in ke] for ke in k.K]
        out["threshold"] = DEFAULT_THRESHOLD
        eye = np.eye(3)
        out["to_working"] = _listed(plan.to_working if plan.to_working is not None else eye)
        out["from_working"] = _listed(plan.from_working if plan.from_working is not None else eye)
        out["encoded_input"] = bool(plan.encoded_input)
    return out


def _listed(matrix) -> list | None:
    return None if matrix is None else [[float(v) for v in row] for row in np.asarray(matrix)]
