"""The service against costly and cross-site clients, end to end (a real ``relight serve``; docs/server.md,
"Costly and cross-site clients"). Assertions are on events and answers, never on wall time: the latencies
are measured by ``python benchmarks/bench_server.py --costly``."""

from __future__ import annotations

import http.client
import json
import select
import socket
import threading
import time

import numpy as np
import pytest

oiio = pytest.importorskip("OpenImageIO")
psutil = pytest.importorskip("psutil")

PROBLEM = "application/problem+json"


@pytest.fixture(scope="module")
def server(costly_server):
    """One server for the module, with conftest.COSTLY's limits."""
    return costly_server


def exr(path, pixels, compression="zip") -> bytes:
    h, w, n = pixels.shape
    spec = oiio.ImageSpec(w, h, n, "half")
    spec.attribute("compression", compression)
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), spec) and out.write_image(np.ascontiguousarray(pixels, np.float32))
    out.close()
    return path.read_bytes()


@pytest.fixture(scope="module")
def images(tmp_path_factory) -> dict:
    tmp = tmp_path_factory.mktemp("costly-img")
    rng = np.random.default_rng(3)
    y, x = np.mgrid[0:1400, 0:1400].astype(np.float32) / 1400
    return {
        "small": exr(tmp / "small.exr", rng.uniform(0, 1, (48, 64, 3))),
        "zeros": exr(tmp / "zeros.exr", np.zeros((2048, 2048, 3), np.float32)),  # 48 MiB from a few KB
        # seconds of per-pixel Smits work, and within the decode budget: a gradient compresses only a few times
        "slow": exr(tmp / "slow.exr", np.stack([x, y, (x + y) / 2], axis=-1), "none"),
    }


def post(port: int, path: str, body: bytes = b"", headers: dict | None = None, source: str = "127.0.0.1"):
    """POST from the address ``source`` (any of 127/8 reaches the server): (status, headers, body)."""
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=120, source_address=(source, 0))
    try:
        conn.request("POST", path, body, {"Content-Type": "application/octet-stream", **(headers or {})})
        resp = conn.getresponse()
        return resp.status, {k.lower(): v for k, v in resp.getheaders()}, resp.read()
    finally:
        conn.close()


def problem(answer, status: int, kind: str) -> dict:
    code, headers, body = answer
    assert code == status, body[:300]
    assert headers["content-type"].startswith(PROBLEM)
    doc = json.loads(body)
    assert doc["type"].endswith("/" + kind), doc
    return doc


def metric(server, name: str) -> float:
    for line in server.get("/metrics")[2].decode().splitlines():
        if line.startswith(name + " "):
            return float(line.split()[1])
    return 0.0


def until(condition, seconds: float) -> bool:
    deadline = time.monotonic() + seconds
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.05)
    return True


def wait_for(condition, seconds: float, what: str) -> None:
    deadline = time.monotonic() + seconds
    while not condition():
        assert time.monotonic() < deadline, what
        time.sleep(0.05)


# --- connections ------------------------------------------------------------------------------------------


def test_healthz_answers_when_every_connection_is_busy(server):
    # first in the module: an early reply's connection lingers 2 s, busy (connections.LINGER_S)
    busy = []
    try:
        head = b"POST /v1/relight?from=D65&to=A HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Length: 9999\r\n\r\nv/1"
        for i in range(7):  # 7 addresses: each holds one connection, busy with an unfinished upload
            busy.append(socket.create_connection(("127.0.0.1", server.port), 30, (f"127.0.5.{i + 1}", 0)))
            busy[-1].sendall(head)
        wait_for(lambda: server.health()["held"] == 7, 20, "seven connections are busy")
        for _ in range(20):  # the eighth, once the server has let go of the connections that looked
            s = socket.create_connection(("127.0.0.1", server.port), 30, ("127.0.5.8", 0))
            s.sendall(head)
            if not select.select([s], [], [], 2)[0]:  # no answer: it is in, its body awaited
                busy.append(s)
                break
            s.close()
        wait_for(lambda: server.health()["held"] == 8, 20, "every connection is busy")  # past the limit: answered
        assert len(busy) == 8 and server.health()["held"] == 8
        assert server.get("/healthz")[0] == 200
        with socket.create_connection(("127.0.0.1", server.port), timeout=30) as s:
            s.sendall(b"GET /v1/methods HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n")
            assert s.recv(65536).startswith(b"HTTP/1.1 503")
    finally:
        for s in busy:
            s.close()
    wait_for(lambda: server.get("/v1/methods")[0] == 200, 20, "the connections are free again")


# --- decode cost ------------------------------------------------------------------------------------------


def test_zero_files_that_claim_many_pixels_are_refused_from_the_header(server, images):
    answers = []
    paths = ("/v1/relight?from=D65&to=A", "/v1/proxy", "/v1/relight?from=D65&to=A", "/v1/preview?from=D65&to=A")
    threads = [
        threading.Thread(
            target=lambda i=i, p=p: answers.append(post(server.port, p, images["zeros"], source=f"127.0.6.{i}"))
        )
        for i, p in enumerate(paths, 1)
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join(120)
    assert len(answers) == 4
    for answer in answers:
        assert "would decode to 48 MiB" in problem(answer, 413, "too-large")["detail"]
    assert post(server.port, "/v1/relight?from=D65&to=A", images["small"])[0] == 200


# --- cancellation -----------------------------------------------------------------------------------------


def test_four_hang_ups_mid_job_stop_their_jobs_and_keep_the_worker(server, images):
    workers = server.workers()
    restarts, cancelled = server.health()["worker_restarts"], metric(server, "relight_jobs_cancelled_total")
    body = images["slow"]
    for _ in range(4):
        s = socket.create_connection(("127.0.0.1", server.port), timeout=60)
        s.sendall(
            b"POST /v1/relight?from=D65&to=A&method=spectral:smits1999 HTTP/1.1\r\nHost: 127.0.0.1\r\n"
            b"Content-Length: %d\r\n\r\n" % len(body) + body
        )
        wait_for(lambda: server.health()["running"] == 1, 60, "the job runs")
        s.close()
        wait_for(lambda: server.health()["running"] == 0, 60, "the job stopped")
    assert metric(server, "relight_jobs_cancelled_total") == cancelled + 4
    assert server.workers() == workers and server.health()["worker_restarts"] == restarts
    assert post(server.port, "/v1/relight?from=D65&to=A", images["small"])[0] == 200


# --- a fair share -----------------------------------------------------------------------------------------


def drip(port: int, source: str, stop: threading.Event) -> None:
    """A body at 5 bytes/s from ``source`` until ``stop``: one upload place held."""
    with socket.create_connection(("127.0.0.1", port), 30, (source, 0)) as s:
        s.sendall(
            b"POST /v1/relight?from=D65&to=A HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Length: 100000\r\n\r\nv/1\x01"
        )
        while not stop.wait(0.2):
            try:
                s.send(b"\0")
            except OSError:
                return


def test_another_client_is_served_while_one_holds_its_share(server, images):
    stop = threading.Event()
    held = metric(server, "relight_requests_held")
    threads = [threading.Thread(target=drip, args=(server.port, "127.0.3.1", stop)) for _ in range(2)]
    for t in threads:
        t.start()
    try:
        wait_for(lambda: metric(server, "relight_requests_held") >= held + 2, 20, "the slow uploads are in")
        greedy = post(server.port, "/v1/relight?from=D65&to=A", images["small"], source="127.0.3.1")
        doc = problem(greedy, 429, "too-many-requests")
        assert int(greedy[1]["retry-after"]) >= 1 and "share is 2 of 8" in doc["detail"]
        assert post(server.port, "/v1/relight?from=D65&to=A", images["small"], source="127.0.3.2")[0] == 200
    finally:
        stop.set()
        for t in threads:
            t.join(30)
    assert 'relight_rejections_total{reason="too-many-requests"}' in server.get("/metrics")[2].decode()


def test_a_client_past_its_cpu_seconds_waits_and_others_do_not(start_server, tmp_path):
    rng = np.random.default_rng(4)
    image = exr(tmp_path / "noise.exr", rng.uniform(0, 1, (256, 256, 3)))
    s = start_server("--jobs", "1", "--client-cpu-s", "0.001", "--client-cpu-share", "0.00001")
    assert post(s.port, "/v1/relight?from=D65&to=A", image, source="127.0.4.1")[0] == 200
    again = post(s.port, "/v1/relight?from=D65&to=A", image, source="127.0.4.1")
    assert "spent its share" in problem(again, 429, "too-many-requests")["detail"]
    assert int(again[1]["retry-after"]) >= 60  # its job's CPU seconds, refilled at 0.00002 a second
    assert post(s.port, "/v1/relight?from=D65&to=A", image, source="127.0.4.2")[0] == 200


# --- cross-site -------------------------------------------------------------------------------------------


def test_dns_rebinding_and_cross_origin_posts_are_refused_before_any_work(server, images):
    done = 'route="/v1/relight",status="200"'
    before = server.get("/metrics")[2].decode().count(done)
    rebound = post(server.port, "/v1/relight?from=D65&to=A", images["small"], {"Host": "attacker.example:8000"})
    problem(rebound, 421, "unknown-host")
    form = {"Content-Type": "text/plain", "Origin": "http://attacker.example"}  # a form a page may send unasked
    answer = post(server.port, "/v1/relight?from=D65&to=A", images["small"], form)
    problem(answer, 403, "cross-origin")
    assert answer[1]["connection"] == "close"  # an early reply: the body is not read
    assert server.get("/metrics")[2].decode().count(done) == before
    same = {"Origin": f"http://127.0.0.1:{server.port}", "Sec-Fetch-Site": "same-origin"}
    assert post(server.port, "/v1/relight?from=D65&to=A", images["small"], same)[0] == 200  # the page itself


# --- the smaller fixes ------------------------------------------------------------------------------------


def test_look_names_of_dots_are_400_not_500(server):
    for name in ("..", ".", "...", "..x"):
        answer = post(server.port, f"/v1/ocio/export?from=D65&to=A&archive=true&name={name}")
        assert "dot" in problem(answer, 400, "bad-parameter")["detail"], name


def test_head_of_the_page_and_no_docs_from_a_cdn(server):
    conn = http.client.HTTPConnection("127.0.0.1", server.port, timeout=30)
    conn.request("HEAD", "/")
    resp = conn.getresponse()
    assert resp.status == 200 and resp.read() == b"" and int(resp.getheader("content-length")) > 100
    conn.close()
    assert server.get("/docs")[0] == 404 and server.get("/openapi.json")[0] == 200
