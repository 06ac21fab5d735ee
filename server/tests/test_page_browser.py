"""The web page in a real browser: headless Chromium from the Debian package, driven by Selenium, on a real
``relight serve``. Skipped only when ``/usr/bin/chromium`` or ``/usr/bin/chromedriver`` is missing
(``apt-get install chromium chromium-driver``; .ci/run installs them). Selenium Manager is never used: the
driver's path is given and ``SE_OFFLINE`` is set, so nothing is downloaded.

``python server/tests/test_page_browser.py --screenshot docs/images/page.png`` makes the README's picture.
"""

from __future__ import annotations

import base64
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


def chromium(downloads: Path, size=(1400, 1000)) -> webdriver.Chrome:
    os.environ["SE_OFFLINE"] = "true"  # Selenium Manager must never fetch a browser or a driver
    options = webdriver.ChromeOptions()
    options.binary_location = str(CHROMIUM)
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                f"--window-size={size[0]},{size[1]}", "--force-color-profile=srgb", "--hide-scrollbars"):  # fmt: skip
        options.add_argument(arg)
    options.add_experimental_option(
        "prefs", {"download.default_directory": str(downloads), "download.prompt_for_download": False}
    )
    driver = webdriver.Chrome(service=Service(str(CHROMEDRIVER)), options=options)
    driver.execute_cdp_cmd("Browser.setDownloadBehavior", {"behavior": "allow", "downloadPath": str(downloads)})
    return driver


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
    settle(driver)
    assert not error_line(driver), error_line(driver)


def load(driver, server: PageServer, example: bool = True) -> None:
    connect(driver, server)
    Select(driver.find_element(By.ID, "preview-size")).select_by_value("256")
    settle(driver)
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


def test_panels_are_the_services_previews_and_follow_the_controls(driver, server, downloads, tmp_path):
    load(driver, server)
    info = driver.find_element(By.ID, "info").text
    assert "MtTamWest.exr: openexr" in info and "lin_rec709" in info and "607×366" in info
    before = {}
    for i, method in enumerate(("classical", "bilinear", "cat:cat16")):
        query = shown_query(driver, f"panel-{i}")
        assert query["method"] == method and query["from"] == "0.4,0.9,1" and query["to"] == "1,0.9,0.1"
        before[i] = canvas(driver, f"panel-{i}")
        assert before[i].shape == (154, 256, 3)
        assert np.array_equal(before[i], service_png(server, "/v1/preview", query)[0]), method

    # the new light as a CCT, moved with the arrow keys; the paper's blend, moved the same way
    Select(driver.find_element(By.ID, "to-kind")).select_by_value("cct")
    press(driver, "to-cct", Keys.ARROW_LEFT, 10)  # 3200 K - 10 x 50 K
    Select(driver.find_element(By.ID, "control-mode")).select_by_value("blend")
    press(driver, "blend", Keys.ARROW_LEFT, 30)  # 1 - 30 x 0.01
    settle(driver)
    assert not error_line(driver), error_line(driver)
    for i in range(3):
        query = shown_query(driver, f"panel-{i}")
        assert query["to"] == "2700K"
        now = canvas(driver, f"panel-{i}")
        assert np.abs(now.astype(int) - before[i]).mean() > 1, f"panel {i} did not change"
        assert np.array_equal(now, service_png(server, "/v1/preview", query)[0]), query
    assert shown_query(driver, "panel-1")["blend"] == "0.7" and "blend" not in shown_query(driver, "panel-0")

    # the wipe: the original's left half, the bilinear panel's right half
    bilinear = shown_query(driver, "panel-1")
    unlit = {k: v for k, v in bilinear.items() if k not in ("blend", "alpha", "coefficients")} | {"method": "original"}
    original = service_png(server, "/v1/preview", unlit)[0]
    wipe = canvas(driver, "wipe")
    x = 128  # 50 % of 256: the white split line
    assert np.array_equal(wipe[:, :x], original[:, :x])
    assert np.array_equal(wipe[:, x + 1 :], canvas(driver, "panel-1")[:, x + 1 :])
    press(driver, "wipe-position", Keys.END)
    assert np.array_equal(canvas(driver, "wipe")[:, :-1], original[:, :-1])

    # the ΔE00 map: the service's, for the two panels chosen (bilinear against classical by default)
    query = shown_query(driver, "delta")
    assert (query["method"], query["b_method"], query["blend"]) == ("bilinear", "classical", "0.7")
    expected, headers = service_png(server, "/v1/preview/delta", query)
    assert np.array_equal(canvas(driver, "delta"), expected)
    mean = float(headers["x-relight-deltae"].split()[0].split("=")[1])
    assert f"mean {mean:.2f}" in driver.find_element(By.ID, "delta-stats").text

    # the matrix shown is the plan's
    plan_query = {k: v for k, v in shown_query(driver, "panel-1").items() if k not in ("preview", "exposure", "view")}
    plan = json.loads(server.post("/v1/plan?" + urllib.parse.urlencode(plan_query), None, AUTH)[0])
    assert f"{plan['matrix'][0][0]:.6f}" in driver.find_element(By.ID, "matrix").text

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
          if (el.disabled || el.offsetParent === null) continue;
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


# --- the README's picture ---------------------------------------------------------------------------


def screenshot(path: Path) -> None:
    """The page on the example: three panels, the ΔE00 map and the wipe, the blend at 0.7."""
    with tempfile.TemporaryDirectory() as tmp:
        server = PageServer(Path(tmp), "--jobs", "2")
        driver = chromium(Path(tmp), size=(1500, 1180))
        try:
            driver.get(server.url("/"))
            WebDriverWait(driver, 30).until(lambda d: d.find_elements(By.ID, "panel-0"))
            settle(driver)
            Select(driver.find_element(By.ID, "preview-size")).select_by_value("512")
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
