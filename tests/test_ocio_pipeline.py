"""OCIO in a pipeline: ``$OCIO`` and ``ocio://`` URIs wherever a config is taken, ``--preview-view``, per-shot
looks keyed by ``$SHOT``, the CLF flavours (SMPTE ST 2136-1 and Academy v3, read by colour-clf-io), the
ACES metadata of LMTs and their AMF snippets, and the warning for outputs that need a newer OCIO."""

from __future__ import annotations

import base64
import copy
import hashlib
import re
import shutil
import subprocess
import xml.etree.ElementTree as ET

import numpy as np
import pytest

ocio = pytest.importorskip("PyOpenColorIO")
oiio = pytest.importorskip("OpenImageIO")

import relight  # noqa: E402
from relight import ocio as rocio  # noqa: E402
from relight.cli import main  # noqa: E402
from relight.colorimetry.spaces import load_config  # noqa: E402
from relight.errors import UnknownName, UsageError  # noqa: E402
from relight.ocio.export import names_of  # noqa: E402
from relight.request import RelightRequest  # noqa: E402

STUDIO = ocio.Config.CreateFromBuiltinConfig(rocio.BASE_CONFIG)
#: The AMF v1.0 schema's pattern of a look transform's ID (ampas/aces-amf, acesMetadataFile.xsd).
AMF_LMT_ID = re.compile(
    r"urn:ampas:aces:transformId:v1.5:(LMT\.\S+\.\S+\.a\d+\.v\d+|LMT\.Academy\.\S+\.a\d+\.\d+\.\d+)"
)


def hdr(n=16, seed=3):
    rng = np.random.default_rng(seed)
    return (rng.uniform(0, 1, (n, n, 3)) * np.exp(rng.uniform(np.log(1 / 256), np.log(64), (n, n, 1)))).astype(
        np.float32
    )


def apply_cpu(processor, img):
    flat = np.ascontiguousarray(img, dtype=np.float32).reshape(-1, 3).copy()
    processor.getDefaultCPUProcessor().apply(ocio.PackedImageDesc(flat, flat.shape[0], 1, 3))
    return flat.reshape(img.shape)


def assert_close(got, ref, rel):
    ref = np.asarray(ref, np.float64)
    scale = np.maximum(np.abs(ref).max(axis=-1, keepdims=True), 1e-30)
    err = (np.abs(np.asarray(got, np.float64) - ref) / scale).max()
    assert err <= rel, f"max relative error {err:.3g} > {rel:g}"


def small_config(path):
    """A config of one's own: the studio config's ACES spaces only, written by PyOpenColorIO."""
    cfg = ocio.Config.CreateRaw()
    cfg.setVersion(2, 1)
    for name in ("ACES2065-1", "ACEScg"):
        cfg.addColorSpace(STUDIO.getColorSpace(name))
    cfg.setRole("aces_interchange", "ACES2065-1")
    cfg.setRole("scene_linear", "ACEScg")
    cfg.setName("small studio")
    path.parent.mkdir(parents=True, exist_ok=True)
    cfg.serialize(str(path))
    return path


# --- $OCIO and ocio:// ---------------------------------------------------------------------------------


def test_ocio_environment_variable_is_the_default_config(tmp_path, monkeypatch, capsys):
    path = small_config(tmp_path / "show" / "config.ocio")
    monkeypatch.setenv("OCIO", str(path))
    assert relight.list_spaces() == ["ACES2065-1", "ACEScg"]
    assert load_config().getName() == "small studio"
    assert main(["ocio", "spaces"]) == 0 and "config: small studio" in capsys.readouterr().out
    assert main(["ocio", "export", "--from", "D65", "--to", "A", "--space", "ACEScg", "-o", str(tmp_path / "o")]) == 0
    assert ocio.Config.CreateFromFile(str(tmp_path / "o" / "config.ocio")).getName() == "small studio"
    with pytest.raises(UnknownName, match=r"Linear Rec\.709"):  # not the studio config's spaces any more
        relight.plan_relight("D65", "A", space="Linear Rec.709 (sRGB)")
    monkeypatch.setenv("OCIO", str(tmp_path / "missing.ocio"))
    with pytest.raises(UnknownName, match=r"OCIO config not found: .*missing.ocio \(from \$OCIO\)"):
        load_config()
    monkeypatch.setenv("OCIO", "ocio://cg-config-latest")
    assert load_config().getName().startswith("cg-config")


def test_ocio_uris_are_taken_wherever_a_config_is(tmp_path, capsys):
    uri = "ocio://studio-config-latest"
    assert main(["ocio", "spaces", "--config", uri]) == 0 and "studio-config" in capsys.readouterr().out
    request = RelightRequest("D65", "A", space="ACEScg", config=uri).checked()
    img = hdr()
    got = relight.relight(img, "D65", "A", space="ACEScg", config=uri)
    studio = relight.plan_relight(
        "D65", "A", space="ACEScg", config=ocio.Config.CreateFromBuiltinConfig("studio-config-latest")
    )
    np.testing.assert_allclose(got, studio.apply(img), rtol=1e-6)
    ex = rocio.export([request], tmp_path / "o")  # the request's own config is the one extended
    assert ocio.Config.CreateFromFile(str(tmp_path / "o" / "config.ocio")).getName().startswith("studio-config-v")
    assert any("needs OCIO >= 2." in w for w in ex.warnings)  # the latest studio config is newer than 2.2
    with pytest.raises(UnknownName, match="unknown built-in OCIO config ocio://nope"):
        load_config("ocio://nope")
    assert main(["ocio", "export", "--from", "D65", "--to", "A", "--config", "ocio://cg-config-v2.1.0_aces-v1.3_ocio-v2.3",
                 "--space", "ACEScg", "-o", str(tmp_path / "p")]) == 0  # fmt: skip
    assert "relight: warning: config.ocio is OCIO profile 2.3: it needs OCIO >= 2.3" in capsys.readouterr().err
    assert not rocio.export([request], tmp_path / "q", config=f"ocio://{rocio.BASE_CONFIG}").warnings


def test_the_service_takes_ocio_uris_and_never_a_file(tmp_path):
    query = pytest.importorskip("relight_server.query")
    from relight_server.problems import Problem

    def request(config):
        return query.defaults(source="D65", target="A", space="ACEScg", config=config).request()

    assert request("ocio://cg-config-latest").config == "ocio://cg-config-latest"
    with pytest.raises(Problem):
        request(str(small_config(tmp_path / "c.ocio")))
    with pytest.raises(UnknownName):
        request("ocio://nope")


# --- --preview-view ------------------------------------------------------------------------------------


def test_preview_views_keep_the_displays_views_and_default(tmp_path):
    looks = [
        rocio.Look(RelightRequest("D65", "A", space="ACEScg"), "warm"),
        rocio.Look(RelightRequest("D65", "FL11"), "green"),
    ]
    rocio.export(looks, tmp_path / "o", preview_view=True)
    cfg = ocio.Config.CreateFromFile(str(tmp_path / "o" / "config.ocio"))
    display, view = STUDIO.getDefaultDisplay(), STUDIO.getDefaultView(STUDIO.getDefaultDisplay())
    active, before = names_of(cfg.getActiveViews()), names_of(STUDIO.getActiveViews())
    assert active == [*before, f"{view} (warm)", f"{view} (green)"]  # names, not an iterator's repr
    assert not any("Iterator" in v for v in active)
    assert cfg.getDefaultDisplay() == display and cfg.getDefaultView(display) == view
    for d in STUDIO.getDisplays():  # every display keeps its views; the default display gains two
        extra = [f"{view} (warm)", f"{view} (green)"] if d == display else []
        assert list(cfg.getViews(d)) == [*STUDIO.getViews(d), *extra]
    assert cfg.getDisplayViewLooks(display, f"{view} (warm)") == "warm"
    img = hdr()
    preview = ocio.DisplayViewTransform(src="ACEScg", display=display, view=f"{view} (warm)")
    plain = ocio.DisplayViewTransform(src="ACEScg", display=display, view=view)
    relit = relight.plan_relight("D65", "A", space="ACEScg", config=STUDIO).apply(img)
    assert_close(apply_cpu(cfg.getProcessor(preview), img), apply_cpu(cfg.getProcessor(plain), relit), 1e-5)


# --- per shot ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("table", ["csv", "yaml"])
def test_per_shot_looks_are_chosen_by_the_shot_variable(table, tmp_path, capsys):
    path = tmp_path / f"shots.{table}"
    if table == "csv":
        path.write_text(
            'shot,from,to,method\nsh010,D65,A,\nsh020,D65,FL11,cat:cat16\nsh030,"0.4,0.9,1.0","1.0,0.9,0.1",\n'
        )
    else:
        path.write_text(
            'sh010: {from: D65, to: A}\nsh020: {from: D65, to: FL11, method: "cat:cat16"}\n'
            "sh030: {from: [0.4, 0.9, 1.0], to: [1.0, 0.9, 0.1]}\n"
        )
    assert main(["ocio", "shots", str(path), "--space", "ACEScg", "-o", str(tmp_path / "o")]) == 0
    assert "shots/${SHOT}_relight.clf (3 shots)" in capsys.readouterr().out
    out = tmp_path / "o"
    assert sorted(p.name for p in (out / "shots").glob("*_relight.clf")) == [
        "default_relight.clf", "sh010_relight.clf", "sh020_relight.clf", "sh030_relight.clf"]  # fmt: skip
    cfg = ocio.Config.CreateFromFile(str(out / "config.ocio"))
    cfg.validate()
    assert cfg.getEnvironmentVarDefault("SHOT") == "default" and "shots" in list(cfg.getSearchPaths())
    img = hdr()
    look = ocio.LookTransform(src="ACEScg", dst="ACEScg", looks="shot_relight")
    shots = {
        "sh010": ("D65", "A", "bilinear"),
        "sh020": ("D65", "FL11", "cat:cat16"),
        "sh030": ("0.4,0.9,1.0", "1.0,0.9,0.1", "bilinear"),
    }
    for shot, (s, t, method) in shots.items():
        ctx = copy.deepcopy(cfg.getCurrentContext())
        ctx["SHOT"] = shot
        plan = relight.plan_relight(s, t, space="ACEScg", method=method, config=STUDIO)
        assert_close(apply_cpu(cfg.getProcessor(ctx, look, ocio.TRANSFORM_DIR_FORWARD), img), plan.apply(img), 1e-5)
    np.testing.assert_allclose(apply_cpu(cfg.getProcessor(look), img), img, rtol=1e-6)  # the default: identity
    if shutil.which("oiiotool"):
        buf = oiio.ImageBuf(oiio.ImageSpec(img.shape[1], img.shape[0], 3, "float"))
        buf.set_pixels(oiio.ROI(), img)
        buf.write(str(tmp_path / "in.exr"))
        cmd = ["oiiotool", "--colorconfig", str(out / "config.ocio"), str(tmp_path / "in.exr")]
        cmd += ["--ociolook:from=ACEScg:to=ACEScg:key=SHOT:value=sh020", "shot_relight", "-o", str(tmp_path / "o.exr")]
        subprocess.run(cmd, check=True, capture_output=True)
        plan = relight.plan_relight("D65", "FL11", space="ACEScg", method="cat:cat16", config=STUDIO)
        assert_close(oiio.ImageBuf(str(tmp_path / "o.exr")).get_pixels(oiio.FLOAT)[..., :3], plan.apply(img), 1e-5)


def test_bad_shot_tables_are_one_line(tmp_path):
    cases = {
        "a.csv": ("sh010,D65,A\n", "header must be shot,from,to"),
        "b.csv": ("shot,from,to\nsh 010,D65,A\n", "shot name 'sh 010' is not valid"),
        "c.csv": ("shot,from,to\nsh010,D65,A\nsh010,D65,FL11\n", "listed twice"),
        "d.yaml": ("sh010: {from: D65}\n", "'from' and 'to' are required"),
        "e.yaml": ("sh010: {from: D65, to: A, colour: red}\n", "unknown keys colour"),
    }
    for name, (text, message) in cases.items():
        (tmp_path / name).write_text(text)
        with pytest.raises(UsageError, match=re.escape(message)) as err:
            rocio.load_shots(tmp_path / name)
        assert "\n" not in str(err.value)
    shots = [
        ("x", rocio.Look(RelightRequest("D65", "A", space="ACEScg"))),
        ("y", rocio.Look(RelightRequest("D65", "A"))),
    ]
    with pytest.raises(UsageError, match="share the look's working space"):
        rocio.build_shots(shots)


# --- CLF flavours, ACES metadata, AMF ------------------------------------------------------------------


def test_clf_flavours_aces_metadata_and_the_amf_snippet(tmp_path):
    colour_clf_io = pytest.importorskip("colour_clf_io")
    request = RelightRequest("D65", "A", space="ACEScg")
    for flavour in ("smpte", "academy"):
        ex = rocio.export([rocio.Look(request, "warm")], tmp_path / flavour, mode="clf", flavour=flavour)
        assert sorted(p.name for p in ex.written) == ["warm.clf", "warm_lmt.amf.xml", "warm_lmt.clf"]
    smpte, academy = (ET.parse(tmp_path / f / "warm_lmt.clf").getroot() for f in ("smpte", "academy"))
    assert smpte.tag == "{http://www.smpte-ra.org/ns/2136-1/2024}ProcessList" and smpte.get("compCLFversion") == "3"
    assert academy.tag == "ProcessList" and academy.get("compCLFversion") == "3.0"
    transform_id = academy.find("Info/ACEStransformID").text
    assert transform_id == rocio.aces_transform_id("warm") and AMF_LMT_ID.fullmatch(transform_id)
    assert academy.find("Info/ACESuserName").text == "relight: warm"
    plan = relight.plan_relight("D65", "A", space="ACEScg", input_space="ACES2065-1", config=STUDIO)
    for name in ("warm.clf", "warm_lmt.clf"):
        # the Academy form reads in colour-clf-io, which refuses the SMPTE namespace
        nodes = colour_clf_io.read_clf_from_file(str(tmp_path / "academy" / name)).process_nodes
        m = np.array(nodes[0].array.values).reshape(3, 3)
        want = (
            plan.matrix
            if name == "warm_lmt.clf"
            else relight.plan_relight("D65", "A", space="ACEScg", config=STUDIO).matrix
        )
        np.testing.assert_allclose(m, want, rtol=1e-13, atol=1e-15)
        with pytest.raises(Exception, match="SMPTE"):
            colour_clf_io.read_clf_from_file(str(tmp_path / "smpte" / name))
        for flavour in ("smpte", "academy"):  # and both in OCIO
            t = ocio.FileTransform(src=str(tmp_path / flavour / name))
            img = hdr()
            assert_close(apply_cpu(STUDIO.getProcessor(t), img), img.astype(np.float64) @ want.T, 1e-6)
    amf = ET.parse(tmp_path / "academy" / "warm_lmt.amf.xml").getroot()
    ns = {"aces": "urn:ampas:aces:amf:v1.0"}
    assert amf.tag == "{urn:ampas:aces:amf:v1.0}lookTransform" and amf.get("applied") == "false"
    assert amf.find("aces:file", ns).text == "warm_lmt.clf"
    digest = base64.b64encode(hashlib.sha256((tmp_path / "academy" / "warm_lmt.clf").read_bytes()).digest()).decode()
    assert amf.find("aces:hash", ns).text == digest
    assert [e.tag.split("}")[1] for e in amf] == ["description", "hash", "file"]  # the schema's order
