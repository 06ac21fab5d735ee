"""A plate's pixels in the working space, and the old light measured on them (``relight light``, ``--from
chart``, the service's ``/v1/light``): the files tier, so that every front reads a plate the same way."""

from __future__ import annotations

from relight.errors import UnsupportedInput, UsageError, safe_text


def read_plate(path, *, space: str = "lin_rec709", input_space: str | None = None, config=None, part=None, layer=None):
    """A part's colour (H, W, 3) float32 in the working space, the WorkingSpace, and how the file's colour
    space was found: part ``part`` (a subimage index; None: the first with colour), its colour layer
    ``layer`` (a prefix such as ``"diffuse."``, ``""`` for the plain R, G, B; None: its first)."""
    import numpy as np

    from relight.colorimetry.spaces import is_scene_linear, load_config, working_space
    from relight.files.io import read_image
    from relight.files.metadata import FileSpace, colour_channel_groups
    from relight.files.pipeline import input_space as space_of

    cfg = load_config(config)
    ws = working_space(space, config=cfg)
    image = read_image(path)
    if part is None:
        chosen = next(p for p in image.parts if colour_channel_groups(p.spec))
    else:
        chosen = next((p for p in image.parts if p.subimage == part and p.miplevel == 0), None)
        if chosen is None:
            raise UsageError(f"{safe_text(path)}: no part {part} (it has {1 + image.parts[-1].subimage})")
    groups = dict(colour_channel_groups(chosen.spec))
    if layer is None:
        if not groups:
            raise UnsupportedInput(f"{safe_text(path)}: part {part} has no colour layer")
        channels = next(iter(groups.values()))
    elif layer in groups:
        channels = groups[layer]
    else:
        names = ", ".join(repr(g) for g in groups) or "none"
        raise UsageError(f"{safe_text(path)}: part {chosen.subimage} has no colour layer {layer!r} (it has {names})")
    pixels = np.ascontiguousarray(chosen.pixels[..., channels], dtype=np.float32)
    source, reason = space_of(chosen.spec, image.format_name, input_space)
    if isinstance(source, FileSpace):
        matrix = ws.xyz_to_rgb @ source.rgb_to_xyz()
    else:
        cs = cfg.getColorSpace(str(source))
        if cs is None:
            raise UnsupportedInput(
                f"{path}: colour space {source!r} ({reason}) is unknown to the config; pass --input-space"
            )
        if cs.getName() == ws.name:
            return pixels, ws, f"{source} ({reason})"
        if not is_scene_linear(cs, cfg):  # an encoded file (sRGB PNG, ...): OCIO linearises it
            import PyOpenColorIO as ocio

            cpu = cfg.getProcessor(cs.getName(), ws.name).getDefaultCPUProcessor()
            flat = pixels.reshape(-1, 3)
            cpu.apply(ocio.PackedImageDesc(flat, flat.shape[0], 1, 3))
            return pixels, ws, f"{source} ({reason})"
        matrix = ws.xyz_to_rgb @ working_space(cs.getName(), config=cfg).rgb_to_xyz
    with np.errstate(all="ignore"):
        pixels = (pixels.reshape(-1, 3) @ matrix.T.astype(np.float32)).reshape(pixels.shape)
    return pixels, ws, f"{source} ({reason})"


def plate_light(path, how: str, *, space="lin_rec709", input_space=None, config=None, part=None, layer=None):
    """:func:`relight.light.measure` of the image file ``path`` (its part and layer as :func:`read_plate`
    takes them); returns (reading, pixels)."""
    from relight.light import check_how, measure

    check_how(how)  # a bad form is a usage error before the file is read
    pixels, ws, _ = read_plate(path, space=space, input_space=input_space, config=config, part=part, layer=layer)
    return measure(pixels, how, space=ws, name=safe_text(path)), pixels
