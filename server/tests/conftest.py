"""A real service on 127.0.0.1 (a subprocess, started as ``relight serve``), spoken to with urllib/sockets."""

from __future__ import annotations

import functools
import json
import os
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest

pytest.importorskip("fastapi")
pytest.importorskip("uvicorn")
pytest.importorskip("relight_server")
pytest.importorskip("OpenImageIO")

PROBLEM = "application/problem+json"

#: ``relight serve``: the core command's pass-through to relight_server.cli.main, tested with the service.
RELIGHT_SERVE = [sys.executable, "-c", "import sys; from relight.cli import main; sys.exit(main())", "serve"]
RELIGHT_SERVER = [sys.executable, "-m", "relight_server"]


@functools.lru_cache(maxsize=1)
def serve_command() -> list[str]:
    # Transition: `relight serve` while the core command passes through to the service, else the service's
    # own command (test_relight_serve_passes_through fails meanwhile). Drop the fallback once it does.
    res = subprocess.run([*RELIGHT_SERVE, "--help"], capture_output=True, text=True, timeout=60)
    return RELIGHT_SERVE if res.returncode == 0 and "--max-body-mb" in res.stdout else RELIGHT_SERVER


#: The shared sample data lies beside the checkout (as CI lays it out).
SHARED_DATA = [Path(__file__).resolve().parents[3] / "shared" / "data"]


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """``shared/data`` beside the checkout; the test is skipped when it is missing."""
    found = next((p for p in SHARED_DATA if p.is_dir()), None)
    if found is None:
        pytest.skip(f"the shared sample data is missing: looked in {', '.join(map(str, SHARED_DATA))}")
    return found


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    def __init__(self, tmp: Path, *flags: str, env: dict | None = None):
        self.port = free_port()
        self.tmp = tmp
        tmp.mkdir(parents=True, exist_ok=True)
        environ = {k: v for k, v in os.environ.items() if not k.startswith("RELIGHT_SERVER_")}
        environ.update({"TMPDIR": str(tmp), **(env or {})})
        cmd = [*serve_command(), "--port", str(self.port), "--log-level", "warning", *flags]
        self.log = open(tmp.parent / f"server-{self.port}.log", "w")
        self.proc = subprocess.Popen(cmd, env=environ, stdout=self.log, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 120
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
            with urllib.request.urlopen(req, timeout=120) as resp:
                return resp.status, dict(resp.headers), resp.read()
        except urllib.error.HTTPError as err:
            return err.code, dict(err.headers), err.read()

    def get(self, path: str, headers: dict | None = None):
        return self.request("GET", path, headers=headers)

    def post(self, path: str, body: bytes = b"", headers: dict | None = None):
        return self.request("POST", path, body, {"Content-Type": "application/octet-stream", **(headers or {})})

    def health(self) -> dict:
        return json.loads(self.get("/healthz")[2])

    def workers(self) -> list:
        """The worker processes (children spawned by multiprocessing), as psutil processes."""
        psutil = pytest.importorskip("psutil")
        return [p for p in psutil.Process(self.proc.pid).children() if "spawn_main" in " ".join(p.cmdline())]

    def stop(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(20)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(5)
        self.log.close()

    def private_files(self, wait: float = 5.0) -> list[str]:
        """Everything the server left in its private temp folders (after a response, the cleanup may lag),
        but for the workers' heartbeats (a folder of the server's own, removed when it stops)."""
        deadline = time.monotonic() + wait
        while True:
            left = [
                str(p)
                for d in self.tmp.glob("relight-server-*")
                for p in d.rglob("*")
                if p.relative_to(d).parts[0] != "heartbeats"
            ]
            if not left or time.monotonic() > deadline:
                return left
            time.sleep(0.05)


@pytest.fixture
def start_server(tmp_path):
    """``start_server(*flags, env=None)``: a server of its own for one test, stopped after it."""
    started = []

    def start(*flags, env=None, name="tmp"):
        server = Server(tmp_path / name, *flags, env=env)
        started.append(server)
        return server

    yield start
    for server in started:
        server.stop()


#: The module server's limits: one job and no queue (so that 503s are easy to provoke), small sizes.
@pytest.fixture(scope="session")
def long_job_frame():
    """``long_job_frame(path, side)``: a ``side`` x ``side`` half EXR of one colour, written by OIIO: a ZIP
    upload of a few hundred KB that keeps a worker busy for seconds under the per-pixel Smits relight
    whatever is cached (about 0.6 s per megapixel on 2 cores), for tests that need a job still running
    when they act on it."""
    return _long_job_frame


def _long_job_frame(path: Path, side: int) -> Path:
    import OpenImageIO as oiio

    spec = oiio.ImageSpec(side, side, 3, "half")
    spec.attribute("compression", "zip")
    frame = oiio.ImageBuf(spec)
    oiio.ImageBufAlgo.fill(frame, [0.4, 0.3, 0.2])
    assert frame.write(str(path)), oiio.geterror()
    return path


LIMITS = ("--jobs", "1", "--queue", "0", "--max-body-mb", "4", "--max-pixels", "4000000", "--max-resolution", "4096")


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    """One server per test module, with :data:`LIMITS`; its private folder must not outlive it."""
    s = Server(tmp_path_factory.mktemp("srv") / "tmp", *LIMITS)
    yield s
    s.stop()
    assert not list(s.tmp.glob("relight-server-*")), "the private temp folder outlived the server"


#: The hostile-client tests' limits (test_hostile.py): one worker, one queued job, timeouts of about a
#: second, 100 connections, 4 KiB of headers, 8 MP and 2 GiB per worker, health checks twice a second.
HOSTILE = (
    *("--jobs", "1", "--queue", "1", "--uploads", "16", "--timeout-s", "60"),
    *("--header-timeout-s", "1", "--body-timeout-s", "1.5", "--min-upload-rate-kib", "16"),
    *("--max-connections", "100", "--max-header-kb", "4", "--health-interval-s", "0.5"),
    *("--max-body-mb", "8", "--max-pixels", "8000000", "--worker-memory-mb", "2048"),
)


@pytest.fixture(scope="module")
def hostile_server(tmp_path_factory):
    s = Server(tmp_path_factory.mktemp("hostile") / "tmp", *HOSTILE)
    yield s
    s.stop()


#: The costly-client tests' limits (test_costly.py): one worker; 8 upload places (2 a client), 4 job places
#: (2 a client); 8 MiB of pixels decoded free; 8 connections.
COSTLY = (
    *("--jobs", "1", "--queue", "3", "--uploads", "8", "--timeout-s", "120", "--max-connections", "8"),
    *("--decode-free-mb", "8", "--body-timeout-s", "8", "--min-upload-rate-kib", "1", "--client-cpu-s", "100000"),
    *("--max-body-mb", "64", "--worker-memory-mb", "3072"),
)


@pytest.fixture(scope="module")
def costly_server(tmp_path_factory):
    s = Server(tmp_path_factory.mktemp("costly") / "tmp", *COSTLY)
    yield s
    s.stop()


def asgi_request(app, method="GET", path="/", query: str = "", headers=(), client="127.0.0.1"):
    """One request to the ASGI ``app``, answered in this process (no server, no socket): ``(status, headers,
    body)``. ``headers`` are (name, value) strings."""
    import asyncio

    sent = []

    async def receive():
        return {"type": "http.request", "body": b"", "more_body": False}

    async def send(message):
        sent.append(message)

    scope = {
        "type": "http",
        "http_version": "1.1",
        "method": method,
        "path": path,
        "raw_path": path.encode(),
        "query_string": query.encode(),
        "headers": [(k.lower().encode(), v.encode()) for k, v in headers],
        "scheme": "http",
        "server": ("127.0.0.1", 8000),
        "client": (client, 5000),
        "root_path": "",
    }
    asyncio.run(app(scope, receive, send))
    answer = {k.decode(): v.decode() for k, v in sent[0].get("headers", [])}
    return sent[0]["status"], answer, b"".join(m.get("body", b"") for m in sent if m["type"] == "http.response.body")
