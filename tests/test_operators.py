import itertools
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import relight
from relight.maths.operators import operator_matrix

colours = arrays(np.float64, (16, 3), elements=st.floats(0.05, 10.0))


@settings(max_examples=40, deadline=None)
@given(colours, colours)
def test_multiplication_commutes(a, b):
    for k in (relight.coefficients("iso_rgb_rr5227"), relight.coefficients("lin_rec709")):
        np.testing.assert_allclose(relight.multiply(a, b, k), relight.multiply(b, a, k), rtol=1e-12, atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(colours, st.floats(1e-3, 1e3))
def test_white_operand_scales(x, w):
    k = relight.coefficients("lin_rec709")
    np.testing.assert_allclose(relight.multiply(x, np.full(x.shape, w), k), w * x, rtol=1e-10)
    np.testing.assert_allclose(relight.divide(x, np.full(x.shape, w), k), x / w, rtol=1e-10)


def test_divide_inverts_multiply_for_well_conditioned_divisors(K, rng):
    x = rng.random((4000, 3)) * 4
    a = 0.3 + rng.random((4000, 3))
    keep = relight.conditioning(a, K) > 0.05
    assert keep.mean() > 0.5
    y = relight.multiply(x[keep], a[keep], K)
    np.testing.assert_allclose(relight.divide(y, a[keep], K), x[keep], rtol=1e-7, atol=1e-9)


def test_identity_tensor_gives_the_classical_operators(rng):
    k = relight.coefficients("classical")
    a, b = rng.random((64, 3)) + 0.1, rng.random((64, 3))
    np.testing.assert_allclose(relight.multiply(a, b, k), a * b, rtol=1e-15)
    np.testing.assert_allclose(relight.divide(b, a, k), b / a, rtol=1e-12)


def test_float32_stays_float32_and_a_constant_does_not_promote(rec709, rng):
    img = rng.random((8, 5, 3)).astype(np.float32)
    assert relight.multiply(img, [0.2, 0.4, 0.9], rec709).dtype == np.float32
    assert relight.multiply(img, img, rec709).dtype == np.float32
    assert relight.divide(img, img + 1, rec709).dtype == np.float32
    assert relight.multiply(img, img.astype(np.float64), rec709).dtype == np.float64
    assert relight.multiply(np.ones((2, 3), int), [1, 2, 3], rec709).dtype == np.float64  # integers: float64


@pytest.mark.parametrize(
    ("sa", "sb"), [((6, 3), (6, 3)), ((2, 3, 3), (2, 3, 3)), ((2, 3, 3), (3, 3)), ((4, 1, 3), (1, 5, 3))]
)
def test_broadcasting_matches_a_reference_einsum(K, rng, sa, sb):
    a, b = rng.random(sa), rng.random(sb)
    expected = np.einsum("...e,ecd,...d->...c", a, K.K, b)
    np.testing.assert_allclose(relight.multiply(a, b, K), expected, rtol=1e-12)
    c = expected + 0.0
    a_full = np.broadcast_to(a, expected.shape) + 0.5
    np.testing.assert_allclose(relight.multiply(relight.divide(c, a_full, K), a_full, K), c, rtol=1e-6, atol=1e-9)


def test_constant_operand_is_one_matrix_on_every_pixel(K, rng):
    img = rng.random((7, 9, 3)).astype(np.float32)
    light = np.array([0.4, 0.9, 1.0])  # the paper's blue sky (section 7.2)
    m = relight.multiplication_matrix(light, K)
    np.testing.assert_allclose(m, np.einsum("e,ecd->cd", light, K.K))
    per_pixel = relight.multiply(img, np.broadcast_to(light, img.shape).astype(np.float32), K)
    np.testing.assert_allclose(relight.multiply(img, light, K), per_pixel, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(relight.multiply(light, img, K), per_pixel, rtol=1e-5, atol=1e-6)
    d = relight.division_matrix(light, K)
    np.testing.assert_allclose(d @ m, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(relight.divide(img, light, K), img @ d.T.astype(np.float32), rtol=1e-5, atol=1e-6)


def test_apply_matrix_in_place(rng):
    img = rng.random((16, 16, 3)).astype(np.float32)
    m = np.array([[0.9, 0.1, 0.0], [0.05, 1.1, -0.05], [0.0, 0.2, 0.8]])
    expected = img @ m.T.astype(np.float32)
    out = relight.apply_matrix(img, m, out=img)
    assert out is img
    np.testing.assert_allclose(img, expected, rtol=1e-6)


def test_divide_multiply_is_the_composition(K, rng):
    c, a, b = rng.random((3, 500, 3)) + 0.2
    expected = relight.multiply(relight.divide(c, a, K), b, K)
    np.testing.assert_allclose(relight.divide_multiply(c, a, b, K), expected, rtol=1e-9, atol=1e-12)


# --- where ⊘ fails ---------------------------------------------------------------------------------


def _near_singular_divisor(k):
    """A saturated colour on the det = 0 surface, found by bisection along a line in the cube."""
    f = lambda t: np.linalg.det(operator_matrix(np.array([1.0, t, 0.0]), k))  # noqa: E731
    ts = np.linspace(0, 1, 1001)
    signs = np.sign([f(t) for t in ts])
    i = int(np.flatnonzero(np.diff(signs))[0])
    lo, hi = ts[i], ts[i + 1]
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if np.sign(f(mid)) == signs[i] else (lo, mid)
    return np.array([1.0, lo, 0.0])


def test_near_singular_divisors_are_regularised_and_reported(K):
    a = _near_singular_divisor(K)
    assert relight.conditioning(a, K) < 1e-9
    c = np.array([[0.5, 0.4, 0.3], [0.5, 0.4, 0.3]])
    divisors = np.stack([a, [0.5, 0.5, 0.5]])
    out, mask = relight.divide(c, divisors, K, return_mask=True)
    assert mask.tolist() == [True, False]
    assert np.isfinite(out).all() and np.abs(out[0]).max() < 1 / relight.DEFAULT_THRESHOLD
    np.testing.assert_allclose(out[1], c[1] / 0.5)
    # the regularised quotient is the least-squares one: it reproduces the reachable part of c
    m = operator_matrix(a, K)
    residual = m @ out[0] - c[0]
    assert np.linalg.norm(residual) <= np.linalg.norm(m @ (np.linalg.pinv(m) @ c[0]) - c[0]) + 1e-3


def test_constant_ill_conditioned_divisor_warns(K):
    a = _near_singular_divisor(K)
    img = np.full((4, 4, 3), 0.5, np.float32)
    with pytest.warns(relight.IllConditionedWarning, match="ill-conditioned"):
        out, mask = relight.divide(img, a, K, return_mask=True)
    assert mask.all() and np.isfinite(out).all()


def test_the_determinant_changes_sign_inside_the_8bit_cube(K):
    """The paper says ⊘ only fails at (0,0,0) for 8-bit colours; the det takes both signs in the cube."""
    v = np.linspace(0, 1, 18)
    cube = np.stack(np.meshgrid(v, v, v, indexing="ij"), -1).reshape(-1, 3)
    det = np.linalg.det(operator_matrix(cube, K))
    assert (det > 0).any() and (det < 0).any()


def test_zero_divisor_gives_zero_not_inf(K):
    out, mask = relight.divide(np.array([[0.3, 0.2, 0.1]]), np.zeros((1, 3)), K, return_mask=True)
    np.testing.assert_array_equal(out, 0.0)
    assert mask.all()


specials = [-1.0, 0.0, 1.0, -np.inf, np.inf, np.nan]


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_non_finite_values_stay_in_their_pixel(K, dtype):
    bad = np.array(list(itertools.product(specials, repeat=3)), dtype)
    good = np.tile(np.array([[0.4, 0.5, 0.6]], dtype), (len(bad), 1))
    c = np.concatenate([bad, good])
    a = np.concatenate([np.full_like(bad, 0.7), good])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        prod = relight.multiply(c, a, K)
        quot = relight.divide(c, a, K)
        quot2 = relight.divide(a, c, K)  # non-finite divisors
    n = len(bad)
    for out in (prod, quot, quot2):
        assert np.isfinite(out[n:]).all()
    np.testing.assert_allclose(quot[n:], 1.0, rtol=1e-5)
    finite = np.isfinite(bad).all(axis=1)
    assert np.isfinite(prod[:n][finite]).all() and np.isfinite(quot[:n][finite]).all()
    assert np.isnan(quot2[:n][~finite]).all()


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_huge_and_negative_values(K, dtype):
    x = np.array([[1e6, 2e6, 5e5], [-0.2, 0.5, 1.3], [1e-8, 1e-8, 2e-8]], dtype)
    a = np.array([[3e6, 1e6, 2e6], [0.6, 0.4, 0.9], [1e6, 1e6, 1e6]], dtype)
    y = relight.multiply(x, a, K)
    assert np.isfinite(y).all()
    back, mask = relight.divide(y, a, K, return_mask=True)
    ok = ~mask
    assert ok.all()
    np.testing.assert_allclose(back, x, rtol=2e-3 if dtype == np.float32 else 1e-9, atol=1e-12)


def test_bad_shapes_are_errors(rec709):
    with pytest.raises(ValueError, match=r"\(\.\.\., 3\)"):
        relight.multiply(np.ones((4, 4)), np.ones((4, 4)), rec709)
    with pytest.raises(ValueError, match="finite"):
        relight.multiply(np.ones((4, 3)), [np.nan, 1, 1], rec709)
    with pytest.raises(ValueError, match="shape"):
        relight.multiply(np.ones((4, 3)), np.ones((4, 3)), np.eye(3))
