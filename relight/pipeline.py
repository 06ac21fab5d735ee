"""One file's relight: the input space policy, the plan per colour space and size, and the file pipeline.

:class:`Planner` plans a :class:`relight.request.RelightRequest` once per input colour space and image
size (the lights resolved and the matrix computed once, not per file) and keeps the :class:`Recipe`
for the next frames; :func:`relight_file` reads one file, relights every colour group of every part
and writes it atomically. The batch runner (:mod:`relight.batch`), its workers and the service all
relight files through these.

Nothing heavy is imported at module level: ``relight --help`` must stay instant.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

from .errors import UnsupportedInput, UsageError, safe_text
from .frames import Task
from .request import RelightRequest

__all__ = ["Planner", "Recipe", "input_space", "probe", "recipe_for", "relight_file"]


DEFAULT_FILE_SPACES = {"png": "srgb_tx", "jpeg": "srgb_tx", "bmp": "srgb_tx", "targa": "srgb_tx"}
DEFAULT_LINEAR_SPACE = "lin_rec709"  # OpenEXR's default chromaticities; also for HDR and float TIFF


def input_space(spec, format_name: str, given: str | None = None) -> tuple[str, str]:
    """The pixels' colour space and why: ``given`` (--input-space), else the metadata, else a default."""
    from .io import detected_space

    if given:
        return given, "--input-space"
    name, reason = detected_space(spec, format_name)
    if name:
        return name, reason
    default = DEFAULT_FILE_SPACES.get(format_name, DEFAULT_LINEAR_SPACE)
    return default, f"{reason}; default for {format_name} files"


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

    def apply(self, pixels, channels) -> None:
        """Relight ``pixels[..., channels]`` of an (H, W, C) part in place."""
        if self.matrix is not None:
            from .operators import apply_matrix_to_channels

            apply_matrix_to_channels(pixels, channels, self.matrix)
        else:
            pixels[..., channels] = self.plan.apply(pixels[..., channels])

    def portable(self) -> Recipe | None:
        """A copy that can go to another process, or None."""
        return dataclasses.replace(self, plan=None) if self.matrix is not None else None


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
            from .spaces import load_config

            try:
                self._config = load_config(self.settings.config)
            except UsageError:
                raise
            except ValueError as exc:  # a config OCIO cannot load: wrong for every frame
                raise UsageError(safe_text(exc)) from None
        return self._config

    def space_of(self, spec, format_name: str, path) -> tuple[str, str]:
        return input_space(spec, format_name, self.settings.input_space)

    def recipe(self, space: str, reason: str, shape, path=None) -> Recipe:
        shape = tuple(shape)
        for key in ((space, shape), (space, None)):
            if key in self.recipes:
                return self.recipes[key]
        if reason != "--input-space" and self.config.getColorSpace(space) is None:
            raise UnsupportedInput(
                f"{path}: colour space {space!r} ({reason}) is unknown to the OCIO config; pass --input-space"
            )
        recipe = self._plan(space, reason, shape)
        key = (space, None if recipe.any_shape else shape)
        self.recipes[key] = recipe
        self.created.append((key, recipe))
        return recipe

    def _plan(self, space, reason, shape) -> Recipe:
        from .engine import plan_relight

        s = self.settings
        try:
            plan = plan_relight(
                s.source,
                s.target,
                space=s.space,
                method=s.method,
                input_space=space,
                coefficients=s.coefficients,
                alpha=s.alpha,
                blend=s.blend,
                config=self.config,
                shape=shape,
            )
        except UsageError:
            raise
        except ValueError as exc:  # the engine's: an unknown light or method, a light map it cannot read
            raise UsageError(safe_text(exc)) from None
        cs = self.config.getColorSpace(space)
        interop = cs.getInteropID() if cs is not None and hasattr(cs, "getInteropID") else None
        attributes = {
            "relight:method": plan.method,
            "relight:from": f"{plan.source.name} {list(map(float, plan.source.rgb))}",
            "relight:to": f"{plan.target.name} {list(map(float, plan.target.rgb))}",
            "relight:space": plan.space.name,
        }
        return Recipe(
            matrix=plan.matrix,
            interop=interop or None,
            attributes=attributes,
            warnings=tuple(plan.plan.warnings),
            description=f"input space: {space} ({reason})\n{plan.describe()}",
            plan=plan,
            any_shape=plan.source.map is None and plan.target.map is None,
        )


def probe(path: str, planner: Planner) -> None:
    """Plan for ``path`` from its header alone (no pixels read), so that workers get the plan ready."""
    import OpenImageIO as oiio

    from .io import colour_channel_groups

    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        oiio.geterror()
        return
    try:
        spec = oiio.ImageSpec(inp.spec())
        space, reason = planner.space_of(spec, inp.format_name(), path)
        subimage = 0
        while inp.seek_subimage(subimage, 0):
            part = inp.spec()
            if colour_channel_groups(part):
                planner.recipe(space, reason, (part.height, part.width), path)
            subimage += 1
    finally:
        inp.close()


def relight_file(task: Task, planner: Planner, *, overwrite: bool = False, make_folders: bool = False) -> Recipe:
    """Read ``task.source``, relight every colour group of every part, write ``task.output`` atomically.

    Returns the recipe of the first colour part (what the manifest's parameter digest is made from).

    A single-part scanline EXR relit by one matrix is streamed band by band (:func:`relight.io.stream_image`);
    anything else is read whole, relit part by part, and written back.
    """
    from .io import colour_channel_groups, read_header, read_image, stream_image, streamable, write_image

    format_name, specs = read_header(task.source)
    if make_folders:
        Path(task.output).parent.mkdir(parents=True, exist_ok=True)
    if streamable(format_name, specs) and colour_channel_groups(specs[0]):
        space, reason = planner.space_of(specs[0], format_name, task.source)
        recipe = planner.recipe(space, reason, (specs[0].height, specs[0].width), task.source)
        if recipe.matrix is not None:
            groups = [idx for _, idx in colour_channel_groups(specs[0])]

            def relight_band(band):
                for idx in groups:
                    recipe.apply(band, idx)

            stream_image(
                task.source,
                task.output,
                relight_band,
                overwrite=overwrite,
                color_interop_id=recipe.interop,
                attributes=recipe.attributes,
            )
            return recipe
    image = read_image(task.source)
    space, reason = planner.space_of(image.parts[0].spec, image.format_name, task.source)
    first = None
    for part in image.parts:
        groups = colour_channel_groups(part.spec)
        if not groups:
            continue
        recipe = planner.recipe(space, reason, part.pixels.shape[:2], task.source)
        first = first or recipe
        for _, idx in groups:
            recipe.apply(part.pixels, idx)
    write_image(task.output, image, overwrite=overwrite, color_interop_id=first.interop, attributes=first.attributes)
    return first


def recipe_for(path, planner: Planner) -> Recipe | None:
    """The recipe :func:`relight_file` would use for ``path``'s first colour part, from its header."""
    from .io import colour_channel_groups, read_header

    format_name, specs = read_header(path)
    space, reason = planner.space_of(specs[0], format_name, path)
    for spec in specs:
        if colour_channel_groups(spec):
            return planner.recipe(space, reason, (spec.height, spec.width), path)
    return None
