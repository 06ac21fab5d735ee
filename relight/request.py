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

__all__ = ["RelightRequest", "parse_rgb"]


@dataclass(frozen=True)
class RelightRequest:
    """Relight from ``source`` to ``target`` with ``method`` in the working space ``space``.

    ``source`` and ``target`` take every form of :func:`relight.illuminants.resolve` (an r,g,b triple or
    text, a name, a CCT such as ``3200K``, an SPD or image-map file). ``input_space`` is the pixels' own
    colour space (default: the working space, or a file's metadata). ``coefficients`` (a preset or a
    space whose computed coefficients to use), ``alpha`` (section 6 transfer) and ``blend`` control the
    bilinear method only. ``config`` is an OCIO config file (default: OCIO's built-in studio config).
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

    def checked(self, *, files: bool = True) -> RelightRequest:
        """This request with its method's canonical name, or a :class:`UsageError` naming the bad field.

        ``files=False`` refuses lights that are files (SPDs, image maps): what a service must not open.
        """
        from .coefficients import PRESETS, is_preset
        from .methods import get as get_method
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
            working_space(self.space, config=config)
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
        return dataclasses.replace(self, method=method, alpha=alpha)
