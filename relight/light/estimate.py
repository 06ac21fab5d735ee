"""The light from the image itself, when it holds no reference: classic colour-constancy estimators.

Each estimator is one function of the plate's usable pixels: finite, not at the plate's maximum in any
channel (clipped pixels carry no colour of the light), read on a copy of at most :data:`MAX_PIXELS` pixels
(a regular subsampling: the estimates are statistics of the whole image). They are the classical
baselines of the colour-constancy literature (Gijsenij, Gevers & van de Weijer 2011, "Computational Color
Constancy: Survey and Experiments", IEEE TIP 20(9)); all assume that something in the scene averages to
grey, and none is right for a scene that does not.

The confidence of an estimate is how well the estimators agree: ``exp(-d / CONFIDENCE_DEG)`` where ``d`` is
the median angle between this estimate and the others. It is a warning sign, not a probability: it is
high when the scene is varied and the light is the only common cast, and low when a dominant surface
colour pulls each estimator its own way.
"""

from __future__ import annotations

import math
import re

import numpy as np

from ..errors import LightNotMeasured, UnknownName
from .reading import angle_deg, reading
from .stats import at_maximum, plate_maximum

MAX_PIXELS = 1_000_000
#: The Minkowski norm of shades of grey and grey edge, and grey edge's Gaussian scale (pixels of the
#: subsampled copy): the values Finlayson & Trezzi and van de Weijer et al. report as good in general.
MINKOWSKI_P, EDGE_SIGMA = 6.0, 2.0
#: The brightest fraction of the pixels averaged by bright pixels (Joze et al. 2012 use 2 %).
BRIGHT_FRACTION = 0.02
#: White patch's per-channel maximum, taken as this percentile to survive noise and hot pixels.
WHITE_PERCENTILE = 99.9
CONFIDENCE_DEG = 5.0
#: The estimator ``estimate`` means without a name: first-order grey edge, the best of these baselines
#: in the survey above.
DEFAULT = "grey-edge"


def grey_world(pixels: np.ndarray, usable: np.ndarray) -> np.ndarray:
    """The mean of the image: the scene averages to grey.

    References: G. Buchsbaum (1980), "A spatial processor model for object colour perception", Journal
    of the Franklin Institute 310(1), 1-26.
    """
    return pixels[usable].mean(axis=0)


def shades_of_grey(pixels: np.ndarray, usable: np.ndarray, p: float = MINKOWSKI_P) -> np.ndarray:
    """The Minkowski p-norm mean of the image (p = 1: grey world; p -> inf: white patch).

    References: G. D. Finlayson and E. Trezzi (2004), "Shades of Gray and Colour Constancy", Proc. IS&T/SID
    12th Color Imaging Conference, 37-41.
    """
    values = np.maximum(pixels[usable], 0.0)
    top = values.max(axis=0)
    top[top == 0] = 1.0
    return top * np.mean((values / top) ** p, axis=0) ** (1.0 / p)


def grey_edge(pixels: np.ndarray, usable: np.ndarray, p: float = MINKOWSKI_P, sigma: float = EDGE_SIGMA) -> np.ndarray:
    """The Minkowski p-norm of each channel's gradient magnitude after a Gaussian of scale sigma: the
    differences between surfaces average to grey (first-order grey edge).

    References: J. van de Weijer, T. Gevers and A. Gijsenij (2007), "Edge-Based Color Constancy", IEEE
    Transactions on Image Processing 16(9), 2207-2214.
    """
    import cv2

    image = np.where(usable[..., None], pixels, 0.0).astype(np.float32)
    blurred = cv2.GaussianBlur(image, (0, 0), sigma)
    gx = cv2.Sobel(blurred, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(blurred, cv2.CV_32F, 0, 1, ksize=3)
    magnitude = np.sqrt(gx * gx + gy * gy)
    reach = 2 * math.ceil(3 * sigma) + 3  # an edge this near an unusable pixel is an edge of the mask
    near_bad = cv2.dilate((~usable).astype(np.uint8), np.ones((reach, reach), np.uint8)).astype(bool)
    values = magnitude[~near_bad].astype(np.float64)
    if len(values) == 0:
        return np.full(3, np.nan)
    top = values.max(axis=0)
    top[top == 0] = 1.0
    return top * np.mean((values / top) ** p, axis=0) ** (1.0 / p)


def white_patch(pixels: np.ndarray, usable: np.ndarray) -> np.ndarray:
    """Each channel's maximum (here its 99.9th percentile): something in the scene is white.

    References: E. H. Land and J. J. McCann (1971), "Lightness and Retinex Theory", Journal of the Optical
    Society of America 61(1), 1-11.
    """
    return np.percentile(pixels[usable], WHITE_PERCENTILE, axis=0)


def bright_pixels(pixels: np.ndarray, usable: np.ndarray) -> np.ndarray:
    """The mean of the brightest 2 % of the pixels (by the sum of their channels).

    References: H. R. V. Joze, M. S. Drew, G. D. Finlayson and P. A. T. Rey (2012), "The Role of Bright
    Pixels in Illumination Estimation", Proc. IS&T 20th Color and Imaging Conference, 41-46.
    """
    values = pixels[usable]
    brightness = values.sum(axis=-1)
    count = max(1, int(len(values) * BRIGHT_FRACTION))
    return values[np.argpartition(brightness, len(values) - count)[-count:]].mean(axis=0)


ESTIMATORS = {
    "grey-world": grey_world,
    "shades-of-grey": shades_of_grey,
    "grey-edge": grey_edge,
    "white-patch": white_patch,
    "bright-pixels": bright_pixels,
}


def estimator_name(text: str | None) -> str:
    """The canonical estimator name for ``text`` (case, spaces, "gray" and punctuation ignored), or an
    :class:`relight.errors.UnknownName` listing them; None or "" is :data:`DEFAULT`."""
    if not text:
        return DEFAULT
    key = re.sub(r"[^a-z]", "", str(text).lower().replace("gray", "grey"))
    for name in ESTIMATORS:
        if name.replace("-", "") == key:
            return name
    raise UnknownName(f"unknown estimator {text!r}; one of {', '.join(ESTIMATORS)}")


def _usable(pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The subsampled copy (h, w, 3) float64 and its usable pixels (h, w)."""
    step = max(1, math.ceil(math.sqrt(pixels.shape[0] * pixels.shape[1] / MAX_PIXELS)))
    small = np.asarray(pixels[::step, ::step, :3], dtype=np.float64)
    finite = np.all(np.isfinite(small), axis=-1)
    clipped = at_maximum(small, plate_maximum(small)) & finite
    # a channel at its maximum in many pixels is a clip level; a single brightest pixel is not
    usable = finite & ~(clipped if np.mean(clipped) > 1e-4 else np.zeros_like(clipped))
    return small, usable


def measure_estimate(pixels: np.ndarray, method: str | None, space, *, name: str = "the image"):
    """The :class:`relight.light.LightReading` of ``method`` (an estimator name; None: :data:`DEFAULT`),
    with every estimator's answer and the confidence in ``details``."""
    method = estimator_name(method)
    small, usable = _usable(pixels)
    if np.count_nonzero(usable) < 16:
        raise LightNotMeasured(f"{name} has too few usable pixels (finite, not clipped) to estimate its light")
    luminance = space.rgb_to_xyz[1]
    answers = {}
    with np.errstate(all="ignore"):
        for key, estimator in ESTIMATORS.items():
            rgb = np.asarray(estimator(small, usable), dtype=np.float64)
            y = float(luminance @ rgb)
            answers[key] = rgb / y if np.all(np.isfinite(rgb)) and y > 0 else np.full(3, np.nan)
    chosen = answers[method]
    if not np.all(np.isfinite(chosen)):
        raise LightNotMeasured(f"{method} finds no light in {name} (its answer has no positive luminance)")
    others = [angle_deg(chosen, v) for k, v in answers.items() if k != method and np.all(np.isfinite(v))]
    agreement = float(np.median(others)) if others else math.nan
    confidence = math.exp(-agreement / CONFIDENCE_DEG) if others else 0.0
    warnings = []
    if confidence < 0.5:
        warnings.append(
            f"low confidence {confidence:.2f}: the estimators disagree by {agreement:.1f}° (median); the scene "
            "may not average to grey"
        )
    details = {
        "method": method,
        "confidence": confidence,
        "agreement_deg": agreement,
        "estimates": {k: v for k, v in answers.items()},
        "pixels_used": int(np.count_nonzero(usable)),
    }
    return reading(chosen, space, f"estimate:{method}", details, warnings)
