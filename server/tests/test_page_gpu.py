"""The page's GPU endpoints (page_images.py): the image kept once under its content id in a bounded cache,
its half-float proxies, relit proxies and view LUTs, against a real server and against relight itself
(relight.relight, OpenImageIO's resize, OCIO). The image store's bounds are also checked on their own,
with a clock of the test's.
"""

from __future__ import annotations

import hashlib
import json
import urllib.parse
from pathlib import Path

import numpy as np
import pytest

oiio = pytest.importorskip("OpenImageIO")

from relight_server import gpu_data  # noqa: E402
from relight_server.image_store import ImageStore  # noqa: E402
from relight_server.problems import Problem  # noqa: E402

EXAMPLE = Path(__file__).resolve().parents[2] / "relight" / "data" / "examples" / "MtTamWest.exr"
SKY, YELLOW = "0.4,0.9,1", "1,0.9,0.1"


def q(**params) -> str:
    names = {"source": "from", "target": "to"}
    return urllib.parse.urlencode({names.get(k, k): v for k, v in params.items()})


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    from .conftest import Server

    env = {"RELIGHT_SERVER_PAGE_CACHE_PER_CLIENT": "2"}
    s = Server(tmp_path_factory.mktemp("gpu") / "tmp", "--jobs", "1", env=env)
    yield s
    s.stop()


def keep(server, body: bytes, headers=None) -> dict:
    code, _, answer = server.post("/v1/images", body, headers)
    assert code == 200, answer
    return json.loads(answer)


def proxy(server, image_id: str, **params) -> tuple[np.ndarray, dict]:
    code, headers, body = server.get(f"/v1/images/{image_id}/proxy?{q(**params)}")
    assert code == 200, body
    values, _ = gpu_data.decode(body)
    return values, {k.lower(): v for k, v in headers.items()}


def test_the_image_is_kept_under_the_sha256_of_its_bytes(server):
    body = EXAMPLE.read_bytes()
    first, again = keep(server, body), keep(server, body)
    assert first["id"] == again["id"] == hashlib.sha256(body).hexdigest()
    assert first["info"]["parts"][0]["width"] == 607 and first["info"]["colour_space"] == "lin_rec709"
    assert first["per_client"] == 2 and first["bytes"] == len(body)


def test_proxy_is_the_layer_fitted_to_the_panel_in_half_floats(server, tmp_path):
    image_id = keep(server, EXAMPLE.read_bytes())["id"]
    values, headers = proxy(server, image_id, width=320, height=400)
    assert values.shape == (193, 320, 3) and headers["x-relight-size"] == "320x193"
    # the same pixels as OpenImageIO's resize of the file to that long edge (the page's old EXR proxy)
    code, _, exr = server.post("/v1/proxy?preview=320", EXAMPLE.read_bytes())
    assert code == 200
    (tmp_path / "p.exr").write_bytes(exr)
    expected = oiio.ImageBuf(str(tmp_path / "p.exr")).get_pixels(oiio.FLOAT)
    assert np.allclose(values, expected, rtol=2**-10, atol=1e-6)  # half floats: 11 significant bits
    big, _ = proxy(server, image_id, width=4000, height=4000)
    assert big.shape == (366, 607, 3)  # never enlarged
    assert len(server.get(f"/v1/images/{image_id}/proxy?width=320&height=400")[2]) == 48 + 193 * 320 * 3 * 2


def test_relit_proxy_is_relight_on_the_same_pixels(server):
    import relight

    image_id = keep(server, EXAMPLE.read_bytes())["id"]
    plain, _ = proxy(server, image_id, width=256, height=256)
    for method in ("spectral:smits1999", "bilinear"):
        relit, _ = proxy(server, image_id, width=256, height=256, source="D65", target="A", method=method)
        # the server relights float32 pixels, then sends half floats; relight here starts from the half ones
        cpu = relight.relight(plain, "D65", "A", method=method)
        assert np.allclose(relit, cpu, rtol=4e-3, atol=2e-4), method
        assert np.abs(relit - plain).mean() > 0.01


def test_unknown_ids_and_bad_requests_are_problems(server):
    image_id = keep(server, EXAMPLE.read_bytes())["id"]
    code, _, body = server.get(f"/v1/images/{'0' * 64}/proxy?width=64&height=64")
    assert code == 404 and "upload it again" in json.loads(body)["detail"]
    assert server.get("/v1/images/nothex/proxy?width=64&height=64")[0] == 400
    assert server.get(f"/v1/images/{image_id}/proxy?width=0&height=64")[0] == 400
    assert server.get(f"/v1/images/{image_id}/proxy?width=64&height=64&method=classical")[0] == 400  # no lights
    assert server.get(f"/v1/images/{image_id}/proxy?width=64&height=64&layer=nope")[0] == 400
    assert server.post("/v1/images", b"not an image")[0] == 415


def test_a_client_keeps_at_most_its_quota(server, tmp_path):
    ids = []
    for i in range(3):  # three different images from one client (per-client quota 2)
        path = tmp_path / f"scaled{i}.exr"
        buf = oiio.ImageBufAlgo.mul(oiio.ImageBuf(str(EXAMPLE)), 1.0 + i)
        assert buf.write(str(path))
        ids.append(keep(server, path.read_bytes(), {"Authorization": "Bearer someone"})["id"])
    auth = {"Authorization": "Bearer someone"}
    status = [server.get(f"/v1/images/{i}/proxy?width=32&height=32", auth)[0] for i in ids]
    assert status == [404, 200, 200]
    # another client's image was not pushed out
    other = keep(server, EXAMPLE.read_bytes())["id"]
    assert server.get(f"/v1/images/{other}/proxy?width=32&height=32")[0] == 200


def test_view_lut_is_the_configs_view_at_its_points(server):
    from relight_server.preview_jobs import views

    view = views()[1][0]
    code, headers, body = server.get(f"/v1/view-lut?{q(view=view, size=17)}")
    assert code == 200
    lut, (lo, hi, *_) = gpu_data.decode(body)
    assert lut.shape == (17, 17, 17, 3) and (lo, hi) == (gpu_data.LUT_LO, gpu_data.LUT_HI)
    s = np.linspace(0, 1, 17)
    point = gpu_data._unshaped(np.array([[s[3], s[9], s[14]]]))  # r, g, b on the grid
    assert np.allclose(lut[14, 9, 3], gpu_data._view(point, view)[0], atol=1e-3)
    error = dict(kv.split("=") for kv in {k.lower(): v for k, v in headers.items()}["x-relight-lut-error"].split())
    assert float(error["max"]) >= float(error["p99"]) > 0
    assert server.get("/v1/view-lut?view=srgb")[0] == 400
    assert server.get("/v1/view-lut?view=nope")[0] == 400
    assert server.get(f"/v1/view-lut?{q(view=view, size=5)}")[0] == 400


def test_plan_gives_the_coefficients_the_gpu_controls(server):
    import relight
    from relight.maths.coefficients import Coefficients
    from relight.maths.operators import division_matrix, multiplication_matrix

    base = {"source": SKY, "target": YELLOW, "space": "ACEScg", "method": "bilinear", "input_space": "lin_rec709"}
    plan = json.loads(server.get(f"/v1/plan?{q(**base)}")[2])
    blended = json.loads(server.get(f"/v1/plan?{q(**base, blend=0.3)}")[2])
    k = Coefficients(np.array(plan["K"]), "from the plan").blend(0.3)
    src, dst = np.array(plan["from"]["rgb"]), np.array(plan["to"]["rgb"])
    m = multiplication_matrix(dst, k) @ division_matrix(src, k, threshold=plan["threshold"])
    assert np.allclose(m, blended["matrix"], atol=1e-9)
    pixel = np.array(plan["from_working"]) @ m @ np.array(plan["to_working"])
    assert np.allclose(pixel, blended["pixel_matrix"], atol=1e-9)
    assert not np.allclose(plan["to_working"], np.eye(3))  # lin_rec709 pixels, ACEScg working space
    assert np.allclose(plan["K"], relight.coefficients("ACEScg").K)


# --- the store on its own ---------------------------------------------------------------------------


class Clock:
    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


def _file(tmp: Path, name: str, size: int) -> str:
    path = tmp / name
    path.write_bytes(b"x" * size)
    return str(path)


def test_store_bounds_total_bytes_idle_time_and_images_per_client(tmp_path):
    clock = Clock()
    store = ImageStore(str(tmp_path / "store"), cap_bytes=250, ttl_s=60, per_client=2, clock=clock)
    ids = [f"{i:064x}" for i in range(6)]
    store.put(_file(tmp_path, "a", 100), ids[0], "openexr", "alice", {})
    store.put(_file(tmp_path, "b", 100), ids[1], "openexr", "bob", {})
    clock.now = 10
    store.get(ids[0])  # alice's is now the more recently used
    store.put(_file(tmp_path, "c", 100), ids[2], "openexr", "carol", {})  # 300 > 250: bob's (LRU) goes
    assert set(store.entries) == {ids[0], ids[2]} and store.bytes == 200
    store.put(_file(tmp_path, "d", 10), ids[3], "openexr", "alice", {})
    store.put(_file(tmp_path, "e", 10), ids[4], "openexr", "alice", {})  # alice's third: her oldest goes
    assert set(store.entries) == {ids[2], ids[3], ids[4]}
    with store.use(ids[2]):  # pinned: kept past its time while a job reads it
        clock.now = 100
        store.expire()
        assert set(store.entries) == {ids[2]}
    store.expire()
    assert not store.entries and not list((tmp_path / "store").iterdir())
    with pytest.raises(Problem) as err:
        store.get(ids[2])
    assert err.value.kind == "not-found"
    with pytest.raises(Problem) as err:
        store.put(_file(tmp_path, "f", 300), ids[5], "openexr", "dave", {})
    assert err.value.kind == "too-large" and not (tmp_path / "f").exists()


def test_grid_format_round_trips_and_refuses_other_bytes():
    values = np.random.default_rng(1).normal(size=(5, 7, 3)).astype(np.float32) * 1e3
    data = gpu_data.encode(values, (1.5, -2))
    back, params = gpu_data.decode(data)
    assert back.shape == (5, 7, 3) and params[:2] == (1.5, -2.0)
    assert np.allclose(back, values, rtol=2**-11)
    huge, _ = gpu_data.decode(gpu_data.encode(np.array([[[1e6, -1e6, np.nan]]])))
    assert huge.tolist() == [[[gpu_data.HALF_MAX, -gpu_data.HALF_MAX, 0.0]]]
    with pytest.raises(ValueError):
        gpu_data.decode(b"XXXX" + data[4:])
