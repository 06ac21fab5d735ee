"""The half-float relight (relight.maths.half_product): its rounding against float64, its non-finite rules, and
the numba kernel and the numpy form giving the same bits."""

from __future__ import annotations

import numpy as np
import pytest

from relight.maths import half_product as hp

M = np.array([[1.678017, 0.358028, 0.006568], [0.080992, 0.937324, 0.024012], [-0.024057, -0.042473, 0.147848]])
HALF_MAX = 65504.0


def needs_kernel():
    """The compiled kernel's module, or a skip where numba or the CPU's F16C is missing."""
    hk = pytest.importorskip("relight.maths.half_kernels")
    if not hk.available():
        pytest.skip("this CPU has no F16C: the numpy form alone relights half")
    return hk


@pytest.fixture(params=["numpy", "numba"])
def form(request):
    """Each test runs with the numpy form and with the compiled kernel."""
    if request.param == "numba":
        needs_kernel()
    before = hp.compiled()
    hp.use_compiled(request.param == "numba")
    yield request.param
    hp.use_compiled(before)


def halves(n: int, seed: int = 2004) -> np.ndarray:
    """(n, 3) finite halves over the whole range: subnormals, normals of every exponent, both signs, zeros."""
    rng = np.random.default_rng(seed)
    bits = rng.integers(0, 0x7C00, size=(n, 3), dtype=np.uint16)  # every finite positive half, evenly
    bits |= rng.integers(0, 2, size=(n, 3), dtype=np.uint16) << 15
    out = bits.view(np.float16)
    out[:8] = [[0, -0.0, 1], [6.1e-5, 2**-24, -(2**-24)], [HALF_MAX, 1, 0.5], [1, 1, 1], [0.1, 0.2, 0.3],
               [2**-14, 2**-15, 3 * 2**-24], [1e-3, -1e-3, 7], [100, 200, 300]]  # fmt: skip
    return out


def ulp(v: np.ndarray) -> np.ndarray:
    """One half ulp at float64 values ``v`` (the spacing of halves around them)."""
    e = np.floor(np.log2(np.maximum(np.abs(v), 2.0**-14)))
    return 2.0 ** (e - 10)


def relit(px: np.ndarray, m) -> tuple[np.ndarray, int]:
    planes = [np.ascontiguousarray(px[:, k]) for k in range(3)]
    over = hp.relight_half_channels(*planes, m)
    return np.stack(planes, axis=-1), over


def test_within_half_an_ulp_of_the_float64_reference(form):
    px = halves(200_000)
    ref = px.astype(np.float64) @ M.T
    got, over = relit(px, M)
    finite = np.abs(ref) < 65520
    err = np.abs(got.astype(np.float64) - ref)[finite]
    assert np.all(err <= 0.5 * ulp(ref[finite]) * (1 + 1e-9))  # rounded once, to nearest
    assert np.all(np.isinf(got[~finite])) and np.all(np.sign(got[~finite]) == np.sign(ref[~finite]))
    assert over == int(np.count_nonzero((~finite).any(axis=-1)))
    # the nearest half, ties to even: numpy's float64 -> half, away from a tie where the float64 sum's
    # own last bit could decide (none of these inputs land within 1e-12 of one but by design)
    with np.errstate(over="ignore"):
        nearest = ref.astype(np.float16)
    gap = np.abs(np.abs(ref) / ulp(ref) % 1 - 0.5)
    clear = gap > 1e-9
    assert np.array_equal(got.view(np.uint16)[clear], nearest.view(np.uint16)[clear])


def test_agrees_with_the_float32_path_to_one_half_ulp(form):
    """relight's float32 path (float32 product, then rounding to half) on image-like values, positive and
    below 4: the two round differently, never by more than one half ulp."""
    px = np.random.default_rng(7).uniform(0, 4, (100_000, 3)).astype(np.float16)
    got, _ = relit(px, M)
    with np.errstate(over="ignore"):
        f32 = (px.astype(np.float32) @ M.astype(np.float32).T).astype(np.float16)
    ref = px.astype(np.float64) @ M.T
    assert np.all(np.abs(got.astype(np.float64) - f32.astype(np.float64)) <= ulp(ref) * (1 + 1e-9))


def test_rounding_at_the_edges():
    hk = needs_kernel()

    rng = np.random.default_rng(3)
    tiny, step = 2.0**-24, 2.0**-10
    edges = [0.0, -0.0, tiny / 2, tiny * 0.75, tiny * 1.5, tiny * 2.5, 2.0**-14 - tiny / 2, 2.0**-14]
    edges += [1 + step / 2, 1 + 3 * step / 2, 2 - step / 4, 65504.0, 65519.99, 65520.0, -65520.0, 1e6, 1e-30]
    # a tie missed by less than float32 can tell: rounded to nearest float32 first, these would round wrong
    edges += [1 + step / 2 + 2.0**-30, 1 + step / 2 - 2.0**-30, -(1 + 3 * step / 2 + 2.0**-35)]
    edges += [tiny * 1.5 + 2.0**-60, tiny * 1.5 - 2.0**-60, tiny / 2 + 2.0**-70, 65519.99999999, 2.0**-126 / 3]
    values = np.concatenate([edges, rng.standard_normal(100_000) * 10.0 ** rng.integers(-9, 6, 100_000)])
    with np.errstate(over="ignore"):
        expected = values.astype(np.float16).view(np.uint16)  # numpy: the nearest half, ties to even
    out = np.empty(values.size, np.uint16)
    hk.round_to_half_bits(values, out)
    assert np.array_equal(out, expected)


def test_the_two_forms_give_the_same_bits():
    needs_kernel()
    px = halves(50_000, seed=11)
    px[5, 1], px[6, 0], px[7, 2] = np.nan, np.inf, -np.inf
    out = {}
    before = hp.compiled()
    try:
        for on in (False, True):
            hp.use_compiled(on)
            out[on] = [relit(px, m) for m in (M, np.diag([0.5, 3.0, 1e-3]))]
    finally:
        hp.use_compiled(before)
    for (a, na), (b, nb) in zip(out[False], out[True], strict=True):
        assert np.array_equal(a.view(np.uint16), b.view(np.uint16)) and na == nb


def test_non_finite_values_keep_their_pixels(form):
    px = np.full((6, 3), 0.5, np.float16)
    px[1, 0], px[2, 1], px[3, 2] = np.nan, np.inf, -np.inf
    full, _ = relit(px, M)
    assert np.array_equal(full[1:4].view(np.uint16), px[1:4].view(np.uint16))  # the whole colour kept
    assert np.allclose(full[0].astype(np.float64), M @ [0.5, 0.5, 0.5], rtol=2**-10)
    diag, _ = relit(px, np.diag([2.0, 0.0, 3.0]))
    assert np.isnan(diag[1, 0]) and diag[1, 1] == 0 and diag[1, 2] == 1.5  # only the non-finite channel kept
    assert np.isposinf(diag[2, 1]) and diag[2, 0] == 1 and np.isneginf(diag[3, 2])


def test_overflow_is_counted_per_pixel(form):
    px = np.array([[40000, 40000, 1], [1, 1, 1], [33000, 0, 0], [np.inf, 1, 1]], np.float16)
    got, over = relit(px, np.diag([2.0, 2.0, 2.0]))
    assert over == 2 and np.isinf(got[0, :2]).all() and np.isinf(got[2, 0]) and got[1, 0] == 2
    assert np.isposinf(got[3, 0])  # Inf as it was: no loss


def test_interleaved_channels_are_relit_in_place(form):
    band = halves(4096, seed=5).reshape(16, 256, 3)[..., [0, 1, 2, 0]].copy()  # RGBA-like, A untouched
    alpha = band[..., 3].copy()
    planar, _ = relit(band[..., :3].reshape(-1, 3), M)
    hp.relight_half_channels(band[..., 0], band[..., 1], band[..., 2], M)
    assert np.array_equal(band[..., :3].reshape(-1, 3).view(np.uint16), planar.view(np.uint16))
    assert np.array_equal(band[..., 3].view(np.uint16), alpha.view(np.uint16))


def test_refuses_what_it_cannot_relight_in_place():
    with pytest.raises(ValueError):
        hp.relight_half_channels(*(np.ones(4, np.float32) for _ in range(3)), M)
    with pytest.raises(ValueError):
        hp.relight_half_channels(np.ones(4, np.float16), np.ones(5, np.float16), np.ones(4, np.float16), M)


def test_a_kernel_loaded_when_used_falls_back_to_numpy_where_numba_cannot_load():
    """A batch's workers load the kernel at their first half frame (``when_used``): where numba cannot
    load then, the frame is relit by the numpy form, the same bits, and numba is not tried again."""
    import subprocess
    import sys

    code = (
        "import sys; sys.modules['numba'] = None  # numba cannot be imported\n"
        "import numpy as np\n"
        "from relight.maths import half_product as hp\n"
        "hp.use_compiled(True, when_used=True)\n"
        "assert hp.compiled()\n"
        "c = [np.full(4, v, np.float16) for v in (0.5, 1.0, 2.0)]\n"
        "hp.relight_half_channels(*c, np.eye(3) * 2)\n"
        "print([float(x[0]) for x in c], hp.compiled())\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.split("]")[0] == "[1.0, 2.0, 4.0" and res.stdout.strip().endswith("False"), res.stdout
