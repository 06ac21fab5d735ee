"""The old light from the plate: a ColorChecker, a neutral region, or the image's own statistics.

>>> reading = measure(pixels, "chart")                # doctest: +SKIP
>>> reading.rgb, reading.cct, reading.chart.corners    # doctest: +SKIP

``how`` is one of ``"chart"`` (:mod:`relight.light.chart`), ``"region:X,Y,W,H"`` (:mod:`.region`, pixels
of the data window), ``"estimate"`` or ``"estimate:METHOD"`` (:mod:`.estimate`). The answer is a
:class:`LightReading` whose ``rgb`` (Y = 1 in the working space) is a light every relight accepts. A plate
that does not give the light asked for is a :class:`relight.errors.LightNotMeasured`, never a guess.

Tier: above the methods, below the request; imports maths, colorimetry, methods and errors only.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..errors import UsageError

if TYPE_CHECKING:
    from .reading import ChartReading, LightReading, angle_deg

__all__ = ["HOW_FORMS", "ChartReading", "LightReading", "angle_deg", "check_how", "is_plate_light", "measure"]

HOW_FORMS = "chart, region:X,Y,W,H or estimate[:METHOD]"


def __getattr__(name: str):
    """The readings' types, imported when first asked for (``relight apply`` asks only :func:`is_plate_light`)."""
    if name in ("ChartReading", "LightReading", "angle_deg"):
        from . import reading

        return getattr(reading, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def is_plate_light(text) -> bool:
    """Whether a light argument asks for the light measured from the plate (chart, region:..., estimate...)."""
    if not isinstance(text, str):
        return False
    head = text.strip().lower().split(":", 1)[0]
    return head in ("chart", "region", "estimate")


def check_how(how: str) -> tuple[str, object]:
    """``how`` parsed: ("chart", None), ("region", (x, y, w, h)) or ("estimate", canonical estimator name),
    or a :class:`relight.errors.UsageError` (an unknown estimator: :class:`relight.errors.UnknownName`)."""
    from .estimate import estimator_name
    from .region import parse_region

    if not isinstance(how, str):
        raise UsageError(f"how to measure the light is text ({HOW_FORMS}), got {type(how).__name__}")
    kind, _, arg = how.strip().partition(":")
    kind = kind.strip().lower()
    if kind == "chart" and not arg:
        return "chart", None
    if kind == "region":
        return "region", parse_region(arg)
    if kind == "estimate":
        return "estimate", estimator_name(arg.strip() or None)
    raise UsageError(f"measure the light from {HOW_FORMS}, got {how!r}")


def measure(pixels, how: str, *, space="lin_rec709", name: str = "the image") -> LightReading:
    """The light of a plate.

    Parameters
    ----------
    pixels : numpy.ndarray
        (H, W, >=3) linear RGB in the working space ``space`` (the first three channels are read).
    how : str
        ``"chart"``, ``"region:X,Y,W,H"``, ``"estimate"`` or ``"estimate:METHOD"`` (grey-world,
        shades-of-grey, grey-edge, white-patch, bright-pixels).
    space : str or relight.colorimetry.spaces.WorkingSpace
        The working space the pixels are in, and the light's.
    name : str
        What to call the image in errors and warnings (a file name).

    Raises
    ------
    relight.errors.UsageError
        A malformed ``how``, an unknown estimator or space, pixels that are not (H, W, >=3).
    relight.errors.LightNotMeasured
        No chart found, a region outside the data window or of non-finite pixels, nothing to estimate from.
    """
    kind, arg = check_how(how)
    pixels = np.asarray(pixels)
    if pixels.ndim != 3 or pixels.shape[2] < 3 or pixels.shape[0] < 1 or pixels.shape[1] < 1:
        raise UsageError(f"pixels must be (height, width, 3 or more channels), got shape {pixels.shape}")
    if not np.issubdtype(pixels.dtype, np.floating):
        raise UsageError(f"pixels must be linear floats, got {pixels.dtype}")
    if isinstance(space, str):
        from relight.colorimetry.spaces import working_space

        space = working_space(space)
    if kind == "chart":
        from .chart import measure_chart

        return measure_chart(pixels, space, name=name)
    if kind == "region":
        from .region import measure_region

        return measure_region(pixels, arg, space, name=name)
    from .estimate import measure_estimate

    return measure_estimate(pixels, arg, space, name=name)
