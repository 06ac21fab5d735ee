"""Files as studio pipelines have them (issue 26): negative frames and fileseq patterns, spaces matched by
primaries, lossy inputs, headers kept (compared through the OpenEXR bindings), integer and damaged files.

Inputs are made by the real tools (the OpenEXR bindings, OpenImageIO, oiiotool when on PATH) or are the
OpenEXR project's sample images in ../shared/data/openexr-images (a few representative ones; set
RELIGHT_FULL_SWEEP=1 to run the header comparison over every sample there).
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

OpenEXR = pytest.importorskip("OpenEXR")
oiio = pytest.importorskip("OpenImageIO")

from relight.batch import frames  # noqa: E402
from relight.cli import main as cli_main  # noqa: E402
from relight.errors import UsageError  # noqa: E402

SAMPLES = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "openexr-images"
needs_samples = pytest.mark.skipif(not SAMPLES.is_dir(), reason="../shared/data/openexr-images is not there")
FROM, TO = "D65", "A"


def run(*argv, capsys):
    code = cli_main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out, [line for line in captured.err.splitlines() if line]


def write_exr(path, channels: dict, **header):
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage, **header}
    OpenEXR.File(header, dict(channels)).write(str(path))  # a copy: the bindings wrap the arrays in place


def rgb(h=8, w=8, value=0.25, dtype=np.float16):
    plane = np.full((h, w), value, dtype)
    return {"R": plane, "G": plane.copy(), "B": plane.copy()}


def headers(path) -> list[dict]:
    return [dict(part.header) for part in OpenEXR.File(str(path), header_only=True).parts]


RELIT_KEYS = {"colorInteropID", "relight:method", "relight:from", "relight:to", "relight:space"}


def header_changes(src, dst) -> dict:
    """{key: (before, after)} of each part's header, but for what every relight adds (relight/files/headers.py)."""
    changes = {}
    for k, (a, b) in enumerate(zip(headers(src), headers(dst), strict=True)):
        for key in (set(a) | set(b)) - RELIT_KEYS:
            va, vb = a.get(key, "<absent>"), b.get(key, "<absent>")
            if key == "preview":  # made again from the relit pixels: its size is what is kept
                va, vb = (getattr(v, "pixels", np.zeros((0, 0))).shape for v in (va, vb))
            if str(va) != str(vb):
                changes[(k, key)] = (va, vb)
    return changes


# --- 1. frames: fileseq patterns, negative frames, what the pattern found -------------------------------


@pytest.fixture
def negative_shot(tmp_path):
    folder = tmp_path / "in"
    folder.mkdir()
    for f in range(-2, 8):
        write_exr(folder / f"plate.{f:04d}.exr", rgb(4, 4, 0.1 + 0.01 * f))
    return folder


def test_frames_are_fileseq_ranges():
    assert frames.parse_frames("-2-9") == list(range(-2, 10))
    assert frames.parse_frames("1-100x2")[:3] == [1, 3, 5] and len(frames.parse_frames("1-100x2")) == 50
    assert frames.parse_frames("-5--2") == [-5, -4, -3, -2]
    with pytest.raises(UsageError, match="bad --frames"):
        frames.parse_frames("1-9x0")


@pytest.mark.parametrize("token", ["####", "@@@@", "%04d", "$F4"])
def test_every_pattern_form_names_negative_frames(negative_shot, token):
    pattern = frames.FramePattern.find(str(negative_shot / f"plate.{token}.exr"))
    assert pattern.on_disk() == list(range(-2, 8))
    assert pattern.path(-2).endswith("plate.-002.exr") and pattern.path(12).endswith("plate.0012.exr")


def test_udim_pattern(tmp_path):
    for tile in (1001, 1002, 1011):
        write_exr(tmp_path / f"tex.{tile}.exr", rgb(2, 2))
    assert frames.FramePattern.find(str(tmp_path / "tex.<UDIM>.exr")).on_disk() == [1001, 1002, 1011]


def test_negative_frames_are_all_relit_and_counted(negative_shot, tmp_path, capsys):
    out = tmp_path / "out"
    code, _, err = run("apply", negative_shot / "plate.####.exr", "-o", f"{out}/", "--from", FROM, "--to", TO,
                       capsys=capsys)  # fmt: skip
    assert code == 0, err
    written = sorted(n for n in os.listdir(out) if n.endswith(".exr"))
    assert written == sorted(f"plate.{f:04d}.exr" for f in range(-2, 8))
    assert err[-1].startswith("relight: 10 frames: 10 done, 0 failed") and err[-1].endswith("found on disk: 10")


def test_frames_option_takes_negative_frames_and_says_what_it_leaves(negative_shot, tmp_path, capsys):
    (negative_shot / "plate.003.exr").write_bytes((negative_shot / "plate.0003.exr").read_bytes())
    out = tmp_path / "out"
    code, _, err = run("apply", negative_shot / "plate.####.exr", "--frames=-2-3", "-o", out / "r.%04d.exr",
                       "--from", FROM, "--to", TO, capsys=capsys)  # fmt: skip
    assert code == 0, err
    assert sorted(n for n in os.listdir(out) if n.endswith(".exr")) == sorted(f"r.{f:04d}.exr" for f in range(-2, 4))
    summary = err[-1]
    assert "6 done" in summary and "found on disk: 10" in summary
    assert "4 not in --frames: 4-7" in summary and "plate.003.exr" in summary  # said, not dropped silently


# --- 2. spaces matched by primaries --------------------------------------------------------------------

# An ACES 1.0.3 style config: its spaces have the old names only, no interop IDs or encodings.
ACES_103 = """ocio_profile_version: 1
search_path: luts
strictparsing: true
luma: [0.2126, 0.7152, 0.0722]
roles:
  aces_interchange: ACES - ACES2065-1
  scene_linear: ACES - ACEScg
  reference: ACES - ACES2065-1
  default: ACES - ACES2065-1
  data: Utility - Raw
displays:
  ACES:
    - !<View> {name: Raw, colorspace: Utility - Raw}
active_displays: [ACES]
active_views: [Raw]
colorspaces:
  - !<ColorSpace>
    name: ACES - ACES2065-1
    isdata: false
  - !<ColorSpace>
    name: ACES - ACEScg
    isdata: false
    to_reference: !<MatrixTransform> {matrix: [0.695452241357, 0.140678696470, 0.163869062172, 0,
      0.044794563372, 0.859671118456, 0.095534318172, 0, -0.005525882558, 0.004025210306, 1.001500672252, 0,
      0, 0, 0, 1]}
  - !<ColorSpace>
    name: Utility - Linear - sRGB
    isdata: false
    to_reference: !<MatrixTransform> {matrix: [0.439632981919, 0.382988698152, 0.177378319929, 0,
      0.089776442959, 0.813439428749, 0.096784128292, 0, 0.017541170383, 0.111546553302, 0.870912276314, 0,
      0, 0, 0, 1]}
  - !<ColorSpace>
    name: Utility - Raw
    isdata: true
"""
P3D65 = (0.680, 0.320, 0.265, 0.690, 0.150, 0.060, 0.3127, 0.3290)


@pytest.fixture
def aces_103(tmp_path):
    path = tmp_path / "aces103" / "config.ocio"
    path.parent.mkdir()
    path.write_text(ACES_103)
    return path


def test_untagged_exr_matches_the_configs_rec709_space(aces_103, tmp_path, capsys):
    src = tmp_path / "untagged.exr"
    write_exr(src, rgb())
    code, out, _ = run("info", src, "--config", aces_103, capsys=capsys)
    assert code == 0 and "colour space: Utility - Linear - sRGB (" in out and "matched by primaries" in out
    code, _, err = run("apply", src, "-o", tmp_path / "o.exr", "--config", aces_103, "--space", "ACES - ACEScg",
                       "--from", FROM, "--to", TO, capsys=capsys)  # fmt: skip
    assert code == 0 and any("'Utility - Linear - sRGB'" in line and "matched by primaries" in line for line in err)


@needs_samples
def test_ap0_carrots_match_an_aces_103_config(aces_103, tmp_path, capsys):
    src = SAMPLES / "ScanLines_Carrots.exr"
    code, _, err = run("apply", src, "-o", tmp_path / "c.exr", "--config", aces_103, "--space", "ACES - ACEScg",
                       "--from", FROM, "--to", TO, capsys=capsys)  # fmt: skip
    assert code == 0, err
    assert any("to 'ACES - ACES2065-1'" in line for line in err)
    # still AP0 for a reader of chromaticities only: the header kept them
    np.testing.assert_allclose(headers(tmp_path / "c.exr")[0]["chromaticities"], headers(src)[0]["chromaticities"])


def test_no_matching_space_names_the_config_and_the_nearest(aces_103, tmp_path, capsys):
    src = tmp_path / "p3.exr"
    write_exr(src, rgb(), chromaticities=P3D65)
    code, _, err = run("apply", src, "-o", tmp_path / "o.exr", "--config", aces_103, "--space", "ACES - ACEScg",
                       "--from", FROM, "--to", TO, capsys=capsys)  # fmt: skip
    assert code == 1 and len(err) == 1
    assert "lin_p3d65" in err[0] and str(aces_103) in err[0] and "nearest: 'Utility - Linear - sRGB'" in err[0]
    assert not (tmp_path / "o.exr").exists()


# --- 4. lossy inputs and --compression ---------------------------------------------------------------


@pytest.fixture
def dwaa_input(tmp_path, rng):
    """A DWAA file written by oiiotool when it is on PATH, else by OpenImageIO's own writer."""
    src = tmp_path / "plain.exr"
    pixels = rng.uniform(0, 2, (32, 48)).astype(np.float16)
    write_exr(src, {"R": pixels, "G": pixels * 0.5, "B": pixels * 0.25})
    dst = tmp_path / "dwaa.exr"
    if shutil.which("oiiotool"):
        subprocess.run(["oiiotool", str(src), "--compression", "dwaa:45", "-o", str(dst)], check=True)
    else:
        buf = oiio.ImageBuf(str(src))
        buf.specmod().attribute("compression", "dwaa:45")
        buf.write(str(dst))
    assert str(headers(dst)[0]["compression"]).endswith("DWAA_COMPRESSION")
    return dst


def test_lossy_input_is_written_lossless_and_said(dwaa_input, tmp_path, capsys):
    out = tmp_path / "o.exr"
    code, _, err = run("apply", dwaa_input, "-o", out, "--from", FROM, "--to", TO, capsys=capsys)
    assert code == 0 and any("dwaa compression is lossy: written zip" in line for line in err), err
    assert str(headers(out)[0]["compression"]).endswith("ZIP_COMPRESSION")
    # lossless: the relit values are those of relighting the decoded input, exactly as written in half
    relit = OpenEXR.File(str(out), separate_channels=True).channels()
    again = tmp_path / "again.exr"
    assert run("apply", out, "-o", again, "--from", TO, "--to", TO, capsys=capsys)[0] == 0  # identity relight
    again_r = OpenEXR.File(str(again), separate_channels=True).channels()["R"].pixels
    np.testing.assert_array_equal(again_r, relit["R"].pixels)


def test_lossy_compression_asked_for_is_a_loss(dwaa_input, tmp_path, capsys):
    out = tmp_path / "o.exr"
    code, _, err = run("apply", dwaa_input, "-o", out, "--compression", "dwab", "--from", FROM, "--to", TO,
                       capsys=capsys)  # fmt: skip
    assert code == 1 and "--allow-loss compression" in err[-1] and not out.exists()
    code, _, err = run("apply", dwaa_input, "-o", out, "--compression", "dwab", "--allow-loss", "compression",
                       "--from", FROM, "--to", TO, capsys=capsys)  # fmt: skip
    assert code == 0 and str(headers(out)[0]["compression"]).endswith("DWAB_COMPRESSION")
    code, _, err = run("apply", dwaa_input, "-o", tmp_path / "p.exr", "--compression", "piz",
                       "--from", FROM, "--to", TO, capsys=capsys)  # fmt: skip
    assert code == 0 and str(headers(tmp_path / "p.exr")[0]["compression"]).endswith("PIZ_COMPRESSION")
    code, _, err = run("apply", dwaa_input, "-o", tmp_path / "q.exr", "--compression", "lzma",
                       "--from", FROM, "--to", TO, capsys=capsys)  # fmt: skip
    assert code == 2 and "unknown compression 'lzma'" in err[-1]


def test_multipart_lossy_parts_are_written_lossless(tmp_path, capsys):
    src, out = tmp_path / "mp.exr", tmp_path / "o.exr"
    parts = [
        OpenEXR.Part({"compression": c, "type": OpenEXR.scanlineimage}, rgb(16, 16), name=n)
        for n, c in (("left", OpenEXR.B44_COMPRESSION), ("right", OpenEXR.PIZ_COMPRESSION))
    ]
    OpenEXR.File(parts).write(str(src))
    assert run("apply", src, "-o", out, "--from", FROM, "--to", TO, capsys=capsys)[0] == 0
    got = [str(h["compression"]) for h in headers(out)]
    assert got[0].endswith("ZIP_COMPRESSION") and got[1].endswith("PIZ_COMPRESSION")  # lossless kept as it was


# --- 5. headers kept -------------------------------------------------------------------------------------


def _preview(w=4, h=3):
    pv = np.zeros((h, w), dtype=[("r", "u1"), ("g", "u1"), ("b", "u1"), ("a", "u1")])
    pv["r"], pv["a"] = 7, 255
    return OpenEXR.PreviewImage(pv)


def test_header_kept_with_preview_density_and_no_capdate(tmp_path, capsys):
    src, out = tmp_path / "in.exr", tmp_path / "o.exr"
    write_exr(src, rgb(12, 16, 0.25), xDensity=72.0, preview=_preview(), owner="studio")
    assert run("apply", src, "-o", out, "--from", FROM, "--to", TO, capsys=capsys)[0] == 0
    assert header_changes(src, out) == {}
    after = headers(out)[0]
    assert "capDate" not in after and "ResolutionUnit" not in after and after["xDensity"] == 72.0
    pixels = after["preview"].pixels
    assert pixels.shape == (3, 4) and pixels["a"].min() == 255
    assert pixels["r"].min() > pixels["b"].max()  # made again from the relit (warmer) pixels, not the old one


def test_multipart_and_deep_gain_no_chunkcount_copy(tmp_path, capsys):
    src, out = tmp_path / "mp.exr", tmp_path / "o.exr"
    parts = [OpenEXR.Part({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}, rgb(), name=n)
             for n in ("a", "b")]  # fmt: skip
    OpenEXR.File(parts).write(str(src))
    assert run("apply", src, "-o", out, "--from", FROM, "--to", TO, capsys=capsys)[0] == 0
    assert header_changes(src, out) == {}


def test_cube_map_keeps_envmap_and_display_window(tmp_path, capsys):
    src, out = tmp_path / "cube.exr", tmp_path / "o.exr"
    write_exr(src, rgb(48, 8), envmap=OpenEXR.Envmap.ENVMAP_CUBE)
    assert run("apply", src, "-o", out, "--from", FROM, "--to", TO, capsys=capsys)[0] == 0
    assert header_changes(src, out) == {}  # no textureformat, the 8x48 display window as it was


def test_chromaticities_contradicting_input_space_are_removed(tmp_path, capsys):
    src, out = tmp_path / "in.exr", tmp_path / "o.exr"
    write_exr(src, rgb(), chromaticities=(0.64, 0.33, 0.30, 0.60, 0.15, 0.06, 0.3127, 0.3290))
    assert run("apply", src, "-o", out, "--input-space", "ACEScg", "--from", FROM, "--to", TO, capsys=capsys)[0] == 0
    after = headers(out)[0]
    assert after["colorInteropID"] == "lin_ap1_scene" and "chromaticities" not in after


def full_sweep() -> list:
    if not SAMPLES.is_dir():
        return []
    found = sorted(SAMPLES.rglob("*.exr"))
    return found if os.environ.get("RELIGHT_FULL_SWEEP") else [p for p in found if "Carrots" in p.name or
                                                                  "Rec709" in p.name]  # fmt: skip


@needs_samples
@pytest.mark.parametrize("src", full_sweep(), ids=lambda p: p.name)
def test_sample_headers_kept(src, tmp_path, capsys):
    out = tmp_path / "o.exr"
    code, _, err = run("apply", src, "-o", out, "--from", FROM, "--to", TO, "--allow-loss", "overflow",
                       capsys=capsys)  # fmt: skip
    assert code == 0, err
    allowed = {key for _, key in header_changes(src, out)} - {"compression"}  # a lossy input: said in err
    assert allowed == set(), header_changes(src, out)
    assert "chromaticities" in headers(out)[0] if "chromaticities" in headers(src)[0] else True


# --- 7. messages -------------------------------------------------------------------------------------------


def test_integer_colour_channel_is_named(tmp_path, capsys):
    src = tmp_path / "ids.exr"
    channels = rgb(4, 4)
    channels["B"] = np.arange(16, dtype=np.uint32).reshape(4, 4)
    write_exr(src, channels)
    code, _, err = run("apply", src, "-o", tmp_path / "o.exr", "--from", FROM, "--to", TO, capsys=capsys)
    assert code == 1 and len(err) == 1 and "B (uint): 32-bit integers" in err[0] and "channels: R, G, B" in err[0]


def _unopenable(path) -> bool:
    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        oiio.geterror()
        return True
    inp.close()
    return False


@needs_samples
def test_damaged_exr_says_so(tmp_path, capsys):
    exr = sorted(p for p in (SAMPLES / "Damaged").iterdir() if p.read_bytes()[:4] == b"\x76\x2f\x31\x01")
    damaged = [p for p in exr[:40] if _unopenable(p)][:12]  # the ones OpenImageIO tried every reader on
    assert damaged
    truncated = tmp_path / "cut.exr"
    truncated.write_bytes((SAMPLES / "Chromaticities_Rec709.exr").read_bytes()[:300])
    for src in [*damaged, truncated]:
        code, _, err = run("apply", src, "-o", tmp_path / "o.exr", "--from", FROM, "--to", TO, capsys=capsys)
        assert code == 1 and len(err) == 1, err
        said = "damaged or truncated EXR" in err[0] or "EXR with sub-sampled channels" in err[0]  # both: OIIO's no
        assert said and "doesn't know about" not in err[0], err[0]
    assert "damaged or truncated EXR" in err[0]  # the truncated copy of a sample


def test_jpeg_of_opaque_alpha_loses_no_alpha(tmp_path, capsys):
    src = tmp_path / "rgba.exr"
    channels = rgb(4, 4, 0.25)
    channels["A"] = np.ones((4, 4), np.float16)
    write_exr(src, channels)
    code, _, err = run("apply", src, "-o", tmp_path / "o.jpg", "--from", FROM, "--to", TO, capsys=capsys)
    assert code == 1 and "--allow-loss quantise" in err[-1] and "alpha dropped" not in err[-1]
    channels["A"][0, 0] = 0.5
    write_exr(src, channels)
    code, _, err = run("apply", src, "-o", tmp_path / "o.jpg", "--from", FROM, "--to", TO, capsys=capsys)
    assert code == 1 and "--allow-loss alpha,quantise" in err[-1]
