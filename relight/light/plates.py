"""Validation plates: a ColorChecker of measured reflectances under a measured light, in perspective, in clutter.

The one renderer the light study (``benchmarks/study_light.py``) and the tests (``tests/test_light_*.py``)
use, so that what is tested is what is reported. Every surface is uniform, so its colour is computed
spectrally once (light x reflectance through the CIE 1931 observer, :func:`surface_rgb`) and painted: the
chart's 24 patches (colour-science's ``BabelColor Average`` spectra, the reference the light module reads
a chart against), a flat 18 % grey card (the truth of a neutral region), and a background of shapes whose
reflectances are mixtures of the ``ColorChecker N Ohta`` spectra (a training set, DESIGN.md's protocol).
The chart is drawn flat and put in perspective with ``cv2.warpPerspective``; then a smooth neutral shading,
an exposure, photon-like noise and, optionally, a clipping level.

Nothing here is used to relight: it makes inputs with a known truth.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .reference import (
    CHART_MM,
    CHART_SPECTRA,
    PATCH_MM,
    observer_wavelengths,
    patch_centres_mm,
    reflectances,
    surface_rgb,
)

#: The background's reflectances (mixed two by two).
CLUTTER_SPECTRA = "ColorChecker N Ohta"
FRAME_REFLECTANCE = 0.035  # the chart's black frame, spectrally flat
GREY_CARD = 0.18


@dataclass
class Plate:
    """A rendered plate and its truth.

    ``pixels`` (H, W, 3) float32 linear in ``space``; ``light_rgb`` the light's RGB in the space (Y = 1, as
    :func:`relight.illuminants.resolve` gives it); ``corners`` (4, 2) the chart's outer corners in pixels
    (its top-left, top-right, bottom-right, bottom-left as printed); ``centres`` (24, 2) the patches'
    centres; ``patches`` (24, 3) their true values (exposure included, noise and clipping not);
    ``grey_card`` (x, y, w, h) a flat grey surface; ``exposure`` the factor applied.
    """

    pixels: np.ndarray
    light_rgb: np.ndarray
    corners: np.ndarray
    centres: np.ndarray
    patches: np.ndarray
    grey_card: tuple[int, int, int, int]
    exposure: float
    meta: dict = field(default_factory=dict)


def _chart_image(patch_rgb: np.ndarray, frame_rgb: np.ndarray, px_per_mm: float) -> np.ndarray:
    w, h = (round(v * px_per_mm) for v in CHART_MM)
    img = np.empty((h, w, 3), np.float32)
    img[...] = frame_rgb
    half = PATCH_MM * px_per_mm / 2
    for (cx, cy), rgb in zip(patch_centres_mm() * px_per_mm, patch_rgb, strict=True):
        img[round(cy - half) : round(cy + half), round(cx - half) : round(cx + half)] = rgb
    return img


def chart_corners(size, rng, *, scale: float, tilt: float) -> np.ndarray:
    """Four corners of a chart covering about ``scale`` of the plate's width, centred at random, rotated
    and put in perspective by up to ``tilt`` (a fraction of its size)."""
    width, height = size
    cw = scale * width
    ch = cw * CHART_MM[1] / CHART_MM[0]
    cx = rng.uniform(0.5 * cw + 0.05 * width, width - 0.5 * cw - 0.05 * width)
    cy = rng.uniform(0.5 * ch + 0.05 * height, height - 0.5 * ch - 0.05 * height)
    base = np.array([[-cw, -ch], [cw, -ch], [cw, ch], [-cw, ch]]) / 2
    angle = rng.uniform(-0.25, 0.25)
    rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    jitter = rng.uniform(-tilt, tilt, (4, 2)) * np.array([cw, ch])
    return base @ rot.T + jitter + (cx, cy)


def _grey_card(size, corners, rng) -> tuple[int, int, int, int]:
    """A square grey card (x, y, w, h) near the bottom of the plate, clear of the chart."""
    width, height = size
    side = int(0.08 * width)
    y = int(0.92 * height - side)
    for _ in range(100):
        x = int(rng.uniform(0.02, 0.9) * width)
        if not len(corners) or x + side < corners[:, 0].min() - 4 or x > corners[:, 0].max() + 4:
            break
        if y > corners[:, 1].max() + 4 or y + side < corners[:, 1].min() - 4:
            break
    return x, y, side, side


def _background(size, light, space, rng, shapes: int) -> np.ndarray:
    width, height = size
    mix = rng.uniform(0, 1, (shapes, 1))
    spectra = reflectances(CLUTTER_SPECTRA)
    a, b = rng.integers(0, 24, shapes), rng.integers(0, 24, shapes)
    colours = surface_rgb(mix * spectra[a] + (1 - mix) * spectra[b], light, space).astype(np.float32)
    img = np.empty((height, width, 3), np.float32)
    img[...] = surface_rgb(0.35 * spectra[[18, 21]].mean(0, keepdims=True) + 0.1, light, space)[0]
    import cv2

    for colour_rgb in colours:
        x, y = rng.uniform(0, width), rng.uniform(0, height)
        r = rng.uniform(0.02, 0.15) * width
        if rng.uniform() < 0.5:
            cv2.circle(img, (int(x), int(y)), int(r / 2), colour_rgb.tolist(), -1, cv2.LINE_AA)
        else:
            box = cv2.boxPoints(((x, y), (r, r * rng.uniform(0.3, 1.5)), rng.uniform(0, 180)))
            cv2.fillConvexPoly(img, box.astype(np.int32), colour_rgb.tolist(), cv2.LINE_AA)
    return img


def render_plate(
    light,
    *,
    space="lin_rec709",
    size=(1280, 720),
    seed: int = 0,
    scale: float = 0.35,
    tilt: float = 0.08,
    exposure: float = 1.0,
    noise: float = 0.004,
    clip: float | None = None,
    falloff: float = 0.0,
    chart: bool = True,
    shapes: int = 60,
) -> Plate:
    """Render a plate of ``size`` (width, height) lit by ``light`` (a name or a colour-science SD).

    ``noise`` is the standard deviation of the noise at the level of a perfect white, relative to it
    (photon-like: it grows with the square root of the signal, plus a floor); ``clip`` a saturation level
    applied after exposure and noise; ``falloff`` a left-to-right luminance ramp across the chart (0.2:
    its right edge 20 % darker) for uneven lighting; ``chart=False`` a plate without a chart.
    """
    import cv2

    from ..illuminants import resolve
    from ..spaces import working_space

    ws = working_space(space) if isinstance(space, str) else space
    rng = np.random.default_rng(seed)
    width, height = size
    img = _background(size, light, ws, rng, shapes)
    # a smooth neutral shading over the background: scenes are not lit flat
    yy, xx = np.mgrid[0:height, 0:width].astype(np.float32)
    gx, gy = rng.uniform(-0.4, 0.4, 2)
    img *= (1 + gx * (xx / width - 0.5) + gy * (yy / height - 0.5))[..., None]

    corners = chart_corners(size, rng, scale=scale, tilt=tilt) if chart else np.zeros((0, 2))
    card = _grey_card(size, corners, rng)
    cx, cy, card_w, card_h = card
    img[cy : cy + card_h, cx : cx + card_w] = surface_rgb(
        np.full((1, observer_wavelengths().size), GREY_CARD), light, ws
    )[0]

    spectra = reflectances(CHART_SPECTRA)
    patch_rgb = surface_rgb(spectra, light, ws)
    centres = np.zeros((0, 2))
    if chart:
        frame = surface_rgb(np.full((1, spectra.shape[1]), FRAME_REFLECTANCE), light, ws)[0]
        px_per_mm = max(2.0, 1.2 * scale * width / CHART_MM[0])  # drawn finer than it lands, then warped
        flat = _chart_image(patch_rgb, frame, px_per_mm)
        h, w = flat.shape[:2]
        if falloff:
            flat *= np.linspace(1, 1 - falloff, w, dtype=np.float32)[None, :, None]
        src = np.array([[0, 0], [w, 0], [w, h], [0, h]], np.float32)
        homography = cv2.getPerspectiveTransform(src, corners.astype(np.float32))
        warped = cv2.warpPerspective(flat, homography, size, flags=cv2.INTER_AREA)
        mask = cv2.warpPerspective(np.ones((h, w), np.float32), homography, size, flags=cv2.INTER_LINEAR)[..., None]
        img = img * (1 - mask) + warped * mask
        mm = np.c_[patch_centres_mm() * px_per_mm, np.ones(24)] @ homography.T
        centres = mm[:, :2] / mm[:, 2:]
        if falloff:  # the truth of each patch follows the ramp at its centre
            ramp = 1 - falloff * patch_centres_mm()[:, 0] / CHART_MM[0]
            patch_rgb = patch_rgb * ramp[:, None]

    img *= exposure
    white_level = exposure  # a perfect white's luminance
    if noise:
        sigma = noise * np.sqrt(white_level * np.maximum(img, 0)) + 0.1 * noise * white_level
        img += (rng.standard_normal(img.shape, dtype=np.float32) * sigma).astype(np.float32)
    if clip is not None:
        np.minimum(img, clip, out=img)
    return Plate(
        pixels=img.astype(np.float32, copy=False),
        light_rgb=np.asarray(resolve(light, ws).rgb, float),
        corners=corners,
        centres=centres,
        patches=patch_rgb * exposure,
        grey_card=card,
        exposure=exposure,
        meta={"light": light if isinstance(light, str) else getattr(light, "name", "spectrum"), "space": ws.name},
    )
