"""OCIO configs of the kinds studios and Blender users run, written here (not by relight), through import,
relight and export: a v1 config; a profile-2 config without ``encoding:`` whose ``Linear ACES`` is a
FileTransform on a ``.spimtx`` beside it (``search_path: luts:.``); a config with only
``cie_xyz_d65_interchange``; a display-only config; a config with no route to XYZ (spi-vfx style). Each
is checked against an independent PyOpenColorIO computation, exported, moved, merged with
``ociomergeconfigs`` and applied by oiiotool; plus ``$OCIO``, ``ocio://`` URIs, re-export, per-shot looks,
``--preview-view`` and the CLF flavours.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

ocio = pytest.importorskip("PyOpenColorIO")
colour = pytest.importorskip("colour")
oiio = pytest.importorskip("OpenImageIO")

import relight  # noqa: E402
from relight import ocio as rocio  # noqa: E402
from relight.cli import build_parser, main  # noqa: E402
from relight.colorimetry.spaces import WorkingSpace, working_space  # noqa: E402
from relight.errors import NotExportable, UnknownName, UsageError  # noqa: E402
from relight.maths.coefficients import compute_coefficients  # noqa: E402
from relight.request import RelightRequest  # noqa: E402

# --- the configs, written by the test -----------------------------------------------------------------


BT709 = colour.RGB_COLOURSPACES["ITU-R BT.709"]
BT2020 = colour.RGB_COLOURSPACES["ITU-R BT.2020"]
P3D65 = colour.RGB_COLOURSPACES["P3-D65"]
AP0 = colour.RGB_COLOURSPACES["ACES2065-1"]
LICENCE = (
    "# SPDX-License-Identifier: CC-BY-4.0\n"
    "# A Blender-style config written by relight's tests; this note must survive an export.\n"
)


def to_rgb(src, dst) -> np.ndarray:
    """src RGB -> dst RGB, the whites adapted with Bradford (as the ACES and Blender configs do)."""
    return colour.matrix_RGB_to_RGB(src, dst, chromatic_adaptation_transform="Bradford")


def matrix44(m: np.ndarray) -> str:
    m44 = np.eye(4)
    m44[:3, :3] = m
    return "[" + ", ".join(repr(float(v)) for v in m44.ravel()) + "]"


def write_spimtx(path: Path, m: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(" ".join(repr(float(v)) for v in row) + " 0\n" for row in m))


def write_spi1d(path: Path, f, lo: float = -0.125, hi: float = 1.125, n: int = 1024) -> None:
    x = np.linspace(lo, hi, n)
    body = "\n".join(f"{float(v):.9g}" for v in f(x))
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(f"Version 1\nFrom {lo} {hi}\nLength {n}\nComponents 1\n{{\n{body}\n}}\n")


def srgb_decode(x):
    x = np.asarray(x, float)
    return np.where(x <= 0.04045, x / 12.92, np.abs((x + 0.055) / 1.055) ** 2.4)


def log_decode(x):
    """A Filmic-like log curve: encoded 0..1 -> linear 2^-12.5 .. 2^12.5 (times 0.18)."""
    return 0.18 * 2.0 ** (np.asarray(x, float) * 25.0 - 12.5)


def write_v1(folder: Path) -> Path:
    write_spimtx(folder / "luts" / "rec709_to_p3.spimtx", to_rgb(BT709, P3D65))
    write_spi1d(folder / "luts" / "srgb_to_linear.spi1d", srgb_decode)
    write_spi1d(folder / "luts" / "lg10_to_linear.spi1d", log_decode, 0.0, 1.0)
    text = f"""ocio_profile_version: 1

search_path: luts
strictparsing: true
luma: [0.2126, 0.7152, 0.0722]

roles:
  default: linear
  reference: linear
  scene_linear: linear
  aces_interchange: aces
  compositing_log: lg10
  color_picking: srgb
  data: raw

displays:
  sRGB:
    - !<View> {{name: Film, colorspace: srgb}}
    - !<View> {{name: Raw, colorspace: raw}}

active_displays: []
active_views: []

colorspaces:
  - !<ColorSpace>
    name: linear
    family: ""
    bitdepth: 32f
    description: Scene-linear, Rec.709 primaries (the reference)
    isdata: false
    allocation: lg2
    allocationvars: [-15, 6]

  - !<ColorSpace>
    name: aces
    bitdepth: 32f
    description: ACES2065-1
    isdata: false
    allocation: lg2
    from_reference: !<MatrixTransform> {{matrix: {matrix44(to_rgb(BT709, AP0))}}}

  - !<ColorSpace>
    name: p3
    bitdepth: 32f
    description: Scene-linear P3-D65, through a .spimtx
    isdata: false
    allocation: lg2
    from_reference: !<FileTransform> {{src: rec709_to_p3.spimtx, interpolation: linear}}

  - !<ColorSpace>
    name: srgb
    bitdepth: 8ui
    isdata: false
    allocation: uniform
    to_reference: !<FileTransform> {{src: srgb_to_linear.spi1d, interpolation: linear}}

  - !<ColorSpace>
    name: lg10
    bitdepth: 10ui
    isdata: false
    allocation: uniform
    to_reference: !<FileTransform> {{src: lg10_to_linear.spi1d, interpolation: linear}}

  - !<ColorSpace>
    name: raw
    bitdepth: 32f
    isdata: true
    allocation: uniform
"""
    (folder / "config.ocio").write_text(text)
    return folder / "config.ocio"


def write_blender(folder: Path) -> Path:
    write_spimtx(folder / "rec709_to_aces.spimtx", to_rgb(BT709, AP0))
    write_spi1d(folder / "luts" / "srgb_to_linear.spi1d", srgb_decode)
    write_spi1d(folder / "luts" / "filmic_to_linear.spi1d", log_decode, 0.0, 1.0)
    write_spi1d(folder / "luts" / "medium_contrast.spi1d", lambda x: np.clip(0.5 + 1.2 * (x - 0.5), 0, 1), 0.0, 1.0)
    text = (
        LICENCE
        + f"""
ocio_profile_version: 2

search_path: "luts:."
strictparsing: true
luma: [0.2126, 0.7152, 0.0722]
description: Blender-style, no encoding tags

roles:
  reference: Linear
  scene_linear: Linear
  default: Linear
  aces_interchange: Linear ACES
  color_picking: sRGB
  compositing_log: Filmic Log
  data: Non-Color

file_rules:
  - !<Rule> {{name: Default, colorspace: Linear}}

displays:
  sRGB:
    - !<View> {{name: Standard, colorspace: sRGB}}
    - !<View> {{name: Filmic, colorspace: Filmic Log, looks: Medium Contrast}}
    - !<View> {{name: Raw, colorspace: Non-Color}}

active_displays: [sRGB]
active_views: [Standard, Filmic, Raw]
inactive_colorspaces: [Linear P3]

looks:
  - !<Look>
    name: Medium Contrast
    process_space: Filmic Log
    transform: !<FileTransform> {{src: medium_contrast.spi1d, interpolation: linear}}

colorspaces:
  - !<ColorSpace>
    name: Linear
    family: linear
    description: Rec.709 primaries, scene-linear (the reference)
    isdata: false

  - !<ColorSpace>
    name: Linear ACES
    family: linear
    description: ACES2065-1, through a .spimtx beside the config
    isdata: false
    from_scene_reference: !<FileTransform> {{src: rec709_to_aces.spimtx, interpolation: linear}}

  - !<ColorSpace>
    name: Linear P3
    family: linear
    isdata: false
    from_scene_reference: !<MatrixTransform> {{matrix: {matrix44(to_rgb(BT709, P3D65))}}}

  - !<ColorSpace>
    name: sRGB
    family: display
    isdata: false
    to_scene_reference: !<FileTransform> {{src: srgb_to_linear.spi1d, interpolation: linear}}

  - !<ColorSpace>
    name: Filmic Log
    family: log
    isdata: false
    to_scene_reference: !<FileTransform> {{src: filmic_to_linear.spi1d, interpolation: linear}}

  - !<ColorSpace>
    name: Non-Color
    family: raw
    isdata: true
"""
    )
    (folder / "config.ocio").write_text(text)
    return folder / "config.ocio"


def write_xyz_only(folder: Path) -> Path:
    to_xyz_709, to_xyz_2020 = BT709.matrix_RGB_to_XYZ, BT2020.matrix_RGB_to_XYZ
    text = f"""ocio_profile_version: 2.1

roles:
  default: Linear Rec.709
  scene_linear: Linear Rec.709
  cie_xyz_d65_interchange: Linear CIE-XYZ D65
  data: Generic Data

file_rules:
  - !<Rule> {{name: Default, colorspace: default}}

displays:
  sRGB:
    - !<View> {{name: Raw, colorspace: Generic Data}}

colorspaces:
  - !<ColorSpace>
    name: Linear CIE-XYZ D65
    description: the reference

  - !<ColorSpace>
    name: Linear Rec.709
    to_scene_reference: !<MatrixTransform> {{matrix: {matrix44(to_xyz_709)}}}

  - !<ColorSpace>
    name: Linear Rec.2020
    to_scene_reference: !<MatrixTransform> {{matrix: {matrix44(to_xyz_2020)}}}

  - !<ColorSpace>
    name: AgX Log
    to_scene_reference: !<GroupTransform>
      children:
        - !<AllocationTransform> {{allocation: lg2, vars: [-12.47393, 4.026069]}}
        - !<MatrixTransform> {{matrix: {matrix44(to_xyz_2020)}}}
      direction: forward

  - !<ColorSpace>
    name: Generic Data
    isdata: true
"""
    (folder / "config.ocio").write_text(text)
    return folder / "config.ocio"


def write_display_only(folder: Path) -> Path:
    text = """ocio_profile_version: 2.1

roles:
  default: CIE-XYZ-D65

file_rules:
  - !<Rule> {name: Default, colorspace: default}

displays:
  sRGB:
    - !<View> {name: Raw, colorspace: sRGB - Display}

view_transforms:
  - !<ViewTransform>
    name: Un-tone-mapped
    from_scene_reference: !<BuiltinTransform> {style: UTILITY - ACES-AP0_to_CIE-XYZ-D65_BFD}

display_colorspaces:
  - !<ColorSpace>
    name: CIE-XYZ-D65
    encoding: display-linear

  - !<ColorSpace>
    name: sRGB - Display
    encoding: sdr-video
    from_display_reference: !<BuiltinTransform> {style: DISPLAY - CIE-XYZ-D65_to_sRGB}
"""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "config.ocio").write_text(text)
    return folder / "config.ocio"


def write_no_route(folder: Path) -> Path:
    write_spi1d(folder / "luts" / "lg10.spi1d", log_decode, 0.0, 1.0)
    write_spi1d(folder / "luts" / "srgb8.spi1d", srgb_decode)
    text = """ocio_profile_version: 2

search_path: luts
roles:
  reference: lnf
  scene_linear: lnf
  default: lnf
  compositing_log: lg10
  color_picking: srgb8
  data: ncf

file_rules:
  - !<Rule> {name: Default, colorspace: default}

displays:
  sRGB:
    - !<View> {name: Film, colorspace: srgb8}
    - !<View> {name: Raw, colorspace: ncf}

colorspaces:
  - !<ColorSpace>
    name: lnf
    description: linear float, the reference; primaries never stated

  - !<ColorSpace>
    name: lnh
    description: linear half, the same primaries
    from_scene_reference: !<MatrixTransform> {matrix: [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]}

  - !<ColorSpace>
    name: lg10
    to_scene_reference: !<FileTransform> {src: lg10.spi1d, interpolation: linear}

  - !<ColorSpace>
    name: srgb8
    to_scene_reference: !<FileTransform> {src: srgb8.spi1d, interpolation: linear}

  - !<ColorSpace>
    name: ncf
    isdata: true
"""
    (folder / "config.ocio").write_text(text)
    return folder / "config.ocio"


WRITERS = {
    "v1": write_v1,
    "blender": write_blender,
    "xyz_only": write_xyz_only,
    "display_only": write_display_only,
    "no_route": write_no_route,
}


# --- helpers -------------------------------------------------------------------------------------------

#: Each kind's working spaces (active, then inactive), or the refusal of `relight ocio spaces`.
SPACES = {
    "v1": (["linear", "aces", "p3"], []),
    "blender": (["Linear", "Linear ACES"], ["Linear P3"]),
    "xyz_only": (["Linear CIE-XYZ D65", "Linear Rec.709", "Linear Rec.2020"], []),
    "display_only": "only display-referred colour spaces",
    "no_route": "--primaries 'lnf=PRIMARIES'",
}
#: A Rec.709-primaries working space of each kind, and another linear space of it (an input space).
REC709 = {
    "v1": ("linear", "p3"),
    "blender": ("Linear", "Linear ACES"),
    "xyz_only": ("Linear Rec.709", "Linear Rec.2020"),
}
STATED = "lnf=ITU-R BT.709"  # the no-route config's statement
STUDIO = ocio.Config.CreateFromBuiltinConfig(rocio.BASE_CONFIG)
TOOLS = {t: shutil.which(t) for t in ("oiiotool", "ociocheck", "ociomergeconfigs")}


@pytest.fixture
def kind_config(tmp_path):
    """kind -> the path of that kind's config, written in a folder of its own."""

    def make(kind: str) -> Path:
        (tmp_path / kind).mkdir(parents=True, exist_ok=True)
        return WRITERS[kind](tmp_path / kind)

    return make


def run_cli(*argv) -> int:
    args = build_parser().parse_args([str(a) for a in argv])
    return args.run(args)


def hdr_image(n=32, seed=7) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = rng.uniform(0, 1, (n, n, 3)) * np.exp(rng.uniform(np.log(1 / 256), np.log(64.0), (n, n, 1)))
    img[0, :3] = [[0.18, 0.18, 0.18], [1, 1, 1], [2000.0, 40.0, 3.0]]
    return img.astype(np.float32)


def apply_cpu(processor, img) -> np.ndarray:
    flat = np.ascontiguousarray(img, dtype=np.float32).reshape(-1, 3).copy()
    processor.getDefaultCPUProcessor().apply(ocio.PackedImageDesc(flat, flat.shape[0], 1, 3))
    return flat.reshape(np.shape(img))


def assert_close(got, ref, rel):
    """Relative to each pixel's largest channel (a relight may cancel one)."""
    ref = np.asarray(ref, np.float64)
    scale = np.maximum(np.abs(ref).max(axis=-1, keepdims=True), 1e-30)
    err = (np.abs(np.asarray(got, np.float64) - ref) / scale).max()
    assert err <= rel, f"max relative error {err:.3g} > {rel:g}"


def probe(cfg, src: str, dst: str) -> np.ndarray:
    """The 3x3 matrix of OCIO's float32 CPU processor from src to dst (columns: the unit vectors' images)."""
    return apply_cpu(cfg.getProcessor(src, dst), np.eye(3)).T.astype(np.float64)


def independent_rgb_to_xyz(cfg, space: str) -> np.ndarray:
    """RGB -> D65 XYZ by PyOpenColorIO and colour-science alone: the processor to the config's XYZ space,
    or to its ACES2065-1 then colour-science's AP0 matrix with Bradford to D65."""
    xyz = cfg.getRoleColorSpace("cie_xyz_d65_interchange")
    if xyz:
        return probe(cfg, space, xyz)
    d65 = colour.xy_to_XYZ(colour.CCS_ILLUMINANTS["CIE 1931 2 Degree Standard Observer"]["D65"])
    cat = colour.adaptation.matrix_chromatic_adaptation_VonKries(colour.xy_to_XYZ(AP0.whitepoint), d65, "Bradford")
    return cat @ AP0.matrix_RGB_to_XYZ @ probe(cfg, space, cfg.getRoleColorSpace("aces_interchange"))


def every_processor_builds(cfg) -> int:
    """Build every colour space's, view transform's and look's processor with PyOpenColorIO; their count."""
    n = 0
    for cs in cfg.getColorSpaces(ocio.SEARCH_REFERENCE_SPACE_ALL, ocio.COLORSPACE_ALL):
        for d in (ocio.COLORSPACE_DIR_TO_REFERENCE, ocio.COLORSPACE_DIR_FROM_REFERENCE):
            if cs.getTransform(d) is not None:
                cfg.getProcessor(cs.getTransform(d)).getDefaultCPUProcessor()
                n += 1
    for look in cfg.getLooks():
        space = look.getProcessSpace()
        cfg.getProcessor(ocio.LookTransform(src=space, dst=space, looks=look.getName())).getDefaultCPUProcessor()
        n += 1
    return n


def config_for(kind: str, path: Path):
    """The config relight reads for a kind: the no-route one with its primaries stated."""
    from relight.colorimetry.stated_primaries import with_stated_primaries

    return with_stated_primaries(path, STATED) if kind == "no_route" else ocio.Config.CreateFromFile(str(path))


# --- import: spaces, matrices, coefficients, relights ------------------------------------------------


@pytest.mark.parametrize("kind", list(WRITERS))
def test_working_spaces_of_each_kind_are_listed_or_refused(kind, kind_config, capsys):
    path = kind_config(kind)
    ocio.Config.CreateFromFile(str(path)).validate()  # a valid config of its kind
    expected = SPACES[kind]
    if isinstance(expected, str):  # refused, after the listing, with the way forward; exit status 2
        assert main(["ocio", "spaces", "--config", str(path)]) == 2
        captured = capsys.readouterr()
        assert expected in captured.err and captured.err.count("\n") == 1, captured.err
        with pytest.raises(rocio.NoWorkingSpace):
            rocio.spaces_report(path)
        return
    active, inactive = expected
    assert relight.list_spaces(path) == active
    assert sorted(relight.list_spaces(path, include_inactive=True)) == sorted(active + inactive)
    assert run_cli("ocio", "spaces", "--config", path) == 0
    text = capsys.readouterr().out
    for name in active:
        assert f"\n{name}" in text
    for name in inactive:
        assert f"\n{name} [inactive]" in text


def test_a_config_with_no_route_to_xyz_takes_stated_primaries(kind_config, capsys):
    path = kind_config("no_route")
    with pytest.raises(UsageError, match=r"no route to CIE XYZ for 'lnf'.*--primaries 'lnf=PRIMARIES'") as err:
        working_space("lnf", config=path)
    assert "\n" not in str(err.value)
    assert run_cli("ocio", "spaces", "--config", path, "--primaries", STATED) == 0
    assert "lnh" in capsys.readouterr().out
    cfg = config_for("no_route", path)
    bt709 = BT709.matrix_RGB_to_XYZ
    for name in ("lnf", "lnh"):
        np.testing.assert_allclose(working_space(name, config=cfg).rgb_to_xyz, bt709, rtol=0, atol=1e-12)
    # chromaticities (white D65 by default) and a 9-number matrix say the same
    for value in ("0.64,0.33,0.30,0.60,0.15,0.06", ",".join(f"{v:.17g}" for v in bt709.ravel())):
        m = working_space("lnf", config=config_with(path, value)).rgb_to_xyz
        np.testing.assert_allclose(m, bt709, rtol=0, atol=2e-4)
    for bad, message in (
        ("lnf", "SPACE=PRIMARIES"),
        ("lg10=ITU-R BT.709", "not a scene-linear"),
        ("lnf=1,2", "6, 8 or 9"),
    ):
        with pytest.raises(UsageError, match=message):
            config_with(path, bad, whole=True)
    with pytest.raises(UsageError, match="already reaches CIE XYZ"):
        config_with(kind_config("blender"), "ITU-R BT.709", space="Linear")


def config_with(path, value, *, whole=False, space="lnf"):
    from relight.colorimetry.stated_primaries import with_stated_primaries

    return with_stated_primaries(path, value if whole else f"{space}={value}")


@pytest.mark.parametrize("kind", ["v1", "blender", "xyz_only", "no_route"])
def test_matrices_and_coefficients_equal_an_independent_ocio_computation(kind, kind_config):
    path = kind_config(kind)
    cfg = config_for(kind, path)
    names = relight.list_spaces(cfg, include_inactive=True)
    for name in names:
        m = working_space(name, config=cfg).rgb_to_xyz
        np.testing.assert_allclose(m, independent_rgb_to_xyz(cfg, name), rtol=0, atol=2e-7)
    name = names[0]
    independent = WorkingSpace(name, (), independent_rgb_to_xyz(cfg, name), "independent")
    k = relight.coefficients(name, config=cfg).K
    np.testing.assert_allclose(k, compute_coefficients(independent).K, rtol=0, atol=2e-6)


@pytest.mark.parametrize("kind", ["v1", "blender", "xyz_only"])
def test_a_relight_equals_the_studio_configs_and_ocio_conversions(kind, kind_config):
    path = kind_config(kind)
    cfg = ocio.Config.CreateFromFile(str(path))
    space, other = REC709[kind]
    img = hdr_image()
    studio = relight.plan_relight("D65", "A", space="lin_rec709", config=STUDIO)
    plan = relight.plan_relight("D65", "A", space=space, config=path)
    np.testing.assert_allclose(plan.matrix, studio.matrix, rtol=0, atol=1e-6)  # the same primaries
    # pixels in another linear space of the config: OCIO's conversions around the matrix
    got = relight.relight(img, "D65", "A", space=space, input_space=other, config=path)
    # a linear input space is one matrix around the relight (not OCIO per pixel), tagged or not
    assert relight.plan_relight("D65", "A", space=space, input_space=other, config=path).matrix is not None
    into = apply_cpu(cfg.getProcessor(other, space), img).astype(np.float64)
    want = apply_cpu(cfg.getProcessor(space, other), into @ plan.matrix.T)
    assert_close(got, want, 1e-5)


# --- export: self-contained, moved, merged, applied ------------------------------------------------------

EXPORT_SPACE = {"v1": "linear", "blender": "Linear", "xyz_only": "Linear Rec.709", "no_route": "lnf"}


def export_kind(kind, path, out, **options):
    looks = [
        rocio.Look(RelightRequest("D65", "A", space=EXPORT_SPACE[kind]), "relit"),
        rocio.Look(RelightRequest("D65", "FL11", space=EXPORT_SPACE[kind], method="spectral:smits1999"), "smits"),
    ]
    primaries = STATED if kind == "no_route" else None
    return rocio.export(looks, out, config=path, primaries=primaries, bake=True, **options)


def plans_of(kind, config):
    requests = {
        "relit": RelightRequest("D65", "A", space=EXPORT_SPACE[kind]),
        "smits": RelightRequest("D65", "FL11", space=EXPORT_SPACE[kind], method="spectral:smits1999"),
    }
    return {name: relight.engine.plan_request(r, config=config) for name, r in requests.items()}


@pytest.mark.parametrize("kind", ["v1", "blender", "xyz_only", "no_route"])
def test_an_export_is_self_contained_builds_after_a_move_and_matches_relight_apply(kind, kind_config, tmp_path):
    path = kind_config(kind)
    ex = export_kind(kind, path, tmp_path / "out")
    assert not ex.warnings, ex.warnings
    moved = tmp_path / "elsewhere" / "looks"
    moved.parent.mkdir()
    shutil.move(tmp_path / "out", moved)
    shutil.rmtree(path.parent)  # nothing of the original is needed any more
    img = hdr_image()
    plans = plans_of(kind, config_for(kind, WRITERS[kind]((tmp_path / "again").mkdir() or tmp_path / "again")))
    for written in (moved / "config.ocio", moved / "config.ocioz"):
        cfg = ocio.Config.CreateFromFile(str(written))
        cfg.validate()
        assert every_processor_builds(cfg) >= 3
        for name, plan in plans.items():
            look = ocio.LookTransform(src=plan.space.name, dst=plan.space.name, looks=name)
            assert_close(apply_cpu(cfg.getProcessor(look), img), plan.apply(img.astype(np.float64)), 1e-5)
    if kind == "blender":
        assert (moved / "config.ocio").read_text().startswith(LICENCE)  # the leading comments are kept
        assert (moved / "rec709_to_aces.spimtx").is_file() and (moved / "luts" / "medium_contrast.spi1d").is_file()
        assert "search_path:\n  - luts\n  - ." in (moved / "config.ocio").read_text()  # kept relative
    if TOOLS["ociocheck"]:
        res = subprocess.run(["ociocheck", "--iconfig", str(moved / "config.ocio")], capture_output=True, text=True)
        assert res.returncode == 0 and "ERROR" not in res.stdout + res.stderr, res.stdout[-2000:]


@pytest.mark.skipif(not TOOLS["oiiotool"], reason="oiiotool is not on PATH")
def test_oiiotool_applies_the_exported_looks_of_a_blender_style_config(kind_config, tmp_path):
    """oiiotool here links OCIO 2.5.1 (`oiiotool --colorconfiginfo`): the looks, LUT files and baked CLF."""
    path = kind_config("blender")
    export_kind("blender", path, tmp_path / "out")
    img = hdr_image()
    buf = oiio.ImageBuf(oiio.ImageSpec(img.shape[1], img.shape[0], 3, "float"))
    buf.set_pixels(oiio.ROI(), img)
    buf.write(str(tmp_path / "in.exr"))
    plans = plans_of("blender", path)
    for name, plan in plans.items():
        cmd = ["oiiotool", "--colorconfig", str(tmp_path / "out" / "config.ocio"), str(tmp_path / "in.exr")]
        cmd += ["--ociolook:from=Linear:to=Linear", name, "-o", str(tmp_path / f"{name}.exr")]
        subprocess.run(cmd, check=True, capture_output=True)
        got = oiio.ImageBuf(str(tmp_path / f"{name}.exr")).get_pixels(oiio.FLOAT)[..., :3]
        assert_close(got, plan.apply(img.astype(np.float64)), 1e-5)


@pytest.mark.parametrize("base", ["blender", "builtin"])
def test_a_fragment_merges_with_ociomergeconfigs_into_the_base_config(base, kind_config, tmp_path):
    path = kind_config("blender") if base == "blender" else None
    space = "Linear" if base == "blender" else "ACEScg"
    looks = [rocio.Look(RelightRequest("D65", "A", space=space), "relit")]
    ex = rocio.export(looks, tmp_path / "frag", config=path, mode="fragment")
    names = sorted(p.name for p in (tmp_path / "frag").iterdir())
    assert {"looks.yaml", "relight_looks.ocio", "merge.ociom", "relit.clf"} <= set(names)
    assert "config.ocio" not in names and not ex.warnings
    snippet = (tmp_path / "frag" / "looks.yaml").read_text()
    assert "looks:\n  - !<Look>\n    name: relit" in snippet and str(tmp_path / "frag") in snippet
    if not TOOLS["ociomergeconfigs"]:
        pytest.skip("ociomergeconfigs (OCIO >= 2.5) is not on PATH")
    merged = (path.parent if path else tmp_path) / "merged.ocio"  # beside the base, as docs/ocio.md says
    subprocess.run(
        ["ociomergeconfigs", str(tmp_path / "frag" / "merge.ociom"), "--out", str(merged)],
        check=True,
        capture_output=True,
    )
    cfg = ocio.Config.CreateFromFile(str(merged))
    cfg.validate()
    every_processor_builds(cfg)
    base_cfg = ocio.Config.CreateFromFile(str(path)) if path else STUDIO
    assert {lk.getName() for lk in base_cfg.getLooks()} | {"relit"} == {lk.getName() for lk in cfg.getLooks()}
    assert list(cfg.getDisplays()) == list(base_cfg.getDisplays())  # the base is not forked
    img = hdr_image()
    plan = relight.plan_relight("D65", "A", space=space, config=path or STUDIO)
    look = ocio.LookTransform(src=space, dst=space, looks="relit")
    assert_close(apply_cpu(cfg.getProcessor(look), img), plan.apply(img.astype(np.float64)), 1e-5)


def test_re_exporting_an_export_keeps_its_looks_and_an_ocioz_keeps_its_luts(kind_config, tmp_path):
    path = kind_config("blender")
    rocio.export([rocio.Look(RelightRequest("D65", "A", space="Linear"), "first")], tmp_path / "one", config=path)
    again = [rocio.Look(RelightRequest("D65", "FL11", space="Linear"), "second")]
    rocio.export(again, tmp_path / "two", config=tmp_path / "one" / "config.ocio")
    rocio.export(again, tmp_path / "three", config=tmp_path / "one" / "config.ocioz")
    shutil.rmtree(tmp_path / "one")
    shutil.rmtree(path.parent)
    img = hdr_image()
    for out in ("two", "three"):
        cfg = ocio.Config.CreateFromFile(str(tmp_path / out / "config.ocio"))
        every_processor_builds(cfg)
        assert {"Medium Contrast", "first", "second"} <= {lk.getName() for lk in cfg.getLooks()}
        for name, target in (("first", "A"), ("second", "FL11")):
            plan = relight.plan_relight("D65", target, space="Linear", config=cfg)
            look = ocio.LookTransform(src="Linear", dst="Linear", looks=name)
            assert_close(apply_cpu(cfg.getProcessor(look), img), plan.apply(img.astype(np.float64)), 1e-5)
    with pytest.raises(UsageError, match="'first' is defined twice"):
        rocio.build([rocio.Look(RelightRequest("D65", "A", space="Linear"), "first")], tmp_path / "two" / "config.ocio")


def test_exports_that_cannot_work_are_refused_and_write_nothing(kind_config, tmp_path):
    cases = [
        (dict(config=kind_config("display_only"), space="CIE-XYZ-D65"), UnknownName, "no scene-linear colour space"),
        (dict(config=kind_config("no_route"), space="lnf"), UsageError, "--primaries 'lnf=PRIMARIES'"),
        (dict(space="ACEScct"), UnknownName, "export in that space: --space 'ACEScg'"),
    ]
    for i, (options, error, message) in enumerate(cases):
        config = options.pop("config", None)
        with pytest.raises(error, match=re.escape(message)) as err:
            rocio.export([RelightRequest("D65", "A", **options)], tmp_path / f"o{i}", config=config)
        assert "--input-space" not in str(err.value) and "\n" not in str(err.value)
        assert not (tmp_path / f"o{i}").exists()
    light = tmp_path / "map.exr"
    buf = oiio.ImageBuf(oiio.ImageSpec(4, 4, 3, "float"))
    buf.set_pixels(oiio.ROI(), np.full((4, 4, 3), 0.5, np.float32))
    buf.write(str(light))
    with pytest.raises(NotExportable, match="light map is not one light"):
        rocio.export([RelightRequest(str(light), "D65")], tmp_path / "m", bake=True)
    with pytest.raises(NotExportable, match="add --bake"):
        rocio.export([RelightRequest("D65", "A", method="spectral:smits1999")], tmp_path / "m")
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["display_only", "no_route", "map.exr"])
