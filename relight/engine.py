"""The relighting engine: plan a relight once, then apply it to pixels (paper, section 7.2).

``relight(pixels, source, target, space=..., method=...)`` divides the pixels by the old illuminant and
multiplies them by the new one. With global lights every method is one 3x3 matrix in the working
space; conversions from and to the pixels' own colour space are folded into it when that space is
linear, so the whole relight is one pass of :func:`relight.apply_matrix`. Image-map lights and encoded
colour spaces take the per-pixel path.

Every plan goes through :func:`guarded_plan`, the one place the engine runs the light check of
:mod:`relight.colorimetry.guard`: the API, the command line, the batch runner, the OCIO export and the
service therefore refuse, warn about or short-circuit (a light to itself) the same lights alike.
"""

from __future__ import annotations

import dataclasses
import warnings
from dataclasses import dataclass

import numpy as np

from relight.colorimetry import guard
from relight.maths.operators import DEFAULT_THRESHOLD, apply_matrix

from .errors import RelightWarning, UnstableRelight
from .methods import Context, Plan, coefficients_for, fmt
from .methods import get as get_method
from .request import NEGATIVE_POLICIES, RelightRequest


@dataclass(frozen=True, eq=False)
class RelightPlan:
    """A planned relight: the method's plan in the working space plus the conversions around it."""

    method: str
    space: object  # WorkingSpace
    source: object  # Illuminant
    target: object  # Illuminant
    plan: Plan
    to_working: np.ndarray | None = None  # input space -> working space, when both are linear
    from_working: np.ndarray | None = None
    input_space: str | None = None
    encoded_input: bool = False
    config: object = None  # the OCIO config, for encoded input spaces
    negative: str = "keep"  # what becomes of negative channels of the relit pixels: NEGATIVE_POLICIES

    @property
    def matrix(self) -> np.ndarray | None:
        """The whole relight as one 3x3 matrix on the input pixels, when it is linear."""
        if self.plan.matrix is None or self.encoded_input or self.negative != "keep":  # a clip is not linear
            return None
        if self.to_working is None:
            return self.plan.matrix
        return self.from_working @ self.plan.matrix @ self.to_working

    def describe(self) -> str:
        lines = [
            f"method: {self.method} ({self.plan.description})",
            f"working space: {self.space.name}",
            f"old illuminant: {self.source.name}  rgb {fmt(self.source.rgb)}",
            f"new illuminant: {self.target.name}  rgb {fmt(self.target.rgb)}",
        ]
        if self.input_space:
            lines.append(
                f"pixels in: {self.input_space}{' (encoded: linearised through OCIO)' if self.encoded_input else ''}"
            )
        if self.matrix is not None:
            lines.append("matrix (column vectors, out = M @ in):")
            lines.extend("  " + "  ".join(f"{v: .8f}" for v in row) for row in self.matrix)
        lines.extend(f"warning: {w}" for w in self.plan.warnings)
        return "\n".join(lines)

    def apply(self, pixels, out=None) -> np.ndarray:
        """Relight (..., 3) pixels; float32 stays float32. ``out`` may be ``pixels`` for a global relight."""
        m = self.matrix
        if m is not None:
            return apply_matrix(pixels, m, out=out)
        pixels = np.asarray(pixels)
        dtype = pixels.dtype if pixels.dtype in (np.float32, np.float64) else np.float32
        converted = self.encoded_input or self.to_working is not None  # then work is changed in place
        work = _convert(self, pixels.astype(dtype, copy=converted), inverse=False)
        if self.plan.matrix is not None:
            work = apply_matrix(work, self.plan.matrix, out=work if converted else None)  # never the caller's
        else:
            work = self.plan.per_pixel(work)
        work = limit_negatives(work, self.negative, self.space.rgb_to_xyz[1])
        work = _convert(self, work, inverse=True)
        if out is not None:
            out[...] = work
            return out
        return work


def _convert(rp: RelightPlan, pixels: np.ndarray, inverse: bool) -> np.ndarray:
    """Pixels from their input space into the working space (or back): a matrix, or OCIO's processor
    for an encoded input space."""
    if not rp.encoded_input:
        if rp.to_working is not None:
            return apply_matrix(pixels, rp.from_working if inverse else rp.to_working)
        return pixels
    import PyOpenColorIO as ocio

    src, dst = (rp.space.name, rp.input_space) if inverse else (rp.input_space, rp.space.name)
    cpu = rp.config.getProcessor(src, dst).getDefaultCPUProcessor()
    flat = np.ascontiguousarray(pixels, dtype=np.float32).reshape(-1, 3)
    cpu.apply(ocio.PackedImageDesc(flat, flat.shape[0], 1, 3))
    return flat.reshape(pixels.shape).astype(pixels.dtype, copy=False)


def plan_relight(
    source,
    target,
    *,
    space="lin_rec709",
    method="bilinear",
    input_space=None,
    coefficients=None,
    alpha=None,
    blend=None,
    config=None,
    cmfs="CIE 1931 2 Degree Standard Observer",
    threshold=DEFAULT_THRESHOLD,
    shape=None,
    method_options=None,
    negative="keep",
    chart=None,
) -> RelightPlan:
    """Resolve everything a relight needs, once: the space, the lights, the method's matrix or kernel.

    ``shape`` (height, width) resamples image-map illuminants to the image; ``method_options`` is a
    dict passed to the method (see docs/methods.md); ``chart`` the plate's measured chart
    (:class:`relight.methods.chart.Chart`), for chart-fit.
    """
    from relight.colorimetry.coefficient_table import coefficients as load_coefficients
    from relight.colorimetry.illuminants import resample_map, resolve
    from relight.colorimetry.spaces import is_scene_linear, load_config, working_space
    from relight.maths.coefficients import Coefficients

    cfg = load_config(config)
    ws = working_space(space, config=cfg)
    src, dst = resolve(source, ws, cmfs=cmfs), resolve(target, ws, cmfs=cmfs)
    if shape is not None:
        src, dst = (_fit_map(light, shape, resample_map) for light in (src, dst))
    method_obj = get_method(method)
    k = coefficients
    if isinstance(k, str):
        k = load_coefficients(k, cmfs=cmfs, config=cfg)
    if (coefficients is not None or alpha is not None or blend is not None) and method_obj.name != "bilinear":
        raise ValueError("coefficients, alpha and blend control the bilinear method only")
    guard.check_controls(alpha, blend)
    if alpha is not None or blend is not None:
        k = k if isinstance(k, Coefficients) else coefficients_for(Context(ws, cmfs=cmfs))
        k = k.with_transfer(alpha) if alpha is not None else k.blend(blend)
    ctx = Context(ws, coefficients=k, threshold=threshold, cmfs=cmfs, options=dict(method_options or {}), chart=chart)
    plan = guarded_plan(method_obj, src, dst, ctx)

    if negative not in NEGATIVE_POLICIES:
        raise ValueError(f"negative must be one of {', '.join(NEGATIVE_POLICIES)}, got {negative!r}")
    rp = dict(method=method_obj.name, space=ws, source=src, target=dst, plan=plan, config=cfg, negative=negative)
    if input_space is not None:
        cs = cfg.getColorSpace(str(input_space))
        if cs is None:
            raise ValueError(f"unknown input colour space {input_space!r} in {cfg.getName() or 'the config'}")
        if cs.getName() != ws.name:
            rp["input_space"] = cs.getName()
            if is_scene_linear(cs, cfg):  # with the config: spaces without an encoding (v1, Blender) too
                to_working = np.linalg.inv(ws.rgb_to_xyz) @ working_space(cs.getName(), config=cfg).rgb_to_xyz
                rp.update(to_working=to_working, from_working=np.linalg.inv(to_working))
            else:
                rp["encoded_input"] = True
    return RelightPlan(**rp)


def guarded_plan(method, source, target, ctx: Context) -> Plan:
    """``method``'s plan for two resolved lights, through the one light check
    (:mod:`relight.colorimetry.guard`): each light checked, a light to itself the identity (exactly, for
    every method), the method's own conditioning test, no raw numpy error, the plan's grey gain checked.
    Warnings go into ``plan.warnings``; a refusal is an :class:`~relight.errors.UnstableRelight`."""
    notes = guard.check_lights(source, target, ctx.space, cmfs=ctx.cmfs)  # the method's own check: in its plan
    if guard.same_light(source, target):
        return Plan(f"identity: the old and new lights are the same light ({source.name})", np.eye(3), None, notes)
    try:
        plan = method.plan(source, target, ctx)
    except np.linalg.LinAlgError as exc:  # a safety net: every method tests its own conditioning first
        raise UnstableRelight(
            f"{method.name} cannot relight from {guard.label(source)} to {guard.label(target)} in {ctx.space.name}: "
            f"its fit is singular ({exc}); use {guard.BOUNDED}"
        ) from None
    notes += tuple(plan.warnings) + guard.check_plan(plan, source, target, ctx.space, method.name)
    return dataclasses.replace(plan, warnings=tuple(dict.fromkeys(notes)))


_REQUESTS = object()  # plan_request's input_space when not given: the request's own


def plan_request(request: RelightRequest, *, input_space=_REQUESTS, shape=None, config=None, **options) -> RelightPlan:
    """:func:`plan_relight` for a :class:`relight.request.RelightRequest`, for pixels in ``input_space``
    (default: the request's; None: the working space's); ``config``: an OCIO config already loaded, used
    instead of ``request.config``."""
    return plan_relight(
        request.source,
        request.target,
        space=request.space,
        method=request.method,
        input_space=request.input_space if input_space is _REQUESTS else input_space,
        coefficients=request.coefficients,
        alpha=request.alpha,
        blend=request.blend,
        config=config if config is not None else request.config,
        shape=shape,
        negative=getattr(request, "negative", "keep"),
        chart=getattr(request, "chart", None),
        **options,
    )


def _fit_map(light, shape, resample_map):
    if light.map is None or tuple(light.map.shape[:2]) == tuple(shape):
        return light
    return dataclasses.replace(light, map=resample_map(light.map, *shape))


def relight(pixels, source, target, *, space="lin_rec709", method="bilinear", out=None, **options) -> np.ndarray:
    """Relight ``pixels`` (..., 3) lit by ``source`` as if lit by ``target``.

    ``pixels`` are in the working space ``space`` unless ``input_space=`` names another colour space
    of the config. Illuminants take every form of :func:`relight.colorimetry.illuminants.resolve`. Other options:
    ``method`` (see :func:`relight.methods`), ``coefficients`` (a preset name or ``Coefficients``),
    ``alpha``/``blend`` (bilinear control), ``config``, ``cmfs``, ``threshold``, ``method_options``, ``chart``
    (the plate's chart, for chart-fit).
    """
    fields = {name: options.pop(name) for name in REQUEST_OPTIONS if name in options}
    request = RelightRequest(source, target, space=space, method=method, **fields)
    pixels = np.asarray(pixels)
    shape = pixels.shape[:2] if pixels.ndim == 3 else None
    planned = plan_request(request, shape=shape, **options)
    for note in planned.plan.warnings:  # what the command line prints and the service sends as a header
        warnings.warn(note, RelightWarning, stacklevel=2)
    return planned.apply(pixels, out=out)


#: The options of :func:`relight` that belong to the request; the rest go to the engine (cmfs, threshold...).
REQUEST_OPTIONS = ("input_space", "coefficients", "alpha", "blend", "config", "negative", "chart")

#: Negative channels (⊗ and ⊘ can give them from non-negative inputs; see docs/validation.md), by
#: NEGATIVE_POLICIES: ``keep`` them (the default: outputs are the operators' own), ``clamp`` them to 0, or
#: ``soft-clip``: below a knee t at SOFT_CLIP_KNEE x the pixel's luminance Y, a channel x becomes
#: t·exp((x - t)/t), smooth, positive and scaling with the pixel (a relight of 2c is twice that of c); a
#: pixel of luminance <= 0 becomes black. Applied in the working space, after the method.
#: The soft-clip knee, chosen on the training reflectances and lights (benchmarks/negative_outputs.py).
SOFT_CLIP_KNEE = 0.05


def limit_negatives(rgb: np.ndarray, policy: str, luminance_row) -> np.ndarray:
    """``rgb`` (..., 3) with its negative channels treated by ``policy`` (a new array unless ``keep``)."""
    if policy == "keep":
        return rgb
    if policy == "clamp":
        return np.maximum(rgb, 0)
    y = rgb @ np.asarray(luminance_row, dtype=rgb.dtype)
    knee = (SOFT_CLIP_KNEE * np.maximum(y, 0))[..., None]
    low = rgb < knee
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        soft = knee * np.exp((rgb - knee) / knee)
    return np.where(low, np.where(knee > 0, soft, 0), rgb).astype(rgb.dtype, copy=False)
