"""The web page's endpoints against a real server (``relight serve``; see conftest.py), checked against the
real tools: ``relight apply``, ``relight info`` and ``relight ocio export`` (the CLI), oiiotool (resize,
clamp, OCIO colour conversion and display views) and colour-science's ΔE00.

The browser itself is in test_page_browser.py.
"""

from __future__ import annotations

import http.client
import json
import re
import socket
import subprocess
import sys
import time
import urllib.parse
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

oiio = pytest.importorskip("OpenImageIO")

EXAMPLE = Path(__file__).resolve().parents[2] / "relight" / "data" / "examples" / "MtTamWest.exr"
RELIGHT = [sys.executable, "-c", "import sys; from relight.cli import main; sys.exit(main())"]
PROBLEM = "application/problem+json"
SKY, YELLOW = "0.4,0.9,1", "1,0.9,0.1"  # the paper's section 7.2
ACES_VIEW = "ACES 2.0 - SDR 100 nits (Rec.709)"


def query(**params) -> str:
    return urllib.parse.urlencode({("from" if k == "source" else k): v for k, v in params.items()})


def run(*args, cwd=None) -> subprocess.CompletedProcess:
    res = subprocess.run([*args], capture_output=True, text=True, timeout=120, cwd=cwd)
    assert res.returncode == 0, res.stderr
    return res


def pixels(data: bytes, tmp: Path, suffix=".png") -> np.ndarray:
    path = tmp / f"read{len(list(tmp.iterdir()))}{suffix}"
    path.write_bytes(data)
    buf = oiio.ImageBuf(str(path))
    return buf.get_pixels(oiio.UINT8 if suffix == ".png" else oiio.FLOAT)


def problem(resp, status: int, kind: str) -> dict:
    code, headers, body = resp
    assert code == status, body
    assert {k.lower(): v for k, v in headers.items()}["content-type"].startswith(PROBLEM)
    doc = json.loads(body)
    assert doc["type"].endswith("/" + kind), doc
    return doc


KEY = {"Authorization": "Bearer s3cret"}
NO_KEY = {"Authorization": ""}
#: The module server: the conftest's limits (4 MiB bodies, 4 Mpx, 4096 per side, one job), an API key, and
#: one place for a request from its first byte to its answer.
LIMITS = ("--jobs", "1", "--max-body-mb", "4", "--max-pixels", "4000000", "--max-resolution", "4096")


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    """``relight serve`` with :data:`LIMITS` and the key; its requests send the key unless told otherwise."""
    from dataclasses import fields

    from relight_server.limits import Limits

    from .conftest import Server

    class KeyedServer(Server):
        def request(self, method, path, body=None, headers=None):
            return super().request(method, path, body, {**KEY, **(headers or {})})

    # Transition: --uploads (a place per request from its first byte) where the service has it, else no
    # queue: the first service version held a job's place from the first byte.
    one = ("--uploads", "1") if "uploads" in {f.name for f in fields(Limits)} else ("--queue", "0")
    s = KeyedServer(tmp_path_factory.mktemp("page") / "tmp", *LIMITS, *one, env={"RELIGHT_SERVER_API_KEY": "s3cret"})
    yield s
    s.stop()
    assert not [p for p in s.tmp.glob("relight-server-*/*") if re.fullmatch(r"[0-9a-f]{32}", p.name)]


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict:
    """The example relit by ``relight apply`` (bilinear and classical), and the example as a two-part EXR
    with a layer, a PNG, a JPEG, a float TIFF and an HDR, all written by oiiotool."""
    tmp = tmp_path_factory.mktemp("page")
    ex = str(EXAMPLE)
    out = {"tmp": tmp}
    for method in ("bilinear", "classical"):
        out[method] = tmp / f"relit_{method}.exr"
        run(*RELIGHT, "apply", ex, "-o", str(out[method]), "--from", SKY, "--to", YELLOW, "--method", method)
    out["multi"] = tmp / "multi.exr"
    run(
        "oiiotool", ex, "--dup", "--mulc", "0.5", "--chnames", "diffuse.R,diffuse.G,diffuse.B", "--chappend",
        "--attrib", "name", "beauty", ex, "--mulc", "2", "--attrib", "name", "bright", "--siappend",
        "-o", str(out["multi"]),
    )  # fmt: skip
    for ext, depth in (("png", "uint8"), ("jpg", "uint8"), ("tif", "float"), ("hdr", "float")):
        out[ext] = tmp / f"example.{ext}"
        convert = ["--colorconvert", "lin_rec709", "srgb_tx"] if depth == "uint8" else []
        run("oiiotool", ex, *convert, "-d", depth, "-o", str(out[ext]))
    return out


# --- the page and its settings ----------------------------------------------------------------------


def test_the_page_is_served_from_this_origin_only(server):
    code, headers, body = server.get("/")
    assert code == 200 and body.startswith(b"<!doctype html>")
    headers = {k.lower(): v for k, v in headers.items()}
    assert "default-src 'self'" in headers["content-security-policy"]
    static = Path(__file__).resolve().parents[1] / "relight_server" / "static"
    names = sorted(p.name for p in static.iterdir())
    assert {"index.html", "app.js", "api.js", "command.js", "controls.js", "page.css"} <= set(names)
    for name in names:
        code, _, data = server.get("/static/" + name)
        assert code == 200 and data == (static / name).read_bytes()
        assert not re.search(rb"(src|href)=\"(https?:)?//|url\(\s*['\"]?https?:|import .* from \"https?:", data), name
    code, _, _ = server.get("/static/../app.py")
    assert code == 404


def test_page_settings_name_the_configs_views(server):
    code, _, body = server.get("/v1/page")
    settings = json.loads(body)
    assert code == 200
    assert settings["views"][0] == "srgb" and ACES_VIEW in settings["views"]
    assert settings["default_space"] == "Linear Rec.709 (sRGB)" and "ACEScct" in settings["input_spaces"]
    assert settings["max_body_bytes"] == 4 * 1024 * 1024  # the module server's --max-body-mb 4
    assert "iso_rgb_rr5227" in settings["coefficients"]
    code, _, data = server.get("/v1/example")
    assert code == 200 and data == EXAMPLE.read_bytes()


# --- info ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["multi", "png", "jpg", "tif", "hdr"])
def test_info_says_what_relight_info_says(server, files, kind):
    code, _, body = server.post("/v1/info", files[kind].read_bytes())
    assert code == 200, body
    info = json.loads(body)
    assert info["format"] == {"multi": "openexr", "jpg": "jpeg", "tif": "tiff"}.get(kind, kind)
    if kind not in ("multi", "png"):
        return  # relight info is asked about one EXR and one encoded file: each call costs a second
    text = run(*RELIGHT, "info", str(files[kind])).stdout
    parts = re.split(r"^part ", text, flags=re.MULTILINE)[1:]  # one block per part, as relight info prints
    assert len(parts) == len(info["parts"])
    for part, block in zip(info["parts"], parts, strict=True):
        assert block.startswith(str(part["index"])) and f"{part['width']}x{part['height']}" in block.splitlines()[0]
        assert ", ".join(part["channels"]) in block
        assert f"{part['colour_space']} ({part['reason']})" in text
    if kind == "multi":
        assert [p["name"] for p in info["parts"]] == ["beauty", "bright"]
        assert [p["layers"] for p in info["parts"]] == [["", "diffuse."], [""]]


def test_data_layers_are_named_as_relight_info_names_them_and_have_no_preview(server, tmp_path):
    # a renderer's beauty with a position layer and a Cryptomatte layer (its attributes as the spec has them)
    path = tmp_path / "aovs.exr"
    names = ("R", "G", "B", "P.R", "P.G", "P.B", "CryptoObject00.R", "CryptoObject00.G", "CryptoObject00.B")
    spec = oiio.ImageSpec(8, 8, len(names), "float")
    spec.channelnames = names
    spec.attribute("cryptomatte/0a1b2c3/name", "CryptoObject")
    spec.attribute("cryptomatte/0a1b2c3/hash", "MurmurHash3_32")
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), spec) and out.write_image(np.full((8, 8, len(names)), 0.5, np.float32))
    out.close()
    data = path.read_bytes()
    code, _, body = server.post("/v1/info", data)
    assert code == 200, body
    (part,) = json.loads(body)["parts"]
    assert part["layers"] == [""]
    reasons = {d["layer"]: d["reason"] for d in part["data_layers"]}
    assert set(reasons) == {"P.", "CryptoObject00."}
    text = run(*RELIGHT, "info", str(path)).stdout
    assert all(reason in text for reason in reasons.values()), text  # the words relight info prints
    doc = problem(server.post("/v1/proxy?" + query(layer="CryptoObject00."), data), 400, "bad-parameter")
    assert "Cryptomatte" in doc["detail"] and "no preview" in doc["detail"]
    assert server.post("/v1/proxy?" + query(layer=""), data)[0] == 200


# --- previews against oiiotool ------------------------------------------------------------------------


def box(pixels: np.ndarray, factor: int) -> np.ndarray:
    """The mean of each ``factor`` x ``factor`` box (the last ones partial): a decode at reduced resolution."""
    h, w, c = pixels.shape
    padded = np.full((-(-h // factor) * factor, -(-w // factor) * factor, c), np.nan)
    padded[:h, :w] = pixels
    boxes = padded.reshape(padded.shape[0] // factor, factor, padded.shape[1] // factor, factor, c)
    return np.nanmean(boxes, axis=(1, 3)).astype(np.float32)


def reduced(relit: Path, tmp: Path, long_edge: int) -> Path:
    """``relit`` as the service decodes a preview of it: box-averaged by the whole factor its long edge is
    over ``long_edge`` (relight_server.reduced), before the resize; a relight by one matrix commutes with it."""
    full = oiio.ImageBuf(str(relit)).get_pixels(oiio.FLOAT).astype(np.float64)
    small = box(full, max(1, max(full.shape[:2]) // long_edge))
    out = tmp / f"reduced{len(list(tmp.iterdir()))}.exr"
    spec = oiio.ImageSpec(small.shape[1], small.shape[0], 3, "float")
    buf = oiio.ImageBuf(spec)
    buf.set_pixels(oiio.ROI(), small)
    assert buf.write(str(out)), oiio.geterror()
    return out


def oiiotool_preview(relit: Path, tmp: Path, size: str, *display: str) -> np.ndarray:
    out = tmp / f"expected{len(list(tmp.iterdir()))}.png"
    source = reduced(relit, tmp, max(int(n) for n in size.split("x")))
    run("oiiotool", str(source), "--resize", size, *display, "-d", "uint8", "-o", str(out))
    return oiio.ImageBuf(str(out)).get_pixels(oiio.UINT8)


def assert_close(got: np.ndarray, want: np.ndarray) -> None:
    """Within one 8-bit code (``relight apply`` stores half floats; resize and relight commute), rarely."""
    assert got.shape == want.shape
    diff = np.abs(got.astype(int) - want.astype(int))
    assert diff.max() <= 1 and (diff > 0).mean() < 0.01, (diff.max(), (diff > 0).mean())


def test_preview_is_relight_apply_downscaled_and_encoded_by_oiiotool(server, files, tmp_path):
    """relight apply's output, decoded at reduced resolution (box-averaged by a whole factor), resized and
    display-encoded by oiiotool: the preview, within one 8-bit code."""
    params = query(source=SKY, to=YELLOW, preview=256, exposure=-1)
    code, headers, body = server.post("/v1/preview?" + params, EXAMPLE.read_bytes())
    assert code == 200, body
    assert {k.lower(): v for k, v in headers.items()}["x-relight-size"] == "256x154"
    want = oiiotool_preview(
        files["bilinear"], tmp_path, "256x154", "--mulc", "0.5", "--clamp:min=0:max=1",
        "--colorconvert", "lin_rec709", "srgb_tx",
    )  # fmt: skip
    assert_close(pixels(body, tmp_path), want)


def test_preview_through_a_view_of_the_config(server, files, tmp_path):
    params = query(source=SKY, to=YELLOW, preview=256, view=ACES_VIEW)
    code, _, body = server.post("/v1/preview?" + params, EXAMPLE.read_bytes())
    assert code == 200, body
    want = oiiotool_preview(
        files["bilinear"], tmp_path, "256x154", "--ociodisplay:from=lin_rec709", "sRGB - Display", ACES_VIEW
    )
    assert_close(pixels(body, tmp_path), want)


def test_the_proxy_previews_exactly_as_the_file(server, files, tmp_path):
    """The page sends /v1/proxy's EXR for every preview: the same PNG as from the whole file."""
    for kind, part, layer in (("multi", 0, "diffuse."), ("multi", 1, ""), ("png", 0, "")):
        data = files[kind].read_bytes()
        code, _, proxy = server.post("/v1/proxy?" + query(part=part, layer=layer, preview=200), data)
        assert code == 200, proxy
        assert pixels(proxy, tmp_path, ".exr").shape == (121, 200, 3)
        look = query(source="D65", to="3200K", method="cat:cat16", preview=200, exposure=0.5)
        code, _, from_file = server.post(f"/v1/preview?{look}&{query(part=part, layer=layer)}", data)
        assert code == 200, from_file
        code, _, from_proxy = server.post(f"/v1/preview?{look}", proxy)
        assert code == 200, from_proxy
        assert np.array_equal(pixels(from_file, tmp_path), pixels(from_proxy, tmp_path)), kind


def test_original_differs_from_relit_and_layers_differ(server, files, tmp_path):
    data = files["multi"].read_bytes()
    shots = {}
    for name, extra in (("original", {"method": "original"}), ("relit", {}), ("diffuse", {"layer": "diffuse."})):
        code, _, body = server.post("/v1/preview?" + query(source=SKY, to=YELLOW, preview=64, **extra), data)
        assert code == 200, body
        shots[name] = pixels(body, tmp_path).astype(int)
    assert np.abs(shots["original"] - shots["relit"]).mean() > 10
    assert np.abs(shots["relit"] - shots["diffuse"]).mean() > 10  # the layer at half the beauty's level


def test_delta_e00_matches_colour_science_on_relight_apply_outputs(server, files, tmp_path):
    colour = pytest.importorskip("colour")
    params = query(source=SKY, to=YELLOW, method="bilinear", b_method="classical", preview=256)
    code, headers, body = server.post("/v1/preview/delta?" + params, EXAMPLE.read_bytes())
    assert code == 200, body
    stats = dict(kv.split("=") for kv in {k.lower(): v for k, v in headers.items()}["x-relight-deltae"].split())
    small = []
    for method in ("bilinear", "classical"):
        out = tmp_path / f"{method}_256.exr"
        run(
            "oiiotool", str(reduced(files[method], tmp_path, 256)), "--resize", "256x154", "-d", "float", "-o", str(out)
        )
        small.append(oiio.ImageBuf(str(out)).get_pixels(oiio.FLOAT).astype(np.float64))
    rec709 = colour.RGB_COLOURSPACES["ITU-R BT.709"].matrix_RGB_to_XYZ
    d65 = colour.CCS_ILLUMINANTS["CIE 1931 2 Degree Standard Observer"]["D65"]
    lab = [colour.XYZ_to_Lab(x @ rec709.T, d65) for x in small]
    want = colour.delta_E(lab[0], lab[1], method="CIE 2000")
    assert float(stats["mean"]) == pytest.approx(want.mean(), rel=2e-3)
    assert float(stats["max"]) == pytest.approx(want.max(), rel=2e-2)
    assert pixels(body, tmp_path).shape == (154, 256, 3)
    code, headers, _ = server.post(
        "/v1/preview/delta?" + query(source=SKY, to=YELLOW, method="classical", preview=64), EXAMPLE.read_bytes()
    )
    assert code == 200  # a panel against itself
    assert {k.lower(): v for k, v in headers.items()}["x-relight-deltae"] == "mean=0 p95=0 max=0"


# --- the plan --------------------------------------------------------------------------------------


def clf_matrix(path: Path) -> np.ndarray:
    array = next(e for e in ET.parse(path).iter() if e.tag.endswith("Array"))
    return np.array(array.text.split(), dtype=np.float64).reshape(3, 3)


@pytest.mark.parametrize("extra", [["--alpha", "0.2,0,0.5"], ["--method", "cat:cat16"]])
def test_plan_matrix_is_relight_ocio_exports(server, tmp_path, extra):
    run(*RELIGHT, "ocio", "export", "--from", SKY, "--to", YELLOW, "--space", "ACEScg", *extra, "-o", str(tmp_path))
    clf = next(p for p in tmp_path.glob("*.clf") if not p.name.endswith("_lmt.clf"))
    params = dict(zip([e.lstrip("-") for e in extra[::2]], extra[1::2], strict=True))
    code, _, body = server.get("/v1/plan?" + query(source=SKY, to=YELLOW, space="ACEScg", **params))
    assert code == 200, body
    plan = json.loads(body)
    assert np.allclose(plan["matrix"], clf_matrix(clf), rtol=0, atol=1e-12)
    if plan["method"] == "bilinear":
        import relight

        assert np.allclose(plan["native_alpha"], 1 - relight.coefficients("ACEScg").diagonal)


# --- errors and limits -------------------------------------------------------------------------------


def test_bad_parameters_are_problems(server, files):
    data, head = EXAMPLE.read_bytes(), EXAMPLE.read_bytes()[:64]  # parameters are refused before the body
    base = query(source=SKY, to=YELLOW)
    problem(server.post(f"/v1/preview?{base}&view=nope", head), 400, "unknown-name")
    problem(server.post(f"/v1/preview?{base}&method=original&blend=0.5", head), 400, "bad-parameter")
    problem(server.post(f"/v1/preview?{base}&exposure=nan", head), 400, "bad-parameter")
    problem(server.post(f"/v1/preview?{base}&preview=8", head), 400, "bad-parameter")
    problem(server.post(f"/v1/preview/delta?{base}&b_method=nope", head), 400, "unknown-name")
    problem(server.post(f"/v1/preview?{base}&part=3", data), 400, "bad-parameter")
    problem(server.post("/v1/proxy?layer=spec.", data), 400, "bad-parameter")
    problem(server.get(f"/v1/plan?{base}&method=original"), 400, "bad-parameter")
    problem(server.get("/v1/plan?" + query(source="/etc/passwd", to=YELLOW)), 400, "bad-parameter")


def test_damaged_and_oversized_files_are_problems(server, shared_data, tmp_path):
    damaged = shared_data / "openexr-images" / "Damaged" / "NULL_pointer"
    for path in ("/v1/info", "/v1/proxy", "/v1/preview?" + query(source=SKY, to=YELLOW)):
        doc = problem(server.post(path, damaged.read_bytes()), 422, "unreadable-image")
        assert str(tmp_path.parent) not in doc["detail"] and "upload" in doc["detail"]
    truncated = EXAMPLE.read_bytes()[:300_000]
    problem(server.post("/v1/proxy", truncated), 422, "unreadable-image")
    problem(server.post("/v1/info", b"GIF89a" + bytes(100)), 415, "unsupported-format")
    conn = http.client.HTTPConnection("127.0.0.1", server.port, timeout=30)
    conn.putrequest("POST", "/v1/proxy")
    conn.putheader("Authorization", KEY["Authorization"])
    conn.putheader("Content-Length", str(5 * 1024 * 1024))  # over --max-body-mb 4: refused unread
    conn.endheaders()
    resp = conn.getresponse()
    assert resp.status == 413 and json.loads(resp.read())["type"].endswith("/too-large")
    conn.close()
    big = tmp_path / "big.exr"
    run("oiiotool", "--create", "2100x2000", "3", "-d", "half", "-o", str(big))  # 4.2 Mpx > --max-pixels 4000000
    doc = problem(server.post("/v1/preview?" + query(source=SKY, to=YELLOW), big.read_bytes()), 413, "too-large")
    assert "4200000 pixels" in doc["detail"]
    uploads = [p for p in server.private_files() if re.search(r"/[0-9a-f]{32}(/|$)", p)]  # the requests' folders
    assert not uploads


def held(server) -> float:
    """Requests holding a place: relight_requests_held (a place from the first byte), or in the first
    service version relight_jobs_admitted."""
    text = server.get("/metrics", KEY)[2].decode()
    values = re.findall(r"^relight_(?:requests_held|jobs_admitted) ([0-9.e+]+)$", text, re.MULTILINE)
    return max(map(float, values), default=0.0)


def test_page_requests_share_the_services_admission(server):
    """A preview still uploading holds the service's only place: /v1/relight, /v1/info and /v1/plan are 503."""
    plan = "/v1/plan?" + query(source=SKY, to=YELLOW)
    with socket.create_connection(("127.0.0.1", server.port)) as slow:
        request = f"POST /v1/preview?{query(source=SKY, to=YELLOW)} HTTP/1.1\r\nHost: 127.0.0.1\r\n"
        headers = f"Authorization: {KEY['Authorization']}\r\nContent-Length: 100000\r\n\r\n"
        slow.sendall((request + headers).encode() + b"v/1\x01")
        deadline = time.monotonic() + 20
        while held(server) < 1:  # watched on /metrics, which takes no place itself
            assert time.monotonic() < deadline, "the slow upload holds no place"
            time.sleep(0.05)
        problem(server.get(plan, KEY), 503, "overloaded")
        for resp in (
            server.post("/v1/relight?from=D65&to=A", EXAMPLE.read_bytes(), KEY),
            server.post("/v1/info", EXAMPLE.read_bytes(), KEY),
        ):
            assert "Retry-After" in resp[1] or "retry-after" in resp[1]
            problem(resp, 503, "overloaded")
    deadline = time.monotonic() + 10  # the place is given back once the server sees the client gone
    while server.get(plan, KEY)[0] != 200:
        assert time.monotonic() < deadline
        time.sleep(0.05)


def test_api_key_guards_the_endpoints_not_the_page(server):
    assert server.get("/", NO_KEY)[0] == 200 and server.get("/static/app.js", NO_KEY)[0] == 200
    for path in ("/v1/page", "/v1/example", "/v1/plan?" + query(source=SKY, to=YELLOW)):
        problem(server.get(path, NO_KEY), 401, "unauthorized")
        assert server.get(path, KEY)[0] == 200
    problem(server.post("/v1/info", EXAMPLE.read_bytes(), NO_KEY), 401, "unauthorized")
    assert server.post("/v1/info", EXAMPLE.read_bytes(), KEY)[0] == 200
