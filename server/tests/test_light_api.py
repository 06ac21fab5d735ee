"""The light from the plate in the service: POST /v1/light, and from=chart|region:...|estimate on /v1/relight,
against a real server (conftest.py) and plates rendered with a known light (relight.light.plates)."""

from __future__ import annotations

import json
import urllib.parse
from pathlib import Path

import numpy as np
import pytest

oiio = pytest.importorskip("OpenImageIO")
pytest.importorskip("cv2")
pytest.importorskip("colour")

from relight.light import angle_deg, measure  # noqa: E402
from relight.light.plates import render_plate  # noqa: E402

PROBLEM = "application/problem+json"


def _write(path: Path, pixels: np.ndarray) -> bytes:
    spec = oiio.ImageSpec(pixels.shape[1], pixels.shape[0], 3, "half")
    spec.attribute("compression", "zip")
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), spec)
    assert out.write_image(np.ascontiguousarray(pixels, dtype=np.float32))
    out.close()
    return path.read_bytes()


@pytest.fixture(scope="module")
def plates(tmp_path_factory):
    """A plate under FL11 with a chart (small enough for the module server's 4 MB), and one without."""
    folder = tmp_path_factory.mktemp("plates")
    plate = render_plate("FL11", size=(720, 405), seed=11, scale=0.5, exposure=1.5, noise=0.002, shapes=20)
    empty = render_plate("FL11", size=(320, 180), seed=12, chart=False, shapes=10)
    return plate, _write(folder / "plate.exr", plate.pixels), _write(folder / "empty.exr", empty.pixels)


def _problem(resp, status: int, kind: str) -> dict:
    code, headers, body = resp
    assert code == status, body
    assert {k.lower(): v for k, v in headers.items()}["content-type"].startswith(PROBLEM)
    doc = json.loads(body)
    assert doc["type"].endswith("/" + kind) and doc["status"] == status, doc
    assert "\n" not in doc["detail"] and "relight-server-" not in doc["detail"], doc  # one line, no private path
    return doc


def _header(headers: dict, name: str) -> str:
    return {k.lower(): v for k, v in headers.items()}[name.lower()]


def _read(body: bytes, tmp_path: Path) -> np.ndarray:
    path = tmp_path / "relit.exr"
    path.write_bytes(body)
    return oiio.ImageBuf(str(path)).get_pixels(oiio.FLOAT)[..., :3]


def _card(pixels, plate) -> np.ndarray:
    x, y, w, h = plate.grey_card
    return pixels[y + 2 : y + h - 2, x + 2 : x + w - 2].reshape(-1, 3).mean(0)


def test_the_light_of_a_chart_a_region_and_an_estimate(server, plates):
    plate, data, _ = plates
    code, _, body = server.post("/v1/light?how=chart", data)
    assert code == 200, body
    reading = json.loads(body)
    assert set(reading) >= {"rgb", "xy", "cct", "duv", "source", "warnings", "details", "width", "height"}
    assert reading["source"] == "chart" and (reading["width"], reading["height"]) == (720, 405)
    assert angle_deg(reading["rgb"], plate.light_rgb) < 1.0
    np.testing.assert_allclose(np.array(reading["details"]["corners"]), plate.corners, atol=4)
    assert len(reading["details"]["patches"]) == 24 and reading["details"]["delta_e00_mean"] < 3
    x, y, w, h = plate.grey_card
    code, _, body = server.post(f"/v1/light?how=region:{x + 2},{y + 2},{w - 4},{h - 4}", data)
    assert code == 200, body
    region = json.loads(body)
    assert region["source"] == "region" and angle_deg(region["rgb"], plate.light_rgb) < 0.5
    code, _, body = server.post("/v1/light?how=estimate:grey-edge", data)
    assert code == 200 and json.loads(body)["source"] == "estimate:grey-edge", body
    assert server.private_files() == []


@pytest.fixture
def keeping_server(tmp_path):
    """A server of its own: the images it keeps stay in its private folder until it stops."""
    from .conftest import Server

    s = Server(tmp_path / "tmp", "--jobs", "1")
    yield s
    s.stop()


def test_the_light_of_a_kept_image_is_the_uploads_without_its_pixels(keeping_server, plates):
    """GET /v1/images/{id}/light (the page's eyedropper): the same reading as POST /v1/light, from the copy
    the service keeps; an id it does not keep is a 404, a bad region the same 422."""
    server = keeping_server
    plate, data, _ = plates
    code, _, body = server.post("/v1/images", data)
    assert code == 200, body
    image = json.loads(body)["id"]
    x, y, w, h = plate.grey_card
    for how in ("chart", f"region:{x + 2},{y + 2},{w - 4},{h - 4}"):
        code, _, body = server.get(f"/v1/images/{image}/light?how={how}")
        assert code == 200, body
        kept = json.loads(body)
        upload = json.loads(server.post(f"/v1/light?how={how}", data)[2])
        np.testing.assert_allclose(kept["rgb"], upload["rgb"], rtol=1e-9)
        assert kept["source"] == upload["source"] and (kept["width"], kept["height"]) == (720, 405)
    _problem(server.get(f"/v1/images/{'0' * 64}/light?how=chart"), 404, "not-found")
    _problem(server.get(f"/v1/images/{image}/light?how=chart&part=3"), 400, "bad-parameter")
    _problem(server.get(f"/v1/images/{image}/light?how=chart&layer=diffuse."), 400, "bad-parameter")
    _problem(server.get(f"/v1/images/{image}/light?how=region:700,400,50,50"), 422, "light-not-measured")
    _problem(server.get(f"/v1/images/{image}/light?how=somewhere"), 400, "bad-parameter")


def test_what_gives_no_light_is_a_422_of_one_line(server, plates):
    _, data, empty = plates
    doc = _problem(server.post("/v1/light?how=chart", empty), 422, "light-not-measured")
    assert "no ColorChecker found" in doc["detail"]
    doc = _problem(server.post("/v1/light?how=region:700,400,50,50", data), 422, "light-not-measured")
    assert "outside" in doc["detail"]
    _problem(server.post("/v1/light?how=somewhere", data), 400, "bad-parameter")
    _problem(server.post("/v1/light?how=estimate:magic", data), 400, "unknown-name")
    _problem(server.post("/v1/light?how=chart&space=lin_nowhere", data), 400, "unknown-name")
    _problem(server.post("/v1/light?how=chart", b""), 400, "empty-body")
    _problem(server.post("/v1/relight?from=chart&to=D65", empty), 422, "light-not-measured")
    assert server.private_files() == []


def test_relight_from_the_plates_chart_neutralises_the_grey_card(server, plates, tmp_path):
    plate, data, _ = plates
    code, headers, body = server.post("/v1/relight?from=chart&to=D65", data)
    assert code == 200, body
    light = _header(headers, "X-Relight-Light")
    assert light.startswith("chart ") and "CCT" in light
    measured = [float(v) for v in light.split()[1].split(",")]
    assert angle_deg(measured, plate.light_rgb) < 1.0
    assert angle_deg(_card(_read(body, tmp_path), plate), np.ones(3)) < 0.5  # grey under D65
    x, y, w, h = plate.grey_card
    how = urllib.parse.quote(f"region:{x + 2},{y + 2},{w - 4},{h - 4}")
    code, headers, body = server.post(f"/v1/relight?from={how}&to=D65&method=cat:cat16", data)
    assert code == 200 and _header(headers, "X-Relight-Light").startswith("region "), body
    assert angle_deg(_card(_read(body, tmp_path), plate), np.ones(3)) < 0.5


def test_chart_fit_through_the_service_relights_the_chart_onto_its_reference(server, plates, tmp_path):
    from relight.colorimetry.illuminants import resolve
    from relight.colorimetry.spaces import working_space
    from relight.methods import chart as cf

    plate, data, _ = plates
    code, _, body = server.post("/v1/relight?from=chart&to=A&method=chart-fit", data)
    assert code == 200, body
    relit = measure(_read(body, tmp_path), "chart")
    ws = working_space("lin_rec709")
    target = resolve("A", ws)
    reference, _ = cf.reference_colours(cf.DEFAULT_REFERENCE, target, ws, "CIE 1931 2 Degree Standard Observer")
    de = cf.chart_de00(relit.chart.patches / plate.exposure, reference, target.rgb, ws)
    assert np.nanmean(de) < 1.5
    x, y, w, h = plate.grey_card
    doc = _problem(server.post(f"/v1/relight?from=region:{x},{y},{w},{h}&to=A&method=chart-fit", data), 400,
                   "bad-parameter")  # fmt: skip
    assert doc["detail"] == "chart-fit needs a chart: pass from=chart"
    doc = _problem(server.post("/v1/relight?from=D65&to=A&method=chart-fit", data), 400, "bad-parameter")
    assert "needs a chart" in doc["detail"]
    assert server.private_files() == []


def test_the_light_of_a_kept_image_is_read_from_the_layer_asked_for(keeping_server, plates, tmp_path):
    """The page measures the layer it shows: a chart in the ``diffuse.`` layer of a file whose plain R, G, B
    hold none is found there, and only there."""
    plate, _, _ = plates
    h, w = plate.pixels.shape[:2]
    spec = oiio.ImageSpec(w, h, 6, "half")
    spec.channelnames = ("R", "G", "B", "diffuse.R", "diffuse.G", "diffuse.B")
    path = tmp_path / "layers.exr"
    out = oiio.ImageOutput.create(str(path))
    pixels = np.concatenate([np.full_like(plate.pixels, 0.18), plate.pixels], axis=-1)
    assert out.open(str(path), spec) and out.write_image(np.ascontiguousarray(pixels, dtype=np.float32))
    out.close()
    code, _, body = keeping_server.post("/v1/images", path.read_bytes())
    assert code == 200, body
    image = json.loads(body)["id"]
    _problem(keeping_server.get(f"/v1/images/{image}/light?how=chart&part=0&layer="), 422, "light-not-measured")
    code, _, body = keeping_server.get(f"/v1/images/{image}/light?how=chart&part=0&layer=diffuse.")
    assert code == 200, body
    assert angle_deg(json.loads(body)["rgb"], plate.light_rgb) < 1.0
