"""The web page's frame times on the GPU: `relight-frame` during a slider drag at a 2 MP proxy, classical
against bilinear (the paper's section 6: 170 against 160 frames a second, a ratio of 1.06).

    python benchmarks/bench_page.py                       # writes docs/page_benchmark.md
    python benchmarks/bench_page.py --moves 10 --out -    # quicker, to stdout

Starts ``relight serve`` on a free loopback port and Debian's headless Chromium with WebGL2 on SwiftShader
(``--use-angle=swiftshader --enable-unsafe-swiftshader``: the CPU draws; there is no GPU here) at 1280×800,
opens the page with ``?proxy=1920x1080`` (a 2 MP proxy texture instead of the panels' size) on the example
photograph resized to 1920×1080, and for each method with every panel (3), the wipe and the ΔE00 map
showing it:

- drags the exposure slider with the mouse (`--moves` steps) and reads the page's `relight-frame` User Timing
  measures (input event to the end of the draw, after a one-pixel read waits for the GPU: 3 panels, the
  wipe and the ΔE00 map), and the requests the page sent during the drag (performance resource entries: must be 0);
- times one panel's shader pass alone (`relightPage.timePass`: draw, wait) at the panel's size and at
  the proxy's full 2 MP.

Timings on SwiftShader on a 2-core machine (often shared) are what they are: the ratios between methods, measured
in the same run, are the result; the absolute numbers say what this machine does.
"""

from __future__ import annotations

import argparse
import os
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "relight" / "data" / "examples" / "MtTamWest.exr"
RELIGHT = [sys.executable, "-c", "import sys; from relight.cli import main; sys.exit(main())"]
PROXY = (1920, 1080)
CHROMIUM, CHROMEDRIVER = "/usr/bin/chromium", "/usr/bin/chromedriver"


def serve(tmp: Path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = {k: v for k, v in os.environ.items() if not k.startswith("RELIGHT_SERVER_")} | {"TMPDIR": str(tmp)}
    log = open(tmp / "server.log", "w")
    cmd = [*RELIGHT, "serve", "--port", str(port), "--jobs", "1", "--log-level", "warning"]
    proc = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT)
    for _ in range(600):
        try:
            urllib.request.urlopen(f"http://127.0.0.1:{port}/healthz", timeout=2).close()
            return proc, f"http://127.0.0.1:{port}"
        except OSError:
            if proc.poll() is not None:
                break
            time.sleep(0.2)
    proc.kill()
    raise SystemExit(f"the server did not start: {(tmp / 'server.log').read_text()}")


def browser():
    os.environ["SE_OFFLINE"] = "true"  # Selenium Manager must not fetch anything
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    for arg in ("--headless=new", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                "--disable-dev-shm-usage", "--window-size=1280,800", "--hide-scrollbars"):  # fmt: skip
        options.add_argument(arg)
    driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=options)
    metrics = {"width": 1280, "height": 800, "deviceScaleFactor": 1, "mobile": False}
    driver.execute_cdp_cmd("Emulation.setDeviceMetricsOverride", metrics)
    return driver


def settle(driver, timeout=120):
    from selenium.webdriver.support.ui import WebDriverWait

    time.sleep(0.1)
    WebDriverWait(driver, timeout, poll_frequency=0.05).until(
        lambda d: d.execute_script("return document.body.dataset.busy") == "0"
    )
    error = driver.execute_script("const e = document.getElementById('error'); return e.hidden ? '' : e.textContent")
    if error:
        raise SystemExit(f"the page says: {error}")


SET = """
const [id, value] = arguments;
const el = document.getElementById(id);
el.value = value;
el.dispatchEvent(new Event(el.tagName === "SELECT" ? "change" : "input", {bubbles: true}));
"""


def two_megapixels(path: Path) -> None:
    import OpenImageIO as oiio

    w, h = PROXY
    big = oiio.ImageBufAlgo.resize(oiio.ImageBuf(str(EXAMPLE)), roi=oiio.ROI(0, w, 0, h, 0, 1, 0, 3))
    big.set_write_format(oiio.HALF)
    if not big.write(str(path)):
        raise SystemExit(big.geterror())


def measure(driver, method: str, moves: int, passes: int) -> dict:
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By

    for i in range(3):
        driver.execute_script(SET, f"panel-{i}-method", method)
    for name, value in (("wipe-panel", "0"), ("delta-a", "0"), ("delta-b", "1"), ("exposure", "0")):
        driver.execute_script(SET, name, value)
    settle(driver)
    driver.execute_script(
        "performance.clearMeasures('relight-frame'); performance.setResourceTimingBufferSize(100000);"
        "performance.clearResourceTimings();"
    )
    slider = driver.find_element(By.ID, "exposure")
    chain = ActionChains(driver).click_and_hold(slider)
    for k in range(moves):
        chain.move_by_offset(3 if (k // 20) % 2 == 0 else -3, 0)
    chain.release().perform()
    settle(driver)
    frames, waits, requests = driver.execute_script(
        "const m = performance.getEntriesByName('relight-frame');"
        "return [m.map((e) => e.duration), m.map((e) => e.detail.gpu_wait),"
        " performance.getEntriesByType('resource').length]"
    )
    size = driver.execute_script("const c = document.getElementById('panel-0'); return [c.width, c.height]")
    timed = "return relightPage.timePass(0, arguments[0], arguments[1], arguments[2])"
    panel = driver.execute_script(timed, *size, passes + 1)[1:]  # the first warms up
    full = driver.execute_script(timed, *PROXY, passes + 1)[1:]
    return {"frames": np.array(frames), "waits": np.array(waits), "requests": requests, "panel": np.array(panel),
            "full": np.array(full), "size": size}  # fmt: skip


def pooled(runs: list[dict]) -> dict:
    out = {k: np.concatenate([r[k] for r in runs]) for k in ("frames", "waits", "panel", "full")}
    return {**out, "requests": sum(r["requests"] for r in runs), "size": runs[0]["size"]}


def table(results: dict, moves: int, proxy_shape, load=(0.0, 0.0)) -> str:
    p = lambda a, q: float(np.percentile(a, q))  # noqa: E731
    c, b = results["classical"], results["bilinear"]
    lines = [
        "| | classical | bilinear | bilinear / classical |",
        "|---|---|---|---|",
        f"| `relight-frame` p50, ms (3 panels + wipe + ΔE00) | {p(c['frames'], 50):.1f} | {p(b['frames'], 50):.1f} "
        f"| {p(b['frames'], 50) / p(c['frames'], 50):.2f} |",
        f"| `relight-frame` p95, ms | {p(c['frames'], 95):.1f} | {p(b['frames'], 95):.1f} "
        f"| {p(b['frames'], 95) / p(c['frames'], 95):.2f} |",
        f"| of which the wait for the GPU (every view's commands sent to the end), p50, ms | {p(c['waits'], 50):.1f} "
        f"| {p(b['waits'], 50):.1f} | {p(b['waits'], 50) / p(c['waits'], 50):.2f} |",
        f"| frames measured during the drag | {len(c['frames'])} | {len(b['frames'])} | |",
        f"| requests sent during the drag | {c['requests']} | {b['requests']} | |",
        f"| one panel's pass ({c['size'][0]}×{c['size'][1]}), median ms | {p(c['panel'], 50):.2f} "
        f"| {p(b['panel'], 50):.2f} | {p(b['panel'], 50) / p(c['panel'], 50):.2f} |",
        f"| one pass at the full {PROXY[0]}×{PROXY[1]} (2 MP), median ms | {p(c['full'], 50):.1f} "
        f"| {p(b['full'], 50):.1f} | {p(b['full'], 50) / p(c['full'], 50):.2f} |",
        f"| the same, frames a second | {1000 / p(c['full'], 50):.0f} | {1000 / p(b['full'], 50):.0f} | |",
    ]
    head = (
        "# The web page's frame times (`benchmarks/bench_page.py`)\n\n"
        "Written by `python benchmarks/bench_page.py` (this file is its output). Headless Chromium with WebGL2 on "
        "**SwiftShader** (the CPU draws: no GPU) on a **2-core machine** (its load below), 1280×800 at "
        f"devicePixelRatio 1, a {proxy_shape[1]}×{proxy_shape[0]} (2 MP) half-float proxy texture, every panel, "
        f"the wipe and the ΔE00 map showing the method; the exposure slider dragged with the mouse ({moves} moves "
        "a method, in four drags, in the order classical, bilinear, bilinear, classical, twice). The ratios "
        "are the result; absolute times are this machine's. The paper's section 6 measured 170 frames a second "
        "for classical and 160 for bilinear on its GPU: a ratio of 1.06.\n\n"
        "Targets (issue 24): `relight-frame` p95 ≤ 33 ms at a 2 MP proxy, bilinear ≤ 1.1 × classical, no request "
        "with pixel data during a drag.\n\n"
        f"The machine's load average (1 minute) was {load[0]:.1f} when the run began and {load[1]:.1f} when it "
        f"ended, on {os.cpu_count()} cores: SwiftShader's threads shared them with other work.\n\n"
    )
    return head + "\n".join(lines) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--moves", type=int, default=40, help="mouse moves of the drags, per method (four drags)")
    ap.add_argument("--passes", type=int, default=16, help="shader passes timed, per method and size")
    ap.add_argument("--out", default=str(ROOT / "docs" / "page_benchmark.md"), help="the table's file, or -")
    args = ap.parse_args()
    from selenium.webdriver.common.by import By

    load_before = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        image = tmp / "MtTamWest_2MP.exr"
        two_megapixels(image)
        proc, url = serve(tmp)
        driver = browser()
        try:
            driver.get(f"{url}/?proxy={PROXY[0]}x{PROXY[1]}")
            settle(driver)
            driver.find_element(By.ID, "file").send_keys(str(image))
            settle(driver)
            shape = driver.execute_script("const g = relightPage.state.proxy.grid; return [g.height, g.width]")
            measure(driver, "bilinear", 4, 3)  # warm up: shaders compiled, textures uploaded
            runs = {"classical": [], "bilinear": []}
            order = ("classical", "bilinear", "bilinear", "classical") * 2  # ABBA ABBA: the machine's drift cancels
            for method in order:
                runs[method].append(measure(driver, method, args.moves // 4, args.passes // 4))
            results = {m: pooled(r) for m, r in runs.items()}
        finally:
            driver.quit()
            proc.terminate()
            proc.wait(20)
    text = table(results, args.moves, shape, (load_before, os.getloadavg()[0]))
    if args.out == "-":
        print(text)
    else:
        Path(args.out).write_text(text)
        print(text)
        print(f"written to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
