"""The attacks of issue 27 (costly and cross-site clients), run by ``python benchmarks/bench_server.py --costly``.

Each attack runs against a server with the default limits (``--jobs 2``); while it runs, a legitimate client
at another address (127.0.8.1; any of 127/8 reaches a loopback server) relights a 256x256 EXR, and the table
gives the attack's answers, that client's latency during it, and after it. A markdown table, for
docs/server.md.
"""

from __future__ import annotations

import http.client
import socket
import threading
import time
from collections import Counter
from pathlib import Path

import numpy as np
import OpenImageIO as oiio

LEGIT = "127.0.8.1"


def exr(path: Path, pixels: np.ndarray, compression: str = "zip") -> bytes:
    h, w, n = pixels.shape
    spec = oiio.ImageSpec(w, h, n, "half")
    spec.attribute("compression", compression)
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), spec) and out.write_image(np.ascontiguousarray(pixels, np.float32))
    out.close()
    return path.read_bytes()


def zero_exr(path: Path, side: int) -> bytes:
    """A ``side`` x ``side`` half ZIP EXR of zeros, written a band at a time (never held whole)."""
    spec = oiio.ImageSpec(side, side, 3, "half")
    spec.attribute("compression", "zip")
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), spec)
    band = np.zeros((256, side, 3), np.float32)
    for y in range(0, side, 256):
        assert out.write_scanlines(y, min(side, y + 256), 0, band[: min(256, side - y)])
    out.close()
    return path.read_bytes()


def post(port: int, path: str, body: bytes = b"", headers=None, source: str = "127.0.0.1", timeout: float = 120):
    """(status, headers, seconds) of one POST from ``source``."""
    start = time.perf_counter()
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=timeout, source_address=(source, 0))
    try:
        conn.request("POST", path, body, {"Content-Type": "application/octet-stream", **(headers or {})})
        resp = conn.getresponse()
        resp.read()
        return resp.status, {k.lower(): v for k, v in resp.getheaders()}, time.perf_counter() - start
    except OSError as exc:
        return type(exc).__name__, {}, time.perf_counter() - start
    finally:
        conn.close()


def health(port: int) -> dict:
    import json
    import urllib.request

    with urllib.request.urlopen(f"http://127.0.0.1:{port}/healthz", timeout=30) as resp:
        return json.loads(resp.read())


class During:
    """The legitimate client's relights while an attack runs: their statuses and worst latency."""

    def __init__(self, port: int, body: bytes):
        self.port, self.body = port, body
        self.answers: list = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        while not self._stop.is_set():
            self.answers.append(post(self.port, "/v1/relight?from=D65&to=A", self.body, source=LEGIT))

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join(300)

    def text(self) -> str:
        if not self.answers:
            return "none answered"
        codes = Counter(a[0] for a in self.answers)
        worst = max(a[2] for a in self.answers)
        return f"{', '.join(f'{n}x {c}' for c, n in codes.items())}; worst {worst:.2f} s"


def zeros(port: int, tmp: Path, body: bytes) -> tuple[str, str]:
    files = {
        "8192x8192": zero_exr(tmp / "z8k.exr", 8192),
        "4096x4096": zero_exr(tmp / "z4k.exr", 4096),
    }
    answers = []
    with During(port, body) as legit:
        threads = [
            threading.Thread(target=lambda d=d, e=e: answers.append(post(port, e, d, source="127.0.9.1")))
            for d in files.values()
            for e in ("/v1/relight?from=D65&to=A", "/v1/proxy")
        ]
        for t in threads:
            t.start()
        for t in threads:
            t.join(300)
        time.sleep(0.5)  # a relight of the legitimate client's during the answers, at least
    sizes = ", ".join(f"{k} {len(v) // 1024} KB" for k, v in files.items())
    got = Counter(a[0] for a in answers)
    worst = max(a[2] for a in answers)
    return f"4 EXRs of zeros at once ({sizes}), relight and proxy", f"{dict(got)} within {worst:.2f} s", legit.text()


def hang_ups(port: int, slow: bytes, body: bytes) -> tuple[str, str, str]:
    before = health(port)["worker_restarts"]
    for _ in range(4):
        s = socket.create_connection(("127.0.0.1", port), timeout=60)
        s.sendall(
            b"POST /v1/relight?from=D65&to=A&method=spectral:smits1999 HTTP/1.1\r\nHost: 127.0.0.1\r\n"
            b"Content-Length: %d\r\n\r\n" % len(slow) + slow
        )
        deadline = time.monotonic() + 60
        while health(port)["running"] < 1 and time.monotonic() < deadline:
            time.sleep(0.02)
        s.close()
    code, _, seconds = post(port, "/v1/relight?from=D65&to=A", body, source=LEGIT)
    restarts = health(port)["worker_restarts"] - before
    return (
        "4 clients hang up mid-job (Smits, 2 MP)",
        f"jobs stopped, {restarts} worker restarts",
        (f"next relight {code} in {seconds:.2f} s"),
    )


def _slow_upload(port: int, source: str, seconds: float, out: list) -> None:
    """An upload at 40 KiB/s for ``seconds`` (a legal rate), from ``source``."""
    try:
        with socket.create_connection(("127.0.0.1", port), 30, (source, 0)) as s:
            s.sendall(
                b"POST /v1/relight?from=D65&to=A HTTP/1.1\r\nHost: 127.0.0.1\r\n"
                b"Content-Length: 100000000\r\n\r\nv/1\x01"
            )
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                s.setblocking(False)
                try:
                    data = s.recv(4096)
                    out.append(data.split(b" ", 2)[1].decode() if data else "closed")
                    return
                except BlockingIOError:
                    pass
                s.setblocking(True)
                s.sendall(bytes(4096))
                time.sleep(0.1)
            out.append("held")
    except OSError as exc:
        out.append(type(exc).__name__)


def share(port: int, body: bytes, uploads: int) -> tuple[str, str, str]:
    out: list = []
    with During(port, body) as legit:
        threads = [threading.Thread(target=_slow_upload, args=(port, "127.0.10.1", 8.0, out)) for _ in range(uploads)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(60)
    return f"one client: {uploads} uploads at 40 KiB/s", str(dict(Counter(out))), legit.text()


def cross_site(port: int, body: bytes) -> list[tuple[str, str, str]]:
    rows = []
    with During(port, body) as legit:
        rebound = post(port, "/v1/relight?from=D65&to=A", body, {"Host": "attacker.example"})
        form = post(
            port, "/v1/relight?from=D65&to=A", body, {"Content-Type": "text/plain", "Origin": "http://a.example"}
        )
        time.sleep(0.5)
    rows.append(("DNS rebinding: Host attacker.example", f"{rebound[0]}", legit.text()))
    rows.append(("cross-origin text/plain POST", f"{form[0]}", legit.text()))
    return rows


def guesses(port: int, seconds: float = 5.0) -> tuple[str, str, str]:
    """Wrong keys as fast as one connection allows: how many got compared (401) and how many waited (429)."""
    got: Counter = Counter()
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
    end = time.monotonic() + seconds
    i = 0
    while time.monotonic() < end:
        conn.request("GET", "/v1/methods", headers={"Authorization": f"Bearer guess{i}"})
        resp = conn.getresponse()
        resp.read()
        got[resp.status] += 1
        if resp.getheader("connection") == "close":
            conn.close()
            conn = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
        i += 1
    conn.close()
    return (
        f"key guessing for {seconds:g} s, one address",
        f"{got[401]} keys compared ({got[401] / seconds:.1f}/s), {got[429]} told to wait (429)",
        "",
    )


def run(service_class, tmp: Path, jobs: int) -> int:
    """All of them; ``service_class(tmp, *flags)`` starts a server (bench_server.Service)."""
    rng = np.random.default_rng(0)
    body = exr(tmp / "legit.exr", rng.uniform(0, 1, (256, 256, 3)))
    y, x = np.mgrid[0:1080, 0:1920].astype(np.float32)
    slow = exr(tmp / "slow.exr", np.stack([x / 1920, y / 1080, (x + y) / 3000], axis=-1), "none")
    rows = []
    server = service_class(tmp, "--jobs", str(jobs))
    try:
        port = server.port
        post(port, "/v1/relight?from=D65&to=A", body, source=LEGIT)  # warm
        rows.append(zeros(port, tmp, body))
        rows.append(hang_ups(port, slow, body))
        rows.append(share(port, body, 10))
        rows.extend(cross_site(port, body))
    finally:
        server.stop()
    keyed = service_class(tmp, "--jobs", "1", env={"RELIGHT_SERVER_API_KEY": "s3cret-key"})
    try:
        rows.append(guesses(keyed.port))
    finally:
        keyed.stop()
    print(f"\n--jobs {jobs}, default limits otherwise; the legitimate client relights 256x256 from {LEGIT}\n")
    print("| attack | answer | legitimate client during it |")
    print("|---|---|---|")
    for attack, answer, legit in rows:
        print(f"| {attack} | {answer} | {legit} |")
    return 0
