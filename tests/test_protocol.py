"""The accuracy protocol (docs/methods.md): nothing the learned methods are fitted or tuned on is evaluated.

Checked by value, not by name: every evaluation reflectance differs from every training reflectance
(measured and synthetic) by at least the bench's distance, every evaluation light from every training
light (and from the Planckian and daylight spectra at its own CCT); the screen is shown to catch a real
copy (colour-science's "SA" is CIE A, a training light).
"""

import numpy as np
import pytest

from relight.bench import data
from relight.methods import learned, training

CMFS = data.CMFS


@pytest.fixture(scope="module")
def training_spds():
    bank = training.training_lights(CMFS)
    return list(bank), np.stack([spd for _, spd in bank.values()])


def test_no_evaluation_reflectance_is_in_a_training_set():
    train = training.training_reflectances(CMFS)
    assert len(train) == 238 + training.SYNTHETIC_REFLECTANCES
    for name, refl in data.evaluation_sets().items():
        nearest = data.nearest_distance(refl, train)
        assert nearest.min() >= data.MIN_DISTANCE, (name, nearest.min())
    # the screen works: the ISO 17321-1 checker is a ColorChecker, and none of its patches gets through
    iso = data._raw_set("ISO 17321-1")
    assert data.nearest_distance(iso, training.measured_reflectances(CMFS)).max() < data.MIN_DISTANCE
    assert "ISO 17321-1" not in data.evaluation_sets()


def test_no_evaluation_light_is_in_the_training_bank(training_spds):
    names, spds = training_spds
    lights = data.evaluation_lights()
    assert len(lights) > 80 and not set(lights) & set(names) and not set(lights) & set(training.NAMED_LIGHTS)
    for name in lights:
        spd = data._named_spd(name)
        d = data.light_distance(spd, spds)
        assert d.min() >= data.MIN_LIGHT_DISTANCE, (name, names[int(d.argmin())], d.min())
        assert data.light_distance(spd, data._cct_twins(spd)).min() >= data.MIN_LIGHT_DISTANCE, name
    # by value, not by name: "SA" is CIE A under another name, and the screen drops it
    assert data.light_distance(data._named_spd("SA"), spds).min() < 1e-3
    assert "SA" not in lights and "Incandescent" not in lights


def test_the_training_bank_has_the_protocols_families_and_is_reproducible(training_spds):
    names, spds = training_spds
    families = {f for f, _ in training.training_lights(CMFS).values()}
    assert families == {"CIE", "Planckian", "daylight", "filtered", "narrow-band", "phosphor LED"}
    assert {"A", "D50", "D65", "D75", "FL1", "FL12"} <= set(names)
    # drawn from a fixed seed: the same spectra again, and others from another seed
    again = training._synthetic_lights(data.grid(), training.SEED)
    np.testing.assert_array_equal(np.stack([s for _, s in again.values()]), spds[-len(again) :])
    other = training.synthetic_reflectances(CMFS, count=30, seed=training.SEED + 1)
    assert not np.allclose(other, training.synthetic_reflectances(CMFS)[:30])
    assert (spds >= 0).all() and np.isfinite(spds).all()


def test_every_evaluation_light_has_a_family():
    families = {data.family(n) for n in data.evaluation_lights()}
    assert families == {f for f, _ in data.FAMILIES}
    assert data.family("HPS") == "high-intensity discharge" and data.family("LED-RGB1") == "multi-chip LED"
    assert data.family("E") == "daylight and CIE broadband" and data.family("FL3.8") == "fluorescent"


def test_the_learned_sensors_were_fitted_on_training_lights_only():
    names = set(training.training_lights(CMFS))
    pairs = learned.TrainingData.pair_names()
    assert len(pairs) == learned.PAIRS and all(s in names and t in names and s != t for s, t in pairs)
    assert not {x for p in pairs for x in p} & set(data.evaluation_lights())
