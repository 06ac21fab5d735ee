"""The HTTP service against a real server on 127.0.0.1 (``relight serve`` in a subprocess; see conftest.py)."""

from __future__ import annotations

import http.client
import json
import os
import select
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

oiio = pytest.importorskip("OpenImageIO")

PROBLEM = "application/problem+json"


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


def assert_problem(resp, status: int, words: str = "", kind: str | None = None) -> dict:
    code, headers, body = resp
    assert code == status, body
    ctype = {k.lower(): v for k, v in headers.items()}["content-type"]
    assert ctype.startswith(PROBLEM)
    doc = json.loads(body)
    assert set(doc) >= {"type", "title", "status", "detail"} and doc["status"] == status
    assert words.lower() in doc["detail"].lower(), doc
    if kind is not None:
        assert doc["type"] == "https://relight.invalid/problems/" + kind, doc
    return doc


# --- the happy path ---------------------------------------------------------------------------------


LIGHTS = ("--from", "0.4,0.9,1.0", "--to", "1.0,0.9,0.1")
RELIGHT = [sys.executable, "-c", "import sys; from relight.cli import main; sys.exit(main())"]


def test_relight_equals_relight_apply_bit_for_bit(server, rgbaz, tmp_path):
    code, headers, body = server.post("/v1/relight?from=0.4,0.9,1.0&to=1.0,0.9,0.1", rgbaz.read_bytes())
    assert code == 200 and headers["content-type"] == "image/x-exr"
    cli = tmp_path / "cli.exr"
    res = subprocess.run(
        [*RELIGHT, "apply", str(rgbaz), "-o", str(cli), *LIGHTS],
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


def test_a_lossy_output_is_refused_unless_allowed_and_then_named(server, tmp_path):
    # an sRGB PNG with white pixels, relit to a yellower light and written back as PNG: the whites go
    # above 1 in red, which 8 bits cannot hold (relight apply refuses it the same way without --allow-loss)
    path = tmp_path / "whites.png"
    buf = oiio.ImageBuf(oiio.ImageSpec(8, 8, 3, "uint8"))
    oiio.ImageBufAlgo.fill(buf, (0.4, 0.4, 0.4))
    oiio.ImageBufAlgo.fill(buf, (1.0, 1.0, 1.0), roi=oiio.ROI(0, 8, 0, 2))
    buf.write(str(path))
    relight = "/v1/relight?from=D65&to=3200K&method=classical&format=input"
    doc = assert_problem(server.post(relight, path.read_bytes()), 422, "25% of pixels clipped", kind="lossy-output")
    assert "pass allow_loss=clip" in doc["detail"] and "--allow-loss" not in doc["detail"]  # the query's words
    code, headers, body = server.post(relight + "&allow_loss=clip", path.read_bytes())
    assert code == 200 and body.startswith(b"\x89PNG"), body
    warnings = {k.lower(): v for k, v in headers.items()}["x-relight-warnings"]
    assert "25% of pixels clipped" in warnings and "(allow_loss)" in warnings
    assert "relight-server-" not in warnings and "/tmp" not in warnings and "out.png" not in warnings  # no private path
    doc = assert_problem(server.post(relight + "&allow_loss=everything", path.read_bytes()), 400, "unknown kind")
    assert doc["detail"].startswith("allow_loss: unknown kind")
    assert server.private_files() == []


def test_listings_and_export(server):
    code, _, body = server.get("/v1/methods")
    assert code == 200 and "bilinear" in [m["name"] for m in json.loads(body)]
    assert "ACEScg" in json.loads(server.get("/v1/spaces")[2])
    assert "D65" in json.loads(server.get("/v1/illuminants")[2])
    code, headers, clf = server.post("/v1/ocio/export?from=D65&to=A&space=ACEScg")
    assert code == 200 and b"<ProcessList" in clf and b"Matrix" in clf
    code, headers, z = server.post("/v1/ocio/export?from=D65&to=A&archive=true")
    assert code == 200 and headers["content-type"] == "application/zip" and z.startswith(b"PK")
    code, headers, lmt = server.post("/v1/ocio/export?from=D65&to=A&space=ACEScg&lmt=true&name=D65_to_A")
    assert code == 200 and b"ACES LMT" in lmt and headers["x-relight-look"] == "D65_to_A"
    smits = server.post("/v1/ocio/export?from=D65&to=A&method=spectral:smits1999")
    assert_problem(smits, 422, "no exact", kind="not-exportable")
    assert_problem(server.post("/v1/ocio/export?from=D65&to=nowhere"), 400, "unknown illuminant", kind="unknown-name")
    schema = json.loads(server.get("/openapi.json")[2])
    assert "Problem" in schema["components"]["schemas"] and "/v1/relight" in schema["paths"]
    assert server.get("/docs")[0] == 404  # Swagger UI loads from a CDN: off by default (--docs 1)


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
    ("query", "words", "kind"),
    [
        ("from=D65&to=nowhere", "unknown illuminant", "unknown-name"),
        ("from=/etc/passwd&to=A", "not accepted here", "bad-parameter"),
        ("from=spd.csv&to=A", "not accepted here", "bad-parameter"),
        ("from=D65&to=A&method=magic", "unknown method", "unknown-name"),
        ("from=D65&to=A&space=lin_x", "unknown colour space", "unknown-name"),
        ("from=D65&to=A&input_space=nope", "unknown input colour space", "unknown-name"),
        ("from=D65&to=A&coefficients=nope", "nope", "unknown-name"),
        ("from=D65&to=A&blend=abc", "blend", "bad-parameter"),
        ("from=D65&to=A&blend=nan", "finite", "bad-parameter"),
        ("from=D65&to=A&alpha=1,2", "three", "bad-parameter"),
        ("from=D65&to=A&alpha=0,0,1&blend=0.5", "exclude", "bad-parameter"),
        ("from=D65&to=A&format=gif", "format", "bad-parameter"),
        ("from=D65", "to", "bad-parameter"),
        ("from=0,0,0&to=A", "black", "bad-parameter"),
        ("from=D65&to=99999K", "range", "bad-parameter"),
        ("from=D65&to=A&method=classical&blend=0.5", "bilinear", "bad-parameter"),
    ],
)
def test_bad_parameters_are_400_problems_of_their_type(server, rgbaz, query, words, kind):
    assert_problem(server.post(f"/v1/relight?{query}", rgbaz.read_bytes()), 400, words, kind)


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
        # OpenImageIO itself refuses a header claiming 5.7 TB in a 384-byte file: corrupt, not large
        "huge data window (bomb)": (_patched_window(tmp_path, 999_999, 999_999), 422, "corrupt"),
        "too wide": (_patched_window(tmp_path, 4999, 9), 413, "limit is 4096"),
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


def metric(server, name: str) -> float:
    """The value of an unlabelled metric of ``/metrics``."""
    for line in server.get("/metrics")[2].decode().splitlines():
        if line.startswith(name + " "):
            return float(line.split()[1])
    raise AssertionError(f"{name} is not in /metrics")


def gradient_exr(path: Path, w: int = 1200, h: int = 900) -> Path:
    """A smooth frame: small once compressed, and seconds of work for the per-pixel Smits relight."""
    y, x = np.mgrid[0:h, 0:w].astype(np.float32)
    px = np.stack([x / w, y / h, (x + y) / (w + h)], axis=-1)
    return write_exr(path, px, "RGB", ["half"] * 3)


def test_a_slow_upload_holds_no_job_place_and_a_full_queue_is_503(server, rgbaz, tmp_path, long_job_frame):
    # jobs=1, queue=0. A job's place is taken only once the body has arrived: a slow upload leaves it free.
    slow = socket.create_connection(("127.0.0.1", server.port))
    slow.sendall(
        b"POST /v1/relight?from=D65&to=A HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/octet-stream\r\n"
        b"Content-Length: 100000\r\n\r\n\x76\x2f\x31\x01"
    )
    big = long_job_frame(tmp_path / "long.exr", 2000).read_bytes()  # 4 MP: the module server's limit
    import threading

    running = {}
    job = threading.Thread(
        target=lambda: running.update(r=server.post("/v1/relight?from=D65&to=A&method=spectral:smits1999", big))
    )
    try:
        deadline = time.monotonic() + 10
        while metric(server, "relight_requests_held") < 1:  # the slow upload holds a request's place
            assert time.monotonic() < deadline
            time.sleep(0.05)
        assert server.post("/v1/relight?from=D65&to=A", rgbaz.read_bytes())[0] == 200
        # a running job holds the only job's place: the next request, its body in, is refused at once
        job.start()
        while server.health()["running"] < 1:
            assert time.monotonic() < deadline + 20 and job.is_alive()
            time.sleep(0.05)
        code, headers, body = server.post("/v1/relight?from=D65&to=A", rgbaz.read_bytes())
        assert_problem((code, headers, body), 503, kind="overloaded")
        assert int({k.lower(): v for k, v in headers.items()}["retry-after"]) >= 1
    finally:
        slow.close()
        if job.is_alive() or running:
            job.join(120)
    assert running["r"][0] == 200
    assert server.post("/v1/relight?from=D65&to=A", rgbaz.read_bytes())[0] == 200
    assert 'relight_rejections_total{reason="overloaded"}' in server.get("/metrics")[2].decode()


#: A one-colour 16 MP frame decodes to 1000 times its size: past the decode budget but for this.
FLAT = ("--max-decode-ratio", "100000")


def _wait_gone(process, seconds: float = 10) -> None:
    psutil = pytest.importorskip("psutil")
    deadline = time.monotonic() + seconds
    while process.is_running() and process.status() != psutil.STATUS_ZOMBIE:
        assert time.monotonic() < deadline
        time.sleep(0.05)


def test_pool_recovers_after_an_idle_worker_is_killed(server, rgbaz):
    (worker,) = server.workers()
    restarts = server.health()["worker_restarts"]
    worker.kill()
    _wait_gone(worker)
    code, _, _ = server.post("/v1/relight?from=D65&to=A", rgbaz.read_bytes())
    assert code == 200
    health = server.health()
    assert health["workers"] == 1 and health["worker_restarts"] >= restarts + 1
    assert [w.pid for w in server.workers()] != [worker.pid]
    assert server.private_files() == []


def test_a_job_past_the_time_limit_is_stopped_and_its_worker_replaced(start_server, tmp_path, rgbaz, long_job_frame):
    # A job many times the limit, whatever is cached: 16 MP through the per-pixel Smits relight is about
    # 10 s on 2 cores; the limit is 1 s. It must run out while the job runs, not before a worker takes it,
    # so the worker is warmed by a small request first.
    big = long_job_frame(tmp_path / "big.exr", 4096)
    s = start_server("--jobs", "1", "--timeout-s", "1", *FLAT)
    warm = time.monotonic() + 30
    while s.post("/v1/relight?from=D65&to=A&method=classical", rgbaz.read_bytes())[0] != 200:
        assert time.monotonic() < warm  # a worker still starting makes the first small requests time out
    (worker,) = s.workers()
    response = s.post("/v1/relight?from=D65&to=A&method=spectral:smits1999", big.read_bytes())
    assert_problem(response, 503, "time limit", kind="timeout")
    assert int({k.lower(): v for k, v in response[1].items()}["retry-after"]) >= 1
    _wait_gone(worker)
    deadline = time.monotonic() + 30
    while s.health()["workers"] != 1:  # the stopped worker's replacement
        assert time.monotonic() < deadline
        time.sleep(0.1)
    assert s.private_files() == []


def test_a_worker_killed_mid_job_is_a_503_service_fault_and_is_replaced(start_server, tmp_path, long_job_frame):
    # what a decoder crash or the OOM killer does: the worker vanishes while it works on the file.
    # That is the machine's fault, not the request's: 503 with Retry-After, and the next request works.
    import threading

    big = long_job_frame(tmp_path / "big.exr", 4096)
    s = start_server("--jobs", "1", "--timeout-s", "60", *FLAT)
    (worker,) = s.workers()
    result = {}
    job = threading.Thread(
        target=lambda: result.update(r=s.post("/v1/relight?from=D65&to=A&method=spectral:smits1999", big.read_bytes()))
    )
    job.start()
    deadline = time.monotonic() + 60
    spent = sum(worker.cpu_times()[:2])
    while s.health()["running"] < 1 or sum(worker.cpu_times()[:2]) - spent < 1.0:  # busy with the job (events,
        assert time.monotonic() < deadline  # not CPU percent: a loaded machine gives it a fifth of a core)
        time.sleep(0.1)
    worker.kill()
    job.join(60)
    assert_problem(result["r"], 503, "SIGKILL", kind="service-fault")
    assert int({k.lower(): v for k, v in result["r"][1].items()}["retry-after"]) >= 1
    assert s.post("/v1/relight?from=D65&to=A", big.read_bytes())[0] == 200
    health = s.health()
    assert health["worker_restarts"] >= 1 and health["workers"] == 1
    assert s.private_files() == []


def test_unknown_route_is_a_problem(server):
    assert_problem(server.get("/nope"), 404, kind="not-found")
    assert_problem(server.get("/v1/relight"), 405, kind="method-not-allowed")


# --- API key, and the command's refusal to bind beyond localhost without one --------------------------


def test_api_key(start_server):
    s = start_server("--jobs", "1", env={"RELIGHT_SERVER_API_KEY": "s3cret"})
    key = {"Authorization": "Bearer s3cret"}
    assert_problem(s.get("/v1/methods"), 401, kind="unauthorized")
    assert_problem(s.get("/v1/methods", {"Authorization": "Bearer wrong"}), 401)
    assert s.get("/v1/methods", key)[0] == 200
    assert s.get("/healthz")[0] == 200
    # the key before validation: a bad request without it is 401, not 400; the docs and unknown paths too
    assert_problem(s.post("/v1/relight?from=D65"), 401, kind="unauthorized")
    for path in ("/docs", "/openapi.json", "/metrics", "/nowhere"):
        assert_problem(s.get(path), 401, kind="unauthorized")
    assert s.get("/openapi.json", key)[0] == 200
    assert_problem(s.get("/nowhere", key), 404, kind="not-found")
    assert_problem(s.post("/v1/relight?from=D65", b"", key), 400, kind="bad-parameter")
    # the workers decode untrusted files: they are spawned without the key in their environment
    (worker,) = s.workers()
    assert "RELIGHT_SERVER_API_KEY" not in worker.environ()
    assert all("s3cret" not in value for value in worker.environ().values())


@pytest.mark.parametrize(
    "command",
    [
        pytest.param(["relight", "serve"], id="relight serve"),
        pytest.param(["relight-server"], id="relight-server"),
        pytest.param([sys.executable, "-m", "relight_server"], id="python -m relight_server"),
    ],
)
def test_the_commands_refuse_bad_flags_and_binding_beyond_localhost_without_a_key(command):
    """The three ways to start the service, ``relight serve`` (the core command passes its arguments to
    relight_server.cli.main) included: the same flags, variables, messages and exit codes."""
    import shutil

    if command[0] != sys.executable:  # the console scripts of this environment
        found = shutil.which(command[0], path=os.path.dirname(sys.executable) + os.pathsep + os.environ["PATH"])
        if found is None:
            pytest.skip(f"{command[0]} is not installed here")
        command = [found, *command[1:]]
    env = {k: v for k, v in os.environ.items() if not k.startswith("RELIGHT_SERVER_")}
    res = subprocess.run(
        [*command, "--host", "0.0.0.0", "--port", "0"], capture_output=True, text=True, timeout=60, env=env
    )
    assert (
        res.returncode == 2
        and "relight: error: binding to 0.0.0.0" in res.stderr
        and "RELIGHT_SERVER_API_KEY" in res.stderr
    )
    res = subprocess.run([*command, "--jobs", "0"], capture_output=True, text=True, timeout=60, env=env)
    assert res.returncode == 2 and "relight: error: --jobs: must be 1 or more" in res.stderr
    res = subprocess.run(
        [*command], capture_output=True, text=True, timeout=60, env={**env, "RELIGHT_SERVER_QUEUE": "x"}
    )
    assert res.returncode == 2 and "RELIGHT_SERVER_QUEUE" in res.stderr
    res = subprocess.run([*command, "--help"], capture_output=True, text=True, timeout=60, env=env)
    assert res.returncode == 0 and "--max-body-mb" in res.stdout and "RELIGHT_SERVER_MAX_BODY_MB" in res.stdout


def test_limits_from_env_and_flags():
    import argparse

    from relight_server import limits

    parser = argparse.ArgumentParser()
    limits.add_arguments(parser)
    args = parser.parse_args(["--jobs", "3"])
    got = limits.from_sources(args, {"RELIGHT_SERVER_JOBS": "7", "RELIGHT_SERVER_QUEUE": "2"})
    assert got.jobs == 3 and got.queue == 2
    with pytest.raises(ValueError, match="RELIGHT_SERVER_FORMATS"):
        limits.from_sources(None, {"RELIGHT_SERVER_FORMATS": "gif"})


def test_imports_stay_light():
    """``import relight`` never loads the service; the service's command loads FastAPI only to serve."""
    code = (
        "import sys, relight, relight.cli; a = [m in sys.modules for m in ('relight_server', 'fastapi', 'uvicorn')]; "
        "import relight_server.cli; b = [m in sys.modules for m in ('fastapi', 'uvicorn', 'OpenImageIO')]; print(a, b)"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert res.stdout.strip() == "[False, False, False] [False, False, False]"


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
