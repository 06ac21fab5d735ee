"""The light from a ColorChecker Classic in the plate: found by OpenCV's mcc detector, read from the linear pixels.

OpenCV's Macbeth chart detector (``cv2.mcc.CCheckerDetector``, chart type ``MCC24``) wants an 8-bit BGR
image: it runs on an encoded copy of the plate (scaled so that its bright pixels reach 1, clipped,
sRGB-encoded, at most :data:`DETECT_SIDE` pixels on its long side; a few exposures are tried, since a chart
may be darker or brighter than the plate around it). The detector gives the patches' positions in the
chart's reading order (dark skin first); a homography from the chart's flat layout
(:mod:`relight.light.reference`) through them gives the chart's corners and each patch's quadrilateral.

Each patch is then read from the LINEAR plate, inside the central :data:`INNER` of its side (away from its
edges and the detector's error): non-finite pixels dropped, a trimmed mean (:data:`TRIM` of each tail by
brightness). A patch whose pixels reach the plate's own maximum in a channel is ``clipped``; one whose
pixels spread beyond :data:`NOISY` of its level (or too few pixels) is ``noisy``: both are rejected.

The light comes from the neutral row: each channel of the light is the least-squares scale from the
neutral patches' reference values (their measured spectra under D65, where the light is 1, 1, 1) to their
measured values, which allows for the patches not being perfectly grey. The neutral patches' own estimates
disagreeing beyond :data:`UNEVEN_LUMINANCE` or :data:`UNEVEN_DEG` is a warning: the chart is lit unevenly.
Every patch's ΔE00 (the chart white-balanced by the light with Bradford, exposure matched on the neutral
row, against its reference under D65) is reported, as darktable shows its fit's; a candidate whose patches
do not look like a ColorChecker (:data:`MAX_MEAN_DE00`) is no chart, never a guess.

The ColorChecker Digital SG (``cv2.mcc.SG140``) is not read: its layout is not in the reference here.
"""

from __future__ import annotations

import functools
import time

import numpy as np

from ..errors import LightNotMeasured
from .reading import ChartReading, angle_deg, reading
from .reference import CHART_SPECTRA, GAP_MM, NEUTRALS, PATCH_MM, outline_mm, patch_centres_mm, reference_rgb
from .stats import at_maximum, plate_maximum, trimmed_mean

#: The long side of the encoded copy the detector runs on: the detector's time grows with the pixels, the
#: patches stay tens of pixels wide at this size, and the patches are read from the full-size plate.
DETECT_SIDE = 2048
#: Exposures of the copy tried, as factors of the one that maps the 99th percentile to 1.
EXPOSURES = (1.0, 4.0, 0.25, 16.0)
#: The part of a patch's side read, centred; the fraction of each tail dropped from its pixels.
INNER, TRIM = 0.5, 0.1
#: A patch is clipped when this fraction of its pixels reach the plate's maximum in a channel.
CLIPPED_FRACTION = 0.02
#: A patch is noisy when its pixels' standard deviation exceeds this fraction of its luminance, or when
#: fewer than MIN_PIXELS pixels lie inside it.
NOISY, MIN_PIXELS = 0.25, 9
#: Uneven lighting: the neutral patches' luminance estimates spread (max - min over mean), or their
#: colours spread (degrees from the light), beyond these. Chosen on training lights (CIE A, D, FL):
#: evenly lit plates stay under a third of each (benchmarks/study_light.py prints the spreads).
UNEVEN_LUMINANCE, UNEVEN_DEG = 0.08, 1.5
#: A candidate whose used patches differ from the reference by more than this mean ΔE00 is not a chart.
MAX_MEAN_DE00 = 15.0


@functools.lru_cache(maxsize=1)
def _srgb_table() -> np.ndarray:
    """8-bit sRGB codes of 4096 linear levels in [0, 1]: a table lookup instead of a power per pixel."""
    x = np.linspace(0.0, 1.0, 4096)
    return (255 * np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055) + 0.5).astype(np.uint8)


def encoded_copy(pixels: np.ndarray, gain: float) -> np.ndarray:
    """8-bit BGR sRGB-encoded copy of linear RGB pixels times ``gain`` (NaN and negatives black)."""
    import cv2

    x = np.asarray(pixels[..., :3], dtype=np.float32) * np.float32(gain * 4095)
    np.nan_to_num(x, copy=False, nan=0.0, posinf=4095.0, neginf=0.0)
    np.clip(x, 0.0, 4095.0, out=x)
    return cv2.cvtColor(_srgb_table()[x.astype(np.uint16)], cv2.COLOR_RGB2BGR)


def _downscaled(pixels: np.ndarray) -> tuple[np.ndarray, float]:
    """A copy at most DETECT_SIDE pixels long (a NaN or Inf spoils only the few pixels it is averaged into)."""
    import cv2

    h, w = pixels.shape[:2]
    scale = min(1.0, DETECT_SIDE / max(h, w))
    if scale == 1.0:
        return pixels, 1.0
    size = (max(1, round(w * scale)), max(1, round(h * scale)))
    return cv2.resize(pixels, size, interpolation=cv2.INTER_AREA), w / size[0]


def detect(pixels: np.ndarray):
    """The 24 patch centres (24, 2) in plate pixels, in reading order, and the detector's cost; or None."""
    import cv2

    small, scale = _downscaled(np.ascontiguousarray(pixels[..., :3], dtype=np.float32))
    bright = small.max(axis=-1)
    bright = bright[np.isfinite(bright) & (bright > 0)]
    if bright.size == 0:
        return None
    base = 1.0 / float(np.percentile(bright, 99))
    for factor in EXPOSURES:
        detector = cv2.mcc.CCheckerDetector_create()
        detector.setColorChartType(cv2.mcc.MCC24)
        if not detector.process(encoded_copy(small, base * factor), 1):
            continue
        checker = detector.getBestColorChecker()
        quads = np.asarray(checker.getColorCharts(), dtype=np.float64).reshape(-1, 4, 2)
        if quads.shape[0] != 24:
            continue
        # the detector's coordinates are those of pixel centres of the copy: back to the plate's
        centres = (quads.mean(axis=1) + 0.5) * scale - 0.5
        return centres, float(checker.getCost())
    return None


def _homography(centres: np.ndarray) -> np.ndarray:
    import cv2

    h, _ = cv2.findHomography(patch_centres_mm(), centres, 0)
    return h


def refine(pixels: np.ndarray, h: np.ndarray) -> np.ndarray:
    """A better homography of the flat chart, from the patches' own centroids on the full-size plate.

    The detector runs on a smaller, encoded copy and its patch positions are off by a few per cent of the
    chart; on the linear plate each patch is the connected set of pixels of its colour around its
    predicted centre (within a tolerance from the centre's own spread, in log RGB). A patch whose set is
    not about a patch's area (the black patch melts into the frame) is left out, and the homography is
    fitted again through the others (RANSAC); with too few, ``h`` is kept.
    """
    import cv2

    centres = _project(h, patch_centres_mm())
    pitch_px = float(np.median(np.linalg.norm(np.diff(centres.reshape(4, 6, 2), axis=1), axis=-1)))
    expected = (pitch_px * PATCH_MM / (PATCH_MM + GAP_MM)) ** 2
    if pitch_px < 8:
        return h
    height, width = pixels.shape[:2]
    reach = int(0.8 * pitch_px)
    core = max(1, int(0.15 * pitch_px))
    found, model = [], []
    for (cx, cy), mm in zip(centres, patch_centres_mm(), strict=True):
        x0, y0 = int(cx) - reach, int(cy) - reach
        x1, y1 = int(cx) + reach + 1, int(cy) + reach + 1
        if x0 < 0 or y0 < 0 or x1 > width or y1 > height:
            continue
        window = np.log(np.maximum(np.nan_to_num(pixels[y0:y1, x0:x1, :3].astype(np.float32), nan=0.0), 1e-6))
        centre = window[reach - core : reach + core + 1, reach - core : reach + core + 1].reshape(-1, 3)
        median = np.median(centre, axis=0)
        tol = np.maximum(0.08, 6 * 1.4826 * np.median(np.abs(centre - median), axis=0))
        mask = np.all(np.abs(window - median) <= tol, axis=-1).astype(np.uint8)
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
        _, labels, stats, centroids = cv2.connectedComponentsWithStats(mask, connectivity=4)
        label = labels[reach, reach]
        if label == 0:
            continue
        x, y, w, hh, area = stats[label]
        touches = x == 0 or y == 0 or x + w >= mask.shape[1] or y + hh >= mask.shape[0]
        if touches or not 0.7 * expected <= area <= 1.3 * expected:
            continue
        found.append(centroids[label] + (x0, y0))
        model.append(mm)
    if len(found) < 8:
        return h
    better, inliers = cv2.findHomography(np.array(model), np.array(found), cv2.RANSAC, 0.05 * pitch_px)
    return better if better is not None and int(inliers.sum()) >= 8 else h


def _project(h: np.ndarray, points_mm: np.ndarray) -> np.ndarray:
    p = np.c_[points_mm, np.ones(len(points_mm))] @ h.T
    return p[:, :2] / p[:, 2:]


def patch_quads(h: np.ndarray, inner: float = INNER) -> np.ndarray:
    """(24, 4, 2) the read part of each patch in plate pixels, from the homography ``h`` of the flat chart."""
    half = inner * PATCH_MM / 2
    square = np.array([[-half, -half], [half, -half], [half, half], [-half, half]])
    return np.stack([_project(h, c + square) for c in patch_centres_mm()])


def _patch_pixels(pixels: np.ndarray, quad: np.ndarray) -> np.ndarray:
    """The pixels (N, 3) whose centres lie inside ``quad``, as float64."""
    import cv2

    height, width = pixels.shape[:2]
    x0, y0 = np.maximum(np.floor(quad.min(axis=0)).astype(int), 0)
    x1, y1 = np.minimum(np.ceil(quad.max(axis=0)).astype(int) + 1, (width, height))
    if x1 <= x0 or y1 <= y0:
        return np.empty((0, 3))
    mask = np.zeros((y1 - y0, x1 - x0), np.uint8)
    cv2.fillConvexPoly(mask, np.round((quad - (x0, y0)) * 16).astype(np.int32), 1, cv2.LINE_8, 4)
    return pixels[y0:y1, x0:x1, :3][mask.astype(bool)].astype(np.float64)


def sample(pixels: np.ndarray, quads: np.ndarray, luminance: np.ndarray) -> tuple[np.ndarray, tuple, np.ndarray]:
    """Each patch's trimmed mean (24, 3), its flag ("", "clipped", "noisy") and relative noise (24,)."""
    top = plate_maximum(pixels)
    means, flags, noise = np.full((24, 3), np.nan), [], np.full(24, np.nan)
    for i, quad in enumerate(quads):
        values = _patch_pixels(pixels, quad)
        values = values[np.all(np.isfinite(values), axis=-1)]
        if len(values) < MIN_PIXELS:
            flags.append("noisy")
            continue
        if np.mean(at_maximum(values, top)) >= CLIPPED_FRACTION:
            flags.append("clipped")
            continue
        mean, kept = trimmed_mean(values, luminance, TRIM)
        level = float(mean @ luminance)
        spread = float(np.std(kept @ luminance)) / level if level > 0 else np.inf
        noise[i] = spread
        if not spread <= NOISY:
            flags.append("noisy")
            continue
        means[i] = mean
        flags.append("")
    return means, tuple(flags), noise


def delta_e00(patches: np.ndarray, light_rgb: np.ndarray, space) -> tuple[np.ndarray, float]:
    """Each patch's ΔE00 against the reference under D65, once white-balanced from ``light_rgb`` (Bradford)
    and scaled to the reference on the neutral row; and that scale (the plate's exposure)."""
    import colour

    from ..spaces import bradford

    white = space.rgb_to_xyz @ np.ones(3)
    adapt = bradford(space.rgb_to_xyz @ light_rgb, white)
    xyz = patches @ (adapt @ space.rgb_to_xyz).T
    ref = reference_rgb(space) @ space.rgb_to_xyz.T
    used = [i for i in NEUTRALS if np.all(np.isfinite(xyz[i]))]
    scale = float(xyz[used, 1] @ ref[used, 1] / (xyz[used, 1] @ xyz[used, 1]))
    wxy = colour.XYZ_to_xy(white)
    lab = colour.XYZ_to_Lab(xyz * scale, wxy)
    return np.asarray(colour.delta_E(lab, colour.XYZ_to_Lab(ref, wxy), method="CIE 2000")), scale


def neutral_light(patches: np.ndarray, space) -> tuple[np.ndarray, list[int], np.ndarray]:
    """The light (3,) from the neutral row's usable patches, which they are, and each one's own estimate."""
    ref = reference_rgb(space)
    used = [i for i in NEUTRALS if np.all(np.isfinite(patches[i]))]
    if not used:
        return np.full(3, np.nan), used, np.empty((0, 3))
    m, r = patches[used], ref[used]
    light = np.sum(m * r, axis=0) / np.sum(r * r, axis=0)
    return light, used, m / r


def measure_chart(pixels: np.ndarray, space, *, name: str = "the image"):
    """The :class:`relight.light.LightReading` of the ColorChecker in ``pixels``, or a
    :class:`relight.errors.LightNotMeasured` when there is none."""
    start = time.perf_counter()
    found = detect(pixels)
    seconds = time.perf_counter() - start
    if found is None:
        raise LightNotMeasured(f"no ColorChecker found in {name} (OpenCV mcc, MCC24, at {len(EXPOSURES)} exposures)")
    centres, cost = found
    h = refine(pixels, _homography(centres))
    luminance = space.rgb_to_xyz[1]
    patches, flags, noise = sample(pixels, patch_quads(h), luminance)
    light, used, own = neutral_light(patches, space)
    corners = _project(h, outline_mm())
    where = "at " + " ".join(f"{x:.0f},{y:.0f}" for x, y in corners)
    if not used:
        raise LightNotMeasured(f"the ColorChecker in {name} ({where}) has no usable neutral patch: {_named(flags)}")
    light = light / float(luminance @ light)
    de, exposure = delta_e00(patches, light, space)
    valid = np.isfinite(de)
    if not np.mean(de[valid]) <= MAX_MEAN_DE00:
        raise LightNotMeasured(
            f"no ColorChecker found in {name}: a candidate {where} does not match its colours "
            f"(mean ΔE00 {np.mean(de[valid]):.1f} > {MAX_MEAN_DE00:g})"
        )
    levels = (own @ luminance) / np.mean(own @ luminance)
    lum_spread = float(levels.max() - levels.min())
    deg_spread = float(angle_deg(own, light).max())
    warnings = []
    if any(flags):
        warnings.append(f"patches rejected: {_named(flags)}")
    if lum_spread > UNEVEN_LUMINANCE or deg_spread > UNEVEN_DEG:
        warnings.append(
            f"the chart looks unevenly lit: its neutral patches disagree by {100 * lum_spread:.0f}% in level "
            f"and {deg_spread:.2f}° in colour (tolerance {100 * UNEVEN_LUMINANCE:.0f}%, {UNEVEN_DEG:g}°)"
        )
    chart = ChartReading(corners=corners, patches=patches, flags=flags, reference_name=CHART_SPECTRA)
    details = {
        "corners": corners,
        "patches": patches,
        "flags": list(flags),
        "delta_e00": de,
        "delta_e00_mean": float(np.mean(de[valid])),
        "delta_e00_max": float(np.max(de[valid])),
        "neutral_patches": [i + 1 for i in used],
        "neutral_spread_luminance": lum_spread,
        "neutral_spread_deg": deg_spread,
        "patch_noise": noise,
        "exposure": exposure,
        "reference": CHART_SPECTRA,
        "detector_cost": cost,
        "detect_seconds": seconds,
    }
    return reading(light, space, "chart", details, warnings, chart)


PATCH_NAMES = (
    "dark skin", "light skin", "blue sky", "foliage", "blue flower", "bluish green",
    "orange", "purplish blue", "moderate red", "purple", "yellow green", "orange yellow",
    "blue", "green", "red", "yellow", "magenta", "cyan",
    "white 9.5", "neutral 8", "neutral 6.5", "neutral 5", "neutral 3.5", "black 2",
)  # fmt: skip


def _named(flags) -> str:
    return ", ".join(f"{i + 1} {PATCH_NAMES[i]} ({f})" for i, f in enumerate(flags) if f)
