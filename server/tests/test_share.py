"""Costly and cross-site clients, in this process (no server): the decode budget, reduced reads, the fair
share's turns and counts, the Host, origin and key checks (relight_server.access), HEAD and the metrics'
route of a refused request. The end-to-end checks are in test_costly.py."""

from __future__ import annotations

import asyncio
import itertools
import types

import numpy as np
import pytest

oiio = pytest.importorskip("OpenImageIO")
pytest.importorskip("fastapi")

from relight.errors import LimitExceeded, UsageError  # noqa: E402
from relight_server import jobs  # noqa: E402
from relight_server.access import Access, Backoff, cross_origin, host_name  # noqa: E402
from relight_server.limits import Limits  # noqa: E402
from relight_server.problems import Problem  # noqa: E402
from relight_server.reduced import read_layer  # noqa: E402
from relight_server.share import FairShare  # noqa: E402

LIMITS = Limits(jobs=1, worker_memory_mb=2048)


# --- the decode budget --------------------------------------------------------------------------------------


def spec(w, h, n):
    return types.SimpleNamespace(width=w, height=h, nchannels=n)


def test_the_default_pixel_budget_is_imgproxys():
    assert Limits(worker_memory_mb=2048).max_pixels == 4096 * 4096  # 16.8 MP, IMGPROXY_MAX_SRC_RESOLUTION


def test_a_file_may_not_decode_to_far_more_than_its_size():
    limits = Limits(worker_memory_mb=2048, max_decode_ratio=100, decode_free_mb=1)
    jobs.check_decode_budget(3 * 1024 * 1024, [spec(1024, 1024, 3)], limits)  # 12 MiB from 3 MiB: 4x
    jobs.check_decode_budget(1000, [spec(256, 256, 4)], limits)  # 1 MiB: under the free budget
    with pytest.raises(LimitExceeded, match="would decode to 192 MiB") as err:
        jobs.check_decode_budget(424_000, [spec(4096, 4096, 3)], limits)  # zeros: 475x
    assert err.value.kind == "too-large"
    parts = [spec(2048, 2048, 4), spec(1024, 1024, 4)]  # every part and MIP level counts
    with pytest.raises(LimitExceeded):
        jobs.check_decode_budget(200_000, parts, limits)


# --- reduced reads ------------------------------------------------------------------------------------------


def gradient(h, w) -> np.ndarray:
    y, x = np.mgrid[0:h, 0:w].astype(np.float32)
    return np.stack([x / w, y / h, (x * y) / (w * h)], axis=-1)


def write(path, pixels, **attributes):
    h, w, n = pixels.shape
    s = oiio.ImageSpec(w, h, n, "float")
    for k, v in attributes.items():
        s.attribute(k, v)
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), s) and out.write_image(pixels)
    out.close()
    return str(path)


def test_a_layer_is_averaged_down_band_by_band_and_each_band_can_stop_it(tmp_path):
    pixels = gradient(600, 1000)
    path = write(tmp_path / "g.exr", pixels)
    calls = []
    layer = read_layer(path, 0, lambda s: [0, 1, 2], 100, check=lambda: calls.append(1))
    assert layer.factor == 10 and layer.level == 0 and layer.rgb.shape == (60, 100, 3)
    expected = pixels.reshape(60, 10, 100, 10, 3).mean(axis=(1, 3))
    np.testing.assert_allclose(layer.rgb, expected, rtol=0, atol=1e-5)
    assert len(calls) == int(np.ceil(600 / 60))  # one look at the cancel flag per band of 60 rows

    def stop():
        if len(calls) > 12:
            raise UsageError("stopped")
        calls.append(1)

    with pytest.raises(UsageError, match="stopped"):
        read_layer(path, 0, lambda s: [0, 1, 2], 100, check=stop)
    assert len(calls) == 13  # it stopped at the third band, not at the end


def test_a_partial_last_box_is_the_mean_of_what_it_covers(tmp_path):
    pixels = gradient(25, 23)
    layer = read_layer(write(tmp_path / "odd.exr", pixels), 0, lambda s: [2, 1, 0], 10)
    assert layer.factor == 2 and layer.rgb.shape == (13, 12, 3)
    np.testing.assert_allclose(layer.rgb[-1, -1], pixels[24, 22, ::-1], atol=1e-6)
    np.testing.assert_allclose(layer.rgb[0, 0], pixels[:2, :2, ::-1].mean(axis=(0, 1)), atol=1e-6)


def test_a_mip_mapped_file_is_read_at_the_smallest_level_big_enough(tmp_path):
    src = oiio.ImageBuf(gradient(1024, 1024))
    path = str(tmp_path / "mip.exr")
    config = oiio.ImageSpec()
    config.attribute("maketx:filtername", "box")
    assert oiio.ImageBufAlgo.make_texture(oiio.MakeTxTexture, src, path, config), oiio.geterror()
    layer = read_layer(path, 0, lambda s: [0, 1, 2], 100)
    assert layer.level == 3 and layer.factor == 1 and layer.rgb.shape == (128, 128, 3)  # 1024 / 2**3
    assert layer.spec.width == 1024  # the part's own size, for the proxy's headers
    with pytest.raises(UsageError, match="1 part"):
        read_layer(path, 1, lambda s: [0, 1, 2], 100)


# --- turns and shares ---------------------------------------------------------------------------------------


def test_turns_go_round_the_clients():
    async def run():
        share = FairShare(LIMITS, turns=1, cpu_rate=1.0)
        order, release = [], asyncio.Event()

        async def job(client, name):
            await share.turn(client, 10)
            order.append(name)
            if name == "a1":
                await release.wait()  # holds the only worker until the others wait
            await asyncio.sleep(0)
            share.end_turn()

        first = asyncio.ensure_future(job("a", "a1"))
        tasks = []
        for client, name in (("a", "a2"), ("a", "a3"), ("b", "b1")):
            await asyncio.sleep(0)
            tasks.append(asyncio.ensure_future(job(client, name)))
        while share.waiting < 3:
            await asyncio.sleep(0)
        release.set()
        await asyncio.gather(first, *tasks)
        return order

    assert asyncio.run(run()) == ["a1", "a2", "b1", "a3"]  # b's job is not behind all of a's


def test_a_turn_given_up_is_passed_on():
    async def run():
        share = FairShare(LIMITS, turns=1, cpu_rate=1.0)
        await share.turn("a", 1)
        with pytest.raises(asyncio.TimeoutError):
            await share.turn("b", 0.01)
        share.end_turn()
        await asyncio.wait_for(share.turn("c", 1), 1)  # b's wait was forgotten: c gets the worker
        return share.waiting

    assert asyncio.run(run()) == 0


def test_a_client_past_its_places_or_its_cpu_seconds_is_refused_and_others_are_not():
    limits = Limits(jobs=1, queue=3, uploads=8, worker_memory_mb=2048, client_cpu_s=1.0)
    share = FairShare(limits, turns=1, cpu_rate=0.001)
    assert limits.client_uploads == 2 and limits.client_jobs == 2
    share.hold("a")
    share.hold("a")
    with pytest.raises(Problem) as err:
        share.hold("a")
    assert err.value.status == 429 and err.value.headers["Retry-After"] == str(limits.retry_after_s)
    share.hold("b")
    share.admit("a")
    share.admit("a")
    with pytest.raises(Problem, match="2 jobs running or queued"):
        share.admit("a")
    share.admit("b")
    share.done("a", 0.5)
    share.done("a", 3.0)  # 3.5 CPU seconds: 2.5 over its burst, refilled at 0.001/s
    share.release("a")
    with pytest.raises(Problem, match="spent its share") as err:
        share.hold("a")
    assert int(err.value.headers["Retry-After"]) >= 2000
    share.hold("b")


# --- who may ask ------------------------------------------------------------------------------------------


def call(app, method="GET", path="/v1/methods", headers=(), client="127.0.0.1"):
    """(status, headers) of one request to the ASGI ``app``, answered in this process."""
    from .conftest import asgi_request

    return asgi_request(app, method, path, "", headers, client)[:2]


async def ok(scope, receive, send):
    await send({"type": "http.response.start", "status": 200, "headers": []})
    await send({"type": "http.response.body", "body": b"ok"})


def test_without_a_key_only_loopback_hosts_are_served():
    app = Access(ok)
    for host in ("127.0.0.1:8000", "localhost", "LOCALHOST:1", "[::1]:8000"):
        assert call(app, headers=[("Host", host)])[0] == 200, host
    for host in ("evil.example", "evil.example:8000", "127.0.0.1.nip.io", ""):
        assert call(app, headers=[("Host", host)])[0] == 421, host
    assert call(app, path="/healthz", headers=[("Host", "lb.internal")])[0] == 200
    assert call(Access(ok, allowed_hosts=("relight.lan",)), headers=[("Host", "relight.lan:80")])[0] == 200
    assert call(Access(ok, allowed_hosts=("*",)), headers=[("Host", "anything")])[0] == 200
    assert call(Access(ok, keys=("k",)), headers=[("Host", "anything"), ("Authorization", "Bearer k")])[0] == 200
    assert host_name("[::1]:80") == "::1" and host_name("::1") == "::1"


def test_a_page_of_another_origin_is_refused_before_any_work():
    app = Access(ok)
    same = [("Host", "127.0.0.1:8000")]
    assert call(app, "POST", "/v1/relight", [*same, ("Origin", "http://127.0.0.1:8000")])[0] == 200
    assert call(app, "POST", "/v1/relight", [*same, ("Sec-Fetch-Site", "same-origin")])[0] == 200
    for header in (("Origin", "http://evil.example"), ("Origin", "null"), ("Origin", "http://127.0.0.1:9999"),
                   ("Sec-Fetch-Site", "cross-site"), ("Sec-Fetch-Site", "same-site")):  # fmt: skip
        assert call(app, "POST", "/v1/relight", [*same, header])[0] == 403, header
    assert call(app, "GET", "/", [*same, ("Sec-Fetch-Site", "cross-site")])[0] == 200  # the page is no work
    assert cross_origin([]) is None  # curl, scripts: no Origin, no Sec-Fetch-Site


def test_wrong_keys_from_an_address_wait_longer_and_longer_and_others_do_not():
    rejected = []
    app = Access(ok, keys=("k1", "k2"), key_failures=2, on_reject=rejected.append)
    host = ("Host", "h")
    right, wrong = [host, ("Authorization", "Bearer k2")], [host, ("Authorization", "Bearer nope")]
    assert call(app, headers=right)[0] == 200
    assert [call(app, headers=wrong)[0] for _ in range(2)] == [401, 401]
    status, headers = call(app, headers=wrong)  # the third: a wait of 1 s
    assert status == 401 and headers["retry-after"] == "1"
    status, headers = call(app, headers=right)  # waiting: not even the right key is compared
    assert status == 429 and int(headers["retry-after"]) >= 1
    assert call(app, headers=right, client="10.0.0.2")[0] == 200
    assert rejected == ["unauthorized"] * 3 + ["too-many-requests"]
    # no key at all is not a guess (a page's first requests, before it asks for the key): never counted
    page = [call(app, headers=[host], client="10.0.0.3")[0] for _ in range(6)]
    assert page == [401] * 6 and call(app, headers=right, client="10.0.0.3")[0] == 200
    backoff = Backoff(free=0)
    waits = [backoff.failed("x") for _ in range(8)]
    # never shorter (to the clock's progress between two calls), doubling, then capped at 60 s
    assert all(b > a - 0.01 for a, b in itertools.pairwise(waits)) and waits[1] > 1.5 * waits[0]
    assert max(waits) <= 60 and waits[-1] > 59


def test_a_refused_request_is_counted_under_its_route_and_head_is_get():
    from relight_server.app import create_app

    app = create_app(LIMITS, "key")
    assert call(app, headers=[("Host", "h")])[0] == 401
    text = app.state.service.metrics.render().decode()
    assert 'route="/v1/methods",status="401"' in text and 'route="other",status="401"' not in text
    status, headers = call(app, "HEAD", "/openapi.json", [("Host", "h"), ("Authorization", "Bearer key")])
    assert status == 200 and int(headers["content-length"]) > 1000
