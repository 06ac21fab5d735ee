"""The two statistics every reading of the plate uses: the plate's own maximum (where clipping sits) and a
trimmed mean."""

from __future__ import annotations

import numpy as np


def plate_maximum(pixels: np.ndarray) -> np.ndarray:
    """(3,) each channel's largest finite value in the plate: a clipped pixel sits at it.

    A reduction along the short channel axis is slow in numpy (0.6 s on a 4K plate); over rows of 1024
    pixels it is one fast pass (10 ms). NaN is ignored; an Inf takes the slow way round.
    """
    flat = pixels[..., :3].reshape(-1, 3)
    n = len(flat) // 1024 * 1024
    top = np.fmax.reduce(flat[:n].reshape(-1, 3072), axis=0).reshape(-1, 3) if n else flat[:0]
    top = np.fmax.reduce(np.vstack([top, flat[n:], np.full((1, 3), -np.inf, flat.dtype)]), axis=0)
    if not np.all(np.isfinite(top)):
        top = np.max(np.where(np.isfinite(flat), flat, -np.inf), axis=0)
    return top.astype(np.float64)


def at_maximum(values: np.ndarray, top: np.ndarray) -> np.ndarray:
    """(N,) whether each pixel (N, 3) reaches the plate's maximum in a channel (within float rounding)."""
    return np.any(values >= top * (1 - 1e-4), axis=-1)


def trimmed_mean(values: np.ndarray, weights: np.ndarray, trim: float) -> tuple[np.ndarray, np.ndarray]:
    """The mean of pixels (N, 3) without the ``trim`` fraction at each end by brightness (``values @
    weights``), and the pixels kept."""
    order = np.argsort(values @ weights)
    cut = int(len(values) * trim)
    kept = values[order[cut : len(values) - cut]]
    return kept.mean(axis=0), kept
