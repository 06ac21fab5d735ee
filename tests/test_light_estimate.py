"""The colour-constancy estimators on synthetic scenes whose light is known."""

import numpy as np
import pytest

from relight.errors import LightNotMeasured, UnknownName
from relight.light import angle_deg, measure
from relight.light.estimate import DEFAULT, ESTIMATORS, estimator_name

LIGHT = np.array([1.6, 0.9, 0.35])  # a warm light in lin_rec709


def mondrian(light, rng, *, size=(240, 320), block=16, white=True):
    """Patches of reflectances drawn independently per channel (the scene averages to grey in every
    statistic the estimators take), with a white patch, under ``light``, with a little noise."""
    h, w = size
    refl = rng.uniform(0.05, 0.8, (h // block, w // block, 3))
    if white:
        refl[0, 0] = 0.95
    scene = np.kron(refl, np.ones((block, block, 1)))
    return (scene * light + rng.normal(0, 1e-3, scene.shape)).astype(np.float32)


@pytest.mark.parametrize("method", list(ESTIMATORS))
def test_each_estimator_finds_a_grey_scenes_light(method):
    rng = np.random.default_rng(5)
    read = measure(mondrian(LIGHT, rng), f"estimate:{method}")
    assert read.source == f"estimate:{method}"
    assert angle_deg(read.rgb, LIGHT) < 3.0
    assert 0 < read.details["confidence"] <= 1 and set(read.details["estimates"]) == set(ESTIMATORS)


def test_estimate_alone_is_the_default_method():
    read = measure(mondrian(LIGHT, np.random.default_rng(6)), "estimate")
    assert read.source == f"estimate:{DEFAULT}"


def test_a_coloured_scene_has_a_lower_confidence():
    rng = np.random.default_rng(7)
    varied = measure(mondrian(LIGHT, rng), "estimate").details["confidence"]
    scene = mondrian(LIGHT, rng, white=False)
    scene[:, :160] *= np.array([0.2, 1.0, 0.2], np.float32)  # half the scene is green
    cast = measure(scene, "estimate").details["confidence"]
    assert cast < varied


def test_non_finite_and_clipped_pixels_are_left_out():
    rng = np.random.default_rng(8)
    scene = mondrian(LIGHT, rng)
    clean = measure(scene, "estimate:grey-world").rgb
    dirty = scene.copy()
    dirty[:40, :40] = np.nan
    dirty[40:50, :] = np.inf
    dirty[100:140, :] = scene.max()  # a clipped band, neutral
    read = measure(dirty, "estimate:grey-world")
    assert np.all(np.isfinite(read.rgb)) and angle_deg(read.rgb, clean) < 1.0


@pytest.mark.parametrize(("text", "name"), [("Gray World", "grey-world"), ("shades_of_grey", "shades-of-grey")])
def test_names_ignore_case_and_spelling(text, name):
    assert estimator_name(text) == name


def test_unknown_estimator_and_empty_image():
    with pytest.raises(UnknownName, match="unknown estimator"):
        measure(np.ones((8, 8, 3), np.float32), "estimate:magic")
    with pytest.raises(LightNotMeasured):
        measure(np.full((8, 8, 3), np.nan, np.float32), "estimate")
