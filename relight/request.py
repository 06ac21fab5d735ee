"""One relight request: the lights, method, working space, coefficients and options, declared once.

The command line (``relight apply``, ``relight ocio export``), the batch runner, the OCIO export, the
HTTP service and :func:`relight.relight` all build a :class:`RelightRequest` and check it with
:meth:`RelightRequest.checked`; nothing else declares these options. A request is frozen and
picklable: it is what goes to worker processes, and its fields (as ``dataclasses.asdict``) are what
the resume manifest's parameter digest is made from. :func:`relight.engine.plan_request` plans it.

Checking is cheap (names are looked up, nothing is computed) and uses only public functions of the
modules that own each name; ``r,g,b`` text is read by :func:`relight.illuminants.parse_rgb`, the one
parser of it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from .errors import UnknownName, UsageError
from .illuminants import check_form, parse_rgb

__all__ = ["LUMINANCE_RANGE", "NEGATIVE_POLICIES", "RelightRequest", "check_lights", "parse_rgb"]

#: The luminance Y a light given as r,g,b may have (in its working space, where D65 and every named or
#: spectral light have Y = 1), and the largest magnitude of each of its components. A relight scales the
#: pixels by Y_to / Y_from: beyond this, lights such as 1e-30,1e-30,1e-30 or 1e308,1e308,1e308 give Inf
#: or NaN pixels (and CLFs), not a relight.
LUMINANCE_RANGE = (1e-6, 1e6)


@dataclass(frozen=True)
class RelightRequest:
    """Relight from ``source`` to ``target`` with ``method`` in the working space ``space``.

    ``source`` and ``target`` take every form of :func:`relight.illuminants.resolve` (an r,g,b triple or
    text, a name, a CCT such as ``3200K``, an SPD or image-map file). ``input_space`` is the pixels' own
    colour space (default: the working space, or a file's metadata). ``coefficients`` (a preset or a
    space whose computed coefficients to use), ``alpha`` (section 6 transfer) and ``blend`` control the
    bilinear method only. ``config`` is an OCIO config file (default: OCIO's built-in studio config).
    For files: ``layers`` (relight exactly the layers these glob patterns match) and ``skip_layers``
    (treat those as data) override the layer policy (:mod:`relight.layers`); ``allow_loss`` names the
    losses an output may have (:data:`relight.outputs.LOSS_KINDS`), each refused otherwise. ``negative``:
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
    chart: object = None

    def checked(self, *, files: bool = True) -> RelightRequest:
        """This request with its method's canonical name, or a :class:`UsageError` naming the bad field.

        ``files=False`` refuses lights that are files (SPDs, image maps): what a service must not open.
        """
        from .coefficients import PRESETS, is_preset
        from .layers import parse_patterns
        from .methods import get as get_method
        from .outputs import parse_allow_loss
        from .spaces import load_config, working_space

        if self.alpha is not None and self.blend is not None:
            raise UsageError("alpha and blend exclude each other")
        alpha = parse_rgb(",".join(map(str, self.alpha)), "alpha") if self.alpha is not None else None
        if self.blend is not None and not math.isfinite(float(self.blend)):
            raise UsageError(f"blend must be a finite number, got {self.blend!r}")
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
        check_lights(self.source, self.target, space, method)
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


def _triple(light):
    """The r,g,b of a light given as three numbers (text, sequence or array), else None."""
    import numpy as np

    if isinstance(light, str):
        try:
            return np.array(parse_rgb(light), dtype=np.float64)
        except UsageError:
            return None
    if isinstance(light, (tuple, list)) or (isinstance(light, np.ndarray) and light.ndim <= 1):
        return np.array(light, dtype=np.float64).reshape(3)
    return None


def check_lights(source, target, space, method: str) -> None:
    """:class:`UsageError` unless both lights are fit for the relight: an r,g,b light has finite components
    within ±``LUMINANCE_RANGE[1]`` and a luminance within :data:`LUMINANCE_RANGE` (names, CCTs and spectra
    are normalised to Y = 1); and a division channel by channel (``classical``) is held to ⊘'s conditioning
    policy: below :data:`relight.operators.DEFAULT_THRESHOLD` it would blow a channel up, and it has no
    regularised form (``bilinear`` regularises its quotient there, with a warning)."""
    import numpy as np

    low, high = LUMINANCE_RANGE
    for what, light in (("from", source), ("to", target)):
        rgb = _triple(light)
        if rgb is None:
            continue
        with np.errstate(all="ignore"):
            y = float(space.rgb_to_xyz[1] @ rgb)
        if not (np.all(np.isfinite(rgb)) and np.abs(rgb).max() <= high and low <= y <= high):
            raise UsageError(
                f"{what}: light {light!r} has luminance {y:.3g} in {space.name}; a light needs a luminance from "
                f"{low:g} to {high:g} (D65 and named lights have 1) and components within ±{high:g}"
            )
    rgb = _triple(source)
    if method == "classical" and rgb is not None:
        from .coefficients import coefficients
        from .operators import DEFAULT_THRESHOLD, conditioning

        score = float(conditioning(rgb, coefficients("classical")))
        if not score >= DEFAULT_THRESHOLD:
            text = ",".join(f"{float(v):g}" for v in rgb)
            raise UsageError(
                f"from: classical divides channel by channel by {text}, whose conditioning {score:.2g} is below "
                f"{DEFAULT_THRESHOLD:g}: a channel would blow up (bilinear regularises such a quotient)"
            )
