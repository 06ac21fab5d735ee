"""The page's light from the image (static/light.js) in a real browser: "Find the chart" outlines the chart and
sets the old light; the eyedropper (a rectangle dragged on the original, which the GPU draws) sets it from a
grey card; neither sends pixels (the service measures its kept copy). Uses the browser and service harness of
test_page_browser.py (skipped where chromium is missing)."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("cv2")
pytest.importorskip("colour")
pytest.importorskip("selenium")

import OpenImageIO as oiio
from selenium.webdriver.common.action_chains import ActionChains
from selenium.webdriver.common.by import By
from selenium.webdriver.support.ui import WebDriverWait

from relight.light import angle_deg
from relight.light.plates import render_plate

from .test_page_browser import KEY, LIMITS, XHR_LOG, PageServer, chromium, connect, settle


@pytest.fixture(scope="module")
def plate(tmp_path_factory):
    """A 640x360 plate under FL11 with a chart and a grey card, as a half EXR (under the page server's limits)."""
    plate = render_plate("FL11", size=(640, 360), seed=21, scale=0.5, exposure=1.5, noise=0.002, shapes=20)
    path = tmp_path_factory.mktemp("plate") / "plate.exr"
    spec = oiio.ImageSpec(640, 360, 3, "half")
    spec.attribute("compression", "zip")
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), spec) and out.write_image(plate.pixels)
    out.close()
    return plate, path


@pytest.fixture(scope="module")
def page(tmp_path_factory, plate):
    tmp = tmp_path_factory.mktemp("light-page")
    server = PageServer(tmp, *LIMITS, env={"RELIGHT_SERVER_API_KEY": KEY})
    driver = chromium(tmp)
    try:
        connect(driver, server)
        driver.find_element(By.ID, "file").send_keys(str(plate[1]))
        settle(driver)
        driver.find_element(By.CSS_SELECTOR, "#light-measure summary").click()  # the eyedropper's box, closed at first
        WebDriverWait(driver, 60).until(lambda d: d.execute_script(
            "const c = document.getElementById('light-picker');"
            "return c.width > 100 && c.width === document.getElementById('light-original').width"
        ))  # fmt: skip
        settle(driver)
        driver.execute_script(XHR_LOG)
        yield driver
    finally:
        driver.quit()
        server.stop()


def _reading(driver, source: str) -> dict:
    WebDriverWait(driver, 60).until(
        lambda d: (
            d.find_element(By.ID, "light-reading").get_attribute("data-source") == source
            and d.execute_script("return document.body.dataset.lightBusy") == "0"
        )
    )
    line = driver.find_element(By.ID, "light-reading")
    sent = driver.execute_script("return window.sent")
    assert any(r.startswith("GET /v1/images/") and "/light?how=" in r for r, _ in sent), sent
    assert all(size == 0 for _, size in sent), sent  # the service measures its kept copy: no pixels sent
    rgb = [float(driver.find_element(By.ID, f"from-{c}").get_attribute("value")) for c in "rgb"]
    return {"text": line.text, "rgb": rgb, "corners": json.loads(line.get_attribute("data-corners") or "null")}


def test_find_the_chart_outlines_it_and_sets_the_old_light(page, plate):
    truth, _ = plate
    page.find_element(By.ID, "find-chart").click()
    got = _reading(page, "chart")
    assert got["text"].startswith("Old light from the chart:") and "ΔE00 mean" in got["text"]
    assert page.find_element(By.ID, "from-kind").get_attribute("value") == "rgb"
    assert angle_deg(got["rgb"], truth.light_rgb) < 1.0
    np.testing.assert_allclose(np.array(got["corners"]), truth.corners, atol=4)
    settle(page)
    shown = page.find_element(By.ID, "command").get_attribute("value")  # the CLI line follows the old light
    assert "--from 0.4,0.9,1 " not in shown and f"--from {got['rgb'][0]:g}" in shown


def test_the_eyedropper_sets_the_old_light_from_a_dragged_grey_card(page, plate):
    truth, _ = plate
    canvas = page.find_element(By.ID, "light-picker")
    box = page.execute_script("const r = arguments[0].getBoundingClientRect(); return [r.width, r.height];", canvas)
    sx, sy = box[0] / 640, box[1] / 360
    x, y, w, h = truth.grey_card

    def offset(px, py):  # Selenium's offsets are from the element's centre, in CSS pixels
        return round(px * sx - box[0] / 2), round(py * sy - box[1] / 2)

    start, end = offset(x + 0.3 * w, y + 0.3 * h), offset(x + 0.7 * w, y + 0.7 * h)
    actions = ActionChains(page)
    actions.move_to_element_with_offset(canvas, *start).click_and_hold()
    actions.move_to_element_with_offset(canvas, *end).release().perform()
    got = _reading(page, "region")
    assert got["text"].startswith("Old light from the region:")
    assert angle_deg(got["rgb"], truth.light_rgb) < 0.5
