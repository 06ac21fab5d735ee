"""The relight service on loopback: under load, under the attacks of issue 14, and a job's memory per format.

    python benchmarks/bench_server.py                  # load: 2 rounds x 100 requests, 8 concurrent, 1-4 MP EXRs
    python benchmarks/bench_server.py --requests 40    # quicker
    python benchmarks/bench_server.py --attacks        # each attack against the default limits (a few minutes)
    python benchmarks/bench_server.py --memory-model   # peak memory per decoded byte, by format (jobs.WORKING_MEMORY)
    python benchmarks/bench_server.py --costly         # costly and cross-site clients: a table (bench_costly.py)

Each mode starts its own server (``python -m relight_server``, pip install ./server) on 127.0.0.1 on a free port.

- load: RGBA half EXR frames of 1, 2, 3 and 4 megapixels; p50/p99 latency per round, the count of each status
  (5xx must be 0), and the RSS of the server with its workers after each round (the second must not exceed the
  first by 10%).
- attacks: for each, the service tree's RSS before, at its peak during and after, how long ``/healthz`` took
  during it, the outcome, and the time from the attack's end to the next normal relight answered 200.
- memory model: ``relight.files.pipeline.relight_file`` in a fresh process per file (warmed up on a 16x16 file of the
  same kind), its peak RSS above the RSS before it (Linux: VmHWM reset through /proc/self/clear_refs) over the
  file's pixels decoded as float32.
"""

from __future__ import annotations

import argparse
import http.client
import json
import os
import random
import resource
import select
import signal
import socket
import string
import subprocess
import sys
import tempfile
import threading
import time
import urllib.error
import urllib.request
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import OpenImageIO as oiio
import psutil

SIZES = ((1024, 1024), (1448, 1448), (1774, 1774), (2048, 2048))  # about 1, 2, 3 and 4 MP
MIB = 2**20


def frame(path: Path, w: int, h: int, seed: int, channels: int = 4) -> bytes:
    px = np.random.default_rng(seed).uniform(0, 2, size=(h, w, channels)).astype(np.float32)
    spec = oiio.ImageSpec(w, h, channels, "half")
    spec.attribute("compression", "zip")
    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), spec)
    out.write_image(px)
    out.close()
    return path.read_bytes()


def rss(pid: int) -> int:
    proc = psutil.Process(pid)
    total = 0
    for p in [proc, *proc.children(recursive=True)]:
        try:
            total += p.memory_info().rss
        except psutil.Error:
            pass
    return total


class Service:
    """``python -m relight_server`` on a free loopback port, its log in the work folder."""

    def __init__(self, tmp: Path, *flags: str, env: dict | None = None):
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            self.port = s.getsockname()[1]
        self.log_path = tmp / f"server-{self.port}.log"
        self.log = open(self.log_path, "w")
        cmd = [sys.executable, "-m", "relight_server", "--port", str(self.port), "--log-level", "warning", *flags]
        environ = {**os.environ, "TMPDIR": str(tmp), **(env or {})}
        self.proc = subprocess.Popen(cmd, env=environ, stdout=self.log, stderr=self.log)
        self.base = f"http://127.0.0.1:{self.port}"
        for _ in range(600):
            try:
                urllib.request.urlopen(self.base + "/healthz", timeout=2).read()
                return
            except OSError:
                time.sleep(0.2)
        raise RuntimeError("the server did not start")

    def request(self, method: str, path: str, body: bytes | None = None, timeout: float = 300):
        req = urllib.request.Request(self.base + path, data=body, method=method)
        start = time.perf_counter()
        try:
            with urllib.request.urlopen(req, timeout=timeout) as resp:
                data, code = resp.read(), resp.status
        except urllib.error.HTTPError as err:
            data, code = err.read(), err.code
        return code, data, time.perf_counter() - start

    def health_ms(self) -> float:
        try:
            return self.request("GET", "/healthz", timeout=30)[2] * 1000
        except OSError:
            return float("inf")

    def workers(self) -> list:
        return [p for p in psutil.Process(self.proc.pid).children() if "spawn_main" in " ".join(p.cmdline())]

    def stop(self) -> None:
        self.proc.terminate()
        self.proc.wait(30)
        self.log.close()


# --- load -----------------------------------------------------------------------------------------------


def load(args, tmp: Path) -> int:
    bodies = [frame(tmp / f"f{i}.exr", w, h, i) for i, (w, h) in enumerate(SIZES)]
    server = Service(tmp, "--jobs", str(args.jobs), "--queue", str(args.concurrency))
    try:

        def one(i: int):
            code, _, seconds = server.request("POST", "/v1/relight?from=D65&to=A", bodies[i % len(bodies)])
            return code, seconds

        print(f"server pid {server.proc.pid}, RSS at start {rss(server.proc.pid) / MIB:.0f} MiB (server + workers)")
        results = []
        for round_ in (1, 2):
            start = time.perf_counter()
            with ThreadPoolExecutor(args.concurrency) as ex:
                got = list(ex.map(one, range(args.requests)))
            wall = time.perf_counter() - start
            lat = np.array([t for _, t in got]) * 1000
            mem = rss(server.proc.pid)
            codes = Counter(c for c, _ in got)
            results.append(mem)
            print(
                f"round {round_}: {args.requests} requests, {args.concurrency} concurrent, {wall:.1f} s "
                f"({args.requests / wall:.1f} req/s); p50 {np.percentile(lat, 50):.0f} ms, "
                f"p99 {np.percentile(lat, 99):.0f} ms; statuses {dict(codes)}; RSS {mem / MIB:.0f} MiB"
            )
            if any(c >= 500 for c in codes):
                print("FAIL: server errors")
                return 1
        growth = results[1] / results[0] - 1
        print(f"RSS growth from round 1 to round 2: {growth * 100:+.1f}% (limit +10%)")
        return 0 if growth <= 0.10 else 1
    finally:
        server.stop()
        print("private temp folders left:", len(list(tmp.glob("relight-server-*"))))


# --- attacks --------------------------------------------------------------------------------------------


class Peak:
    """The service tree's largest RSS while the block runs (sampled every 50 ms)."""

    def __init__(self, pid: int):
        self.pid, self.peak, self._stop = pid, 0, threading.Event()

    def __enter__(self):
        self.before = rss(self.pid)
        self._thread = threading.Thread(target=self._sample, daemon=True)
        self._thread.start()
        return self

    def _sample(self):
        while not self._stop.is_set():
            self.peak = max(self.peak, rss(self.pid))
            time.sleep(0.05)

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()
        self.after = rss(self.pid)


def readable(sock: socket.socket, timeout: float) -> bool:
    """Whether ``sock`` has data (or its end) within ``timeout`` seconds (poll: any descriptor number)."""
    poller = select.poll()
    poller.register(sock, select.POLLIN)
    return bool(poller.poll(timeout * 1000))


def recover(server: Service, body: bytes, limit_s: float = 120) -> float:
    """Seconds until a normal relight is answered 200."""
    start = time.monotonic()
    while time.monotonic() - start < limit_s:
        if server.request("POST", "/v1/relight?from=D65&to=A", body)[0] == 200:
            return time.monotonic() - start
        time.sleep(0.1)
    return float("inf")


def attack_methods(server: Service, n: int = 20000) -> str:
    before = len(server.request("GET", "/metrics")[1])

    def worker(seed: int) -> None:
        rng = random.Random(seed)
        conn = http.client.HTTPConnection("127.0.0.1", server.port, timeout=30)
        for _ in range(n // 8):
            conn.request("".join(rng.choices(string.ascii_uppercase, k=rng.randint(3, 12))), "/v1/relight")
            conn.getresponse().read()
        conn.close()

    with ThreadPoolExecutor(8) as ex:
        list(ex.map(worker, range(8)))
    after = len(server.request("GET", "/metrics")[1])
    return f"{n} random method tokens: /metrics {before / 1024:.1f} KB -> {after / 1024:.1f} KB"


def _drip(port: int, seconds: float, out: list) -> None:
    with socket.create_connection(("127.0.0.1", port), timeout=60) as s:
        s.sendall(
            b"POST /v1/relight?from=D65&to=A HTTP/1.1\r\nHost: 127.0.0.1\r\n"
            b"Content-Length: 100000\r\n\r\n\x76\x2f\x31\x01"
        )
        start, answer = time.monotonic(), b""
        try:
            while time.monotonic() - start < seconds:
                s.send(b"\0")
                if readable(s, 1.0):
                    answer = s.recv(4096)
                    break
        except OSError:
            pass
        out.append((time.monotonic() - start, answer[:12].decode("latin-1")))


def attack_drip(server: Service, body: bytes) -> str:
    ends: list = []
    threads = [threading.Thread(target=_drip, args=(server.port, 200, ends)) for _ in range(10)]
    for t in threads:
        t.start()
    time.sleep(1)
    normal = [server.request("POST", "/v1/relight?from=D65&to=A", body) for _ in range(10)]
    for t in threads:
        t.join()
    codes = Counter(c for c, _, _ in normal)
    slowest = max(s for _, _, s in normal)
    cut = max(s for s, _ in ends)
    return (
        f"10 clients at 1 byte/s: 10 normal requests meanwhile {dict(codes)}, slowest {slowest:.2f} s; "
        f"drip-feeders answered {Counter(a for _, a in ends)} after at most {cut:.0f} s"
    )


def attack_slowloris(server: Service, n: int = 2000) -> str:
    socks = []
    for _ in range(n):
        s = socket.create_connection(("127.0.0.1", server.port), timeout=10)
        s.sendall(b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Slow: ")
        socks.append(s)
    health = server.health_ms()
    start, open_ = time.monotonic(), set(socks)
    poller = select.poll()
    by_fd = {s.fileno(): s for s in socks}
    for s in socks:
        poller.register(s, select.POLLIN)
    while open_ and time.monotonic() - start < 120:
        for fd, _ in poller.poll(500):
            s = by_fd[fd]
            try:
                data = s.recv(4096)
            except OSError:
                data = b""
            if not data or data.startswith(b"HTTP/1.1 408"):
                open_.discard(s)
                poller.unregister(fd)
    closed_in = time.monotonic() - start
    for s in socks:
        s.close()
    return f"{n} half-sent headers: /healthz {health:.0f} ms meanwhile; all closed by the server in {closed_in:.0f} s"


def attack_flood(server: Service, n: int = 20000) -> str:
    _, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    resource.setrlimit(resource.RLIMIT_NOFILE, (hard, hard))
    n = min(n, hard - 1000)  # this process's own descriptors: its files, the other attacks' sockets
    log_before = server.log_path.stat().st_size
    socks, refused, most_fds = [], 0, 0
    proc = psutil.Process(server.proc.pid)
    for i in range(n):
        try:
            socks.append(socket.create_connection(("127.0.0.1", server.port), timeout=2))
        except OSError:
            refused += 1
        if i % 500 == 0:
            most_fds = max(most_fds, proc.num_fds())
    health = server.health_ms()
    most_fds = max(most_fds, proc.num_fds())
    for s in socks:
        s.close()
    log = (server.log_path.stat().st_size - log_before) / 1024
    return (
        f"{n} idle sockets ({refused} not connected): /healthz {health:.0f} ms at the end; the server held at most "
        f"{most_fds} file descriptors; its log grew {log:.1f} KB"
    )


def _parts_exr(path: Path, parts: int, size: int) -> bytes:
    specs = []
    for i in range(parts):
        spec = oiio.ImageSpec(size, size, 3, "half")
        spec.attribute("name", f"part{i}")
        spec.attribute("compression", "zip")
        specs.append(spec)
    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), specs)
    pixels = np.full((size, size, 3), 0.25, np.float32)
    for i, spec in enumerate(specs):
        if i:
            out.open(str(path), spec, "AppendSubimage")
        out.write_image(pixels)
    out.close()
    return path.read_bytes()


def _png_bomb(path: Path, w: int = 16384, h: int = 4096) -> bytes:
    spec = oiio.ImageSpec(w, h, 4, "uint16")
    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), spec)
    rows = np.zeros((256, w, 4), np.uint16)
    for y in range(0, h, 256):
        out.write_scanlines(y, y + 256, 0, rows)
    out.close()
    return path.read_bytes()


def attack_file(server: Service, name: str, body: bytes) -> tuple[str, Peak]:
    with Peak(server.proc.pid) as peak:
        code, data, seconds = server.request("POST", "/v1/relight?from=D65&to=A", body)
    detail = json.loads(data).get("detail", "") if code != 200 else ""
    return f"{name} ({len(body) / 1024:.0f} KB): {code} in {seconds:.2f} s ({detail[:90]})", peak


def attack_early_reply(server: Service) -> str:
    with socket.create_connection(("127.0.0.1", server.port), timeout=10) as s:
        s.sendall(b"POST /v1/relight?from=D65 HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Length: 21474836480\r\n\r\n")
        sent, start, chunk = 0, time.monotonic(), bytes(MIB)
        answer = b""
        try:
            while time.monotonic() - start < 20:
                sent += s.send(chunk)
                if not answer and readable(s, 0):
                    answer = s.recv(4096)
        except OSError:
            pass
    first = answer.split(b"\r\n", 1)[0].decode("latin-1")
    closes = b"connection: close" in answer.lower()
    return (
        f"400 with a 20 GiB body announced: {first!r}, Connection: close {closes}; the client pushed "
        f"{sent / MIB:.0f} MiB before the server closed ({time.monotonic() - start:.1f} s)"
    )


def attack_kill(server: Service, slow: bytes) -> str:
    result = {}
    t = threading.Thread(
        target=lambda: result.update(
            r=server.request("POST", "/v1/relight?from=D65&to=A&method=spectral:smits1999", slow)
        )
    )
    workers = server.workers()
    for w in workers:
        w.cpu_percent()
    t.start()
    busy = None
    while busy is None and t.is_alive():  # the worker that took the job
        time.sleep(0.1)
        busy = next((w for w in workers if w.cpu_percent() > 50), None)
    if busy is not None:
        busy.kill()
    t.join()
    doc = json.loads(result["r"][1]) if result["r"][0] != 200 else {}
    return f"a worker killed mid-job: {result['r'][0]} {doc.get('type', '').rsplit('/', 1)[-1]}"


def attack_stop(server: Service) -> str:
    worker = server.workers()[0]
    start = time.monotonic()
    os.kill(worker.pid, signal.SIGSTOP)
    while worker.is_running() and worker.status() != psutil.STATUS_ZOMBIE and time.monotonic() - start < 60:
        time.sleep(0.05)
    return f"SIGSTOP of an idle worker: found and killed after {time.monotonic() - start:.1f} s"


def attack_lights(server: Service, body: bytes) -> str:
    codes = {}
    for light in ("1e-30,1e-30,1e-30", "1e308,1e308,1e308"):
        codes[light] = (
            server.request("POST", f"/v1/relight?from={light}&to=D65", body)[0],
            server.request("POST", f"/v1/ocio/export?from=D65&to={light}")[0],
        )
    return f"degenerate lights (relight, export): {codes}"


def attacks(args, tmp: Path) -> int:
    body = frame(tmp / "normal.exr", 256, 256, 0, 3)
    slow = frame(tmp / "slow.exr", 1920, 1080, 1, 3)
    files = {
        "8 parts of 4096x4096 (134 MP)": _parts_exr(tmp / "parts.exr", 8, 4096),
        "16384x4096 RGBA16 PNG of zeros": _png_bomb(tmp / "bomb.png"),
    }
    server = Service(tmp, "--jobs", str(args.jobs), *(args.server_flags or []))
    print(f"server pid {server.proc.pid}, --jobs {args.jobs}, default limits otherwise; RSS in MiB (server + workers)")
    print(f"{'attack':<32} {'before':>7} {'peak':>7} {'after':>7} {'recover':>8}  outcome")
    try:
        runs = [
            ("random method tokens", lambda: attack_methods(server)),
            ("10 drip-feeding clients", lambda: attack_drip(server, body)),
            ("2000 slowloris sockets", lambda: attack_slowloris(server)),
            ("idle socket flood", lambda: attack_flood(server)),
            ("early 400, 20 GiB body", lambda: attack_early_reply(server)),
            ("degenerate lights", lambda: attack_lights(server, body)),
            ("worker killed mid-job", lambda: attack_kill(server, slow)),
            ("idle worker stopped", lambda: attack_stop(server)),
        ]
        for name, data in files.items():
            runs.append((name, lambda name=name, data=data: attack_file(server, name, data)[0]))
        for name, run in runs:
            with Peak(server.proc.pid) as peak:
                outcome = run()
            back = recover(server, body)
            print(
                f"{name:<32} {peak.before / MIB:7.0f} {max(peak.peak, peak.after) / MIB:7.0f} "
                f"{peak.after / MIB:7.0f} {back:7.2f}s  {outcome}",
                flush=True,
            )
        print(f"worker restarts: {json.loads(server.request('GET', '/healthz')[1])['worker_restarts']}")
        return 0
    finally:
        server.stop()


# --- memory model ---------------------------------------------------------------------------------------

MEASURE = r"""
import gc, sys
from relight.files.task import Task
from relight.files.pipeline import Planner, relight_file
from relight.request import RelightRequest


def status(field):
    for line in open("/proc/self/status"):
        if line.startswith(field + ":"):
            return int(line.split()[1]) * 1024


path, small, method = sys.argv[1:4]
planner = Planner(RelightRequest("D65", "A", method=method).checked(files=False))
relight_file(Task(0, small, small + ".out.exr"), planner, overwrite=True)  # imports, compiles, plans
gc.collect()
with open("/proc/self/clear_refs", "w") as f:
    f.write("5")  # Linux: the peak RSS (VmHWM) starts again from the RSS now
before = status("VmRSS")
relight_file(Task(0, path, path + ".out.exr"), planner, overwrite=True)
print(status("VmHWM") - before)
"""

CASES = (
    ("openexr (streamed)", "exr", 4, "half", "bilinear"),
    ("openexr uncompressed half (whole)", "raw.exr", 4, "half", "bilinear"),
    ("openexr uncompressed float (whole)", "raw.exr", 3, "float", "bilinear"),
    ("openexr tiled (read whole)", "tiled.exr", 4, "half", "bilinear"),
    ("openexr, per pixel (smits1999)", "exr", 3, "half", "spectral:smits1999"),
    ("tiff uint16", "tif", 4, "uint16", "bilinear"),
    ("tiff float", "tif", 3, "float", "bilinear"),
    ("hdr", "hdr", 3, "float", "bilinear"),
    ("png uint16 (sRGB)", "png", 4, "uint16", "bilinear"),
    ("png uint8 (sRGB)", "png", 3, "uint8", "bilinear"),
    ("jpeg (sRGB)", "jpg", 3, "uint8", "bilinear"),
)


def _write(path: Path, size: int, channels: int, pixel_type: str) -> None:
    spec = oiio.ImageSpec(size, size, channels, pixel_type)
    if path.name.endswith(".tiled.exr"):
        spec.tile_width = spec.tile_height = 64
    if path.name.endswith(".raw.exr"):  # uncompressed: relit whole through the OpenEXR bindings
        spec.attribute("compression", "none")
    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), spec)
    y, x = np.mgrid[0:size, 0:size].astype(np.float32) / size
    out.write_image(np.repeat(((x + y) / 2)[..., None], channels, axis=-1))
    out.close()


def memory_model(args, tmp: Path) -> int:
    print(f"{'file':<36} {'size':>10} {'decoded MiB':>12} {'peak MiB':>9} {'peak/decoded':>13}")
    for name, ext, channels, pixel_type, method in CASES:
        if args.only and args.only not in name:
            continue
        small = tmp / f"small.{ext}"
        _write(small, 16, channels, pixel_type)
        for size in (2048, 4096):
            path = tmp / f"m{size}.{ext}"
            _write(path, size, channels, pixel_type)
            res = subprocess.run(
                [sys.executable, "-c", MEASURE, str(path), str(small), method], capture_output=True, text=True
            )
            if res.returncode:
                print(f"{name:<36} failed: {res.stderr.strip().splitlines()[-1:]}")
                continue
            peak = int(res.stdout.split()[-1])
            decoded = size * size * channels * 4
            print(f"{name:<36} {size:>5}x{size:<4} {decoded / MIB:12.0f} {peak / MIB:9.0f} {peak / decoded:13.2f}")
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--requests", type=int, default=100, help="load: requests per round (default 100)")
    ap.add_argument("--concurrency", type=int, default=8, help="load: requests at once (default 8)")
    ap.add_argument("--jobs", type=int, default=2, help="server worker processes (default 2)")
    ap.add_argument("--attacks", action="store_true", help="run the attacks instead of the load")
    ap.add_argument("--memory-model", action="store_true", help="measure a job's peak memory per decoded byte")
    ap.add_argument("--costly", action="store_true", help="the attacks of costly and cross-site clients (a table)")
    ap.add_argument("--only", help="memory model: only the files whose name holds this")
    ap.add_argument("--server-flags", nargs=argparse.REMAINDER, help="attacks: more flags for the server")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench-server-"))
    if args.memory_model:
        return memory_model(args, tmp)
    if args.costly:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        import bench_costly

        return bench_costly.run(Service, tmp, args.jobs)
    return attacks(args, tmp) if args.attacks else load(args, tmp)


if __name__ == "__main__":
    sys.exit(main())
