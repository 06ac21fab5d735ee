"""cat:learned: a von Kries relight in learned sensors, from the lights' RGB only; the shipped sensors are
spot-checked against their training objective (scripts/make_learned_cat.py makes them)."""

import numpy as np
import pytest

import relight
from relight.engine import plan_relight
from relight.methods import learned

METHOD = "cat:learned"


@pytest.mark.parametrize("space", ["lin_rec709", "ACEScg"])
def test_white_identity_and_the_lights_scale(rng, space):
    for _ in range(20):
        s, t = rng.uniform(0.1, 1.2, 3), rng.uniform(0.1, 1.2, 3)
        m = plan_relight(tuple(s), tuple(t), space=space, method=METHOD).matrix
        np.testing.assert_allclose(m @ s, t, rtol=1e-10)  # white to white
        np.testing.assert_allclose(
            plan_relight(tuple(s), tuple(s), space=space, method=METHOD).matrix, np.eye(3), atol=1e-12
        )
        half = plan_relight(tuple(2 * s), tuple(t), space=space, method=METHOD).matrix
        np.testing.assert_allclose(half, m / 2, rtol=1e-10)  # a light twice as bright: half the gain
        pixels = rng.random((16, 3))
        out = relight.relight(pixels, tuple(s), tuple(t), space=space, method=METHOD)
        np.testing.assert_allclose(relight.relight(2 * pixels, tuple(s), tuple(t), space=space, method=METHOD), 2 * out)


def test_it_needs_rgb_only_and_refuses_light_maps():
    method = relight.get_method(METHOD)
    assert method.needs == "RGB"
    plan = plan_relight((0.4, 0.9, 1.0), (1.0, 0.9, 0.1), method=METHOD)  # the paper's lights, no SPD
    assert plan.matrix is not None and "sensors learned for relighting" in plan.plan.description
    with pytest.raises(ValueError, match="global illuminants"):
        relight.relight(np.ones((2, 2, 3), np.float32), np.ones((2, 2, 3), np.float32), "A", method=METHOD)


def test_sensors_are_the_same_transform_in_every_working_space():
    """Like Bradford, the relight is defined in XYZ: the same light pair gives the same XYZ transform."""
    a = plan_relight("D65", "HPS", space="lin_rec709", method=METHOD)
    b = plan_relight("D65", "HPS", space="ACEScg", method=METHOD)
    xyz_a = a.space.rgb_to_xyz @ a.matrix @ a.space.xyz_to_rgb
    xyz_b = b.space.rgb_to_xyz @ b.matrix @ b.space.xyz_to_rgb
    np.testing.assert_allclose(xyz_a, xyz_b, atol=2e-4)  # the lights' RGB round to the spaces' whites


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
        de = training_data.delta_e(t)
        z = (de / learned.LOSS_SCALE) ** 2
        return (2 * (np.sqrt(1 + z) - 1)).sum()

    at = loss(t)
    for _ in range(2):
        d = rng.normal(size=t.shape)
        d *= 2e-3 * np.abs(t).max() / np.abs(d).max()
        assert loss(t + d) > at * (1 - 1e-6) and loss(t - d) > at * (1 - 1e-6)
