"""cat:learned (von Kries in learned sensors) and bilinear:learned (the paper's operators with learned
coefficients): RGB-only relights whose shipped parameters are spot-checked against their training
objective (scripts/make_learned.py makes them)."""

import numpy as np
import pytest

import relight
from relight.engine import plan_relight
from relight.methods import learned, learned_bilinear

LEARNED = ("cat:learned", "bilinear:learned")


@pytest.mark.parametrize("method", LEARNED)
@pytest.mark.parametrize("space", ["lin_rec709", "ACEScg"])
def test_white_identity_and_the_lights_scale(rng, space, method):
    for _ in range(20):
        s, t = rng.uniform(0.1, 1.2, 3), rng.uniform(0.1, 1.2, 3)
        m = plan_relight(tuple(s), tuple(t), space=space, method=method).matrix
        np.testing.assert_allclose(m @ s, t, rtol=1e-9)  # white to white
        same = plan_relight(tuple(s), tuple(s), space=space, method=method).matrix
        np.testing.assert_allclose(same, np.eye(3), atol=1e-10)
        half = plan_relight(tuple(2 * s), tuple(t), space=space, method=method).matrix
        np.testing.assert_allclose(half, m / 2, rtol=1e-9, atol=1e-12)  # a light twice as bright: half the gain
        pixels = rng.random((16, 3))
        out = relight.relight(pixels, tuple(s), tuple(t), space=space, method=method)
        np.testing.assert_allclose(relight.relight(2 * pixels, tuple(s), tuple(t), space=space, method=method), 2 * out)


@pytest.mark.parametrize("method", LEARNED)
def test_it_needs_rgb_only_and_refuses_light_maps(method):
    assert relight.get_method(method).needs == "RGB"
    plan = plan_relight((0.4, 0.9, 1.0), (1.0, 0.9, 0.1), method=method)  # the paper's lights, no SPD
    assert plan.matrix is not None and "learned for relighting" in plan.plan.description
    with pytest.raises(ValueError, match="global illuminants"):
        relight.relight(np.ones((2, 2, 3), np.float32), np.ones((2, 2, 3), np.float32), "A", method=method)


@pytest.mark.parametrize("method", LEARNED)
def test_the_same_transform_in_every_working_space(method):
    """Like Bradford, the relight is one transform of XYZ: the same light pair gives it in any space."""
    a = plan_relight("D65", "HPS", space="lin_rec709", method=method)
    b = plan_relight("D65", "HPS", space="ACEScg", method=method)
    xyz_a = a.space.rgb_to_xyz @ a.matrix @ a.space.xyz_to_rgb
    xyz_b = b.space.rgb_to_xyz @ b.matrix @ b.space.xyz_to_rgb
    np.testing.assert_allclose(xyz_a, xyz_b, atol=2e-4)  # the lights' RGB round to the spaces' whites


def test_a_sensor_whose_response_changes_sign_is_refused():
    t = learned.sensors()
    xyz = np.linalg.solve(t[:3], [1.0, 1.0, 1.0])  # a light with responses 1, 1, 1 in the first three
    last = t[3] @ xyz
    rgb = relight.working_space("lin_rec709").xyz_to_rgb @ xyz
    flipped = relight.working_space("lin_rec709").xyz_to_rgb @ (xyz - 2 * last * t[3] / (t[3] @ t[3]))
    with pytest.raises(ValueError, match="changes sign"):
        plan_relight(tuple(rgb), tuple(flipped), method="cat:learned")


@pytest.fixture(scope="module")
def training_data():
    return learned.TrainingData()


def test_shipped_sensors_reach_their_recorded_objective_and_beat_bradford(training_data):
    import colour

    shipped = learned.shipped()
    t = learned.sensors()
    assert t.shape == (shipped["sensors"], 3) and shipped["training"]["pairs"] == learned.PAIRS
    assert learned.objective(t, training_data) == pytest.approx(shipped["objective"], rel=1e-9)
    bradford = learned.objective(colour.adaptation.CAT_BRADFORD, training_data)
    assert bradford == pytest.approx(shipped["objective_bradford"], rel=1e-9)
    assert shipped["objective"] < 0.95 * bradford


def test_shipped_sensors_are_a_minimum_of_the_fit(training_data, rng):
    """The fit's loss (soft-L1 of ΔE00) does not go down along random directions from the shipped sensors."""
    t = learned.sensors()

    def loss(t):
        z = (training_data.delta_e(t) / learned.LOSS_SCALE) ** 2
        return (2 * (np.sqrt(1 + z) - 1)).sum()

    at = loss(t)
    for _ in range(2):
        d = rng.normal(size=t.shape)
        d *= 2e-3 * np.abs(t).max() / np.abs(d).max()
        assert loss(t + d) > at * (1 - 1e-6) and loss(t - d) > at * (1 - 1e-6)


def test_shipped_coefficients_are_coherent_and_reach_their_objective(training_data):
    """Coherence (eq. 9): K_e (1, 1, 1) is the e-th unit vector, so (1, 1, 1) ⊗ a = a and white is kept."""
    shipped = learned_bilinear.shipped()
    k = learned_bilinear.coefficients()
    np.testing.assert_allclose(np.einsum("ecd,d->ec", k, np.ones(3)), np.eye(3), atol=1e-9)
    assert learned_bilinear.objective(k, training_data) == pytest.approx(shipped["objective"], rel=1e-9)
    assert shipped["objective"] < 0.95 * shipped["objective_bradford"]
    computed = relight.coefficients("lin_rec709").K
    assert learned_bilinear.objective(computed, training_data) == pytest.approx(
        shipped["objective_cmf_coefficients"], rel=1e-9
    )
    assert shipped["objective"] < shipped["objective_cmf_coefficients"]  # learning helped
