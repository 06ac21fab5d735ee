"""What a measurement of the light gives: :class:`LightReading` (and :class:`ChartReading` for a chart).

Plain data, as a chart tool returns it: the light's RGB in the working space at luminance Y = 1 (the
form every illuminant argument of relight accepts), its chromaticity, CCT and Duv (Ohno 2013, as
``relight illuminants`` lists them), where it came from, and what the method found (``details``, JSON
values only) with its warnings.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import LightNotMeasured


@dataclass(frozen=True, eq=False)
class ChartReading:
    """A ColorChecker found in a plate.

    ``corners`` (4, 2) float pixel coordinates (x, y) of the chart's outer corners, top-left, top-right,
    bottom-right, bottom-left as the chart is printed (dark skin at the top-left); ``patches`` (24, 3)
    each patch's robust mean linear RGB in the working space, row by row from dark skin (NaN where the
    patch was rejected); ``flags`` one string per patch: "" (used), "clipped" or "noisy";
    ``reference_name`` the colour-science ColorChecker dataset the chart is read against
    (``colour.SDS_COLOURCHECKERS[reference_name]``).
    """

    corners: np.ndarray
    patches: np.ndarray
    flags: tuple[str, ...]
    reference_name: str


@dataclass(frozen=True, eq=False)
class LightReading:
    """The light of a plate: ``rgb`` (3,) in the working space with Y = 1; ``xy`` (2,) CIE 1931; ``cct`` (K)
    and ``duv`` (Ohno 2013; NaN outside its range); ``source`` ("chart", "region", "estimate:grey-edge");
    ``details`` (JSON values only: lists, numbers, None for NaN); ``warnings``; ``chart`` the
    :class:`ChartReading` for a chart."""

    rgb: np.ndarray
    xy: np.ndarray
    cct: float
    duv: float
    source: str
    details: dict = field(default_factory=dict)
    warnings: tuple[str, ...] = ()
    chart: ChartReading | None = None

    def to_json(self) -> dict:
        """One JSON object: rgb, xy, cct, duv, source, warnings and details (chart corners, patches...)."""
        return {
            "rgb": _plain(self.rgb),
            "xy": _plain(self.xy),
            "cct": _plain(self.cct),
            "duv": _plain(self.duv),
            "source": self.source,
            "warnings": list(self.warnings),
            "details": _plain(self.details),
        }

    def triple(self) -> str:
        """The light as ``r,g,b`` text, as ``--from`` takes it."""
        return ",".join(f"{float(v):.6g}" for v in self.rgb)


def _plain(value):
    """JSON values only: arrays to lists, NaN and Inf to None."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_plain(v) for v in (value.tolist() if isinstance(value, np.ndarray) else value)]
    if isinstance(value, (np.floating, float)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def angle_deg(a, b) -> np.ndarray:
    """The angle in degrees between RGB vectors ``a`` and ``b`` (..., 3): the colour-constancy literature's
    recovery error, blind to intensity."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    cos = np.sum(a * b, -1) / (np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1))
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def reading(rgb, space, source: str, details=None, warnings=(), chart=None) -> LightReading:
    """A :class:`LightReading` for the light ``rgb`` measured in ``space`` (a WorkingSpace): scaled to Y = 1,
    with its chromaticity, CCT and Duv. A light with no positive luminance is a :class:`LightNotMeasured`."""
    rgb = np.asarray(rgb, dtype=np.float64).reshape(3)
    y = float(space.rgb_to_xyz[1] @ rgb) if np.all(np.isfinite(rgb)) else math.nan
    if not y > 0:
        raise LightNotMeasured(f"{source}: the measured light has no positive luminance (r,g,b {rgb.tolist()})")
    rgb = rgb / y
    xyz = space.rgb_to_xyz @ rgb
    xy = xyz[:2] / xyz.sum()
    cct, duv = cct_duv(xy)
    rgb.flags.writeable = False
    xy.flags.writeable = False
    return LightReading(rgb, xy, cct, duv, source, _plain(dict(details or {})), tuple(warnings), chart)


def cct_duv(xy) -> tuple[float, float]:
    """CCT (K) and Duv of a chromaticity by Ohno (2013); NaN, NaN where the method has no answer."""
    import warnings

    import colour

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            cct, duv = colour.uv_to_CCT(colour.xy_to_UCS_uv(np.asarray(xy, float)), method="Ohno 2013")
    except Exception:  # outside the method's tables: no CCT, not an error of the light
        return math.nan, math.nan
    return (float(cct), float(duv)) if math.isfinite(cct) else (math.nan, math.nan)
