"""Bounded load test of ``relight serve`` on loopback: two equal rounds of requests, latency and memory.

    python benchmarks/bench_server.py                  # 2 rounds x 100 requests, 8 concurrent, 1-4 MP EXRs
    python benchmarks/bench_server.py --requests 40    # quicker

Starts the server (``python -m relight_server``, pip install ./server) on 127.0.0.1 on a free port, posts RGBA
half EXR frames of 1, 2, 3 and 4 megapixels, and prints p50/p99 latency per round, the count of each status (5xx
must be 0), and the RSS of the server with its workers after each round (the second must not exceed the first by
10%).
"""

from __future__ import annotations

import argparse
import os
import socket
import subprocess
import sys
import tempfile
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


def frame(path: Path, w: int, h: int, seed: int) -> bytes:
    px = np.random.default_rng(seed).uniform(0, 2, size=(h, w, 4)).astype(np.float32)
    spec = oiio.ImageSpec(w, h, 4, "half")
    spec.attribute("compression", "zip")
    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), spec)
    out.write_image(px)
    out.close()
    return path.read_bytes()


def rss(pid: int) -> int:
    proc = psutil.Process(pid)
    return sum(p.memory_info().rss for p in [proc, *proc.children(recursive=True)])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--requests", type=int, default=100, help="requests per round (default 100)")
    ap.add_argument("--concurrency", type=int, default=8)
    ap.add_argument("--jobs", type=int, default=2, help="server worker processes (default 2)")
    args = ap.parse_args()
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    tmp = Path(tempfile.mkdtemp(prefix="bench-server-"))
    bodies = [frame(tmp / f"f{i}.exr", w, h, i) for i, (w, h) in enumerate(SIZES)]
    cmd = [sys.executable, "-m", "relight_server", "--port", str(port), "--log-level", "warning"]
    cmd += ["--jobs", str(args.jobs), "--queue", str(args.concurrency)]
    server = subprocess.Popen(cmd, env={**os.environ, "TMPDIR": str(tmp)})
    base = f"http://127.0.0.1:{port}"
    try:
        for _ in range(300):
            try:
                urllib.request.urlopen(base + "/healthz", timeout=2).read()
                break
            except OSError:
                time.sleep(0.2)

        def one(i: int):
            body = bodies[i % len(bodies)]
            req = urllib.request.Request(base + "/v1/relight?from=D65&to=A", data=body, method="POST")
            start = time.perf_counter()
            try:
                with urllib.request.urlopen(req, timeout=300) as resp:
                    resp.read()
                    code = resp.status
            except urllib.error.HTTPError as err:
                err.read()
                code = err.code
            return code, time.perf_counter() - start

        print(f"server pid {server.pid}, RSS at start {rss(server.pid) / 2**20:.0f} MiB (server + workers)")
        results = []
        for round_ in (1, 2):
            start = time.perf_counter()
            with ThreadPoolExecutor(args.concurrency) as ex:
                got = list(ex.map(one, range(args.requests)))
            wall = time.perf_counter() - start
            lat = np.array([t for _, t in got]) * 1000
            mem = rss(server.pid)
            codes = Counter(c for c, _ in got)
            results.append(mem)
            print(
                f"round {round_}: {args.requests} requests, {args.concurrency} concurrent, {wall:.1f} s "
                f"({args.requests / wall:.1f} req/s); p50 {np.percentile(lat, 50):.0f} ms, "
                f"p99 {np.percentile(lat, 99):.0f} ms; statuses {dict(codes)}; RSS {mem / 2**20:.0f} MiB"
            )
            if any(c >= 500 for c in codes):
                print("FAIL: server errors")
                return 1
        growth = results[1] / results[0] - 1
        print(f"RSS growth from round 1 to round 2: {growth * 100:+.1f}% (limit +10%)")
        return 0 if growth <= 0.10 else 1
    finally:
        server.terminate()
        server.wait(30)
        left = [p for p in tmp.rglob("relight-server-*")]
        print("private temp folders left:", len(left))


if __name__ == "__main__":
    sys.exit(main())
