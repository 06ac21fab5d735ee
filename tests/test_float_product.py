"""One matrix on three float channels in place (relight.maths.float_product): the stated order of the float32
sum, planes and interleaved views alike, the band edges, and the non-finite rules."""

from __future__ import annotations

import numpy as np
import pytest

from relight.maths import float_product as fp

M = np.array([[1.678017, 0.358028, 0.006568], [0.080992, 0.937324, 0.024012], [-0.024057, -0.042473, 0.147848]])


def image(h: int, w: int, seed: int = 2004) -> np.ndarray:
    """(h, w, 3) float32 values over many magnitudes, both signs."""
    rng = np.random.default_rng(seed)
    return (rng.standard_normal((h, w, 3)) * 10.0 ** rng.integers(-6, 6, (h, w, 3))).astype(np.float32)


def in_order(px: np.ndarray, m) -> np.ndarray:
    """The stated sum, pixel by pixel in float32: (m0 r + m1 g) + m2 b, the matrix rounded to float32."""
    mt = np.asarray(m).astype(np.float32)
    r, g, b = (px[..., k] for k in range(3))
    return np.stack([(mt[i, 0] * r + mt[i, 1] * g) + mt[i, 2] * b for i in range(3)], axis=-1)


def planes_of(px: np.ndarray) -> list[np.ndarray]:
    return [px[..., k].copy() for k in range(3)]  # copies (a 1x1 slice would be a view of px)


@pytest.mark.parametrize("shape", [(37, 53), (3, 70_001), (1, 1)])  # band edges; a row wider than a band
def test_planes_get_the_stated_float32_sum_bit_for_bit(shape):
    px = image(*shape)
    planes = planes_of(px)
    fp.relight_float_channels(planes, M)
    assert np.array_equal(np.stack(planes, axis=-1).view(np.uint32), in_order(px, M).view(np.uint32))
    ref = px.astype(np.float64) @ M.T  # and close to the float64 product, relative to the largest term
    scale = np.abs(px.astype(np.float64)).max(axis=-1, keepdims=True) * np.abs(M).max()
    assert np.all(np.abs(np.stack(planes, axis=-1) - ref) <= 4 * 2.0**-24 * scale)


def test_interleaved_views_are_relit_in_place_and_other_channels_kept():
    px = image(20, 300, seed=5)
    rgba = np.concatenate([px, px[..., :1] * 0.5], axis=-1)
    alpha = rgba[..., 3].copy()
    fp.relight_float_channels([rgba[..., k] for k in range(3)], M)
    assert np.array_equal(rgba[..., :3].view(np.uint32), in_order(px, M).view(np.uint32))
    assert np.array_equal(rgba[..., 3], alpha)


def test_non_finite_values_keep_their_channel_or_their_pixel():
    px = np.full((4, 5, 3), 0.5, np.float32)
    px[0, 0, 0], px[1, 1, 1], px[2, 2, 2] = np.nan, np.inf, -np.inf
    full = planes_of(px)
    fp.relight_float_channels(full, M)
    full = np.stack(full, axis=-1)
    for y, x in [(0, 0), (1, 1), (2, 2)]:
        assert np.array_equal(full[y, x].view(np.uint32), px[y, x].view(np.uint32))  # the whole colour as it was
    assert np.allclose(full[3, 4], M @ [0.5, 0.5, 0.5], rtol=1e-6)
    diag = planes_of(px)
    fp.relight_float_channels(diag, np.diag([2.0, -1.0, 3.0]))
    diag = np.stack(diag, axis=-1)
    assert np.isnan(diag[0, 0, 0]) and diag[0, 0, 1] == -0.5 and diag[0, 0, 2] == 1.5  # that channel alone kept
    assert np.isposinf(diag[1, 1, 1]) and np.isneginf(diag[2, 2, 2])  # Inf times -1 would be -Inf


def test_a_finite_value_past_the_range_is_inf():
    px = np.full((2, 2, 3), 3e38, np.float32)
    planes = planes_of(px)
    fp.relight_float_channels(planes, np.eye(3) * 2)
    assert np.isposinf(np.stack(planes)).all()


def test_the_watch_sees_every_relit_pixel_once():
    px = image(41, 3000, seed=9)
    seen = []
    fp.relight_float_channels(planes_of(px), M, watch=lambda rgb: seen.append(rgb.copy()))
    assert all(b.shape[1:] == (3000, 3) for b in seen)
    assert np.array_equal(np.concatenate(seen).view(np.uint32), in_order(px, M).view(np.uint32))


def test_refuses_channels_of_different_shapes():
    with pytest.raises(ValueError):
        fp.relight_float_channels([np.ones((2, 3), np.float32)] * 2 + [np.ones((2, 4), np.float32)], M)
