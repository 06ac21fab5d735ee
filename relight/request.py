"""One relight request: the lights, method, working space, coefficients and options, declared once.

The command line (``relight apply``, ``relight ocio export``), the batch runner, the OCIO export, the
HTTP service and :func:`relight.relight` all build a :class:`RelightRequest` and check it with
:meth:`RelightRequest.checked`; nothing else declares these options. A request is frozen and
picklable: it is what goes to worker processes, and its fields (as ``dataclasses.asdict``) are what
the resume manifest's parameter digest is made from. :func:`relight.engine.plan_request` plans it.

Checking is cheap (names are looked up, the lights resolved, no method planned) and uses only public
functions of the modules that own each name; ``r,g,b`` text is read by
:func:`relight.colorimetry.illuminants.parse_rgb`, the one parser of it. The lights go through the one light check
(:mod:`relight.colorimetry.guard`) that the engine runs again when it plans, so a front refuses a bad
light before it reads a file, with the message the engine would give.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from relight.colorimetry import guard
from relight.colorimetry.illuminants import SPD_SUFFIXES, check_form, parse_rgb

from .errors import UnknownName, UsageError

__all__ = ["LUMINANCE_RANGE", "NEGATIVE_POLICIES", "RelightRequest", "check_lights", "parse_rgb"]

#: The luminance range of a light: :data:`relight.colorimetry.guard.LUMINANCE_RANGE`.
LUMINANCE_RANGE = guard.LUMINANCE_RANGE


@dataclass(frozen=True)
class RelightRequest:
    """Relight from ``source`` to ``target`` with ``method`` in the working space ``space``.

    ``source`` and ``target`` take every form of :func:`relight.colorimetry.illuminants.resolve` (an r,g,b triple or
    text, a name, a CCT such as ``3200K``, an SPD or image-map file). ``input_space`` is the pixels' own
    colour space (default: the working space, or a file's metadata). ``coefficients`` (a preset or a
    space whose computed coefficients to use), ``alpha`` (section 6 transfer) and ``blend`` control the
    bilinear method only. ``config`` is an OCIO config file (default: OCIO's built-in studio config).
    For files: ``layers`` (relight exactly the layers these glob patterns match) and ``skip_layers``
    (treat those as data) override the layer policy (:mod:`relight.files.layers`); ``allow_loss`` names the
    losses an output may have (:data:`LOSS_KINDS`), each refused otherwise. ``negative``:
    keep, clamp or soft-clip the relit pixels' negative channels (:data:`NEGATIVE_POLICIES`). ``chart``: the
    plate's chart as measured (:class:`relight.methods.chart.Chart`, or its 24x3 patches), which chart-fit
    needs and the other methods ignore.
    """

    source: object
    target: object
    space: str = "lin_rec709"
    method: str = "bilinear"
    input_space: str | None = None
    coefficients: str | None = None
    alpha: tuple | None = None
    blend: float | None = None
    config: str | None = None
    layers: tuple[str, ...] | None = None
    skip_layers: tuple[str, ...] = ()
    allow_loss: tuple[str, ...] = ()
    negative: str = "keep"
    compression: str | None = None  # an EXR output's compression (--compression; relight.files.headers)
    chart: object = None

    def checked(self, *, files: bool = True) -> RelightRequest:
        """This request with its method's canonical name, or a :class:`UsageError` naming the bad field.

        ``files=False`` refuses lights that are files (SPDs, image maps): what a service must not open.
        """
        from relight.colorimetry.spaces import load_config, working_space
        from relight.maths.coefficients import PRESETS, is_preset

        from .methods import get as get_method

        if self.alpha is not None and self.blend is not None:
            raise UsageError("alpha and blend exclude each other")
        alpha = parse_rgb(",".join(map(str, self.alpha)), "alpha") if self.alpha is not None else None
        if self.blend is not None and not math.isfinite(float(self.blend)):
            raise UsageError(f"blend must be a finite number, got {self.blend!r}")
        guard.check_controls(alpha, self.blend)
        for what, light in (("from", self.source), ("to", self.target)):
            check_form(light, files=files, what=what)
        try:
            config = load_config(self.config)
            method = get_method(self.method).name
            space = working_space(self.space, config=config)
            if self.input_space is not None and config.getColorSpace(str(self.input_space)) is None:
                raise UnknownName(
                    f"unknown input colour space {self.input_space!r} in {config.getName() or 'the config'}"
                )
            if self.coefficients is not None and not is_preset(self.coefficients):
                try:
                    working_space(self.coefficients, config=config)
                except ValueError as exc:
                    presets = ", ".join(PRESETS)
                    raise UnknownName(f"coefficients: {str(exc).splitlines()[0]} (or a preset: {presets})") from None
        except UsageError:
            raise
        except ValueError as exc:  # the owners' own ValueErrors: unknown names
            raise UnknownName(str(exc).splitlines()[0]) from None
        if method != "bilinear" and (self.coefficients is not None or alpha is not None or self.blend is not None):
            raise UsageError("coefficients, alpha and blend control the bilinear method only")
        check_lights(self.source, self.target, space, method, files=files)
        chart = _chart(self.chart, method)
        return dataclasses.replace(
            self,
            method=method,
            alpha=alpha,
            layers=parse_patterns(self.layers) if self.layers is not None else None,
            skip_layers=parse_patterns(self.skip_layers),
            allow_loss=parse_allow_loss(self.allow_loss),
            negative=_negative_policy(self.negative),
            chart=chart,
        )


#: The losses an output may be allowed (``--allow-loss``); :mod:`relight.files.outputs` finds them.
LOSS_KINDS = ("alpha", "channels", "clip", "compression", "overflow", "quantise")


def parse_allow_loss(values) -> tuple[str, ...]:
    """``--allow-loss`` values (comma-separated, repeatable; ``all``) -> kinds, or a UsageError."""
    kinds = []
    for value in [values] if isinstance(values, str) else list(values or ()):
        for kind in str(value).split(","):
            kind = {"quantize": "quantise", "": None}.get(kind.strip(), kind.strip())
            if kind == "all":
                kinds.extend(LOSS_KINDS)
            elif kind in LOSS_KINDS:
                kinds.append(kind)
            elif kind is not None:
                raise UsageError(f"--allow-loss: unknown kind {kind!r}; kinds: {', '.join(LOSS_KINDS)}, all")
    return tuple(k for k in LOSS_KINDS if k in kinds)


def parse_patterns(values) -> tuple[str, ...]:
    """``["crypto*,P", "N"]`` (repeated flags, each a comma-separated list) -> ``("crypto*", "P", "N")``."""
    if values is None:
        return ()
    if isinstance(values, str):
        values = [values]
    return tuple(p.strip() for v in values for p in str(v).split(",") if p.strip())


def _chart(chart, method: str):
    """The request's chart as a :class:`relight.methods.chart.Chart` (or None), or a :class:`UsageError`: a
    malformed chart, or a method that needs a chart without one."""
    from .methods import get as get_method
    from .methods.chart import NEEDS_CHART, Chart

    if chart is not None and not isinstance(chart, Chart):
        chart = Chart(chart)
    if chart is None and get_method(method).needs == "chart":
        raise UsageError(f"{method} {NEEDS_CHART}")
    return chart


#: What a relight may do with negative channels of its output (see :func:`relight.engine.limit_negatives`).
NEGATIVE_POLICIES = ("keep", "clamp", "soft-clip")


def _negative_policy(policy) -> str:
    """The policy for negative channels, or a :class:`UsageError`."""
    if policy not in NEGATIVE_POLICIES:
        raise UsageError(f"negative must be one of {', '.join(NEGATIVE_POLICIES)}, got {policy!r}")
    return policy


def check_lights(source, target, space, method: str, *, files: bool = True) -> tuple[str, ...]:
    """The one light check of :mod:`relight.colorimetry.guard` (what the engine runs when it plans), on lights
    as a request gives them: warnings, or an :class:`~relight.errors.UnstableRelight` (a
    :class:`UsageError`). Lights that are image maps are checked when the engine reads them."""
    from relight.colorimetry.illuminants import resolve

    from .methods import Context
    from .methods import get as get_method

    resolved = []
    for what, light in (("from", source), ("to", target)):
        form = check_form(light, files=files, what=what)
        if form == "map" or (form == "file" and not str(light).lower().endswith(SPD_SUFFIXES)):
            return ()
        try:
            resolved.append(resolve(light, space))
        except UsageError:
            raise
        except ValueError as exc:  # an SPD file or spectrum that is no light
            raise UsageError(f"{what}: {str(exc).splitlines()[0]}") from None
    method_obj = get_method(method)
    ctx = Context(space)
    check = None if method_obj.check is None else (lambda s, t: method_obj.check(s, t, ctx))
    return guard.check_lights(*resolved, space, cmfs=ctx.cmfs, method_check=check)
