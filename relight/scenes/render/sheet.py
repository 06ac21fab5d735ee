"""Images out: EXR through OpenImageIO, ΔE00 statistics, and the comparison sheet (PNG).

ΔE00 compares each RGB method with the spectral reference in CIELAB; the same exposure is used for
all images: Lab's white is D65 scaled to the 99th percentile luminance of the reference's lit,
non-emitting pixels, so the numbers do not depend on the light's absolute radiance.
"""

from __future__ import annotations

import sys

import numpy as np


def write_exr(path: str, rgb: np.ndarray, attributes: dict | None = None, overwrite: bool = False) -> None:
    """Write a float32 RGB EXR (ZIP)."""
    import OpenImageIO as oiio

    rgb = np.ascontiguousarray(rgb, dtype="f4")
    spec = oiio.ImageSpec(rgb.shape[1], rgb.shape[0], rgb.shape[2], "float")
    spec.attribute("compression", "zip")
    for key, val in (attributes or {}).items():
        spec.attribute(f"relight:{key}", str(val))
    _write(path, rgb, spec, overwrite)


def _write(path, pixels, spec, overwrite: bool = False):
    """Through relight.files.io, so scene images get the guarantees of `relight apply` (atomic, no partial file)."""
    from relight.files.io import Image, Part, write_image

    write_image(path, Image(path, "", [Part(spec, pixels)]), overwrite=overwrite)


def reference_white(ref: np.ndarray, mask: np.ndarray, cm) -> float:
    """The luminance Lab's white is scaled to: the 99th percentile Y of the reference in ``mask``."""
    y = cm.xyz(ref[mask])[:, 1]
    return float(np.percentile(y, 99)) if y.size else 1.0


def delta_e_stats(de: np.ndarray) -> dict:
    return {"mean": float(de.mean()), "p95": float(np.percentile(de, 95)), "max": float(de.max())}


def compare(images: dict, reference: str, mask: np.ndarray, cm) -> tuple[dict, dict]:
    """ΔE00 maps (0 outside ``mask``) and statistics over ``mask`` of each image against ``reference``."""
    ref = images[reference]
    white_y = reference_white(ref, mask, cm)
    maps, stats = {}, {}
    for name, img in images.items():
        if name == reference:
            continue
        de = np.zeros(mask.shape)
        de[mask] = cm.delta_e00(img[mask], ref[mask], white_y)
        maps[name], stats[name] = de, delta_e_stats(de[mask])
    return maps, stats


def per_surface(de: np.ndarray, surface: np.ndarray, mask: np.ndarray, names) -> dict:
    """{surface name: {mean, max}} of a ΔE00 map over the pixels of ``mask`` showing each surface."""
    out = {}
    for i, name in enumerate(names):
        at = mask & (surface == i)
        if at.any():
            out[name] = {"mean": float(de[at].mean()), "max": float(de[at].max())}
    return out


def _display(rgb: np.ndarray, exposure: float) -> np.ndarray:
    """Linear RGB -> sRGB-encoded [0, 1] for the PNG sheet."""
    x = np.clip(rgb * exposure, 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)


def _heat(de: np.ndarray, top: float) -> np.ndarray:
    """ΔE00 as a black -> red -> yellow -> white ramp, saturating at ``top``."""
    t = np.clip(de / top, 0, 1)[..., None]
    return np.clip(np.concatenate([3 * t, 3 * t - 1, 3 * t - 2], axis=-1), 0, 1)


def write_sheet(
    path: str, images: dict, maps: dict, exposure: float, de_top: float = 10.0, overwrite: bool = False
) -> None:
    """classical | bilinear | spectral | ΔE00 maps, side by side, as an 8-bit sRGB PNG."""
    import OpenImageIO as oiio

    tiles = [_display(img, exposure) for img in images.values()] + [_heat(m, de_top) for m in maps.values()]
    gap = np.ones((tiles[0].shape[0], 4, 3))
    sheet = np.concatenate([x for t in tiles for x in (t, gap)][:-1], axis=1).astype("f4")
    spec = oiio.ImageSpec(sheet.shape[1], sheet.shape[0], 3, "uint8")
    spec.attribute("relight:columns", " | ".join([*images, *(f"dE00 {k} (0..{de_top:g})" for k in maps)]))
    _write(path, np.ascontiguousarray(sheet), spec, overwrite)


def progress(message: str) -> None:
    print(f"relight: {message}", file=sys.stderr, flush=True)
