"""The light from a neutral region of the plate (a grey card, a white wall): ``X,Y,W,H`` in data-window pixels.

The region's pixels are averaged (a trimmed mean by brightness, :data:`TRIM` of each tail) and their
spread reported: how far their colours stray from the mean (degrees, median and 95th percentile) and how
much their level varies. A region outside the data window, empty, of non-finite pixels or with no positive
luminance is a :class:`relight.errors.LightNotMeasured`; text that is not four integers a
:class:`relight.errors.UsageError`. Whether the surface is grey is the user's word: a region whose colours
spread beyond :data:`UNIFORM_DEG` is a warning, not an error.
"""

from __future__ import annotations

import re

import numpy as np

from ..errors import LightNotMeasured, UsageError
from .reading import angle_deg, reading
from .stats import at_maximum, plate_maximum, trimmed_mean

TRIM = 0.05
#: A region whose pixels' colours stray beyond this (95th percentile, degrees) is reported as not uniform.
UNIFORM_DEG = 5.0
#: Pixels at the plate's maximum in a channel beyond this fraction of the region: a clipped region.
CLIPPED_FRACTION = 0.02


def parse_region(text: str) -> tuple[int, int, int, int]:
    """``X,Y,W,H`` (non-negative integers, W and H at least 1) from text, or a :class:`UsageError`.

    >>> parse_region("10, 20, 30, 40")
    (10, 20, 30, 40)
    """
    fields = [f for f in re.split(r"[,\s]+", str(text).strip()) if f]
    if len(fields) != 4 or not all(re.fullmatch(r"[0-9]+", f) for f in fields):
        raise UsageError(f"a region is X,Y,W,H: four non-negative integers in pixels, got {text!r}")
    x, y, w, h = (int(f) for f in fields)
    if w < 1 or h < 1:
        raise UsageError(f"region {text!r}: its width and height must be at least 1 pixel")
    return x, y, w, h


def measure_region(pixels: np.ndarray, region, space, *, name: str = "the image"):
    """The :class:`relight.light.LightReading` of the region ``(x, y, w, h)`` of ``pixels``."""
    x, y, w, h = parse_region(region) if isinstance(region, str) else (int(v) for v in region)
    height, width = pixels.shape[:2]
    text = f"{x},{y},{w},{h}"
    if x + w > width or y + h > height or min(x, y) < 0:
        raise LightNotMeasured(f"region {text} is outside the data window of {name} ({width}x{height} pixels)")
    values = pixels[y : y + h, x : x + w, :3].reshape(-1, 3).astype(np.float64)
    bad = int(np.count_nonzero(~np.all(np.isfinite(values), axis=-1)))
    if bad:
        raise LightNotMeasured(f"region {text} of {name} holds {bad} non-finite pixel(s) (NaN or Inf) of {len(values)}")
    luminance = space.rgb_to_xyz[1]
    mean, kept = trimmed_mean(values, luminance, TRIM)
    level = float(mean @ luminance)
    if not level > 0:
        raise LightNotMeasured(f"region {text} of {name} is black (mean luminance {level:.3g}): no light to measure")
    clipped = float(np.mean(at_maximum(values, plate_maximum(pixels))))
    with np.errstate(all="ignore"):
        angles = angle_deg(kept, mean)
    angles = angles[np.isfinite(angles)]
    median_deg, p95_deg = (float(np.percentile(angles, q)) for q in (50, 95)) if angles.size else (0.0, 0.0)
    level_spread = float(np.std(kept @ luminance) / level)
    warnings = []
    if clipped >= CLIPPED_FRACTION:
        warnings.append(f"region {text}: {100 * clipped:.0f}% of its pixels are at the plate's maximum (clipped)")
    if p95_deg > UNIFORM_DEG:
        warnings.append(
            f"region {text} is not uniform: its pixels' colours stray {p95_deg:.1f}° from their mean (95th "
            f"percentile; tolerance {UNIFORM_DEG:g}°); is it neutral?"
        )
    details = {
        "region": [x, y, w, h],
        "pixels": len(values),
        "spread_deg_median": median_deg,
        "spread_deg_p95": p95_deg,
        "spread_luminance": level_spread,
        "clipped_fraction": clipped,
        "level": level,
    }
    return reading(mean, space, "region", details, warnings)
