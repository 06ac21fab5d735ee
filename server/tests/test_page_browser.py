"""The web page in a real browser: headless Chromium from the Debian package, driven by Selenium, on a real
``relight serve``. Skipped only when ``/usr/bin/chromium`` or ``/usr/bin/chromedriver`` is missing
(``apt-get install chromium chromium-driver``; .ci/run installs them). Selenium Manager is never used: the
driver's path is given and ``SE_OFFLINE`` is set, so nothing is downloaded.

``python server/tests/test_page_browser.py --screenshot docs/images/page.png`` makes the README's picture.
"""

from __future__ import annotations

import base64
import hashlib
import json
import os
import shlex
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.parse
import urllib.request
from pathlib import Path

import numpy as np
import pytest

CHROMIUM, CHROMEDRIVER = Path("/usr/bin/chromium"), Path("/usr/bin/chromedriver")
if __name__ != "__main__" and not (CHROMIUM.exists() and CHROMEDRIVER.exists()):
    pytest.skip("chromium and chromium-driver are not installed (apt-get install chromium chromium-driver)",
                allow_module_level=True)  # fmt: skip

import OpenImageIO as oiio  # noqa: E402
from selenium import webdriver  # noqa: E402
from selenium.webdriver.chrome.service import Service  # noqa: E402
from selenium.webdriver.common.action_chains import ActionChains  # noqa: E402
from selenium.webdriver.common.by import By  # noqa: E402
from selenium.webdriver.common.keys import Keys  # noqa: E402
from selenium.webdriver.support.ui import Select, WebDriverWait  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "relight" / "data" / "examples" / "MtTamWest.exr"
SHARED = ROOT.parent / "shared" / "data" / "openexr-images"
RELIGHT = [sys.executable, "-c", "import sys; from relight.cli import main; sys.exit(main())"]
#: 3 MiB per body (ScanLines_StillLife.exr, 3.8 MB, is over it), 300000 pixels (ScanLines_Desk.exr is over).
LIMITS = ("--jobs", "2", "--queue", "8", "--max-body-mb", "3", "--max-pixels", "300000")
KEY = "s3cret"  # the service runs with an API key: the page asks for it once per tab
AUTH = {"Authorization": "Bearer " + KEY}


# --- a real service and a real browser --------------------------------------------------------------


class PageServer:
    """``relight serve`` on a free loopback port, in a subprocess."""

    def __init__(self, tmp: Path, *flags: str, env: dict | None = None):
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            self.port = s.getsockname()[1]
        environ = {k: v for k, v in os.environ.items() if not k.startswith("RELIGHT_SERVER_")}
        environ.update({"TMPDIR": str(tmp), **(env or {})})
        self.log = open(tmp / f"server-{self.port}.log", "w")
        cmd = [*RELIGHT, "serve", "--port", str(self.port), "--log-level", "warning", *flags]
        self.proc = subprocess.Popen(cmd, env=environ, stdout=self.log, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 120
        while True:
            try:
                with urllib.request.urlopen(self.url("/healthz"), timeout=5):
                    return
            except (OSError, urllib.error.URLError):
                if self.proc.poll() is not None or time.monotonic() > deadline:
                    self.stop()
                    raise RuntimeError(f"the server did not start: {Path(self.log.name).read_text()}") from None
                time.sleep(0.2)

    def url(self, path: str) -> str:
        return f"http://127.0.0.1:{self.port}{path}"

    def post(self, path: str, body: bytes | None, headers: dict | None = None) -> tuple[bytes, dict]:
        req = urllib.request.Request(self.url(path), data=body, method="POST" if body else "GET", headers=headers or {})
        with urllib.request.urlopen(req, timeout=60) as resp:
            return resp.read(), {k.lower(): v for k, v in resp.headers.items()}

    def stop(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(20)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(5)
        self.log.close()


def chromium(downloads: Path, size=(1280, 800)) -> webdriver.Chrome:
    os.environ["SE_OFFLINE"] = "true"  # Selenium Manager must never fetch a browser or a driver
    options = webdriver.ChromeOptions()
    options.binary_location = str(CHROMIUM)
    # WebGL2 on the CPU: SwiftShader through ANGLE (no GPU here; the page draws its panels with WebGL2)
    for arg in ("--headless=new", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                "--disable-dev-shm-usage", f"--window-size={size[0]},{size[1]}", "--force-color-profile=srgb",
                "--hide-scrollbars"):  # fmt: skip
        options.add_argument(arg)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    options.add_experimental_option(
        "prefs", {"download.default_directory": str(downloads), "download.prompt_for_download": False}
    )
    driver = webdriver.Chrome(service=Service(str(CHROMEDRIVER)), options=options)
    driver.execute_cdp_cmd("Browser.setDownloadBehavior", {"behavior": "allow", "downloadPath": str(downloads)})
    viewport(driver, *size)
    return driver


def viewport(driver, width: int, height: int, scale: float = 1.0) -> None:
    """The page's viewport exactly ``width`` × ``height`` CSS pixels at devicePixelRatio ``scale``."""
    metrics = {"width": width, "height": height, "deviceScaleFactor": scale, "mobile": False}
    driver.execute_cdp_cmd("Emulation.setDeviceMetricsOverride", metrics)


def console(driver) -> list[str]:
    """What the page wrote to the console (warnings and errors) since the last call."""
    return [e["message"] for e in driver.get_log("browser") if e["level"] in ("WARNING", "SEVERE")]


def settle(driver, timeout: float = 60) -> None:
    """Wait until the page has nothing scheduled and no request in flight."""
    time.sleep(0.05)
    WebDriverWait(driver, timeout, poll_frequency=0.05).until(
        lambda d: d.execute_script("return document.body.dataset.busy") == "0"
    )


def connect(driver, server: PageServer) -> None:
    """Open the page; give it the key if it asks (once per tab: it keeps it in sessionStorage)."""
    driver.get(server.url("/"))
    WebDriverWait(driver, 30).until(lambda d: d.find_elements(By.ID, "panel-0") or error_line(d))
    if error_line(driver).startswith("Missing or wrong API key"):
        assert driver.execute_script("return document.activeElement.id") == "api-key"
        driver.switch_to.active_element.send_keys(KEY, Keys.ENTER)
        WebDriverWait(driver, 30).until(lambda d: d.find_elements(By.ID, "panel-0"))
        console(driver)  # the browser's own lines for the 401 answers before the key
    settle(driver)
    assert not error_line(driver), error_line(driver)


def load(driver, server: PageServer, example: bool = True) -> None:
    console(driver)  # what earlier tests provoked (refused files, a missing key) is theirs
    connect(driver, server)
    if example:
        driver.find_element(By.ID, "example").send_keys(Keys.ENTER)  # a button, pressed from the keyboard
        settle(driver)
        assert not error_line(driver), error_line(driver)


def error_line(driver) -> str:
    el = driver.find_element(By.ID, "error")
    return el.text if el.is_displayed() else ""


def decode_png(data: bytes) -> np.ndarray:
    with tempfile.NamedTemporaryFile(suffix=".png") as f:
        f.write(data)
        f.flush()
        return oiio.ImageBuf(f.name).get_pixels(oiio.UINT8)[..., :3]


def canvas(driver, element_id: str) -> np.ndarray:
    url = driver.execute_script(f"return document.getElementById('{element_id}').toDataURL('image/png')")
    return decode_png(base64.b64decode(url.split(",", 1)[1]))


def shown_query(driver, element_id: str) -> dict:
    return json.loads(driver.find_element(By.ID, element_id).get_attribute("data-query"))


def service_png(server: PageServer, path: str, params: dict) -> tuple[np.ndarray, dict]:
    """What the service answers for these parameters on the whole example file (not the page's proxy)."""
    body, headers = server.post(f"{path}?{urllib.parse.urlencode(params)}", EXAMPLE.read_bytes(), AUTH)
    return decode_png(body), headers


def downloaded(folder: Path, name: str, timeout: float = 30) -> Path:
    path = folder / name
    deadline = time.monotonic() + timeout
    while not path.exists() or any(folder.glob("*.crdownload")):
        assert time.monotonic() < deadline, f"{name} was not downloaded: {sorted(os.listdir(folder))}"
        time.sleep(0.05)
    return path


def press(driver, element_id: str, key: str, times: int = 1) -> None:
    element = driver.find_element(By.ID, element_id)
    element.send_keys(*([key] * times))


# --- fixtures ---------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    s = PageServer(tmp_path_factory.mktemp("page-server"), *LIMITS, env={"RELIGHT_SERVER_API_KEY": KEY})
    yield s
    s.stop()


@pytest.fixture(scope="module")
def downloads(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("downloads")


@pytest.fixture(scope="module")
def driver(downloads):
    d = chromium(downloads)
    yield d
    d.quit()


# --- the tests --------------------------------------------------------------------------------------


def test_panels_follow_the_controls_and_the_exports_are_relight_apply(driver, server, downloads, tmp_path):
    load(driver, server)
    info = driver.find_element(By.ID, "info").text
    assert "MtTamWest.exr: openexr" in info and "lin_rec709" in info and "607×366" in info
    assert "half floats, scene-linear Rec.709" in info
    before = {}
    for i, method in enumerate(("classical", "bilinear", "cat:cat16")):
        query = shown_query(driver, f"panel-{i}")
        assert query["method"] == method and query["from"] == "0.4,0.9,1" and query["to"] == "1,0.9,0.1"
        before[i] = canvas(driver, f"panel-{i}")

    # the new light as a CCT, moved with the arrow keys; the paper's blend, moved the same way
    Select(driver.find_element(By.ID, "to-kind")).select_by_value("cct")
    press(driver, "to-cct", Keys.ARROW_LEFT, 10)  # 3200 K - 10 x 50 K
    Select(driver.find_element(By.ID, "control-mode")).select_by_value("blend")
    press(driver, "blend", Keys.ARROW_LEFT, 30)  # 1 - 30 x 0.01
    settle(driver)
    assert not error_line(driver), error_line(driver)
    for i in range(3):
        assert shown_query(driver, f"panel-{i}")["to"] == "2700K"
        now = canvas(driver, f"panel-{i}")
        assert np.abs(now.astype(int) - before[i]).mean() > 1, f"panel {i} did not change"
    assert shown_query(driver, "panel-1")["blend"] == "0.7" and "blend" not in shown_query(driver, "panel-0")

    # the wipe: the original's left half, the bilinear panel's right half, split by a white line
    proxy, _ = page_proxy(driver, server)
    wipe = canvas(driver, "wipe")
    assert wipe.shape[:2] == proxy.shape[:2]
    x = proxy.shape[1] // 2
    assert np.abs(wipe[:, :x].astype(int) - srgb8(proxy[:, :x])).max() <= 1
    relit = srgb8(cpu_relight(proxy, shown_query(driver, "panel-1"), 0.0))
    assert np.abs(wipe[:, x + 1 :].astype(int) - relit[:, x + 1 :]).max() <= 1
    assert (wipe[:, x] == 255).all()
    press(driver, "wipe-position", Keys.END)
    settle(driver)
    assert np.abs(canvas(driver, "wipe")[:, :-1].astype(int) - srgb8(proxy)[:, :-1]).max() <= 1

    # the matrix shown is the plan's, the blend applied on the page as the service applies it
    plan_query = shown_query(driver, "panel-1")
    plan = json.loads(server.post("/v1/plan?" + urllib.parse.urlencode(plan_query), None, AUTH)[0])
    text = driver.find_element(By.ID, "matrix").text
    assert all(f"{v:.6f}" in text for v in plan["matrix"][0]), (text, plan["matrix"])

    # the command line for the exported (bilinear) panel, run as it is shown, gives the downloaded file
    command = driver.find_element(By.ID, "command").get_attribute("value")
    assert command == (
        "relight apply MtTamWest.exr -o MtTamWest_relit.exr --from 0.4,0.9,1 --to 2700K "
        "--space 'Linear Rec.709 (sRGB)' --method bilinear --blend 0.7"
    )
    shutil.copy(EXAMPLE, tmp_path / "MtTamWest.exr")
    words = shlex.split(command)
    assert words[:2] == ["relight", "apply"]
    res = subprocess.run([*RELIGHT, *words[1:]], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    driver.find_element(By.ID, "download-relit").send_keys(Keys.ENTER)
    settle(driver)
    page_file = downloaded(downloads, "MtTamWest_relit.exr")
    cli, web = oiio.ImageBuf(str(tmp_path / "MtTamWest_relit.exr")), oiio.ImageBuf(str(page_file))
    assert cli.spec().channelnames == web.spec().channelnames and cli.spec().format == web.spec().format
    assert np.array_equal(cli.get_pixels(oiio.FLOAT), web.get_pixels(oiio.FLOAT))
    assert console(driver) == []


def test_exported_look_is_relight_ocio_exports(driver, server, downloads, tmp_path):
    load(driver, server, example=False)  # a look needs no image
    Select(driver.find_element(By.ID, "to-kind")).select_by_value("name")
    Select(driver.find_element(By.ID, "to-name")).select_by_value("A")
    Select(driver.find_element(By.ID, "space")).select_by_value("ACEScg")
    Select(driver.find_element(By.ID, "control-mode")).select_by_value("alpha")
    settle(driver)
    press(driver, "alpha-b", Keys.ARROW_RIGHT, 100)  # + 0.1 to the blue channel's transfer
    settle(driver)
    words = shlex.split(driver.find_element(By.ID, "command").get_attribute("value"))
    flags = words[words.index("--from") :]
    assert "--alpha" in flags and flags[flags.index("--to") + 1] == "A"
    out = tmp_path / "cli"
    res = subprocess.run([*RELIGHT, "ocio", "export", *flags, "-o", str(out)], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    for button, suffix in (("download-clf", ".clf"), ("download-lmt", "_lmt.clf")):
        driver.find_element(By.ID, button).send_keys(Keys.ENTER)
        settle(driver)
        (cli,) = [p for p in out.glob("*" + suffix) if suffix == "_lmt.clf" or not p.name.endswith("_lmt.clf")]
        assert downloaded(downloads, cli.name).read_bytes() == cli.read_bytes()
    driver.find_element(By.ID, "download-ocioz").send_keys(Keys.ENTER)
    settle(driver)
    assert downloaded(downloads, "config.ocioz").read_bytes()[:2] == b"PK"
    assert not error_line(driver), error_line(driver)


DROP = """
const [name, done] = arguments;
fetch("/v1/example", {headers: {Authorization: "Bearer " + sessionStorage.getItem("relight.apiKey")}})
  .then((r) => r.blob())
  .then((blob) => {
    const data = new DataTransfer();
    data.items.add(new File([blob], name));
    const zone = document.getElementById("drop");
    for (const type of ["dragenter", "dragover", "drop"]) {
      zone.dispatchEvent(new DragEvent(type, {dataTransfer: data, bubbles: true, cancelable: true}));
    }
    done();
  });
"""


def test_bad_files_are_one_readable_line_and_the_page_stays(driver, server, tmp_path):
    load(driver, server, example=False)
    driver.execute_async_script(DROP, "dropped.exr")  # a file dropped on the page, as a desktop would
    settle(driver)
    assert "dropped.exr: openexr" in driver.find_element(By.ID, "info").text and not error_line(driver)
    damaged = tmp_path / "damaged.exr"
    damaged.write_bytes(EXAMPLE.read_bytes()[:200_000])  # the example, truncated
    cases = [
        (SHARED / "ScanLines_StillLife.exr", "ScanLines_StillLife.exr is 3.6 MiB: over the service's limit of 3.0 MiB"),
        (SHARED / "ScanLines_Desk.exr", "Too large: "),  # 644x874 pixels, refused by the service from the header
        (damaged, "Unreadable image: upload"),
    ]
    for path, words in cases:
        driver.find_element(By.ID, "file").send_keys(str(path))
        settle(driver)
        line = error_line(driver)
        assert line.startswith(words) and "\n" not in line and str(tmp_path) not in line, line
        assert "562856 pixels" in line or "Desk" not in path.name, line
        # the page is still there, showing the image it had
        assert "dropped.exr" in driver.find_element(By.ID, "info").text
        assert shown_query(driver, "panel-1")["method"] == "bilinear"


def reachable_by_tab(driver) -> list[str]:
    driver.execute_script("document.getElementById('api-key').focus()")  # the page's first control
    seen = ["api-key"]
    for _ in range(120):
        ActionChains(driver).send_keys(Keys.TAB).perform()
        focused = driver.execute_script("return document.activeElement.id")
        if focused in seen:
            break
        seen.append(focused)
    return seen


def visible_controls(driver) -> dict:
    """Every visible, enabled control, with its accessible name (its label's text, or aria-label)."""
    return driver.execute_script(
        """
        const out = {};
        for (const el of document.querySelectorAll("input, select, button, textarea")) {
          if (el.disabled || el.offsetParent === null || !el.checkVisibility()) continue;  // a closed <details>
          const label = [...(el.labels || [])].map((l) => l.textContent.trim()).join(" ");
          const text = el.tagName === "BUTTON" ? el.textContent.trim() : "";
          out[el.id] = label || el.getAttribute("aria-label") || text;
        }
        return out;
        """
    )


def test_every_control_is_labelled_and_reached_by_the_keyboard(driver, server):
    load(driver, server)
    Select(driver.find_element(By.ID, "panel-count")).select_by_value("4")
    checked = set()
    for mode, kind_from, kind_to in (("alpha", "name", "cct"), ("blend", "rgb", "rgb")):
        Select(driver.find_element(By.ID, "control-mode")).select_by_value(mode)
        Select(driver.find_element(By.ID, "from-kind")).select_by_value(kind_from)
        Select(driver.find_element(By.ID, "to-kind")).select_by_value(kind_to)
        settle(driver)
        controls = visible_controls(driver)
        assert all(controls.values()), [k for k, v in controls.items() if not v]
        order = reachable_by_tab(driver)
        assert set(controls) <= set(order), set(controls) - set(order)
        assert order.index("api-key") < order.index("file") < order.index("example") < order.index("panel-count")
        checked |= set(controls)
    assert {
        "alpha-r",
        "alpha-g",
        "alpha-b",
        "blend",
        "from-name",
        "to-cct",
        "panel-3-method",
        "wipe-position",
    } <= checked
    assert len(checked) >= 40
    # a select and a slider are worked from the keyboard alone
    panel = driver.find_element(By.ID, "panel-2-method")
    assert panel.get_attribute("value") == "cat:cat16"
    panel.send_keys(Keys.ARROW_UP)
    settle(driver)
    assert panel.get_attribute("value") == shown_query(driver, "panel-2")["method"] == "cat:cat02"
    assert not error_line(driver), error_line(driver)


def test_api_key_is_asked_once_and_kept_in_the_tabs_session(driver, server):
    first = driver.current_window_handle
    driver.switch_to.new_window("tab")  # a tab of its own: a sessionStorage of its own, no key yet
    try:
        driver.get(server.url("/"))
        WebDriverWait(driver, 30).until(lambda d: error_line(d))
        assert error_line(driver).startswith("Missing or wrong API key")
        assert not driver.find_elements(By.ID, "panel-0")  # nothing asked of the service worked, but the page is there
        connect(driver, server)  # asks once: the key typed into the focused field, then Enter
        storage = driver.execute_script("return [sessionStorage.getItem('relight.apiKey'), localStorage.length]")
        assert storage == [KEY, 0] and not driver.get_cookies()
        driver.refresh()  # the same tab: the key is kept, not asked again
        WebDriverWait(driver, 30).until(lambda d: d.find_elements(By.ID, "panel-0") or error_line(d))
        settle(driver)
        assert not error_line(driver) and driver.find_elements(By.ID, "panel-0")
    finally:
        driver.close()
        driver.switch_to.window(first)


# --- the GPU's panels against relight on the CPU ------------------------------------------------------

SET = """
const [id, value] = arguments;
const el = document.getElementById(id);
el.value = value;
el.dispatchEvent(new Event(el.tagName === "SELECT" ? "change" : "input", {bubbles: true}));
"""


def set_control(driver, element_id: str, value) -> None:
    """A control set as a script would, with the event the page listens to."""
    driver.execute_script(SET, element_id, str(value))


def page_proxy(driver, server: PageServer) -> tuple[np.ndarray, dict]:
    """The proxy the page draws from, fetched again from the service: what the CPU relights."""
    from relight_server.gpu_data import decode

    image_id, key = driver.execute_script("const s = relightPage.state; return [s.image.id, s.proxy.key]")
    query = urllib.parse.urlencode(json.loads(key))
    body, _ = server.post(f"/v1/images/{image_id}/proxy?{query}", None, AUTH)
    return decode(body)[0], json.loads(key)


def gpu_read(driver, which, display: str = "linear", size=None, direct: bool = False) -> np.ndarray:
    """What panel ``which`` shows, drawn by the page into a float target at the proxy's size (or ``size``:
    through the view's resampled copy, or ``direct``ly from the proxy), read back."""
    script = "return relightPage.read(...arguments)"
    got = driver.execute_script(script, which, display, list(size) if size else None, direct)
    assert got is not None, f"panel {which} is not drawn"
    values = np.frombuffer(base64.b64decode(got["data"]), np.float32)
    return values.reshape(got["height"], got["width"], 4)[..., :3]


def cpu_relight(proxy: np.ndarray, query: dict, exposure: float) -> np.ndarray:
    """relight.relight on the proxy's pixels (scene-linear Rec.709), with the panel's query, × 2^exposure."""
    import relight
    from relight.request import parse_rgb

    options = {"input_space": "lin_rec709", "space": query["space"], "method": query["method"]}
    if "blend" in query:
        options["blend"] = float(query["blend"])
    if "alpha" in query:
        options["alpha"] = parse_rgb(query["alpha"], "alpha")
    return relight.relight(proxy.astype(np.float64), query["from"], query["to"], **options) * 2.0**exposure


def srgb8(linear: np.ndarray) -> np.ndarray:
    """Clip and the sRGB encoding, to 8 bits: the page's plain display (preview_jobs.display, view srgb)."""
    v = np.clip(linear, 0, 1)
    return np.round(255 * np.where(v <= 0.0031308, 12.92 * v, 1.055 * v ** (1 / 2.4) - 0.055)).astype(int)


#: Every method whose plan is one 3x3 (SPD methods need lights with spectra: named lights and CCTs).
MATRIX_METHODS = ("classical", "bilinear", "bilinear:learned", "cat:bradford", "cat:cat02", "cat:cat16",
                  "cat:learned", "spectral:mallett2019", "spectral-fit", "spectral-fit:de2000", "auto")  # fmt: skip


def lights(driver, old: str, new: str) -> None:
    """The old light by name, the new one as a CCT in kelvin."""
    set_control(driver, "from-kind", "name")
    set_control(driver, "from-name", old)
    set_control(driver, "to-kind", "cct")
    set_control(driver, "to-cct", new)


REC709 = "Linear Rec.709 (sRGB)"  # the built-in config's name of lin_rec709


def test_gpu_panels_are_relight_on_the_same_proxy(driver, server):
    load(driver, server)
    proxy, key = page_proxy(driver, server)
    widest = max(c.size["width"] for c in driver.find_elements(By.CSS_SELECTOR, "#views canvas"))
    # the proxy is sized to the largest view in device pixels (devicePixelRatio 1 here), not to a fixed 1024
    assert proxy.shape[1] <= key["width"] < 607 and abs(key["width"] - widest) <= 32, (key, widest)
    lights(driver, "D65", 3400)
    cases = [(m, REC709, "native", None, e) for m, e in zip(MATRIX_METHODS, [0, -1.5, 2.3] * 4, strict=False)]
    cases += [
        ("bilinear", REC709, "blend", 0.0, 0.0),
        ("bilinear", REC709, "blend", 0.35, 1.0),
        ("bilinear", "ACEScg", "blend", 0.8, -0.7),
        ("bilinear", "ACEScg", "alpha", (0.05, 0.2, 0.5), 0.0),
        ("bilinear", REC709, "alpha", (0.9, 0.0, 0.3), 1.5),
        ("classical", "ACEScg", "native", None, 0.4),
        ("cat:cat16", "ACEScg", "native", None, 0.0),
    ]
    seen = set()
    for method, space, mode, value, exposure in cases:
        set_control(driver, "panel-0-method", method)
        set_control(driver, "space", space)
        set_control(driver, "control-mode", mode)
        settle(driver)
        if mode == "blend":
            set_control(driver, "blend", value)
        if mode == "alpha":
            for channel, v in zip("rgb", value, strict=True):
                set_control(driver, f"alpha-{channel}", v)
        set_control(driver, "exposure", exposure)
        settle(driver)
        assert not error_line(driver), error_line(driver)
        query = shown_query(driver, "panel-0")
        assert query["method"] == method and query["space"] == space
        gpu = gpu_read(driver, 0)
        cpu = cpu_relight(proxy, query, exposure)
        scale = np.abs(cpu).max()
        # float32 on the GPU against float64 here, on the same half-float pixels: half-float tolerance; a
        # per-pixel method (auto may choose one) is the service's relight, sent as half floats: twice that
        served = "served" in driver.find_element(By.ID, "panel-0-figure").get_attribute("class")
        assert served == (method == "auto"), method
        rtol = 2**-10 if served else 2**-11
        assert np.allclose(gpu, cpu, rtol=rtol, atol=rtol * 1e-2 * scale), (method, space, mode, value, exposure)
        seen.add(hashlib.sha1(np.round(gpu, 3).tobytes()).hexdigest())
        if method == "bilinear" and mode != "native":  # the display too: clip, sRGB
            shown = np.round(255 * gpu_read(driver, 0, "srgb")).astype(int)
            assert np.abs(shown - srgb8(cpu)).max() <= 1
    assert len(seen) == len(cases) - 1  # every case drew something of its own, but blend 0: the classical product
    assert console(driver) == []


def test_a_view_smaller_than_the_proxy_draws_from_its_resampled_copy(driver, server):
    """A view drawn smaller than the proxy relights a copy resampled once to its size (a texel fetch per
    pass, not a filtered sample of the whole proxy): it shows what sampling the proxy in the pass shows,
    for a matrix method and for bilinear's in-shader operators."""
    load(driver, server)
    proxy, _ = page_proxy(driver, server)
    size = (proxy.shape[1] // 3, proxy.shape[0] // 3)
    set_control(driver, "control-mode", "blend")
    settle(driver)
    set_control(driver, "blend", 0.6)
    set_control(driver, "exposure", 0.7)
    settle(driver)
    for method in ("bilinear", "cat:cat16"):
        set_control(driver, "panel-0-method", method)
        settle(driver)
        made = driver.execute_script("return relightPage.copies(0)")
        copy = gpu_read(driver, 0, size=size)
        direct = gpu_read(driver, 0, size=size, direct=True)
        assert driver.execute_script("return relightPage.copies(0)") == made + 1  # the copy was drawn from
        assert "proxy@" in driver.execute_script("return relightPage.textureNames(0)")
        # the same sample, to the precision of SwiftShader's filtering: far inside a half's rounding (2^-11)
        assert np.abs(copy - direct).max() <= 2**-14 * np.abs(direct).max(), method
        # and it is the scene, not a constant: a third of the proxy's relight, on average, by region
        full = gpu_read(driver, 0)
        assert abs(copy.mean() - full.mean()) < 0.02 * full.mean() and copy.std() > 0.2 * full.std()
    assert console(driver) == []


def test_per_pixel_panels_are_the_services_and_say_so(driver, server):
    load(driver, server)
    proxy, _ = page_proxy(driver, server)
    lights(driver, "D65", 3000)
    set_control(driver, "panel-2-method", "spectral:smits1999")
    settle(driver)
    figure = driver.find_element(By.ID, "panel-2-figure")
    assert "served" in figure.get_attribute("class")
    assert "relit by the service" in driver.execute_script(
        "return getComputedStyle(arguments[0].querySelector('.panel-head'), '::after').content", figure
    )
    query = shown_query(driver, "panel-2")
    set_control(driver, "exposure", 1)
    settle(driver)
    # the service's relit proxy (half floats), shown with the page's exposure
    assert np.allclose(gpu_read(driver, 2), cpu_relight(proxy, query, 1.0), rtol=4e-3, atol=1e-3)
    assert "served" not in driver.find_element(By.ID, "panel-0-figure").get_attribute("class")
    # a new light is a new relit proxy: the view lets the old one go (each is a proxy's size on the GPU)
    names = "return relightPage.textureNames(2).filter((n) => n.startsWith('relit:') && !n.endsWith('@'))"
    relit = driver.execute_script(names)  # (name@ is its resampled copy)
    set_control(driver, "to-cct", 4500)
    settle(driver)
    now = driver.execute_script(names)
    assert len(relit) == len(now) == 1 and relit != now, (relit, now)
    # redrawn with another exposure, the shown relit proxy's copy is kept, not made again
    made = driver.execute_script("return relightPage.copies(2)")
    for exposure in (0.5, -0.5):
        set_control(driver, "exposure", exposure)
        settle(driver)
    assert driver.execute_script("return relightPage.copies(2)") == made
    assert console(driver) == []


def test_delta_map_and_view_are_drawn_on_the_gpu(driver, server):
    from relight_server import gpu_data
    from relight_server.preview_jobs import delta_e00, views

    load(driver, server)
    proxy, _ = page_proxy(driver, server)
    set_control(driver, "control-mode", "blend")
    settle(driver)
    set_control(driver, "blend", 0.6)
    settle(driver)
    a, b = shown_query(driver, "delta")["a"], shown_query(driver, "delta")["b"]
    assert (a["method"], a["blend"], b["method"]) == ("bilinear", "0.6", "classical")
    de = delta_e00(cpu_relight(proxy, a, 0), cpu_relight(proxy, b, 0), "lin_rec709", 0.0)
    canvas_size = driver.execute_script("const c = document.getElementById('delta'); return [c.width, c.height]")
    assert canvas_size == [proxy.shape[1], proxy.shape[0]]  # the map is drawn at the proxy's size
    stats = driver.find_element(By.ID, "delta-stats").text
    assert f"mean {de.mean():.2f}" in stats or f"mean {de.mean() + 0.005:.2f}" in stats, (stats, de.mean())
    shown = canvas(driver, "delta").astype(float)
    expected = np.round(255 * np.clip(np.stack([3 * de / 10, 3 * de / 10 - 1, 3 * de / 10 - 2], -1), 0, 1))
    assert np.percentile(np.abs(shown - expected), 99) <= 2
    # a view of the config: its LUT from the service, its measured error shown, and within it
    view = views()[1][0]
    set_control(driver, "view", view)
    settle(driver)
    note = driver.find_element(By.ID, "view-note").text
    assert "65³ LUT" in note and "max=" in note
    worst = float(note.split("max=")[1].split()[0])
    relit = cpu_relight(proxy, shown_query(driver, "panel-1"), 0.0)
    exact = gpu_data._view(relit.reshape(-1, 3), view).reshape(relit.shape)
    err = np.abs(gpu_read(driver, 1, "lut") - exact) * 255
    assert np.percentile(err, 99) <= worst and err.mean() < 1.0
    set_control(driver, "view", "srgb")
    settle(driver)
    assert console(driver) == []


def test_delta_shader_is_ciede2000_on_every_kind_of_pair(driver, server):
    """The ΔE00 shader (hue-free identities) against colour.delta_E("CIE 2000") on the same pixels: random
    colours, greys, one grey against a colour, hues across 0°/360°, blues (where R_T and Δθ matter)."""
    import colour

    load(driver, server)
    rng = np.random.default_rng(2004)
    to_xyz = colour.RGB_COLOURSPACES["sRGB"].matrix_RGB_to_XYZ  # the shader's (lin_rec709's), and its white
    white = colour.XYZ_to_xy(to_xyz @ np.ones(3))

    def rgb_of(lab):
        return colour.Lab_to_XYZ(lab, white) @ np.linalg.inv(to_xyz).T

    # hue pairs (each with the one before it): across 0°, blues, 170° apart (exactly opposite hues are a
    # discontinuity of CIEDE2000's mean hue, which float32 pixels cannot pin down)
    hues = np.radians([350, 20, 5, 355, 270, 280, 262, 290, 0, 170, 90, 45])
    lab_a = [np.c_[rng.uniform(5, 95, 200), rng.normal(0, 30, 200), rng.normal(0, 30, 200)]]
    lab_b = [lab_a[0] + rng.normal(0, 4, (200, 3)) * rng.choice([0.1, 1, 5], (200, 1))]
    polar = lambda L, c, h: np.c_[L, c * np.cos(h), c * np.sin(h)]  # noqa: E731
    lab_a.append(polar(np.full(12, 50.0), np.full(12, 25.0), hues))
    lab_b.append(polar(np.full(12, 55.0), np.full(12, 30.0), np.roll(hues, 1)))
    lab_a.append(np.c_[np.linspace(10, 90, 8), np.zeros(8), np.zeros(8)])  # greys against greys and colours
    lab_b.append(np.r_[np.c_[np.linspace(20, 80, 4), np.zeros(4), np.zeros(4)], polar(np.full(4, 40.0), 20, hues[:4])])
    a, b = np.concatenate(lab_a), np.concatenate(lab_b)
    ra, rb = rgb_of(a), rgb_of(b)
    # the shader sees these pixels: compare colour's ΔE00 of the Lab they are to float32 precision
    expected = colour.delta_E(
        colour.XYZ_to_Lab(ra.astype(np.float32) @ to_xyz.T, white),
        colour.XYZ_to_Lab(rb.astype(np.float32) @ to_xyz.T, white),
        method="CIE 2000",
    )
    n = len(a)
    got = np.array(driver.execute_script("return relightPage.deltaOf(...arguments)", ra.ravel().tolist(),
                                         rb.ravel().tolist(), n, 1))  # fmt: skip
    assert np.abs(got - expected).max() < 2e-3 * max(1.0, expected.max()), np.abs(got - expected).max()
    assert console(driver) == []


XHR_LOG = """
window.sent = [];
const open = XMLHttpRequest.prototype.open, send = XMLHttpRequest.prototype.send;
XMLHttpRequest.prototype.open = function (method, url) {
  this.line = method + " " + url;
  return open.apply(this, arguments);
};
XMLHttpRequest.prototype.send = function (body) {
  window.sent.push([this.line, body ? body.size ?? body.byteLength ?? String(body).length : 0]);
  return send.apply(this, arguments);
};
performance.setResourceTimingBufferSize(100000);
performance.clearResourceTimings();
"""


def drag(driver, element_id: str, steps: int = 12, dx: int = -6) -> None:
    """A real mouse drag along a slider: press on it, move in steps, release."""
    chain = ActionChains(driver).click_and_hold(driver.find_element(By.ID, element_id))
    for _ in range(steps):
        chain.move_by_offset(dx, 0).pause(0.03)
    chain.release().perform()


def test_dragging_a_slider_asks_the_service_for_nothing(driver, server):
    load(driver, server)
    set_control(driver, "control-mode", "alpha")
    set_control(driver, "wipe-panel", "1")
    settle(driver)
    driver.execute_script(XHR_LOG)
    frames = driver.execute_script("return performance.getEntriesByName('relight-frame').length")
    for slider in ("alpha-g", "exposure", "wipe-position"):
        drag(driver, slider)
    set_control(driver, "control-mode", "blend")
    drag(driver, "blend")
    settle(driver)
    sent = driver.execute_script("return [window.sent, performance.getEntriesByType('resource').length]")
    assert sent == [[], 0]  # not one request, let alone one with pixels
    measures = driver.execute_script(
        "return performance.getEntriesByName('relight-frame').map((e) => [e.duration, e.detail.gpu_wait])"
    )
    assert len(measures) - frames >= 12  # redrawn while dragging, each redraw measured
    assert all(0 <= wait <= duration for duration, wait in measures)  # the GPU's part of the frame, said in it
    # a light dragged: a plan or two (no pixels either way), asked once the slider rests
    set_control(driver, "to-kind", "cct")
    settle(driver)
    driver.execute_script("window.sent = []")
    drag(driver, "to-cct", steps=10, dx=4)
    settle(driver)
    sent = driver.execute_script("return window.sent")
    cct = driver.find_element(By.ID, "to-cct").get_attribute("value") + "K"
    assert sent and all(line.startswith("GET /v1/plan?") and size == 0 for line, size in sent), sent
    assert len(sent) == 3 and all("to=" + cct in line for line, _ in sent)  # once, when let go: 3 panels' plans
    assert not error_line(driver) and console(driver) == []


ON_SCREEN = """
const out = [];
const sections = ["h-lights", "h-control", "h-display"].map((h) => document.getElementById(h).parentElement);
const shown = (el) => el.offsetParent !== null;
const els = [...sections.flatMap((s) => [...s.querySelectorAll("input, select")]),
             ...document.querySelectorAll("#views canvas, #views select, #views input")].filter(shown);
for (const el of els) {
  const r = el.getBoundingClientRect();
  if (r.top < 0 || r.left < 0 || r.bottom > innerHeight + 0.5 || r.right > innerWidth + 0.5 || r.height < 4)
    out.push(el.id + " " + JSON.stringify([r.left, r.top, r.right, r.bottom]));
}
return [els.length, out, scrollY, document.getElementById("controls").scrollTop];
"""


def test_panels_and_their_controls_fit_1280_by_800(driver, server):
    load(driver, server)
    assert driver.execute_script("return [innerWidth, innerHeight]") == [1280, 800]
    for mode, from_kind, to_kind in (("alpha", "cct", "cct"), ("blend", "rgb", "name"), ("alpha", "rgb", "rgb")):
        set_control(driver, "control-mode", mode)
        set_control(driver, "from-kind", from_kind)
        set_control(driver, "to-kind", to_kind)
        settle(driver)
        count, outside, *scrolled = driver.execute_script(ON_SCREEN)
        assert count >= 12 and outside == [] and scrolled == [0, 0], (mode, outside)
    canvases = driver.execute_script(
        "return [...document.querySelectorAll('#views canvas')].map((c) => c.getBoundingClientRect().width)"
    )
    assert len(canvases) == 5 and min(canvases) > 250


def test_proxy_follows_the_device_pixel_ratio(driver, server):
    viewport(driver, 1280, 800, 2.0)
    try:
        load(driver, server)
        _, key = page_proxy(driver, server)
        height = max(c.size["height"] for c in driver.find_elements(By.CSS_SELECTOR, "#views canvas"))
        assert abs(key["height"] - 2 * height) <= 32, (key, height)
    finally:
        viewport(driver, 1280, 800)
    assert console(driver) == []


# --- the README's picture ---------------------------------------------------------------------------


def screenshot(path: Path) -> None:
    """The page on the example: three panels, the ΔE00 map and the wipe, the blend at 0.7."""
    with tempfile.TemporaryDirectory() as tmp:
        server = PageServer(Path(tmp), "--jobs", "2")
        driver = chromium(Path(tmp))  # 1280x800: the panels and their controls together
        try:
            driver.get(server.url("/"))
            WebDriverWait(driver, 30).until(lambda d: d.find_elements(By.ID, "panel-0"))
            settle(driver)
            driver.find_element(By.ID, "example").click()
            settle(driver)
            Select(driver.find_element(By.ID, "control-mode")).select_by_value("blend")
            press(driver, "blend", Keys.ARROW_LEFT, 30)
            settle(driver)
            driver.execute_script("document.activeElement.blur(); window.scrollTo(0, 0)")
            driver.save_screenshot(str(path))
        finally:
            driver.quit()
            server.stop()


if __name__ == "__main__":
    if sys.argv[1:2] != ["--screenshot"] or len(sys.argv) != 3:
        sys.exit("usage: python server/tests/test_page_browser.py --screenshot docs/images/page.png")
    screenshot(Path(sys.argv[2]))
