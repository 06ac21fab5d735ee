import itertools
import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import relight
from relight.maths.coefficients import (
    ISO_RGB_RR5227,
    classical_tensor,
    coherence_residual,
    project_symmetric_coherent,
    symmetry_residual,
)


def test_preset_is_the_papers_table_verbatim(paper):
    assert paper.K.shape == (3, 3, 3)
    assert paper.K[0, 0, 0] == 0.6533043776 and paper.K[2, 1, 1] == 0.0469318388  # K_r[r][r], K_b[g][g]
    np.testing.assert_array_equal(paper.K, np.array(ISO_RGB_RR5227))
    assert "RR-5227" in paper.provenance["source"]


def test_preset_is_symmetric_and_coherent_to_printed_precision(paper):
    assert symmetry_residual(paper.K) < 1e-10
    assert coherence_residual(paper.K) < 1e-9
    assert all(abs(d) > 1e-4 for d in paper.determinants)  # the paper: all three K_e non-singular


@pytest.mark.parametrize("space", ["lin_rec709", "ACEScg", "lin_ap1", "lin_rec2020", "lin_p3d65", "ACES2065-1"])
@pytest.mark.parametrize("cmfs", ["1931", "1964", "2015"])
def test_computed_coefficients_satisfy_symmetry_and_coherence(space, cmfs):
    k = relight.coefficients(space, cmfs=cmfs)
    assert k.symmetry_residual < 1e-12
    assert k.coherence_residual < 1e-12
    assert k.provenance["cmfs"].startswith("CIE " + cmfs)
    # a white light (k, k, k) only scales: eq. 9 seen through the operator
    x = np.array([[0.2, 0.5, 0.9], [3.0, 0.01, 0.4]])
    np.testing.assert_allclose(relight.multiply(x, [2.0, 2.0, 2.0], k), 2 * x, rtol=1e-12)


def test_the_observer_changes_the_coefficients():
    a, b = relight.coefficients("lin_rec709", cmfs="1931"), relight.coefficients("lin_rec709", cmfs="1964")
    assert np.abs(a.K - b.K).max() > 1e-3


def test_computed_rec709_is_near_the_papers_iso_rgb(rec709, paper):
    # ISO RGB has Rec.709 primaries and D65; the paper's exact CMFs are unknown (docs/coefficients.md).
    assert np.abs(rec709.K - paper.K).max() < 0.06
    assert np.array_equal(np.sign(np.round(rec709.diagonal - 1, 2)), [-1, -1, -1])  # transfer into each channel
    assert rec709.K[0, 0, 0] == min(rec709.diagonal)  # like the paper: most transfer goes to red


def _constrained_least_squares(k):
    """Reference: minimise ||x - k|| over all 27 entries subject to eqs. 5 and 9, by a KKT solve."""
    rows, rhs = [], []
    idx = lambda e, c, d: (e * 3 + c) * 3 + d  # noqa: E731
    for c, d, e in itertools.product(range(3), repeat=3):
        if d < e:  # symmetry k^c_{d,e} = k^c_{e,d}, i.e. K[d, c, e] = K[e, c, d]
            r = np.zeros(27)
            r[idx(d, c, e)], r[idx(e, c, d)] = 1, -1
            rows.append(r)
            rhs.append(0.0)
    for c, d in itertools.product(range(3), repeat=2):  # sum_e K[e, c, d] = delta_cd
        r = np.zeros(27)
        for e in range(3):
            r[idx(e, c, d)] = 1
        rows.append(r)
        rhs.append(float(c == d))
    a, b = np.array(rows), np.array(rhs)
    kkt = np.block([[np.eye(27), a.T], [a, np.zeros((len(a), len(a)))]])
    sol = np.linalg.lstsq(kkt, np.concatenate([k.ravel(), b]), rcond=None)[0]
    return sol[:27].reshape(3, 3, 3)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(-2, 2), min_size=27, max_size=27))
def test_projection_is_the_least_squares_closed_form(values):
    k = np.array(values).reshape(3, 3, 3)
    k = 0.5 * (k + k.transpose(2, 1, 0))  # eq. 4 yields symmetric tensors
    projected = project_symmetric_coherent(k)
    np.testing.assert_allclose(projected, _constrained_least_squares(k), atol=1e-9)
    assert symmetry_residual(projected) < 1e-12 and coherence_residual(projected) < 1e-12


def test_projection_leaves_valid_tensors_alone(paper):
    np.testing.assert_allclose(project_symmetric_coherent(classical_tensor()), classical_tensor(), atol=0)
    np.testing.assert_allclose(project_symmetric_coherent(paper.K), paper.K, atol=1e-9)


def test_json_round_trip_is_exact(rec709):
    again = relight.Coefficients.from_json(rec709.to_json())
    np.testing.assert_array_equal(again.K, rec709.K)
    assert again.name == rec709.name and again.provenance == json.loads(json.dumps(rec709.provenance))


def test_bad_json_is_a_clear_error():
    with pytest.raises(ValueError, match="missing"):
        relight.Coefficients.from_json('{"name": "x"}')
    with pytest.raises(ValueError, match="shape"):
        relight.Coefficients(np.zeros((3, 3)), "x")


def test_printout_shows_the_three_matrices_and_checks(rec709):
    text = str(rec709)
    for label in ("K_r", "K_g", "K_b", "symmetry residual", "coherence residual", "det K_r"):
        assert label in text
    assert f"{rec709.K[1, 2, 0]: .10f}" in text


def test_unknown_space_and_cmfs_name_the_choices():
    with pytest.raises(ValueError, match="ACEScg"):
        relight.coefficients("lin_nowhere")
    with pytest.raises(ValueError, match="1964"):
        relight.coefficients("lin_rec709", cmfs="1977")
    with pytest.raises(ValueError, match="not a scene-linear"):
        relight.coefficients("ACEScct")


# --- section 6: control of the transfer ---------------------------------------------------------


def test_zero_transfer_is_the_classical_product_exactly(K, rng):
    classical = K.with_transfer((0, 0, 0))
    np.testing.assert_array_equal(classical.K, classical_tensor())
    a, b = rng.random((50, 3)), rng.random((50, 3))
    np.testing.assert_array_equal(relight.multiply(a, b, K.blend(0.0)), a * b)


@settings(max_examples=40, deadline=None)
@given(st.tuples(*[st.floats(0, 1)] * 3))
def test_transfer_keeps_symmetry_and_coherence(alpha):
    for base in (relight.coefficients("iso_rgb_rr5227"), relight.coefficients("lin_rec709")):
        k = base.with_transfer(alpha)
        assert k.symmetry_residual < 1e-12
        beta = np.asarray(alpha) / (1 - base.diagonal)  # scales the base's own residual (~1e-10 for the paper)
        assert k.coherence_residual <= 1e-12 + 3 * base.coherence_residual * max(1.0, beta.max())
        np.testing.assert_allclose(1 - k.diagonal, alpha, atol=1e-15)


def test_native_transfer_gives_back_the_coefficients(K):
    np.testing.assert_allclose(K.with_transfer(1 - K.diagonal).K, K.K, atol=1e-15)
    np.testing.assert_allclose(K.blend(1.0).K, K.K, atol=1e-15)


def test_blend_is_linear_between_classical_and_native(K):
    for t in (0.25, 0.5, 0.8):
        np.testing.assert_allclose(K.blend(t).K, (1 - t) * classical_tensor() + t * K.K, atol=1e-14)


def test_full_transfer_to_blue_as_in_figure_6(paper):
    k = paper.with_transfer((0, 0, 1))
    assert k.K[2, 2, 2] == 0  # no blue stays blue: k'^b_{b,b} = 1 - 1
    np.testing.assert_array_equal(k.K[:, :2, :], classical_tensor()[:, :2, :])  # r and g: classical
    # blue light on a white-ish surface: red and green keep their classical values, blue is all transfer
    light, surface = np.array([0.0, 0.0, 1.0]), np.array([0.8, 0.8, 0.8])
    out = relight.multiply(light, surface, k)
    np.testing.assert_allclose(out[:2], 0.0)
    # a red surface under blue light, black classically, is lit in blue
    assert relight.multiply(np.array([0.0, 0.0, 1.0]), np.array([0.9, 0.1, 0.05]), k)[2] > 0.1


def test_transfer_needs_a_channel_with_transfer():
    with pytest.raises(ValueError, match="no transfer"):
        relight.coefficients("classical").with_transfer((0, 0, 0.5))
    with pytest.raises(ValueError, match="three finite"):
        relight.coefficients("iso_rgb_rr5227").with_transfer((0, np.nan, 1))


def test_checked_in_table_is_what_the_computation_gives(tmp_path):
    from relight.colorimetry.coefficient_table import TABLE, write_table

    write_table(tmp_path / "table.json")
    fresh, shipped = (json.loads(p.read_text())["entries"] for p in (tmp_path / "table.json", TABLE))
    assert [e["name"] for e in fresh] == [e["name"] for e in shipped], "rerun scripts/make_coefficient_table.py"
    for a, b in zip(fresh, shipped, strict=True):
        np.testing.assert_allclose(a["K"], b["K"], rtol=0, atol=1e-12, err_msg=a["name"])


def test_table_is_used_only_for_the_same_matrix():
    from relight.colorimetry.coefficient_table import for_space
    from relight.colorimetry.spaces import WorkingSpace, working_space
    from relight.maths.coefficients import compute_coefficients

    ws = working_space("lin_rec709")
    shipped = for_space(ws)
    assert shipped.provenance["table"] == "relight/data/coefficients.json"
    np.testing.assert_allclose(shipped.K, compute_coefficients(ws).K, rtol=0, atol=1e-12)
    other = WorkingSpace(ws.name, ws.aliases, ws.rgb_to_xyz * [[1.0], [1.0], [1.001]], "a user's config")
    assert "table" not in for_space(other).provenance


def test_default_coefficients_load_without_colour_science():
    import subprocess
    import sys

    code = "import sys, relight; relight.coefficients('ACEScg'); print('colour' in sys.modules)"
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert res.stdout.strip() == "False"
