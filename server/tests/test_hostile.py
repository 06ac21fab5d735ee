"""The service against hostile clients: a real ``relight serve`` on 127.0.0.1, small limits so that each
attack is over in seconds, and loops that stop by themselves. See docs/server.md, "Hostile clients"."""

from __future__ import annotations

import http.client
import json
import os
import random
import select
import signal
import socket
import string
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

oiio = pytest.importorskip("OpenImageIO")
psutil = pytest.importorskip("psutil")

PROBLEM = "application/problem+json"
RELIGHT = [sys.executable, "-c", "import sys; from relight.cli import main; sys.exit(main())"]


@pytest.fixture(scope="module")
def server(hostile_server):
    """One server for the module, with conftest.HOSTILE's limits: one worker, timeouts of about a second."""
    return hostile_server


def write_exr(path: Path, pixels: np.ndarray) -> Path:
    h, w, n = pixels.shape
    spec = oiio.ImageSpec(w, h, n, "half")
    spec.attribute("compression", "zip")
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), spec)
    assert out.write_image(np.ascontiguousarray(pixels, dtype=np.float32))
    out.close()
    return path


@pytest.fixture(scope="module")
def small(tmp_path_factory) -> bytes:
    rng = np.random.default_rng(1)
    return write_exr(tmp_path_factory.mktemp("img") / "small.exr", rng.uniform(0, 1, (48, 64, 3))).read_bytes()


@pytest.fixture(scope="module")
def slow_frame(tmp_path_factory, long_job_frame) -> bytes:
    """A 7.8 MP frame (within HOSTILE's 8 MP) small once compressed, seconds of per-pixel Smits work."""
    return long_job_frame(tmp_path_factory.mktemp("img") / "slow.exr", 2800).read_bytes()


def problem(code, headers, body, status: int, kind: str) -> dict:
    headers = {k.lower(): v for k, v in headers.items()}
    assert code == status, body
    assert headers["content-type"].startswith(PROBLEM), headers
    doc = json.loads(body)
    assert doc["status"] == status and doc["type"].endswith("/" + kind), doc
    return doc


def raw(port: int, data: bytes, timeout: float = 10.0) -> tuple[float, bytes]:
    """Send ``data`` on a new connection and read until the server closes it: (seconds, what came back)."""
    with socket.create_connection(("127.0.0.1", port), timeout=timeout) as s:
        start = time.monotonic()
        s.sendall(data)
        out = b""
        while chunk := s.recv(65536):
            out += chunk
        return time.monotonic() - start, out


def split(response: bytes) -> tuple[int, dict, bytes]:
    head, _, body = response.partition(b"\r\n\r\n")
    lines = head.decode("latin-1").split("\r\n")
    headers = dict(line.split(": ", 1) for line in lines[1:])
    return int(lines[0].split()[1]), headers, body


def metric(server, name: str) -> float:
    for line in server.get("/metrics")[2].decode().splitlines():
        if line.startswith(name + " "):
            return float(line.split()[1])
    raise AssertionError(f"{name} is not in /metrics")


def wait_for(condition, seconds: float, what: str) -> None:
    deadline = time.monotonic() + seconds
    while not condition():
        assert time.monotonic() < deadline, what
        time.sleep(0.05)


def tree_rss(server) -> int:
    proc = psutil.Process(server.proc.pid)
    return sum(p.memory_info().rss for p in [proc, *proc.children(recursive=True)])


# --- metrics ------------------------------------------------------------------------------------------


def test_random_method_tokens_leave_the_metrics_bounded(server):
    """Two rounds of 500 requests with random method tokens and paths: the second adds nothing to /metrics
    (the labels are the known methods or "other", and the route table's paths or "other")."""
    rng = random.Random(14)
    server.get("/metrics")  # its own series exist from here on
    sizes = []
    for _ in range(2):
        conn = http.client.HTTPConnection("127.0.0.1", server.port, timeout=30)
        for _ in range(500):
            token = "".join(rng.choices(string.ascii_uppercase, k=rng.randint(3, 12)))
            conn.request(token, rng.choice(["/healthz", "/v1/relight", f"/x{rng.random()}"]))
            resp = conn.getresponse()
            resp.read()
            assert resp.status in (404, 405) and resp.getheader("content-type").startswith(PROBLEM)
        conn.close()
        text = server.get("/metrics")[2].decode()
        sizes.append(len(text))
    methods = {line.split('method="')[1].split('"')[0] for line in text.splitlines() if 'method="' in line}
    routes = {line.split('route="')[1].split('"')[0] for line in text.splitlines() if 'route="' in line}
    assert methods <= {"GET", "HEAD", "POST", "PUT", "DELETE", "PATCH", "OPTIONS", "other"}, methods
    assert "other" in methods and all(r == "other" or r.startswith("/") for r in routes), routes
    assert sizes[1] - sizes[0] < 200 and sizes[1] < 20_000, sizes  # only the counts' digits change


# --- slow clients ---------------------------------------------------------------------------------------


def test_ten_drip_feeding_clients_do_not_stop_a_normal_request(server, small):
    """10 bodies at 5 bytes/s (each announcing 100 kB), from 10 addresses (one client's share of the upload
    places is 4): they hold no job's place, the normal request is answered at once, and each drip-feeder is
    cut off with 408 once below the minimum rate."""
    answers = {}

    def drip(i: int) -> None:
        with socket.create_connection(("127.0.0.1", server.port), 30, (f"127.0.1.{i + 1}", 0)) as s:
            s.sendall(
                b"POST /v1/relight?from=D65&to=A HTTP/1.1\r\nHost: 127.0.0.1\r\n"
                b"Content-Length: 100000\r\n\r\n\x76\x2f\x31\x01"
            )
            start, out = time.monotonic(), b""
            try:
                while time.monotonic() - start < 20:
                    s.send(b"\0")
                    if select.select([s], [], [], 0.2)[0]:
                        chunk = s.recv(65536)
                        if not chunk:
                            break
                        out += chunk
            except OSError:
                pass
            answers[i] = (time.monotonic() - start, out)

    threads = [threading.Thread(target=drip, args=(i,)) for i in range(10)]
    for t in threads:
        t.start()
    wait_for(lambda: metric(server, "relight_requests_held") >= 10, 10, "the drip-feeders are in")
    code, _, _ = server.post("/v1/relight?from=D65&to=A", small)
    assert code == 200  # served while the drip-feeders hold their places (no wall-time bound: events only)
    for t in threads:
        t.join(30)
    assert len(answers) == 10
    for _, out in answers.values():
        assert out.startswith(b"HTTP/1.1 408") and b"too slowly" in out, out[:300]  # cut, not left to drip


def test_an_unfinished_header_is_closed_within_the_header_timeout(server):
    seconds, out = raw(server.port, b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Half: ")
    code, headers, body = split(out)
    problem(code, headers, body, 408, "request-timeout")
    assert headers["connection"] == "close" and seconds >= 1  # --header-timeout-s 1: not before it
    seconds, out = raw(server.port, b"")  # a silent connection too
    assert out.startswith(b"HTTP/1.1 408") and seconds >= 1


def test_500_idle_sockets_then_healthz_answers(server):
    fds_before = psutil.Process(server.proc.pid).num_fds()
    idle = []
    try:
        for _ in range(500):  # 5x --max-connections: the longest idle ones are closed to make room
            idle.append(socket.create_connection(("127.0.0.1", server.port), timeout=10))
        code, _, body = server.get("/healthz")
        assert code == 200 and json.loads(body)["workers"] == 1
        assert psutil.Process(server.proc.pid).num_fds() <= fds_before + 100 + 10
    finally:
        for s in idle:
            s.close()
    assert server.get("/healthz")[0] == 200


def test_an_early_4xx_closes_the_connection_and_reads_no_more_of_the_body(server):
    """A bad request announcing 1 GiB: 400 with Connection: close at once; the server half-closes and
    stops reading, so the client cannot push more than a little of the body."""
    with socket.create_connection(("127.0.0.1", server.port), timeout=10) as s:
        s.sendall(b"POST /v1/relight?from=D65 HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Length: 1073741824\r\n\r\n")
        s.sendall(b"\x76\x2f\x31\x01" + bytes(4096))
        out = b""
        while b"\r\n\r\n" not in out or len(split(out)[2]) < int(split(out)[1]["content-length"]):
            out += s.recv(65536)
        code, headers, body = split(out)
        problem(code, headers, body, 400, "bad-parameter")
        assert headers["connection"] == "close"
        sent, start, chunk = 0, time.monotonic(), bytes(1 << 20)
        try:
            while sent < 1 << 30 and time.monotonic() - start < 15:
                sent += s.send(chunk)
        except OSError:  # the server has closed: what it did not read is refused
            pass
    assert sent < 64 << 20, sent  # not drained: at most the linger's and the kernel's buffers
    assert server.get("/healthz")[0] == 200


# --- malformed HTTP and uploads -------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("request_bytes", "status", "kind"),
    [
        (b"GARBAGE\r\n\r\n", 400, "bad-request"),
        (b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Big: " + b"a" * 5000 + b"\r\n\r\n", 431, "headers-too-large"),
        (b"POST /v1/relight HTTP/1.1\r\nHost: 127.0.0.1\r\nTransfer-Encoding: gzip\r\n\r\n", 501, "not-implemented"),
    ],
)
def test_what_the_parser_refuses_is_a_problem_document(server, request_bytes, status, kind):
    _, out = raw(server.port, request_bytes)
    code, headers, body = split(out)
    problem(code, headers, body, status, kind)
    assert headers["connection"] == "close"


def test_head_healthz(server):
    conn = http.client.HTTPConnection("127.0.0.1", server.port, timeout=10)
    conn.request("HEAD", "/healthz")
    resp = conn.getresponse()
    assert resp.status == 200 and resp.read() == b""
    conn.close()


def test_an_unterminated_multipart_body_is_refused(server, small):
    head = b'--b\r\nContent-Disposition: form-data; name="file"; filename="x.exr"\r\n\r\n'
    headers = {"Content-Type": "multipart/form-data; boundary=b"}
    for body in (head + small, head + small + b"\r\n--b"):  # no closing boundary
        problem(*server.post("/v1/relight?from=D65&to=A", body, headers), 400, "bad-multipart")
    assert server.post("/v1/relight?from=D65&to=A", head + small + b"\r\n--b--\r\n", headers)[0] == 200


# --- files over the limits of the whole file -------------------------------------------------------------


def test_a_multipart_exr_over_the_total_pixel_limit_is_refused_in_seconds(server, tmp_path):
    """8 parts of 1024x1024: each under --max-pixels 8000000, together over it."""
    path = str(tmp_path / "parts.exr")
    specs = []
    for i in range(8):
        spec = oiio.ImageSpec(1024, 1024, 3, "half")
        spec.attribute("name", f"part{i}")
        spec.attribute("compression", "zip")
        specs.append(spec)
    out = oiio.ImageOutput.create(path)
    assert out.open(path, specs)
    for i, spec in enumerate(specs):
        if i:
            assert out.open(path, spec, "AppendSubimage")
        assert out.write_image(np.full((1024, 1024, 3), 0.25, np.float32))
    out.close()
    doc = problem(*server.post("/v1/relight?from=D65&to=A", Path(path).read_bytes()), 413, "too-large")
    assert "8388608 pixels" in doc["detail"] and "8 parts" in doc["detail"]  # from the header: nothing decoded


def test_a_png_bomb_is_refused_before_it_is_decoded(server, tmp_path):
    """A 2800x2800 RGBA16 PNG of zeros (small): its pixels are under the limit, but relighting it through
    its sRGB encoding would take about 1.2 GiB (a worker allows 1 GiB): 413 from the header, nothing decoded."""
    path = str(tmp_path / "bomb.png")
    buf = oiio.ImageBuf(oiio.ImageSpec(2800, 2800, 4, "uint16"))  # zeros
    assert buf.write(path)
    data = Path(path).read_bytes()
    assert len(data) < 200_000
    (worker,) = server.workers()
    peak = _peak_rss(worker.pid)
    doc = problem(*server.post("/v1/relight?from=D65&to=A", data), 413, "too-large")
    assert "would take about" in doc["detail"], doc
    assert _peak_rss(worker.pid) < peak + (100 << 20)  # its peak memory: nothing decoded


def _peak_rss(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) * 1024
    raise AssertionError("no VmHWM")


# --- lights -----------------------------------------------------------------------------------------------


DEGENERATE = ("1e-30,1e-30,1e-30", "1e308,1e308,1e308")


def test_degenerate_lights_are_refused_by_the_service_the_cli_and_the_ocio_export(server, small, tmp_path, capsys):
    """Lights that would give all-Inf or all-NaN pixels (and a CLF mapping grey to NaN): 400, exit 2."""
    from relight.cli import main

    src = tmp_path / "in.exr"
    src.write_bytes(small)
    for light in DEGENERATE:
        problem(*server.post(f"/v1/relight?from={light}&to=D65", small), 400, "bad-parameter")
        problem(*server.post(f"/v1/relight?from=D65&to={light}", small), 400, "bad-parameter")
        problem(*server.post(f"/v1/ocio/export?from={light}&to=A"), 400, "bad-parameter")
        assert main(["apply", str(src), "-o", str(tmp_path / "out.exr"), "--from", light, "--to", "D65"]) == 2
        assert main(["ocio", "export", "--from", "D65", "--to", light, "-o", str(tmp_path / "looks")]) == 2
        err = capsys.readouterr().err
        assert err.count("relight: error:") == 2 and err.count("has luminance") == 2, err
    assert not (tmp_path / "out.exr").exists() and not (tmp_path / "looks").exists()


# --- workers: hung, and abandoned ----------------------------------------------------------------------


def test_a_stopped_idle_worker_is_found_and_replaced(server, small):
    (worker,) = server.workers()
    restarts = server.health()["worker_restarts"]
    start = time.monotonic()
    os.kill(worker.pid, signal.SIGSTOP)
    try:
        wait_for(lambda: not worker.is_running() or worker.status() == psutil.STATUS_ZOMBIE, 10, "killed")
        found = time.monotonic() - start
    finally:
        if worker.is_running():
            os.kill(worker.pid, signal.SIGCONT)
    assert found < 3  # --health-interval-s 0.5
    wait_for(lambda: server.health()["worker_restarts"] > restarts, 10, "replaced")
    assert server.post("/v1/relight?from=D65&to=A", small)[0] == 200
    assert metric(server, "relight_workers_unhealthy_total") >= 1


def test_a_client_that_goes_away_has_its_job_stopped_and_its_worker_kept(server, slow_frame, small):
    """The job stops at its next band (the cancel flag); the worker is not killed for it, and serves the next."""
    (worker,) = server.workers()
    restarts, cancelled = server.health()["worker_restarts"], metric(server, "relight_jobs_cancelled_total")
    s = socket.create_connection(("127.0.0.1", server.port), timeout=30)
    s.sendall(
        b"POST /v1/relight?from=D65&to=A&method=spectral:smits1999 HTTP/1.1\r\nHost: 127.0.0.1\r\n"
        b"Content-Length: %d\r\n\r\n" % len(slow_frame) + slow_frame
    )
    wait_for(lambda: server.health()["running"] == 1, 20, "the job runs")
    s.close()
    wait_for(lambda: server.health()["running"] == 0, 20, "the job stopped")
    assert metric(server, "relight_jobs_cancelled_total") == cancelled + 1
    assert worker.is_running() and worker.status() != psutil.STATUS_ZOMBIE and server.workers() == [worker]
    assert server.health()["worker_restarts"] == restarts
    assert 'status="499"' in server.get("/metrics")[2].decode()
    assert server.post("/v1/relight?from=D65&to=A", small)[0] == 200
    assert server.workers() == [worker]


# --- logs ---------------------------------------------------------------------------------------------------

EMFILE_SCRIPT = r"""
import asyncio, logging, resource, sys
from relight_server.connections import quiet_logs
logging.basicConfig(stream=sys.stderr, level=logging.ERROR)
if sys.argv[1] == "quiet":
    quiet_logs(interval_s=60)
resource.setrlimit(resource.RLIMIT_NOFILE, (64, resource.getrlimit(resource.RLIMIT_NOFILE)[1]))

async def main():
    server = await asyncio.get_running_loop().create_server(asyncio.Protocol, "127.0.0.1", 0)
    print(server.sockets[0].getsockname()[1], flush=True)
    await asyncio.sleep(2.5)

asyncio.run(main())
"""


def test_emfile_on_accept_is_logged_once_per_interval():
    """Real asyncio servers out of file descriptors (RLIMIT_NOFILE 64, 100 clients each): accept() fails
    with EMFILE again and again; with quiet_logs it is written once, without it once per retry."""
    runs = {}
    for mode in ("quiet", "default"):
        proc = subprocess.Popen(
            [sys.executable, "-c", EMFILE_SCRIPT, mode], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        port = int(proc.stdout.readline())
        runs[mode] = (proc, [socket.create_connection(("127.0.0.1", port)) for _ in range(100)])
    lines = {}
    for mode, (proc, clients) in runs.items():
        _, err = proc.communicate(timeout=30)
        for c in clients:
            c.close()
        lines[mode] = err.count("out of system resource")
    assert lines["quiet"] == 1 and lines["default"] >= 2, lines  # asyncio retries accept() every second
