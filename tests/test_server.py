"""The HTTP service against a real uvicorn server on 127.0.0.1 (a subprocess), spoken to with urllib/sockets."""

from __future__ import annotations

import http.client
import json
import os
import select
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("fastapi")
pytest.importorskip("uvicorn")
oiio = pytest.importorskip("OpenImageIO")

PROBLEM = "application/problem+json"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    def __init__(self, tmp: Path, *flags: str, env: dict | None = None):
        self.port = _free_port()
        self.tmp = tmp
        tmp.mkdir(parents=True, exist_ok=True)
        environ = {**os.environ, "TMPDIR": str(tmp), **(env or {})}
        environ.pop("RELIGHT_SERVER_API_KEY", None) if not env or "RELIGHT_SERVER_API_KEY" not in env else None
        cmd = [sys.executable, "-m", "relight.server", "--port", str(self.port), "--log-level", "warning", *flags]
        self.log = open(tmp.parent / f"server-{self.port}.log", "w")
        self.proc = subprocess.Popen(cmd, env=environ, stdout=self.log, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"server exited: {Path(self.log.name).read_text()}")
            try:
                if self.get("/healthz")[0] == 200:
                    return
            except OSError:
                pass
            time.sleep(0.2)
        self.stop()
        raise RuntimeError("server did not start")

    def url(self, path: str) -> str:
        return f"http://127.0.0.1:{self.port}{path}"

    def request(self, method: str, path: str, body: bytes | None = None, headers: dict | None = None):
        req = urllib.request.Request(self.url(path), data=body, method=method, headers=headers or {})
        try:
            with urllib.request.urlopen(req, timeout=60) as resp:
                return resp.status, dict(resp.headers), resp.read()
        except urllib.error.HTTPError as err:
            return err.code, dict(err.headers), err.read()

    def get(self, path: str, headers: dict | None = None):
        return self.request("GET", path, headers=headers)

    def post(self, path: str, body: bytes = b"", headers: dict | None = None):
        return self.request("POST", path, body, {"Content-Type": "application/octet-stream", **(headers or {})})

    def stop(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(20)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(5)
        self.log.close()

    def private_files(self, wait: float = 5.0) -> list[str]:
        """Everything the server left in its private temp folders (after a response, the cleanup may lag)."""
        deadline = time.monotonic() + wait
        while True:
            left = [str(p) for d in self.tmp.glob("relight-server-*") for p in d.rglob("*")]
            if not left or time.monotonic() > deadline:
                return left
            time.sleep(0.05)


LIMITS = ("--jobs", "1", "--queue", "0", "--max-body-mb", "4", "--max-pixels", "4000000", "--max-resolution", "4096")


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    s = Server(tmp_path_factory.mktemp("srv") / "tmp", *LIMITS)
    yield s
    s.stop()
    assert not list(s.tmp.glob("relight-server-*")), "the private temp folder outlived the server"


def write_exr(path: Path, pixels: np.ndarray, channels, formats) -> Path:
    h, w, n = pixels.shape
    spec = oiio.ImageSpec(w, h, n, "float")
    spec.channelnames = tuple(channels)
    spec.channelformats = tuple(oiio.TypeDesc(f) for f in formats)
    spec.attribute("compression", "zip")
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), spec)
    assert out.write_image(np.ascontiguousarray(pixels, dtype=np.float32))
    out.close()
    return path


@pytest.fixture(scope="module")
def rgbaz(tmp_path_factory) -> Path:
    rng = np.random.default_rng(5)
    px = rng.uniform(0, 2, size=(48, 64, 5)).astype(np.float32)
    px[..., 3] = rng.uniform(0, 1, size=(48, 64))
    px[..., 4] = rng.uniform(1, 1000, size=(48, 64))
    return write_exr(tmp_path_factory.mktemp("img") / "rgbaz.exr", px, "RGBAZ", ["half"] * 4 + ["float"])


def read(path_or_bytes, tmp: Path | None = None):
    if isinstance(path_or_bytes, bytes):
        path = tmp / f"r{time.monotonic_ns()}.exr"
        path.write_bytes(path_or_bytes)
    else:
        path = path_or_bytes
    buf = oiio.ImageBuf(str(path))
    spec = buf.spec()
    attrs = {
        a.name: spec.getattribute(a.name) for a in spec.extra_attribs if a.name not in ("DateTime", "oiio:SourcePath")
    }
    return buf.get_pixels(oiio.FLOAT), spec, attrs


def assert_problem(resp, status: int, words: str = ""):
    code, headers, body = resp
    assert code == status, body
    ctype = {k.lower(): v for k, v in headers.items()}["content-type"]
    assert ctype.startswith(PROBLEM)
    doc = json.loads(body)
    assert set(doc) >= {"type", "title", "status", "detail"} and doc["status"] == status
    assert words.lower() in doc["detail"].lower(), doc
    return doc


# --- the happy path ---------------------------------------------------------------------------------


LIGHTS = ("--from", "0.4,0.9,1.0", "--to", "1.0,0.9,0.1")


def test_relight_equals_relight_apply_bit_for_bit(server, rgbaz, tmp_path):
    code, headers, body = server.post("/v1/relight?from=0.4,0.9,1.0&to=1.0,0.9,0.1", rgbaz.read_bytes())
    assert code == 200 and headers["content-type"] == "image/x-exr"
    cli = tmp_path / "cli.exr"
    res = subprocess.run(
        [sys.executable, "-m", "relight.cli", "apply", str(rgbaz), "-o", str(cli), *LIGHTS],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 0, res.stderr
    got, spec, attrs = read(body, tmp_path)
    want, spec_cli, attrs_cli = read(cli)
    assert got.tobytes() == want.tobytes()  # bit for bit, Z included
    assert spec.channelnames == ("R", "G", "B", "A", "Z")
    assert [str(f) for f in spec.channelformats] == [str(f) for f in spec_cli.channelformats]
    assert attrs == attrs_cli and attrs["relight:method"] == "bilinear"
    src, _, _ = read(rgbaz)
    assert np.array_equal(got[..., 3:], src[..., 3:])
    assert server.private_files() == []


def test_multipart_upload_and_pixel_type(server, rgbaz, tmp_path):
    boundary = "relightboundary"
    body = (
        (
            f'--{boundary}\r\nContent-Disposition: form-data; name="file"; filename="../../etc/x.exr"\r\n'
            "Content-Type: image/x-exr\r\n\r\n"
        ).encode()
        + rgbaz.read_bytes()
        + f"\r\n--{boundary}--\r\n".encode()
    )
    headers = {"Content-Type": f"multipart/form-data; boundary={boundary}"}
    code, _, out = server.post("/v1/relight?from=D65&to=A&pixel_type=float", body, headers)
    assert code == 200, out
    _, spec, _ = read(out, tmp_path)
    assert all(str(f) == "float" for f in spec.channelformats) or str(spec.format) == "float"
    assert server.private_files() == []


def test_png_in_png_out(server, tmp_path):
    path = tmp_path / "x.png"
    buf = oiio.ImageBuf(oiio.ImageSpec(8, 8, 3, "uint8"))
    oiio.ImageBufAlgo.fill(buf, (0.2, 0.5, 0.8))
    buf.write(str(path))
    code, headers, body = server.post("/v1/relight?from=D65&to=3200K&format=input", path.read_bytes())
    assert code == 200 and headers["content-type"] == "image/png" and body.startswith(b"\x89PNG")
    assert_problem(server.post("/v1/relight?from=D65&to=A&format=input&pixel_type=half", path.read_bytes()), 400)


def test_listings_and_export(server):
    code, _, body = server.get("/v1/methods")
    assert code == 200 and "bilinear" in [m["name"] for m in json.loads(body)]
    assert "ACEScg" in json.loads(server.get("/v1/spaces")[2])
    assert "D65" in json.loads(server.get("/v1/illuminants")[2])
    code, headers, clf = server.post("/v1/ocio/export?from=D65&to=A&space=ACEScg")
    assert code == 200 and b"<ProcessList" in clf and b"Matrix" in clf
    code, headers, z = server.post("/v1/ocio/export?from=D65&to=A&archive=true")
    assert code == 200 and headers["content-type"] == "application/zip" and z.startswith(b"PK")
    assert_problem(server.post("/v1/ocio/export?from=D65&to=A&method=spectral:smits1999"), 422, "no exact")
    schema = json.loads(server.get("/openapi.json")[2])
    assert "Problem" in schema["components"]["schemas"] and "/v1/relight" in schema["paths"]
    assert server.get("/docs")[0] == 200


def test_metrics(server):
    server.get("/healthz")
    text = server.get("/metrics")[2].decode()
    for name in (
        "relight_http_requests_total",
        "relight_http_request_duration_seconds_bucket",
        "relight_http_requests_in_flight",
        "relight_rejections_total",
        "relight_workers 1",
    ):
        assert name in text


# --- bad parameters and bad files ---------------------------------------------------------------------


@pytest.mark.parametrize(
    ("query", "status", "words"),
    [
        ("from=D65&to=nowhere", 400, "unknown illuminant"),
        ("from=/etc/passwd&to=A", 400, "no SPD files"),
        ("from=D65&to=A&method=magic", 400, "unknown method"),
        ("from=D65&to=A&space=lin_x", 400, "unknown colour space"),
        ("from=D65&to=A&input_space=nope", 400, "unknown colour space"),
        ("from=D65&to=A&blend=abc", 400, "blend"),
        ("from=D65&to=A&blend=nan", 400, "finite"),
        ("from=D65&to=A&alpha=1,2", 400, "three"),
        ("from=D65&to=A&alpha=0,0,1&blend=0.5", 400, "exclude"),
        ("from=D65&to=A&format=gif", 400, "format"),
        ("from=D65", 400, "to"),
        ("from=0,0,0&to=A", 400, "black"),
        ("from=D65&to=A&method=classical&blend=0.5", 400, "bilinear"),
    ],
)
def test_bad_parameters_are_400_problems(server, rgbaz, query, status, words):
    assert_problem(server.post(f"/v1/relight?{query}", rgbaz.read_bytes()), status, words)


def _patched_window(tmp_path: Path, xmax: int, ymax: int) -> bytes:
    data = bytearray(
        write_exr(tmp_path / "small.exr", np.ones((4, 4, 3), np.float32), "RGB", ["half"] * 3).read_bytes()
    )
    key = b"dataWindow\x00box2i\x00"
    at = data.index(key) + len(key) + 4  # the attribute's size, then xmin ymin xmax ymax
    data[at + 8 : at + 16] = np.array([xmax, ymax], "<i4").tobytes()
    return bytes(data)


def _corpus(tmp_path: Path, rgbaz: Path) -> dict:
    good = rgbaz.read_bytes()
    bmp = tmp_path / "x.bmp"
    oiio.ImageBuf(oiio.ImageSpec(4, 4, 3, "uint8")).write(str(bmp))
    return {
        "empty": (b"", 400, "empty"),
        "truncated exr": (good[: len(good) // 2], 422, ""),
        "header only": (good[:400], 422, ""),
        "exr magic then garbage": (b"\x76\x2f\x31\x01" + os.urandom(2000), 422, ""),
        "huge data window (bomb)": (_patched_window(tmp_path, 999_999, 999_999), 413, ""),
        "too many pixels": (_patched_window(tmp_path, 3999, 3999), 413, "pixels"),
        "bmp renamed exr": (bmp.read_bytes(), 415, "allowed"),
        "text": (b"hello, this is not an image at all", 415, ""),
        "three bytes": (b"\x76\x2f\x31", 415, ""),
        "png magic then garbage": (b"\x89PNG\r\n\x1a\n" + os.urandom(500), 422, ""),
    }


def test_malformed_files_are_4xx_and_leave_nothing(server, rgbaz, tmp_path):
    for name, (body, status, words) in _corpus(tmp_path, rgbaz).items():
        resp = server.post("/v1/relight?from=D65&to=A", body)
        assert resp[0] == status, (name, resp[2])
        assert_problem(resp, status, words)
        assert server.get("/healthz")[0] == 200, name
    assert server.private_files() == []


def test_tiny_and_nan_images(server, tmp_path):
    one = write_exr(tmp_path / "one.exr", np.full((1, 1, 3), 0.5, np.float32), "RGB", ["half"] * 3)
    code, _, body = server.post("/v1/relight?from=D65&to=A", one.read_bytes())
    assert code == 200
    px = np.full((4, 4, 4), 0.5, np.float32)
    px[1, 1, :3] = np.nan
    px[2, 2, 3] = np.nan
    nan = write_exr(tmp_path / "nan.exr", px, "RGBA", ["half"] * 4)
    code, _, body = server.post("/v1/relight?from=D65&to=A", nan.read_bytes())
    assert code == 200  # documented: NaN pixels are relit as they are (NaN stays NaN), not refused
    got, _, _ = read(body, tmp_path)
    assert np.isnan(got[1, 1, :3]).all() and np.isnan(got[2, 2, 3]) and np.isfinite(got[0, 0]).all()


def test_body_over_the_limit_is_413_before_it_is_read(server):
    # Declared too large: refused from the header, nothing read.
    conn = http.client.HTTPConnection("127.0.0.1", server.port, timeout=30)
    conn.putrequest("POST", "/v1/relight?from=D65&to=A")
    conn.putheader("Content-Length", str(5 * 1024 * 1024))
    conn.endheaders()
    resp = conn.getresponse()
    assert resp.status == 413 and resp.getheader("content-type").startswith(PROBLEM)
    conn.close()
    # Chunked, no length: refused once past the limit while it streams (the rest is never sent).
    conn = http.client.HTTPConnection("127.0.0.1", server.port, timeout=30)
    conn.putrequest("POST", "/v1/relight?from=D65&to=A")
    conn.putheader("Transfer-Encoding", "chunked")
    conn.endheaders()
    chunk = b"\x76\x2f\x31\x01" + bytes(1024 * 1024 - 4)
    sent = 0
    try:
        for _ in range(64):  # up to 64 MiB, far past the 4 MiB limit
            conn.send(b"%x\r\n%s\r\n" % (len(chunk), chunk))
            sent += 1
            if select.select([conn.sock], [], [], 0.05)[0]:  # the answer is there
                break
    except OSError:  # the server answered and closed the connection
        pass
    resp = conn.getresponse()
    assert resp.status == 413
    assert sent < 16  # answered soon after the limit, not after the whole body
    conn.close()
    assert server.get("/healthz")[0] == 200


def test_queue_full_is_503_with_retry_after(server, rgbaz):
    # jobs=1, queue=0: a slow upload holds the only place; the next request is refused at once.
    slow = socket.create_connection(("127.0.0.1", server.port))
    slow.sendall(
        b"POST /v1/relight?from=D65&to=A HTTP/1.1\r\nHost: x\r\nContent-Type: application/octet-stream\r\n"
        b"Content-Length: 100000\r\n\r\n\x76\x2f\x31\x01"
    )
    try:
        deadline = time.monotonic() + 10
        while json.loads(server.get("/healthz")[2])["queued"] + json.loads(server.get("/healthz")[2])["running"] < 1:
            assert time.monotonic() < deadline
            time.sleep(0.05)
        code, headers, body = server.post("/v1/relight?from=D65&to=A", rgbaz.read_bytes())
        assert_problem((code, headers, body), 503)
        assert int({k.lower(): v for k, v in headers.items()}["retry-after"]) >= 1
    finally:
        slow.close()
    deadline = time.monotonic() + 10
    while server.post("/v1/relight?from=D65&to=A", rgbaz.read_bytes())[0] != 200:
        assert time.monotonic() < deadline
        time.sleep(0.1)
    assert 'relight_rejections_total{reason="overloaded"}' in server.get("/metrics")[2].decode()


def test_pool_recovers_after_a_worker_is_killed(server, rgbaz):
    psutil = pytest.importorskip("psutil")
    workers = [p for p in psutil.Process(server.proc.pid).children() if "spawn_main" in " ".join(p.cmdline())]
    assert len(workers) == 1
    workers[0].kill()
    deadline = time.monotonic() + 10
    while workers[0].is_running() and workers[0].status() != psutil.STATUS_ZOMBIE:
        assert time.monotonic() < deadline
        time.sleep(0.05)
    code, _, _ = server.post("/v1/relight?from=D65&to=A", rgbaz.read_bytes())
    assert code == 200
    health = json.loads(server.get("/healthz")[2])
    assert health["workers"] == 1 and health["worker_restarts"] >= 1
    assert server.private_files() == []


def test_a_job_past_the_time_limit_is_stopped_and_its_worker_replaced(tmp_path):
    # a 2 MP frame through the per-pixel Smits relight takes seconds on 2 cores (the first call also
    # compiles its kernel); the limit is a fraction of that
    rng = np.random.default_rng(9)
    big = write_exr(tmp_path / "big.exr", rng.uniform(0, 1, (1080, 1920, 3)).astype(np.float32), "RGB", ["half"] * 3)
    s = Server(tmp_path / "tmp", "--jobs", "1", "--timeout-s", "0.5")
    try:
        started = time.monotonic()
        response = s.post("/v1/relight?from=D65&to=A&method=spectral:smits1999", big.read_bytes())
        assert time.monotonic() - started < 30
        assert_problem(response, 503)
        health = json.loads(s.get("/healthz")[2])
        assert health["workers"] == 1
        assert s.private_files() == []
    finally:
        s.stop()


def test_a_worker_that_dies_mid_job_is_a_422_and_is_replaced(tmp_path):
    # what a decoder crash (or the OOM killer) does: the worker vanishes while it works on the file
    psutil = pytest.importorskip("psutil")
    import threading

    rng = np.random.default_rng(3)
    big = write_exr(tmp_path / "big.exr", rng.uniform(0, 1, (1080, 1920, 3)).astype(np.float32), "RGB", ["half"] * 3)
    s = Server(tmp_path / "tmp", "--jobs", "1", "--timeout-s", "60")
    try:
        (worker,) = [p for p in psutil.Process(s.proc.pid).children() if "spawn_main" in " ".join(p.cmdline())]
        result = {}
        job = threading.Thread(
            target=lambda: result.update(
                r=s.post("/v1/relight?from=D65&to=A&method=spectral:smits1999", big.read_bytes())
            )
        )
        job.start()
        deadline = time.monotonic() + 20
        while worker.cpu_percent(interval=0.05) < 50:  # busy with the job
            assert time.monotonic() < deadline
        worker.kill()
        job.join(60)
        assert_problem(result["r"], 422, "crashed its worker")
        health = json.loads(s.get("/healthz")[2])
        assert health["worker_restarts"] >= 1 and health["workers"] == 1
        assert s.post("/v1/relight?from=D65&to=A", big.read_bytes())[0] == 200
        assert s.private_files() == []
    finally:
        s.stop()


def test_unknown_route_is_a_problem(server):
    assert_problem(server.get("/nope"), 404)
    assert_problem(server.get("/v1/relight"), 405)


# --- API key, and the command's refusal to bind beyond localhost without one --------------------------


def test_api_key(tmp_path):
    s = Server(tmp_path / "tmp", "--jobs", "1", env={"RELIGHT_SERVER_API_KEY": "s3cret"})
    try:
        assert_problem(s.get("/v1/methods"), 401)
        assert_problem(s.get("/v1/methods", {"Authorization": "Bearer wrong"}), 401)
        assert s.get("/v1/methods", {"Authorization": "Bearer s3cret"})[0] == 200
        assert s.get("/healthz")[0] == 200
    finally:
        s.stop()


def test_binding_beyond_localhost_needs_a_key():
    env = {k: v for k, v in os.environ.items() if k != "RELIGHT_SERVER_API_KEY"}
    res = subprocess.run(
        [sys.executable, "-m", "relight.server", "--host", "0.0.0.0", "--port", "0"],
        capture_output=True,
        text=True,
        timeout=60,
        env=env,
    )
    assert res.returncode == 2 and "RELIGHT_SERVER_API_KEY" in res.stderr
    res = subprocess.run(
        [sys.executable, "-m", "relight.server", "--jobs", "0"], capture_output=True, text=True, timeout=60, env=env
    )
    assert res.returncode == 2 and "--jobs" in res.stderr


def test_limits_from_env_and_flags():
    import argparse

    from relight.server import limits

    parser = argparse.ArgumentParser()
    limits.add_arguments(parser)
    args = parser.parse_args(["--jobs", "3"])
    got = limits.from_sources(args, {"RELIGHT_SERVER_JOBS": "7", "RELIGHT_SERVER_QUEUE": "2"})
    assert got.jobs == 3 and got.queue == 2
    with pytest.raises(ValueError, match="RELIGHT_SERVER_FORMATS"):
        limits.from_sources(None, {"RELIGHT_SERVER_FORMATS": "gif"})


def test_import_relight_does_not_load_the_server():
    code = "import sys, relight, relight.server.commands; print('fastapi' in sys.modules, 'uvicorn' in sys.modules)"
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert res.stdout.strip() == "False False"


def test_schemathesis_finds_no_server_errors(server):
    """Generated requests against the served schema: no 5xx, every response as the schema says."""
    schemathesis = pytest.importorskip("schemathesis")
    from hypothesis import HealthCheck, given, settings
    from schemathesis import checks as st_checks

    wanted = [
        st_checks.not_a_server_error,
        st_checks.status_code_conformance,
        st_checks.content_type_conformance,
        st_checks.response_schema_conformance,
        st_checks.response_headers_conformance,
    ]
    schema = schemathesis.openapi.from_url(server.url("/openapi.json"))
    failures = []
    for operation in schema.get_all_operations():
        op = operation.ok()

        @settings(max_examples=15, deadline=None, suppress_health_check=list(HealthCheck), database=None)
        @given(case=op.as_strategy())
        def check(case):
            response = case.call()
            if response.status_code >= 500:
                failures.append(f"{case.method} {case.formatted_path} {case.query}: {response.status_code}")
            case.validate_response(response, checks=wanted)

        check()
    assert not failures, failures
