"""A neutral region of the plate: its light, its spread, and the errors of a bad region."""

import numpy as np
import pytest

from relight.errors import LightNotMeasured, UsageError
from relight.light import angle_deg, measure
from relight.light.plates import render_plate
from relight.light.region import parse_region


@pytest.fixture(scope="module")
def plate():
    return render_plate("FL11", size=(640, 360), seed=21, chart=False)


def test_a_grey_card_gives_the_light(plate):
    x, y, w, h = plate.grey_card
    read = measure(plate.pixels, f"region:{x + 2},{y + 2},{w - 4},{h - 4}")
    assert read.source == "region" and not read.warnings
    assert angle_deg(read.rgb, plate.light_rgb) < 0.3
    assert read.details["region"] == [x + 2, y + 2, w - 4, h - 4] and read.details["spread_deg_p95"] < 5


def test_a_coloured_region_is_a_warning(plate):
    read = measure(plate.pixels, "region:0,0,640,360")  # the whole cluttered plate
    assert any("not uniform" in w for w in read.warnings)


@pytest.mark.parametrize("region", ["600,10,50,50", "10,340,5,21", "640,0,1,1"])
def test_outside_the_data_window_is_an_error(plate, region):
    with pytest.raises(LightNotMeasured, match=r"outside the data window of shot\.exr \(640x360"):
        measure(plate.pixels, f"region:{region}", name="shot.exr")


def test_non_finite_pixels_are_an_error(plate):
    pixels = plate.pixels.copy()
    pixels[5, 6, 1] = np.nan
    pixels[7, 8, 0] = np.inf
    with pytest.raises(LightNotMeasured, match="2 non-finite pixel"):
        measure(pixels, "region:0,0,20,20")


def test_a_black_region_is_an_error(plate):
    pixels = plate.pixels.copy()
    pixels[:10, :10] = 0
    with pytest.raises(LightNotMeasured, match="black"):
        measure(pixels, "region:0,0,10,10")


@pytest.mark.parametrize("text", ["1,2,3", "1,2,3,4,5", "a,b,c,d", "-1,0,4,4", "0,0,0,4", "1.5,0,4,4"])
def test_malformed_regions_are_usage_errors(text):
    with pytest.raises(UsageError, match="region"):
        parse_region(text)


def test_a_clipped_region_is_a_warning(plate):
    pixels = plate.pixels.copy()
    top = pixels.max()
    pixels[:20, :20] = top
    read = measure(pixels, "region:0,0,20,20")
    assert any("clipped" in w for w in read.warnings)
