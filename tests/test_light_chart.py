"""The ColorChecker reading: found in rendered plates (relight.light.plates, the study's renderer), its
corners, its light, and what it says about clipped, noisy and unevenly lit charts."""

import json

import numpy as np
import pytest

from relight.errors import LightNotMeasured, UsageError
from relight.light import ChartReading, LightReading, angle_deg, measure
from relight.light.plates import render_plate
from relight.light.reference import CHART_SPECTRA, NEUTRALS

SIZE = (960, 540)


@pytest.fixture(scope="module")
def plate():
    return render_plate("FL2", size=SIZE, seed=11, scale=0.45, exposure=2.0)


@pytest.fixture(scope="module")
def read(plate):
    return measure(plate.pixels, "chart")


def test_the_chart_is_found_with_its_corners_and_light(plate, read):
    assert isinstance(read, LightReading) and isinstance(read.chart, ChartReading)
    assert read.source == "chart" and read.chart.reference_name == CHART_SPECTRA
    assert read.chart.corners.shape == (4, 2) and read.chart.patches.shape == (24, 3)
    diagonal = np.hypot(*SIZE)
    assert np.linalg.norm(read.chart.corners - plate.corners, axis=-1).max() < 0.005 * diagonal
    assert angle_deg(read.rgb, plate.light_rgb) < 0.5
    assert read.chart.flags == ("",) * 24 and not read.warnings
    # every patch read within noise of its true value, and Y = 1
    np.testing.assert_allclose(read.chart.patches, plate.patches, rtol=0.03, atol=2e-3)
    from relight.colorimetry.spaces import working_space

    assert working_space("lin_rec709").rgb_to_xyz[1] @ read.rgb == pytest.approx(1.0)


def test_the_reading_is_one_json_object(read):
    json.dumps(read.details)  # plain JSON values already
    doc = json.loads(json.dumps(read.to_json()))
    assert {"rgb", "xy", "cct", "duv", "source", "details"} <= set(doc)
    assert len(doc["details"]["corners"]) == 4 and len(doc["details"]["delta_e00"]) == 24
    assert doc["details"]["delta_e00_max"] < 15 and 3000 < doc["cct"] < 5000  # FL2: 4200 K


@pytest.mark.parametrize("exposure", [0.02, 40.0])
def test_any_exposure(exposure):
    plate = render_plate("A", size=SIZE, seed=12, scale=0.45, exposure=exposure)
    assert angle_deg(measure(plate.pixels, "chart").rgb, plate.light_rgb) < 0.5


def test_no_chart_is_an_error_never_a_guess():
    plate = render_plate("D65", size=SIZE, seed=13, chart=False)
    with pytest.raises(LightNotMeasured, match=r"no ColorChecker found in shot\.exr"):
        measure(plate.pixels, "chart", name="shot.exr")


def test_a_clipped_patch_is_rejected_and_named():
    plate = render_plate("D50", size=SIZE, seed=14, scale=0.45, exposure=1.0)
    white = plate.patches[NEUTRALS[0]].max()
    clipped = render_plate("D50", size=SIZE, seed=14, scale=0.45, exposure=1.0, clip=0.9 * white)
    read = measure(clipped.pixels, "chart")
    assert read.chart.flags[NEUTRALS[0]] == "clipped" and np.all(np.isnan(read.chart.patches[NEUTRALS[0]]))
    assert any("19 white 9.5 (clipped)" in w for w in read.warnings)
    assert angle_deg(read.rgb, plate.light_rgb) < 0.5  # from the other neutral patches


def test_an_unevenly_lit_chart_is_a_warning():
    plate = render_plate("D65", size=SIZE, seed=15, scale=0.45, falloff=0.35)
    read = measure(plate.pixels, "chart")
    assert any("unevenly lit" in w for w in read.warnings)


def test_bad_arguments_are_usage_errors(plate):
    with pytest.raises(UsageError, match="measure the light from"):
        measure(plate.pixels, "charts")
    with pytest.raises(UsageError, match="shape"):
        measure(plate.pixels[..., 0], "chart")
    with pytest.raises(UsageError, match="floats"):
        measure((plate.pixels * 255).astype(np.uint8), "chart")
