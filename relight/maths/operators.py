"""The colour operators ⊗ and ⊘ (section 4.1), their constant-operand matrices (section 4.3), and
the stability policy for ⊘.

``a ⊗ b = (sum_e a_e K_e) b`` and ``c ⊘ a = (sum_e a_e K_e)⁻¹ c`` on (..., 3) arrays, broadcasting
like numpy. When one operand is a single colour (shape (3,)), the operator is one 3x3 matrix,
computed once and applied to every pixel (:func:`multiplication_matrix`, :func:`division_matrix`).

Stability: the divisor's matrix A = sum_e a_e K_e is singular on a cubic surface in colour space, which
crosses the cube of ordinary colours (docs/stability.md). Each divisor is scored by
``conditioning(a) = 3√3 |det A| / ||A||_F³`` (1 for a scaled rotation, 0 when singular). Below
``threshold`` the exact quotient is replaced by the Tikhonov-regularised one,
``(AᵀA + μ²I)⁻¹ Aᵀ c`` with ``μ = threshold · ||A||_F / √3``, which stays bounded and tends to the
least-squares (pseudo-inverse) quotient as A becomes singular; the caller can get the mask of those
pixels. A zero divisor gives 0. A non-finite divisor gives NaN for that pixel only.
"""

from __future__ import annotations

import warnings

import numpy as np

#: Smallest conditioning 3√3|det A|/||A||³ for which ⊘ returns the exact quotient.
DEFAULT_THRESHOLD = 1e-3


class IllConditionedWarning(RuntimeWarning):
    """A constant divisor whose matrix is (nearly) singular: the quotient was regularised."""


def as_tensor(K) -> np.ndarray:
    """The (3, 3, 3) tensor of a :class:`~relight.maths.coefficients.Coefficients` or an array."""
    k = np.asarray(getattr(K, "K", K), dtype=np.float64)
    if k.shape != (3, 3, 3):
        raise ValueError(f"coefficients must have shape (3, 3, 3), got {k.shape}")
    return k


def _colours(x, name: str) -> np.ndarray:
    x = np.asarray(x)
    if x.ndim == 0 or x.shape[-1] != 3:
        raise ValueError(f"{name} must be colours of shape (..., 3), got shape {x.shape}")
    if not (np.issubdtype(x.dtype, np.floating) or np.issubdtype(x.dtype, np.integer)):
        raise ValueError(f"{name} must be numbers, got dtype {x.dtype}")
    return x


def _result_dtype(*operands: np.ndarray) -> np.dtype:
    """Pixels keep their float32/float64 dtype; a constant colour does not promote them."""
    pixels = [x for x in operands if x.ndim > 1] or list(operands)
    dtype = np.result_type(*[x.dtype for x in pixels], np.float32)
    return np.dtype(np.float64) if dtype.itemsize > 4 else np.dtype(np.float32)


def operator_matrix(a, K) -> np.ndarray:
    """sum_e a_e K_e for colours a of shape (..., 3): the paper's matrix R (eq. 7), shape (..., 3, 3)."""
    return np.einsum("...e,ecd->...cd", np.asarray(a, dtype=np.float64), as_tensor(K))


def conditioning(a, K) -> np.ndarray:
    """3√3 |det A| / ||A||_F³ of A = sum_e a_e K_e: 1 is perfectly conditioned, 0 is singular."""
    m = operator_matrix(_colours(a, "divisor"), K)
    norm = np.sqrt((m * m).sum(axis=(-2, -1)))
    with np.errstate(divide="ignore", invalid="ignore"):
        score = np.sqrt(27.0) * np.abs(np.linalg.det(m)) / norm**3
    return np.where(norm > 0, score, 0.0)


def multiplication_matrix(a, K) -> np.ndarray:
    """The 3x3 matrix R with ``a ⊗ x = R @ x`` for one constant colour a (section 4.3)."""
    a = np.asarray(a, dtype=np.float64)
    if a.shape != (3,) or not np.isfinite(a).all():
        raise ValueError(f"a constant operand must be three finite numbers, got {a.tolist()}")
    return operator_matrix(a, K)


def regularised_inverse(m: np.ndarray, threshold: float = DEFAULT_THRESHOLD) -> np.ndarray:
    """(AᵀA + μ²I)⁻¹ Aᵀ with μ = threshold·||A||_F/√3 for (..., 3, 3) matrices; 0 for A = 0."""
    m = np.asarray(m, dtype=np.float64)
    mu2 = (threshold**2 / 3.0) * (m * m).sum(axis=(-2, -1))
    mt = np.swapaxes(m, -1, -2)
    normal = mt @ m + mu2[..., None, None] * np.eye(3)
    zero = mu2 == 0
    normal[zero] = np.eye(3)  # A = 0: solve against I so that the result is Aᵀ = 0
    return np.linalg.solve(normal, mt)


def division_matrix(a, K, *, threshold: float = DEFAULT_THRESHOLD) -> np.ndarray:
    """The 3x3 matrix D with ``x ⊘ a = D @ x`` for one constant divisor a (section 4.3).

    If ``conditioning(a) < threshold`` the regularised inverse is returned and an
    :class:`IllConditionedWarning` says so.
    """
    m = multiplication_matrix(a, K)
    score = float(conditioning(a, K))
    if score >= threshold:
        return np.linalg.inv(m)
    warnings.warn(
        f"divisor {np.asarray(a).tolist()} is ill-conditioned (conditioning {score:.2g} < {threshold:g}); "
        "the quotient is regularised",
        IllConditionedWarning,
        stacklevel=2,
    )
    return regularised_inverse(m, threshold)


def apply_matrix(pixels, m, out=None) -> np.ndarray:
    """``m @ p`` for every colour p of ``pixels`` (..., 3), float32/float64 kept; ``out`` may be ``pixels``."""
    from relight.maths import kernels

    pixels = _colours(pixels, "pixels")
    dtype = _result_dtype(pixels)
    src = np.ascontiguousarray(pixels, dtype=dtype)
    out = _output(out, src.shape, dtype)
    m = np.asarray(m, dtype=dtype)
    if np.may_share_memory(src, out):
        if out is not src:
            out[...] = src  # partial overlap: make the in-place case exact
        kernels.apply_matrix_in_place(out.reshape(-1, 3), m)
    else:
        kernels.apply_matrix(src.reshape(-1, 3), m, out.reshape(-1, 3))
    return out


def _output(out, shape, dtype) -> np.ndarray:
    """``out`` checked against the result's shape and dtype, or a new array."""
    if out is None:
        return np.empty(shape, dtype)
    if out.shape != tuple(shape) or out.dtype != dtype or not out.flags.c_contiguous:
        raise ValueError(f"out must be a C-contiguous {dtype} array of shape {tuple(shape)}")
    return out


def _pixel_rows(x: np.ndarray, shape, dtype) -> np.ndarray:
    """(N, 3) C-contiguous rows; broadcast only when needed, since numba's code for the read-only
    views that broadcast_to returns was measured 30% slower."""
    if x.shape != tuple(shape):
        x = np.broadcast_to(x, shape)
    return np.ascontiguousarray(x, dtype=dtype).reshape(-1, 3)


def multiply(a, b, K, *, out=None) -> np.ndarray:
    """a ⊗ b (section 4.1), broadcasting over (..., 3). Commutative; K = classical gives a * b."""
    from relight.maths import kernels

    a, b = _colours(a, "a"), _colours(b, "b")
    for const, other in ((a, b), (b, a)):
        if const.shape == (3,) and other.ndim > 1:
            return apply_matrix(other, multiplication_matrix(const, K), out=out)
    shape = np.broadcast_shapes(a.shape, b.shape)
    dtype = _result_dtype(a, b)
    result = _output(out, shape, dtype)
    kernels.multiply_pixels(
        _pixel_rows(a, shape, dtype), _pixel_rows(b, shape, dtype), as_tensor(K).astype(dtype), result.reshape(-1, 3)
    )
    return result


def divide(c, a, K, *, threshold: float = DEFAULT_THRESHOLD, return_mask: bool = False, out=None):
    """c ⊘ a (section 4.1): the colour x with x ⊗ a = c, broadcasting over (..., 3).

    Returns the quotient, and with ``return_mask=True`` also a boolean array of shape ``shape[:-1]``
    marking the pixels whose divisor was ill-conditioned and whose quotient was regularised.
    """
    from relight.maths import kernels

    c, a = _colours(c, "c"), _colours(a, "divisor")
    shape = np.broadcast_shapes(c.shape, a.shape)
    if a.shape == (3,) and c.ndim > 1:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", IllConditionedWarning)
            m = division_matrix(a, K, threshold=threshold)
        for w in caught:
            warnings.warn(w.message, w.category, stacklevel=2)
        result = apply_matrix(c, m, out=out)
        mask = np.full(shape[:-1], bool(caught))
        return (result, mask) if return_mask else result

    dtype = _result_dtype(c, a)
    rows_c, rows_a = _pixel_rows(c, shape, dtype), _pixel_rows(a, shape, dtype)
    result = _output(out, shape, dtype)
    bad = np.zeros(rows_c.shape[0], np.uint8)
    consts = kernels.constants(dtype, threshold)
    flagged = kernels.divide_pixels(rows_c, rows_a, as_tensor(K).astype(dtype), consts, result.reshape(-1, 3), bad)
    mask = _regularise(bad, rows_c, rows_a, K, threshold, result.reshape(-1, 3)) if flagged else bad.view(bool)
    return (result, mask.reshape(shape[:-1])) if return_mask else result


def _regularise(bad, rows_c, rows_a, K, threshold, rows_out) -> np.ndarray:
    """Redo the flagged pixels with the regularised inverse; return the mask of regularised ones."""
    flagged = np.flatnonzero(bad)
    mask = np.zeros(bad.shape, bool)
    if flagged.size:
        divisors = rows_a[flagged].astype(np.float64)
        finite = np.isfinite(divisors).all(axis=1)
        inv = regularised_inverse(operator_matrix(np.where(finite[:, None], divisors, 0.0), K), threshold)
        quotient = np.einsum("ncd,nd->nc", inv, rows_c[flagged].astype(np.float64))
        quotient[~finite] = np.nan
        rows_out[flagged] = quotient
        mask[flagged[finite]] = True
    return mask


def divide_multiply(c, a, b, K, *, threshold: float = DEFAULT_THRESHOLD, return_mask: bool = False, out=None):
    """(c ⊘ a) ⊗ b in one pass, for per-pixel lights a (old) and b (new): a relight (section 7.2)."""
    from relight.maths import kernels

    c, a, b = _colours(c, "c"), _colours(a, "divisor"), _colours(b, "b")
    shape = np.broadcast_shapes(c.shape, a.shape, b.shape)
    dtype = _result_dtype(c, a, b)
    rows_c, rows_a = _pixel_rows(c, shape, dtype), _pixel_rows(a, shape, dtype)
    rows_b = _pixel_rows(b, shape, dtype)
    k = as_tensor(K)
    result = _output(out, shape, dtype)
    rows_out = result.reshape(-1, 3)
    bad = np.zeros(rows_c.shape[0], np.uint8)
    consts = kernels.constants(dtype, threshold)
    mask = bad.view(bool)  # all False unless the kernel flags a pixel
    if kernels.divide_multiply_pixels(rows_c, rows_a, rows_b, k.astype(dtype), consts, rows_out, bad):
        # redo the flagged pixels: regularised quotient, then the product
        flagged = np.flatnonzero(bad)
        mask = np.zeros(bad.shape, bool)
        quotient = np.empty((flagged.size, 3), np.float64)
        mask[flagged] = _regularise(bad[flagged], rows_c[flagged], rows_a[flagged], k, threshold, quotient)
        rows_out[flagged] = np.einsum("ncd,nd->nc", operator_matrix(rows_b[flagged], k), quotient)
    return (result, mask.reshape(shape[:-1])) if return_mask else result
