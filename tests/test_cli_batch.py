"""`relight apply` over several files and frame sequences; errors, exit codes, --debug; file safety at the CLI."""

import os
import subprocess
import sys
import warnings

import numpy as np
import OpenImageIO as oiio
import pytest

import relight
from relight import cli
from relight.batch import frames
from relight.batch.executors import Result
from relight.batch.manifest import MANIFEST_NAME
from relight.batch.progress import Progress
from relight.errors import UsageError
from relight.files.task import Task

FROM, TO = "D65", "A"
HEAVY = ("colour", "numba", "OpenImageIO", "PyOpenColorIO", "moderngl", "cv2")


def write_exr(path, pixels, names=("R", "G", "B", "A"), fmt="float", **attributes):
    h, w, n = pixels.shape
    spec = oiio.ImageSpec(w, h, n, fmt)
    spec.channelnames = names
    for key, value in attributes.items():
        spec.attribute(key, value)
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), spec) and out.write_image(np.ascontiguousarray(pixels, np.float32)) and out.close()


def read_parts(path):
    inp = oiio.ImageInput.open(str(path))
    assert inp is not None, oiio.geterror()
    parts, k = [], 0
    while inp.seek_subimage(k, 0):
        spec = oiio.ImageSpec(inp.spec())
        parts.append((spec, inp.read_image(k, 0, 0, spec.nchannels, "float")))
        k += 1
    inp.close()
    return parts


def pixels(path):
    return read_parts(path)[0][1]


@pytest.fixture(scope="module")
def matrix():
    """The relight the CLI must apply to a file without colour metadata (OpenEXR's default: lin_rec709)."""
    return relight.plan_relight(FROM, TO, input_space="lin_rec709").matrix.astype(np.float32)


def expected(before, m):
    out = before.copy()
    out[..., :3] = (before[..., :3].astype(np.float64) @ m.T.astype(np.float64)).astype(np.float32)
    return out


@pytest.fixture
def shot(tmp_path):
    """Five 16x16 float RGBA frames shot.1001.exr .. shot.1005.exr, different content each."""
    rng = np.random.default_rng(7)
    folder = tmp_path / "in"
    folder.mkdir()
    for frame in range(1001, 1006):
        write_exr(folder / f"shot.{frame}.exr", rng.random((16, 16, 4), dtype=np.float32) * 4)
    return folder


def main(*args, capsys=None):
    """relight.cli.main in this process: (exit code, stderr lines)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        code = cli.main([str(a) for a in args])
    err = capsys.readouterr().err if capsys is not None else ""
    return code, [line for line in err.splitlines() if line.strip()]


def run(*args, timeout=300):
    return subprocess.run(
        [sys.executable, "-m", "relight.cli", *map(str, args)], capture_output=True, text=True, timeout=timeout
    )


def listdir(path):
    """The folder's files, less the batch manifest (.relight-manifest.jsonl)."""
    return [name for name in os.listdir(path) if name != MANIFEST_NAME]


def truncate(path):
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


# --- frame numbers and patterns ----------------------------------------------------------------


def test_frames_and_patterns(tmp_path):
    assert frames.parse_frames("1001-1005") == [1001, 1002, 1003, 1004, 1005]
    assert frames.parse_frames("1001-1009x4") == [1001, 1005, 1009]
    assert frames.parse_frames("1,5,7-9,5") == [1, 5, 7, 8, 9]
    for bad in ("", "a-b", "1-5x0", "1-5xq"):  # 9-1 and 1--5 are fileseq ranges (down, to -5)
        with pytest.raises(UsageError):
            frames.parse_frames(bad)
    for text in ("shot.####.exr", "shot.%04d.exr"):
        p = frames.FramePattern.find(str(tmp_path / text))
        assert p.path(7) == str(tmp_path / "shot.0007.exr") and p.path(12345).endswith("shot.12345.exr")
    assert frames.FramePattern.find(str(tmp_path / "shot.%d.exr")).path(7).endswith("shot.7.exr")
    assert frames.FramePattern.find(str(tmp_path / "plain.exr")) is None
    for name in ("shot.0001.exr", "shot.0003.exr", "shot.003.exr", "shot.0002.tif", "other.0004.exr"):
        (tmp_path / name).write_bytes(b"")
    assert frames.FramePattern.find(str(tmp_path / "shot.####.exr")).on_disk() == [1, 3]


# --- batches -----------------------------------------------------------------------------------


def test_pattern_with_frames_and_output_pattern(shot, tmp_path, matrix, capsys):
    out = tmp_path / "out"
    code, err = main(
        "apply", shot / "shot.####.exr", "--frames", "1001-1005", "-o", out / "shot_relit.####.exr",
        "--from", FROM, "--to", TO, capsys=capsys,
    )  # fmt: skip
    assert code == 0, err
    assert sorted(listdir(out)) == [f"shot_relit.{f}.exr" for f in range(1001, 1006)]
    for f in range(1001, 1006):
        before, after = pixels(shot / f"shot.{f}.exr"), pixels(out / f"shot_relit.{f}.exr")
        np.testing.assert_allclose(after, expected(before, matrix), rtol=1e-5, atol=1e-6)
        np.testing.assert_array_equal(after[..., 3], before[..., 3])
    assert err[-1].startswith("relight: 5 frames: 5 done, 0 failed, 0 skipped in ")
    assert sum("wrote" in line for line in err) == 5  # not a terminal: one line per frame


def test_printf_pattern_from_disk_and_every_other_frame(shot, tmp_path, capsys):
    code, err = main("apply", shot / "shot.%04d.exr", "--frames", "1001-1005x2", "-o", f"{tmp_path / 'o'}/",
                     "--from", FROM, "--to", TO, capsys=capsys)  # fmt: skip
    assert code == 0, err
    assert sorted(listdir(tmp_path / "o")) == ["shot.1001.exr", "shot.1003.exr", "shot.1005.exr"]
    code, err = main("apply", shot / "shot.####.exr", "-o", f"{tmp_path / 'all'}/", "--from", FROM, "--to", TO,
                     capsys=capsys)  # fmt: skip
    assert code == 0 and len(listdir(tmp_path / "all")) == 5 and "5 done" in err[-1]


def test_several_inputs_to_a_folder(shot, tmp_path, matrix, capsys):
    inputs = [shot / "shot.1002.exr", shot / "shot.1004.exr"]
    code, err = main("apply", *inputs, "-o", f"{tmp_path / 'relit'}/", "--from", FROM, "--to", TO, capsys=capsys)
    assert code == 0, err
    for src in inputs:
        after = pixels(tmp_path / "relit" / src.name)
        np.testing.assert_allclose(after, expected(pixels(src), matrix), rtol=1e-5, atol=1e-6)
    assert "2 done, 0 failed" in err[-1]
    # several inputs need a folder or a pattern, and an existing output is refused before anything runs
    code, err = main("apply", *inputs, "-o", tmp_path / "one.exr", "--from", FROM, "--to", TO, capsys=capsys)
    assert code == 2 and len(err) == 1 and "folder" in err[0]
    before = {p: p.stat().st_mtime_ns for p in (tmp_path / "relit").iterdir()}
    code, err = main("apply", *inputs, "-o", f"{tmp_path / 'relit'}/", "--from", FROM, "--to", TO, capsys=capsys)
    assert code == 2 and len(err) == 1 and "already exists (and 1 more outputs)" in err[0]
    code, err = main("apply", *inputs, "-o", f"{tmp_path / 'relit'}/", "--from", FROM, "--to", TO,
                     "--skip-existing", capsys=capsys)  # fmt: skip
    assert code == 0 and "0 done, 0 failed, 2 skipped" in err[-1]
    assert before == {p: p.stat().st_mtime_ns for p in (tmp_path / "relit").iterdir()}


def test_jobs_2_gives_identical_outputs(shot, tmp_path, capsys):
    for jobs in (1, 2):
        code, err = main("apply", shot / "shot.####.exr", "--frames", "1001-1005", "-o", f"{tmp_path / f'j{jobs}'}/",
                         "--jobs", jobs, "--from", FROM, "--to", TO, capsys=capsys)  # fmt: skip
        assert code == 0, err
        assert "5 done, 0 failed" in err[-1]
    for f in range(1001, 1006):
        np.testing.assert_array_equal(
            pixels(tmp_path / "j1" / f"shot.{f}.exr"), pixels(tmp_path / "j2" / f"shot.{f}.exr")
        )


@pytest.mark.parametrize("jobs", [1, 2])
def test_a_corrupt_frame_is_reported_and_the_others_finish(shot, tmp_path, capsys, jobs):
    truncate(shot / "shot.1003.exr")
    out = tmp_path / "out"
    code, err = main("apply", shot / "shot.####.exr", "--frames", "1001-1005", "-o", out / "r.####.exr",
                     "--jobs", jobs, "--from", FROM, "--to", TO, capsys=capsys)  # fmt: skip
    assert code == 1
    errors = [line for line in err if line.startswith("relight: error:")]
    assert len(errors) == 1 and "shot.1003.exr" in errors[0]
    assert not any("Traceback" in line for line in err)
    assert sorted(listdir(out)) == [f"r.{f}.exr" for f in (1001, 1002, 1004, 1005)]  # no partial, no temp
    assert "4 done, 1 failed, 0 skipped" in err[-1]


def test_missing_frames_fail_and_fail_fast_stops(shot, tmp_path, capsys):
    out = tmp_path / "out"
    code, err = main("apply", shot / "shot.####.exr", "--frames", "999-1002", "-o", out / "r.####.exr",
                     "--from", FROM, "--to", TO, capsys=capsys)  # fmt: skip
    assert code == 1 and "2 done, 2 failed" in err[-1]
    assert sum("no such file" in line for line in err) == 2
    truncate(shot / "shot.1002.exr")
    code, err = main("apply", shot / "shot.####.exr", "--frames", "1001-1005", "-o", out / "f.####.exr",
                     "--fail-fast", "--from", FROM, "--to", TO, capsys=capsys)  # fmt: skip
    assert code == 1
    assert sorted(p for p in os.listdir(out) if p.startswith("f.")) == ["f.1001.exr"]
    assert "1 done, 1 failed, 0 skipped, 3 not run (--fail-fast)" in err[-1]


def test_debug_shows_the_traceback_and_the_default_does_not(shot, tmp_path):
    truncate(shot / "shot.1002.exr")
    args = [
        "apply",
        shot / "shot.####.exr",
        "--frames",
        "1001-1002",
        "-o",
        f"{tmp_path / 'o'}/",
        "--from",
        FROM,
        "--to",
        TO,
    ]
    res = run(*args)
    assert res.returncode == 1 and "Traceback" not in res.stderr and "1 done, 1 failed" in res.stderr
    res = run("--debug", *args, "--overwrite")
    assert res.returncode == 1 and "Traceback" in res.stderr and "relight/files/stream.py" in res.stderr
    res = run("apply", tmp_path / "none.exr", "-o", tmp_path / "x.exr", "--from", FROM, "--to", TO)
    assert res.returncode == 1 and res.stderr.count("\n") == 1 and "none.exr: no such file" in res.stderr
    res = run("apply", tmp_path / "none.exr", "-o", tmp_path / "x.exr", "--from", FROM, "--to", TO, "--debug")
    assert res.returncode == 1 and "Traceback" in res.stderr and res.stderr.strip().endswith("no such file")


def test_progress_on_a_terminal_is_one_line_updated_in_place():
    class Tty:
        text = ""

        def isatty(self):
            return True

        def write(self, s):
            Tty.text += s

        def flush(self):
            pass

    progress = Progress(3, Tty())
    for k in range(3):
        progress.update(Result(Task(k, f"in.{k}.exr", f"out.{k}.exr"), ok=k != 1, message="in.1.exr: bad"))
    progress.finish("relight: 3 frames: 2 done, 1 failed, 0 skipped in 0.01 s")
    assert "\r" in Tty.text and "3/3" in Tty.text and "frames/s" in Tty.text and "ETA" in Tty.text
    lines = Tty.text.split("\n")
    assert any(line.endswith("relight: error: in.1.exr: bad") for line in lines)
    assert lines[-2].endswith("2 done, 1 failed, 0 skipped in 0.01 s") and "wrote" not in Tty.text


# --- a multi-part EXR with data channels and an AOV layer --------------------------------------


def test_multipart_exr_keeps_data_channels_and_relights_both_colour_groups(tmp_path, matrix, capsys):
    rng = np.random.default_rng(3)
    src, dst = tmp_path / "multi.exr", tmp_path / "multi_relit.exr"
    rec709 = (0.64, 0.33, 0.30, 0.60, 0.15, 0.06, 0.3127, 0.3290)
    beauty = oiio.ImageSpec(16, 16, 5, "half")
    beauty.channelnames = ("R", "G", "B", "A", "Z")
    beauty.channelformats = ("half", "half", "half", "half", "float")
    aov = oiio.ImageSpec(16, 16, 4, "half")
    aov.channelnames = ("diffuse.R", "diffuse.G", "diffuse.B", "id")
    aov.channelformats = ("half", "half", "half", "float")
    for spec, name in ((beauty, "beauty"), (aov, "aov")):
        spec.attribute("name", name)
        spec.attribute("compression", "zip")
        spec.attribute("chromaticities", oiio.TypeDesc("float[8]"), rec709)
        spec.attribute("studio:shot", "sq010_sh020")
    data = [rng.random((16, 16, 5), dtype=np.float32) * 8, rng.random((16, 16, 4), dtype=np.float32) * 2]
    data[0][0, 0, 4] = 1e30  # a depth value no half could hold: Z must stay float
    out = oiio.ImageOutput.create(str(src))
    assert out.open(str(src), (beauty, aov))
    assert out.write_image(data[0])
    assert out.open(str(src), aov, "AppendSubimage") and out.write_image(data[1]) and out.close()

    code, err = main("apply", src, "-o", dst, "--from", FROM, "--to", TO, capsys=capsys)
    assert code == 0 and err == []
    before, after = read_parts(src), read_parts(dst)
    assert len(after) == 2
    for (spec_in, px_in), (spec_out, px_out) in zip(before, after, strict=True):
        names = list(spec_in.channelnames)  # in the file's order, which OpenEXR chooses
        prefix = "diffuse." if "diffuse.R" in names else ""
        rgb = [names.index(prefix + c) for c in "RGB"]
        rest = [i for i in range(len(names)) if i not in rgb]
        assert len(rgb) == 3 and len(rest) == (2 if "Z" in names else 1)
        assert spec_out.channelnames == spec_in.channelnames
        assert tuple(map(str, spec_out.channelformats)) == tuple(map(str, spec_in.channelformats))
        assert spec_out.getattribute("name") == spec_in.getattribute("name")
        assert spec_out.getattribute("compression") == "zip"
        assert spec_out.getattribute("studio:shot") == "sq010_sh020"
        np.testing.assert_array_equal(px_out[..., rest].view(np.uint32), px_in[..., rest].view(np.uint32))
        want = relight.apply_matrix(np.ascontiguousarray(px_in[..., rgb]), matrix).astype(np.float16)
        np.testing.assert_allclose(px_out[..., rgb], want.astype(np.float32), rtol=1e-3, atol=1e-3)
        assert not np.allclose(px_out[..., rgb], px_in[..., rgb], rtol=1e-2)  # it was relit
        assert spec_out.getattribute("colorInteropID") == "lin_rec709_scene"
        # kept beside the colorInteropID they agree with, for readers that ignore the ID
        np.testing.assert_allclose(spec_out.getattribute("chromaticities"), rec709, atol=1e-6)
        assert spec_out.getattribute("relight:method") == "bilinear"
        assert spec_out.getattribute("relight:space") == "Linear Rec.709 (sRGB)"
        assert spec_out.getattribute("relight:to").startswith("A ")
    assert after[0][1][0, 0, 4] == np.float32(1e30)


# --- bad inputs ---------------------------------------------------------------------------------


def _bad_input(kind, tmp_path):
    good = tmp_path / "good.exr"
    write_exr(good, np.full((16, 16, 4), 0.5, np.float32))
    path, extra, out = good, [], tmp_path / "out.exr"
    if kind == "missing file":
        path = tmp_path / "missing.exr"
    elif kind == "not an image":
        path = tmp_path / "notes.exr"
        path.write_text("this is not an image\n")
    elif kind == "truncated EXR":
        path = tmp_path / "truncated.exr"
        write_exr(path, np.random.default_rng(1).random((64, 64, 4), dtype=np.float32))
        truncate(path)
    elif kind == "one-channel image":
        path = tmp_path / "mask.exr"
        write_exr(path, np.ones((16, 16, 1), np.float32), names=("Z",))  # Y alone would be a luminance image
    elif kind == "same path in and out":
        out = good
    else:
        extra = {
            "unknown space": ["--space", "lin_nowhere"],
            "unknown input space": ["--input-space", "nowhere"],
            "unknown illuminant": ["--to", "nowhere"],
            "unknown method": ["--method", "magic"],
        }[kind]
    return path, out, ["--from", FROM, "--to", TO, *extra]


BAD = {
    "missing file": (1, "no such file"),
    "not an image": (1, "not an image"),
    "truncated EXR": (1, "truncated.exr"),
    "one-channel image": (1, "no colour channels"),
    "unknown space": (2, "unknown colour space"),
    "unknown input space": (2, "unknown input colour space"),
    "unknown illuminant": (2, "unknown illuminant"),
    "unknown method": (2, "unknown method"),
    "same path in and out": (2, "the output is the input"),
}


@pytest.mark.parametrize("kind", list(BAD))
def test_bad_inputs_are_one_line_leave_no_output_and_keep_the_input(kind, tmp_path, capsys):
    path, out, options = _bad_input(kind, tmp_path)
    files = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    code, err = main("apply", path, "-o", out, *options, capsys=capsys)
    status, words = BAD[kind]
    assert code == status and len(err) == 1, err
    assert err[0].startswith("relight: error: ") and words in err[0] and "Traceback" not in err[0]
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == files  # no output, no temp, input unchanged


def test_bad_inputs_in_a_real_process_and_usage_errors(tmp_path):
    path, out, options = _bad_input("truncated EXR", tmp_path)
    res = run("apply", path, "-o", out, *options)
    assert res.returncode == 1 and len(res.stderr.splitlines()) == 1 and not out.exists()
    res = run("apply", path, "--to", "A")  # argparse: also one line, exit 2
    assert res.returncode == 2 and len(res.stderr.splitlines()) == 1 and "required" in res.stderr
    res = run("apply", path, "-o", out, "--from", "A", "--to", "D65", "--frames", "1-5")
    assert res.returncode == 2 and len(res.stderr.splitlines()) == 1 and "frame pattern" in res.stderr


def test_same_path_with_overwrite_relights_in_place(tmp_path, matrix, capsys):
    path = tmp_path / "f.exr"
    write_exr(path, np.random.default_rng(2).random((16, 16, 4), dtype=np.float32))
    before = pixels(path)
    code, err = main("apply", path, "-o", path, "--overwrite", "--from", FROM, "--to", TO, capsys=capsys)
    assert code == 0 and err == [] and os.listdir(tmp_path) == ["f.exr"]
    np.testing.assert_allclose(pixels(path), expected(before, matrix), rtol=1e-5, atol=1e-6)


# --- atomicity ----------------------------------------------------------------------------------


def test_a_failure_mid_write_leaves_no_output(shot, tmp_path, monkeypatch, capsys):
    import relight.files.commit as rcommit

    real, calls = rcommit._fsync, []

    def failing(path, **kwargs):  # called once the temporary file is written, before it is renamed
        if kwargs.get("directory"):
            return real(path, **kwargs)
        calls.append(path)
        if len(calls) == 2:
            raise OSError(28, "No space left on device")  # named after the frame's output
        return real(path, **kwargs)

    monkeypatch.setattr(rcommit, "_fsync", failing)
    out = tmp_path / "out"
    code, err = main("apply", shot / "shot.####.exr", "--frames", "1001-1003", "-o", out / "r.####.exr",
                     "--from", FROM, "--to", TO, capsys=capsys)  # fmt: skip
    assert code == 1 and "2 done, 1 failed" in err[-1]
    assert any("r.1002.exr: No space left on device" in line for line in err)
    assert sorted(listdir(out)) == ["r.1001.exr", "r.1003.exr"]  # no partial file, no temporary file
    calls.clear()
    calls.append("skip")  # the next call fails: a single file
    code, err = main("apply", shot / "shot.1001.exr", "-o", tmp_path / "single.exr", "--from", FROM, "--to", TO,
                     capsys=capsys)  # fmt: skip
    assert code == 1 and len(err) == 1 and "No space left" in err[0]
    assert not (tmp_path / "single.exr").exists() and not [p for p in tmp_path.iterdir() if ".tmp" in p.name]


# --- a fast --help ------------------------------------------------------------------------------


def test_help_imports_no_heavy_module():
    code = (
        "import io, sys, contextlib\n"
        "import relight.cli\n"
        "parser = relight.cli.build_parser()\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        "    for argv in (['--help'], ['apply', '--help']):\n"
        "        try:\n"
        "            relight.cli.main(argv)\n"
        "        except SystemExit:\n"
        "            pass\n"
        f"print(sorted(m for m in sys.modules if m.split('.')[0] in {HEAVY!r}))\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "[]"
