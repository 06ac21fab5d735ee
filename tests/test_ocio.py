"""OCIO export and import with real files and the real OCIO tools (ociocheck, oiiotool, ocioconvert)."""

import base64
import hashlib
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ocio = pytest.importorskip("PyOpenColorIO")
oiio = pytest.importorskip("OpenImageIO")

import relight  # noqa: E402
from relight import ocio as rocio  # noqa: E402
from relight.cli import build_parser  # noqa: E402
from relight.colorimetry.spaces import working_space  # noqa: E402
from relight.engine import plan_request  # noqa: E402
from relight.errors import NotExportable, UnknownName, UsageError  # noqa: E402
from relight.request import RelightRequest  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
TOOLS = all(shutil.which(t) for t in ("ociocheck", "oiiotool", "ocioconvert"))
needs_tools = pytest.mark.skipif(not TOOLS, reason="ociocheck, oiiotool and ocioconvert must be on PATH")

#: Every matrix method, each as an exported look: (name, spec options)
MATRIX_RELIGHTS = [
    ("classical_rec709", dict(source="0.4,0.9,1.0", target="1.0,0.9,0.1", method="classical")),
    ("bilinear_rec709", dict(source="0.4,0.9,1.0", target="1.0,0.9,0.1")),
    ("bilinear_acescg", dict(source="D65", target="A", space="ACEScg")),
    ("bilinear_alpha", dict(source="D65", target="FL11", alpha=(0.0, 0.0, 1.0))),
    ("bilinear_iso", dict(source="0.4,0.9,1.0", target="1.0,0.9,0.1", coefficients="iso_rgb_rr5227", blend=0.5)),
    ("bradford", dict(source="D65", target="A", method="cat:bradford", space="ACEScg")),
    ("cat02", dict(source="D65", target="A", method="cat:cat02")),
    ("cat16", dict(source="A", target="D65", method="cat:cat16")),
    ("mallett2019", dict(source="D65", target="A", method="spectral:mallett2019")),
    ("spectral_fit", dict(source="D65", target="FL11", method="spectral-fit", space="ACEScg")),
    ("spectral_fit_de2000", dict(source="D65", target="A", method="spectral-fit:de2000")),
    ("bilinear_learned", dict(source="0.4,0.9,1.0", target="1.0,0.9,0.1", method="bilinear:learned", space="ACEScg")),
    ("cat_learned", dict(source="D65", target="FL11", method="cat:learned")),
]


def run_cli(*argv) -> int:
    """``relight ARGV``: the CLI's table and command, its errors raised (not printed)."""
    args = build_parser().parse_args(list(argv))
    return args.run(args)


def hdr_image(n=64, seed=1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = rng.uniform(0, 1, (n, n, 3)) * np.exp(rng.uniform(np.log(1e-3), np.log(200.0), (n, n, 1)))
    img[0, :4] = [[0, 0, 0], [1, 1, 1], [-0.01, 0.2, 0.5], [65000.0, 1.0, 0.0]]
    return img.astype(np.float32)


def write_exr(path, img):
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), oiio.ImageSpec(img.shape[1], img.shape[0], 3, "float"))
    out.write_image(img)
    out.close()


def read_exr(path) -> np.ndarray:
    buf = oiio.ImageBuf(str(path))
    assert buf.spec().format == oiio.FLOAT, buf.spec().format
    return buf.get_pixels(oiio.FLOAT)[..., :3]


def assert_close(got, ref, rel):
    """Relative to each pixel's magnitude (a matrix can cancel one channel to about zero)."""
    scale = np.maximum(np.abs(ref).max(axis=-1, keepdims=True), 1e-30)
    err = (np.abs(got.astype(np.float64) - ref) / scale).max()
    assert err <= rel, f"max relative error {err:.3g} > {rel:g}"


def apply_cpu(processor, img):
    flat = np.ascontiguousarray(img, dtype=np.float32).reshape(-1, 3).copy()
    processor.getDefaultCPUProcessor().apply(ocio.PackedImageDesc(flat, flat.shape[0], 1, 3))
    return flat.reshape(img.shape)


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    out = tmp_path_factory.mktemp("export")
    looks = [rocio.Look(RelightRequest(**opts), name) for name, opts in MATRIX_RELIGHTS]
    ex = rocio.export(looks, out)
    img = hdr_image()
    write_exr(out / "in.exr", img)
    cfg = ocio.Config.CreateFromBuiltinConfig(rocio.BASE_CONFIG)
    refs = {name: rocio.plan_matrix(RelightRequest(**opts), cfg) for name, opts in MATRIX_RELIGHTS}
    return out, ex, img, refs


def test_written_config_validates_and_ociocheck_reports_no_error(exported):
    out, _ex, _, _ = exported
    cfg = ocio.Config.CreateFromFile(str(out / rocio.CONFIG_FILE))
    cfg.validate()
    assert (cfg.getMajorVersion(), cfg.getMinorVersion()) == (2, 1)
    assert [lk.getName() for lk in cfg.getLooks()][-len(MATRIX_RELIGHTS) :] == [n for n, _ in MATRIX_RELIGHTS]
    look = cfg.getLook("bilinear_acescg")
    assert look.getProcessSpace() == "ACEScg" and "method bilinear" in look.getDescription()
    if TOOLS:
        res = subprocess.run(["ociocheck", "--iconfig", str(out / rocio.CONFIG_FILE)], capture_output=True, text=True)
        assert res.returncode == 0 and "ERROR" not in res.stdout + res.stderr, res.stdout[-2000:]


def test_clf_holds_one_exact_matrix_with_metadata(exported):
    out, _ex, _, refs = exported
    text = (out / "cat16.clf").read_text()
    assert text.count("<Matrix") == 1 and 'name="cat16"' in text
    assert "<InputDescriptor>Linear Rec.709 (sRGB)</InputDescriptor>" in text and "method cat:cat16" in text
    values = re.search(r"<Array dim=\"3 3\">(.*?)</Array>", text, re.S).group(1).split()
    np.testing.assert_allclose(np.array(values, float).reshape(3, 3), refs["cat16"].matrix, rtol=1e-14, atol=1e-15)


@needs_tools
@pytest.mark.parametrize("name", [n for n, _ in MATRIX_RELIGHTS])
def test_look_and_clf_match_the_engine_in_every_ocio_tool(exported, name):
    out, _ex, img, refs = exported
    plan = refs[name]
    ref = plan.apply(img.copy()).astype(np.float64)
    cfg = ocio.Config.CreateFromFile(str(out / rocio.CONFIG_FILE))
    space = plan.space.name
    look = ocio.LookTransform(src=space, dst=space, looks=name)
    assert_close(apply_cpu(cfg.getProcessor(look), img), ref, 1e-5)
    alias = "lin_rec709" if space.startswith("Linear Rec.709") else space
    conf = ["oiiotool", "--colorconfig", str(out / rocio.CONFIG_FILE), str(out / "in.exr")]
    runs = {
        "ociolook": [*conf, f"--ociolook:from={alias}:to={alias}", name, "-o"],
        "ociofiletransform": [*conf, "--ociofiletransform", f"{name}.clf", "-o"],
        "ocioconvert": ["ocioconvert", "--lut", str(out / f"{name}.clf"), str(out / "in.exr")],
    }
    for tool, cmd in runs.items():
        dst = out / f"{name}_{tool}.exr"
        subprocess.run([*cmd, str(dst)], check=True, capture_output=True)
        assert_close(read_exr(dst), ref, 1e-5)


@needs_tools
def test_aces_lmt_matches_the_engine_on_aces2065_pixels(exported):
    out, _ex, img, _refs = exported
    spec = RelightRequest(**dict(MATRIX_RELIGHTS)["bilinear_rec709"])
    cfg = ocio.Config.CreateFromBuiltinConfig(rocio.BASE_CONFIG)
    plan = relight.plan_relight(
        (0.4, 0.9, 1.0), (1.0, 0.9, 0.1), space=spec.space, input_space="ACES2065-1", config=cfg
    )
    text = (out / "bilinear_rec709_lmt.clf").read_text()
    assert "<InputDescriptor>ACES2065-1</InputDescriptor>" in text
    dst = out / "lmt.exr"
    subprocess.run(
        ["ocioconvert", "--lut", str(out / "bilinear_rec709_lmt.clf"), str(out / "in.exr"), str(dst)],
        check=True,
        capture_output=True,
    )
    assert_close(read_exr(dst), plan.apply(img.copy()).astype(np.float64), 1e-5)


def test_ocioz_archive_loads_and_applies_the_look(exported):
    out, _ex, img, refs = exported
    cfg = ocio.Config.CreateFromFile(str(out / rocio.ARCHIVE_FILE))
    cfg.validate()
    look = ocio.LookTransform(src="ACEScg", dst="ACEScg", looks="bilinear_acescg")
    assert_close(apply_cpu(cfg.getProcessor(look), img), refs["bilinear_acescg"].apply(img.copy()), 1e-5)


def test_a_look_converts_other_spaces_through_its_process_space(exported):
    out, _ex, img, _refs = exported
    cfg = ocio.Config.CreateFromFile(str(out / rocio.CONFIG_FILE))
    look = ocio.LookTransform(src="ACES2065-1", dst="ACES2065-1", looks="bilinear_acescg")
    base = ocio.Config.CreateFromBuiltinConfig(rocio.BASE_CONFIG)
    plan = relight.plan_relight("D65", "A", space="ACEScg", input_space="ACES2065-1", config=base)
    assert_close(apply_cpu(cfg.getProcessor(look), img), plan.apply(img.copy()), 1e-5)


def test_per_shot_relight_through_a_context_variable(tmp_path):
    doc = (ROOT / "docs" / "ocio.md").read_text()
    yaml_text = re.search(r"<!-- per-shot config -->\s*```yaml\n(.*?)```", doc, re.S).group(1)
    (tmp_path / "shots").mkdir()
    (tmp_path / "config.ocio").write_text(yaml_text)
    shots = {"default": ("D65", "D65"), "sh010": ("D65", "A"), "sh020": ("0.4,0.9,1.0", "1.0,0.9,0.1")}
    for shot, (s, t) in shots.items():
        ex = rocio.build([rocio.Look(RelightRequest(s, t, space="ACEScg"), f"{shot}_relight")])
        rocio.write_clf(ex, f"{shot}_relight.clf", tmp_path / "shots")
    cfg = ocio.Config.CreateFromFile(str(tmp_path / "config.ocio"))
    cfg.validate()
    if TOOLS:
        res = subprocess.run(["ociocheck", "--iconfig", str(tmp_path / "config.ocio")], capture_output=True, text=True)
        assert res.returncode == 0 and "ERROR" not in res.stdout + res.stderr, res.stdout[-2000:]
    img = hdr_image(16)
    look = ocio.LookTransform(src="ACEScg", dst="ACEScg", looks="shot_relight")
    for shot, (s, t) in shots.items():
        ctx = cfg.getCurrentContext()
        ctx["SHOT"] = shot
        plan = rocio.plan_matrix(
            RelightRequest(s, t, space="ACEScg"), ocio.Config.CreateFromBuiltinConfig(rocio.BASE_CONFIG)
        )
        assert_close(
            apply_cpu(cfg.getProcessor(ctx, look, ocio.TRANSFORM_DIR_FORWARD), img), plan.apply(img.copy()), 1e-5
        )
    if TOOLS:
        write_exr(tmp_path / "in.exr", img)
        cmd = ["oiiotool", "--colorconfig", str(tmp_path / "config.ocio"), str(tmp_path / "in.exr")]
        cmd += ["--ociolook:from=ACEScg:to=ACEScg:key=SHOT:value=sh010", "shot_relight", "-o", str(tmp_path / "o.exr")]
        subprocess.run(cmd, check=True, capture_output=True)
        plan = rocio.plan_matrix(
            RelightRequest("D65", "A", space="ACEScg"), ocio.Config.CreateFromBuiltinConfig(rocio.BASE_CONFIG)
        )
        assert_close(read_exr(tmp_path / "o.exr"), plan.apply(img.copy()), 1e-5)


_NUMBER = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?")
_AMF_HASH = re.compile(r"(<aces:hash [^>]*>)([^<]*)(</aces:hash>)")


def assert_same_but_float_digits(made: Path, checked_in: Path, rtol=1e-12):
    """The files are the same text but for the last digits of their numbers (another CPU's libm and
    compiler round differently) and an AMF's hash, which must be the SHA-256 of its own LMT file."""
    a, b = made.read_text(), checked_in.read_text()
    if made.name.endswith(".amf.xml"):
        lmt = checked_in.with_name(checked_in.name.removesuffix(".amf.xml") + ".clf")
        digest = base64.b64encode(hashlib.sha256(lmt.read_bytes()).digest()).decode()
        assert _AMF_HASH.search(b).group(2) == digest, f"{checked_in.name}: the hash is not its LMT's"
        a, b = (_AMF_HASH.sub(r"\1\3", t) for t in (a, b))
    assert _NUMBER.split(a) == _NUMBER.split(b), f"{made.name} differs beyond its numbers"
    x = np.array([float(v) for v in _NUMBER.findall(a)])
    y = np.array([float(v) for v in _NUMBER.findall(b)])
    np.testing.assert_allclose(x, y, rtol=rtol, atol=1e-15, err_msg=made.name)


def test_checked_in_configs_are_what_the_script_makes(tmp_path):
    res = subprocess.run(
        [sys.executable, str(ROOT / "ocio_configs" / "make_configs.py"), "-o", str(tmp_path / "out")],
        capture_output=True,
        text=True,
    )
    assert res.returncode == 0, res.stderr
    checked_in = ROOT / "ocio_configs" / "relight_looks"
    made = sorted(p.name for p in (tmp_path / "out").iterdir())
    assert made == sorted(p.name for p in checked_in.iterdir())
    for name in made:
        assert_same_but_float_digits(tmp_path / "out" / name, checked_in / name)
    cfg = ocio.Config.CreateFromFile(str(checked_in / "config.ocio"))
    cfg.validate()
    if TOOLS:
        res = subprocess.run(
            ["ociocheck", "--iconfig", str(checked_in / "config.ocio")], capture_output=True, text=True
        )
        assert res.returncode == 0 and "ERROR" not in res.stdout + res.stderr, res.stdout[-2000:]
    names = [lk.getName() for lk in cfg.getLooks()]
    for n in (
        "D65_to_A_ACEScg",
        "FL11_to_D65_lin_rec709",
        "blue_sky_to_yellow_lin_rec709",
        "cyan_gel_correction_ACEScg",
    ):
        assert n in names


def test_cli_export_with_a_preset_and_repeated_options(tmp_path):
    preset = tmp_path / "p.json"
    preset.write_text('[{"from": [0.4, 0.9, 1.0], "to": [1.0, 0.9, 0.1], "name": "sky", "space": "ACEScg"}]')
    out = tmp_path / "o"
    argv = ["ocio", "export", "--from", "D65", "--to", "A", "--from", "D65", "--to", "FL11", "--preset", str(preset)]
    assert run_cli(*argv, "--preview-view", "-o", str(out)) == 0
    cfg = ocio.Config.CreateFromFile(str(out / "config.ocio"))
    cfg.validate()
    assert {"D65_to_A_bilinear_lin_rec709", "D65_to_FL11_bilinear_lin_rec709", "sky"} <= {
        lk.getName() for lk in cfg.getLooks()
    }
    display = cfg.getDefaultDisplay()
    assert any("(sky)" in v for v in cfg.getViews(display))
    with pytest.raises(UsageError, match="not empty"):
        run_cli("ocio", "export", "--from", "D65", "--to", "A", "-o", str(out))


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--from", "D65", "--to", "A", "--method", "spectral:smits1999"], "no exact OCIO transform exists"),
        (["--from", "D65", "--to", "A", "--name", "a,b"], "is not valid"),
        (["--from", "D65", "--to", "A", "--name=-a"], "is not valid"),
        (["--from", "D65", "--to", "A", "--space", "ACEScct"], "working spaces of this config: .*ACEScg"),
        (["--from", "D65", "--to", "A", "--config", "/nonexistent/config.ocio"], "OCIO config not found"),
        (["--from", "D65"], "in pairs"),
        (["--from", "D65", "--to", "A", "--from", "D65", "--to", "A"], "defined twice"),
    ],
)
def test_cli_export_refuses_bad_input_in_one_line_and_writes_nothing(tmp_path, argv, message):
    with pytest.raises(UsageError, match=message) as err:
        run_cli("ocio", "export", *argv, "-o", str(tmp_path / "o"))
    assert "\n" not in str(err.value)
    assert not (tmp_path / "o").exists() and not list(tmp_path.iterdir())


def test_invalid_config_file_is_one_line(tmp_path):
    bad = tmp_path / "bad.ocio"
    bad.write_text("ocio_profile_version: 2\nroles: [\n")
    with pytest.raises(UsageError, match="cannot read OCIO config") as err:
        run_cli("ocio", "spaces", "--config", str(bad))
    assert "\n" not in str(err.value)


def test_per_pixel_light_map_is_refused(tmp_path):
    light = tmp_path / "map.exr"
    write_exr(light, np.full((4, 4, 3), 0.5, np.float32))
    with pytest.raises(NotExportable, match="a per-pixel light map is not one light"):
        rocio.build([RelightRequest(str(light), "D65")], bake=True)  # not even baked: a LUT is one per image


def test_auto_exports_the_matrix_method_it_chose_and_names_it(tmp_path):
    # with SPDs auto would pick the per-pixel root-polynomial fit for a relight; an export asks for one
    # matrix instead, says which, and holds exactly that method's matrix
    request = RelightRequest("A", "FL11", method="auto")
    assert plan_request(request).matrix is None
    out = tmp_path / "out"
    rocio.write(rocio.build([rocio.Look(request, "auto")]), out)
    text = (out / "auto.clf").read_text()
    chosen = re.search(r"method auto \(auto chose (\S+)\)", text).group(1)
    values = re.search(r"<Array dim=\"3 3\">(.*?)</Array>", text, re.S).group(1).split()
    expected = plan_request(RelightRequest("A", "FL11", method=chosen)).matrix
    np.testing.assert_allclose(np.array(values, float).reshape(3, 3), expected, rtol=1e-14, atol=1e-15)
    with pytest.raises(NotExportable, match="works per pixel"):  # the method itself is not exportable
        rocio.build([RelightRequest("A", "FL11", method="spectral-fit:rootpoly")])


def test_look_names_are_sanitised_by_a_clear_rule():
    assert rocio.sanitise_name("+D65 to A, bilinear: ACEScg") == "D65_to_A_bilinear_ACEScg"
    assert rocio.sanitise_name("-x|y") == "x_y"
    assert rocio.check_name("D65_to_A.v2-final") == "D65_to_A.v2-final"
    for bad in ("a:b", "a b", "+a", "-a", ""):
        with pytest.raises(ValueError):
            rocio.check_name(bad)


def test_user_config_is_extended_with_relative_search_paths_kept(tmp_path):
    src = tmp_path / "user"
    (src / "luts").mkdir(parents=True)
    cfg = ocio.Config.CreateFromBuiltinConfig(rocio.BASE_CONFIG)
    cfg.setSearchPath("luts")
    cfg.serialize(str(src / "config.ocio"))
    ex = rocio.build([RelightRequest("D65", "A")], config=src / "config.ocio")
    assert list(ex.config.getSearchPaths()) == ["luts", "."]  # kept relative; '.' finds the CLFs
    rocio.write(ex, tmp_path / "out", archive=False)
    written = ocio.Config.CreateFromFile(str(tmp_path / "out" / "config.ocio"))
    written.validate()
    assert list(written.getSearchPaths()) == ["luts", "."]


def test_spaces_report_reads_any_config(capsys):
    assert run_cli("ocio", "spaces") == 0
    text = capsys.readouterr().out
    assert "role aces_interchange: ACES2065-1" in text and "ACEScg" in text
    report = rocio.spaces_report()
    ws = next(s for s in report["spaces"] if s["name"] == "ACEScg")
    np.testing.assert_array_equal(ws["rgb_to_xyz_d65"], working_space("ACEScg").rgb_to_xyz)


def test_looks_are_requests_with_a_name_and_errors_are_typed(tmp_path):
    request = RelightRequest("D65", "A", space="ACEScg")
    ex = rocio.build([request, (request, "second"), rocio.Look(RelightRequest("D65", "FL11"), "third")])
    assert [lk.name for lk in ex.looks] == ["D65_to_A_bilinear_ACEScg", "second", "third"]
    with pytest.raises(UnknownName, match="unknown illuminant"):
        rocio.build([RelightRequest("D65", "nowhere")])
    with pytest.raises(UnknownName, match="unknown method"):
        rocio.build([RelightRequest("D65", "A", method="magic")])
    with pytest.raises(NotExportable):
        rocio.build([RelightRequest("D65", "A", method="spectral:smits1999")])
    with pytest.raises(UsageError, match="is not valid"):
        rocio.build([rocio.Look(request, "a b")])
    spd = tmp_path / "light.csv"
    spd.write_text("".join(f"{nm},1\n" for nm in range(380, 781, 5)))
    with pytest.raises(UsageError, match="not accepted here"):  # a service opens no files
        rocio.build([RelightRequest(str(spd), "D65")], files=False)
    assert rocio.build([RelightRequest(str(spd), "D65")]).looks[0].matrix.shape == (3, 3)
    preset = tmp_path / "p.yaml"
    preset.write_text("- {from: [0.4, 0.9, 1.0], to: A, name: sky, alpha: [0, 0, 1]}\n")
    (look,) = rocio.load_preset(preset)
    assert look == rocio.Look(RelightRequest("0.4,0.9,1", "A", alpha=(0.0, 0.0, 1.0)), "sky")
    preset.write_text("- {from: D65, to: A, colour: red}\n")
    with pytest.raises(UsageError, match="unknown keys colour"):
        rocio.load_preset(preset)


def test_export_writes_nothing_partial_and_refuses_a_non_empty_folder(tmp_path):
    out = tmp_path / "o"
    ex = rocio.export([RelightRequest("D65", "A")], out, archive=False)
    assert ex.folder == out and sorted(p.name for p in ex.written) == sorted(p.name for p in out.iterdir())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o"]  # no temporary folder left beside it
    with pytest.raises(UsageError, match="not empty"):
        rocio.export([RelightRequest("D65", "A")], out)
    with pytest.raises(UnknownName, match="unknown illuminant"):
        rocio.export([RelightRequest("D65", "nowhere")], tmp_path / "p")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o"]
