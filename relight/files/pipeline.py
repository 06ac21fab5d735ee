"""One file's relight: the input space policy, the plan per colour space and size, and the file pipeline.

:class:`Planner` plans a :class:`relight.request.RelightRequest` once per input colour space and image
size (the lights resolved and the matrix computed once, not per file) and keeps the :class:`Recipe`
for the next frames; :func:`relight_file` reads one file, relights the colour layers of every part (the
layer policy, :mod:`relight.files.layers`), converts it for the output's format (:mod:`relight.files.outputs`) and
writes it atomically. The batch runner (:mod:`relight.batch.runner`), its workers and the service all relight
files through these.

Non-finite values: a matrix that is diagonal (``classical``, and any method whose lights make it so)
scales each channel alone and leaves NaN and Inf as they were, bit for bit; a full matrix would mix a
non-finite channel into the pixel's others (0 x Inf is NaN), so a pixel with a non-finite colour channel
keeps its colour channels as they were, and so does every per-pixel method. No numpy warning is shown.

Nothing heavy is imported at module level: ``relight --help`` must stay instant.
"""

from __future__ import annotations

import dataclasses
import warnings
from dataclasses import dataclass
from pathlib import Path

from relight.errors import UnsupportedInput, UsageError, WriteError, safe_text
from relight.files.task import Task
from relight.request import RelightRequest

__all__ = [
    "Planner",
    "Recipe",
    "apply_to_channels",
    "input_space",
    "layers_of",
    "probe",
    "recipe_for",
    "relight_file",
]


DEFAULT_FILE_SPACES = {"png": "srgb_tx", "jpeg": "srgb_tx", "bmp": "srgb_tx", "targa": "srgb_tx"}
DEFAULT_LINEAR_SPACE = "lin_rec709"  # OpenEXR's default chromaticities; also for HDR and float TIFF


def input_space(spec, format_name: str, given: str | None = None) -> tuple:
    """The pixels' colour space and why: ``given`` (--input-space), else the metadata, else a default.

    The space is a name of the OCIO config, or a :class:`relight.files.metadata.FileSpace` when the file's own
    chromaticities match no known space: the pixels are relit through the RGB those define.
    """
    from relight.files.metadata import detected_space, file_space

    if given:
        return given, "--input-space"
    name, reason = detected_space(spec, format_name)
    if name:
        return name, reason
    own = file_space(spec)
    if own is not None:
        return own, f"{reason}: relit through the RGB they define, written back in it"
    default = DEFAULT_FILE_SPACES.get(format_name, DEFAULT_LINEAR_SPACE)
    return default, f"{reason}; default for {format_name} files"


_MATCH_NOTE = "matched by primaries"


def space_in_config(space, reason: str, spec, format_name: str, config, path=None) -> tuple:
    """``space`` (what :func:`input_space` found) as the config names it: itself when the config knows it,
    else the config's scene-linear space with the same primaries and white
    (:func:`relight.colorimetry.matching.match_space`), or an :class:`UnsupportedInput` naming the config and
    its nearest spaces. The file's RGB comes from its chromaticities, OpenEXR's default (Rec.709, D65) for
    an untagged EXR, or the built-in studio config for a name (an interop ID) this config lacks."""
    import numpy as np

    from relight.colorimetry.matching import MATRIX_TOLERANCE, match_space, reference_matrix
    from relight.colorimetry.spaces import config_name
    from relight.files.metadata import DEFAULT_CHROMATICITIES, FileSpace, declares_by_name

    if isinstance(space, FileSpace) or config.getColorSpace(str(space)) is not None:
        return space, reason
    chroma = spec.getattribute("chromaticities")
    matrix = None
    if not declares_by_name(spec) and chroma is not None and np.asarray(chroma).shape == (8,):
        matrix = FileSpace(tuple(float(v) for v in chroma)).rgb_to_xyz()
    elif not declares_by_name(spec) and format_name == "openexr":
        matrix = FileSpace(DEFAULT_CHROMATICITIES).rgb_to_xyz()
    else:
        matrix = reference_matrix(str(space))
    if matrix is None:
        return space, reason  # nothing to match by: Planner.recipe names the space the config lacks
    found = match_space(matrix, config)
    if found.name is None:
        raise UnsupportedInput(
            f"{path}: colour space {space!r} ({reason}) is not in {config_name(config)}, and no scene-linear "
            f"space of it has these primaries and white (RGB->XYZ within {MATRIX_TOLERANCE:g}; "
            f"{found.nearest_text()}); pass --input-space"
        )
    return found.name, (
        f"{reason}; {space!r} is not in {config_name(config)}: {_MATCH_NOTE} and white to {found.name!r} "
        f"(RGB->XYZ within {found.distance:.2g}, tolerance {MATRIX_TOLERANCE:g})"
    )


@dataclass
class Recipe:
    """A planned relight for one input space (and image size, for image-map lights), ready to apply."""

    matrix: object  # numpy (3, 3), or None when the relight is not one matrix
    interop: str | None  # colorInteropID of the output pixels (those of the input space)
    attributes: dict
    warnings: tuple[str, ...]
    description: str
    plan: object = None  # the RelightPlan; not sent to worker processes when the matrix is enough
    any_shape: bool = True  # no image-map light: the same for every image size
    notes: tuple[str, ...] = ()  # what one file's output lost, when --allow-loss let it (relight_file's copy)

    def apply(self, pixels, channels, watch=None) -> None:
        """Relight ``pixels[..., channels]`` of an (H, W, C) part in place; NaN and Inf as the module says.
        ``watch`` (e.g. a :class:`relight.files.outputs.Overflow`) is shown the relit colour."""
        if self.matrix is not None:
            apply_to_channels(pixels, channels, self.matrix, watch=watch)
        else:
            _per_pixel(pixels, list(channels), self.plan.apply, watch)

    def checkpoint(self) -> None:
        """Where a relight that is not done through :meth:`apply` may stop (a frame held whole, between its
        read, its relight and its write): nothing here; the service's recipes stop a cancelled job."""

    def portable(self) -> Recipe | None:
        """A copy that can go to another process, or None."""
        return dataclasses.replace(self, plan=None) if self.matrix is not None else None


def apply_to_channels(image, channels, m, *, watch=None):
    """``m @ image[..., channels]`` in place for an (H, W, C) array, non-finite values kept (module docstring);
    ``watch(rgb)``, when given, sees each band's relit colour. The product is
    :func:`relight.maths.float_product.relight_float_channels` on the channels' strided views: the colour is
    not copied out of the image."""
    from relight.maths.float_product import relight_float_channels

    relight_float_channels([image[..., c] for c in channels], m, watch=watch)
    return image


def _per_pixel(pixels, idx: list[int], relight, watch=None) -> None:
    """``pixels[..., idx] = relight(pixels[..., idx])``, pixels with a non-finite colour channel kept."""
    import numpy as np

    rgb = pixels[..., idx]
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        relit = np.asarray(relight(rgb), dtype=pixels.dtype)
        bad = ~np.isfinite(rgb).all(axis=-1)
    relit[bad] = rgb[bad]
    if watch is not None:
        watch(relit)
    pixels[..., idx] = relit


class Planner:
    """Plans the relight once per (input space, image size) and keeps it for the next frames."""

    def __init__(self, settings: RelightRequest, recipes: dict | None = None):
        self.settings = settings
        self.recipes: dict = dict(recipes or {})
        self._config = None
        self.created: list[tuple[tuple, Recipe]] = []  # planned here, in order (for -v and warnings)

    @property
    def config(self):
        if self._config is None:
            from relight.colorimetry.spaces import load_config

            try:
                self._config = load_config(self.settings.config)
            except UsageError:
                raise
            except ValueError as exc:  # a config OCIO cannot load: wrong for every frame
                raise UsageError(safe_text(exc)) from None
        return self._config

    def space_of(self, spec, format_name: str, path) -> tuple[str, str]:
        space, reason = input_space(spec, format_name, self.settings.input_space)
        if reason == "--input-space":
            return space, reason
        return space_in_config(space, reason, spec, format_name, self.config, path)

    def recipe(self, space, reason: str, shape, path=None) -> Recipe:
        """The recipe for pixels in ``space`` (a config name or a FileSpace) of this ``shape``."""
        from relight.files.metadata import FileSpace

        shape = tuple(shape)
        for key in ((space, shape), (space, None)):
            if key in self.recipes:
                return self.recipes[key]
        own = isinstance(space, FileSpace)
        if not own and reason != "--input-space" and self.config.getColorSpace(space) is None:
            raise UnsupportedInput(
                f"{path}: colour space {space!r} ({reason}) is unknown to the OCIO config; pass --input-space"
            )
        recipe = self._plan(space, reason, shape, path)
        key = (space, None if recipe.any_shape else shape)
        self.recipes[key] = recipe
        self.created.append((key, recipe))
        return recipe

    def _plan(self, space, reason, shape, path=None) -> Recipe:
        from relight.engine import plan_request
        from relight.files.metadata import FileSpace

        own = space if isinstance(space, FileSpace) else None
        try:  # a file in its own chromaticities is planned in the working space, and converted around it
            plan = plan_request(self.settings, input_space=None if own else space, config=self.config, shape=shape)
        except UsageError:
            raise
        except ValueError as exc:  # the engine's: an unknown light or method, a light map it cannot read
            raise UsageError(safe_text(exc)) from None
        if own is not None:
            plan = _through_file_space(plan, own, path)
            interop = None  # the file keeps its own chromaticities: the pixels are still in them
        else:
            cs = self.config.getColorSpace(space)
            interop = cs.getInteropID() if cs is not None and hasattr(cs, "getInteropID") else None
        attributes = {
            "relight:method": plan.method,
            "relight:from": f"{plan.source.name} {list(map(float, plan.source.rgb))}",
            "relight:to": f"{plan.target.name} {list(map(float, plan.target.rgb))}",
            "relight:space": plan.space.name,
        }
        matched = (f"input space {space!r}: {reason.rpartition('; ')[2]}",) if _MATCH_NOTE in reason else ()
        return Recipe(
            matrix=plan.matrix,
            interop=interop or None,
            attributes=attributes,
            warnings=tuple(plan.plan.warnings) + matched,
            description=f"input space: {space} ({reason})\n{plan.describe()}",
            plan=plan,
            any_shape=plan.source.map is None and plan.target.map is None,
        )


def _through_file_space(plan, own, path):
    """``plan`` (for pixels in the working space) for pixels in a file's own RGB: its matrix to the
    working space and back folded around the relight, as for any linear input space."""
    import numpy as np

    try:
        to_xyz = own.rgb_to_xyz()
    except ValueError as exc:
        raise UnsupportedInput(f"{path}: {own} define no colour space ({exc}); pass --input-space") from None
    to_working = plan.space.xyz_to_rgb @ to_xyz
    return dataclasses.replace(
        plan, to_working=to_working, from_working=np.linalg.inv(to_working), input_space=str(own)
    )


def layers_of(spec, settings) -> list:
    """The layer policy's decisions (:func:`relight.files.layers.decide`) for a part, under the request's flags."""
    from relight.files.layers import decide

    return decide(spec, only=getattr(settings, "layers", None), skip=getattr(settings, "skip_layers", ()))


def _relit_layers(specs, settings, path) -> list[list]:
    """Each part's layers; an :class:`UnsupportedInput` naming why when no part has one to relight."""
    from relight.files.layers import BASE_LAYER

    decided = [layers_of(spec, settings) for spec in specs]
    if any(layer.relit for layers in decided for layer in layers):
        return decided
    found = {layer.name: layer.reason for layers in decided for layer in layers}
    if getattr(settings, "layers", None) is not None:
        patterns = ",".join(settings.layers)
        names = ", ".join(found) or "none"
        raise UnsupportedInput(f"{path}: --layers {patterns} matches no R, G, B layer (its layers: {names})")
    if found:
        why = "; ".join(f"{name}: {reason.removeprefix('data: ')}" for name, reason in found.items())
        raise UnsupportedInput(f"{path}: nothing to relight, every R, G, B layer is data ({why}); --layers overrides")
    from relight.files.metadata import integer_colour_channels

    names = ", ".join(safe_text(n) for n in specs[0].channelnames)
    ints = [n for spec in specs for n in integer_colour_channels(spec)]
    why = f" ({', '.join(map(safe_text, ints))}: 32-bit integers, IDs rather than colour)" if ints else ""
    raise UnsupportedInput(
        f"{path}: no colour channels ({BASE_LAYER}: R, G, B, or layer.R/G/B) to work on{why}; channels: {names}"
    )


def _checked_output(task: Task, overwrite: bool) -> Path:
    """The file to write (a symbolic link's target when overwriting), or the one-line error that the output
    is the input."""
    from relight.files.commit import check_not_the_input, through_links

    output = Path(task.output)
    check_not_the_input(task.source, output, overwrite)
    return through_links(output) if overwrite else output


def probe(path: str, planner: Planner) -> None:
    """Plan for ``path`` from its header alone (no pixels read), so that workers get the plan ready."""
    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        oiio.geterror()
        return
    try:
        subimage = 0
        while inp.seek_subimage(subimage, 0):
            part = oiio.ImageSpec(inp.spec())
            if any(layer.relit for layer in layers_of(part, planner.settings)):
                space, reason = planner.space_of(part, inp.format_name(), path)
                planner.recipe(space, reason, (part.height, part.width), path)
            subimage += 1
    finally:
        inp.close()


def relight_file(
    task: Task, planner: Planner, *, overwrite: bool = False, make_folders: bool = False, on_written=None
) -> Recipe:
    """Read ``task.source``, relight it, write ``task.output`` (:func:`_relight_file`), with the output's
    compression chosen by the header policy (:mod:`relight.files.headers`): ``--compression``, else the
    input's, a lossy input compression replaced by a lossless one (said in the recipe's notes), a lossy
    ``--compression`` counted as a ``compression`` loss."""
    from relight.errors import InputError
    from relight.files.headers import check_compression, compression_choice, compression_losses
    from relight.files.io import output_format, read_header
    from relight.files.luminance_chroma import is_luminance_chroma
    from relight.files.outputs import verdict

    try:
        fmt, first_specs = read_header(task.source)
        channels = set(first_specs[0].channelnames)
        yc = fmt == "openexr" and "Y" in channels and not channels & set("RGB") and is_luminance_chroma(task.source)
    except InputError:  # OpenImageIO refuses sub-sampled channels (RY, BY)
        if not is_luminance_chroma(task.source):
            raise
        yc = True
    if yc:
        return _relight_luminance_chroma(task, planner, overwrite=overwrite, make_folders=make_folders,
                                         on_written=on_written)  # fmt: skip
    requested = check_compression(getattr(planner.settings, "compression", None))
    out_format = output_format(task.output)
    if requested and out_format != "openexr":
        raise UsageError(f"{task.output}: --compression names an EXR compression; this output is {out_format}")
    notes = []
    if out_format == "openexr":
        specs = first_specs
        loss = verdict(compression_losses(specs, requested, out_format), getattr(planner.settings, "allow_loss", ()),
                       task.output)  # fmt: skip
        notes += [loss] if loss else []
        notes += [f"{task.output}: {n}" for n in dict.fromkeys(compression_choice(s, requested)[1] for s in specs) if n]
    extra = {"compression": requested} if requested else {}
    recipe = _relight_file(task, planner, overwrite=overwrite, make_folders=make_folders, on_written=on_written,
                           extra=extra)  # fmt: skip
    if notes:
        recipe = dataclasses.replace(recipe, notes=(*recipe.notes, *notes))
    return recipe


def _relight_luminance_chroma(task: Task, planner: Planner, **options) -> Recipe:
    """A luminance/chroma EXR, decoded to RGB (:mod:`relight.files.luminance_chroma`), relit and written as RGB."""
    import shutil
    import tempfile

    from relight.errors import RelightError
    from relight.files.luminance_chroma import rgb_copy

    folder = tempfile.mkdtemp(prefix="relight-yc-")
    try:
        rgb = rgb_copy(task.source, folder)
        try:
            recipe = relight_file(dataclasses.replace(task, source=str(rgb)), planner, **options)
        except RelightError as exc:  # name the user's file, not the decoded copy
            raise type(exc)(str(exc).replace(str(rgb), str(task.source))) from None
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    note = f"{task.output}: {task.source} is a luminance/chroma EXR: decoded to RGB by its chromaticities"
    return dataclasses.replace(recipe, notes=(*recipe.notes, note))


def _relight_file(
    task: Task, planner: Planner, *, overwrite: bool = False, make_folders: bool = False, on_written=None, extra=None
) -> Recipe:
    """Read ``task.source``, relight the colour layers of every part, write ``task.output`` atomically, through
    the back-end the file needs (:mod:`relight.files.backends`): the OpenEXR bindings for deep parts and exact
    32-bit integers, streamed bands for a single-part scanline EXR relit by one matrix, else the whole image.

    Returns the recipe of the first relit part (what the manifest's parameter digest is made from), with
    ``notes`` saying what the output lost when ``--allow-loss`` let it. Each part is relit in its own colour
    space. ``on_written(tmp)`` is called with the finished file while it is synced
    (:func:`relight.files.commit.commit`; the manifest's output checksum).
    """
    from relight.files import backends, exr
    from relight.files.io import output_format, read_header
    from relight.files.stream import streamable

    output = _checked_output(task, overwrite)
    format_name, specs = read_header(task.source)
    out_format = output_format(task.output)  # a WriteError naming the extension, once the input is readable
    decided = _relit_layers(specs, planner.settings, task.source)
    if make_folders:
        Path(task.output).parent.mkdir(parents=True, exist_ok=True)
    elif not output.parent.is_dir():
        raise WriteError(f"{task.output}: cannot write: no such folder {output.parent}")
    write = backends.Write(task, output, overwrite, getattr(planner.settings, "allow_loss", ()), extra or {},
                           on_written)  # fmt: skip
    if exr.handles(format_name, specs) and out_format == format_name:  # deep, or exact 32-bit integers
        work = []  # per part: (recipe, the channel triples it relights), or None for a part copied as it is
        for spec, layers in zip(specs, decided, strict=True):
            groups = [layer.channels for layer in layers if layer.relit]
            if groups:
                space, reason = planner.space_of(spec, format_name, task.source)
                groups = (planner.recipe(space, reason, (spec.height, spec.width), task.source), groups)
            work.append(groups or None)
        return backends.through_bindings(write, specs, work)
    if streamable(format_name, specs) and out_format == format_name:
        space, reason = planner.space_of(specs[0], format_name, task.source)
        recipe = planner.recipe(space, reason, (specs[0].height, specs[0].width), task.source)
        if recipe.matrix is not None:
            return backends.streamed(write, specs, recipe, [layer.channels for layer in decided[0] if layer.relit])
    return backends.whole(write, planner, out_format, lambda spec: layers_of(spec, planner.settings))


def recipe_for(path, planner: Planner) -> Recipe | None:
    """The recipe :func:`relight_file` would use for ``path``'s first relit part, from its header."""
    from relight.files.io import read_header

    format_name, specs = read_header(path)
    for spec in specs:
        if any(layer.relit for layer in layers_of(spec, planner.settings)):
            space, reason = planner.space_of(spec, format_name, path)
            return planner.recipe(space, reason, (spec.height, spec.width), path)
    return None
