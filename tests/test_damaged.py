"""The OpenEXR project's 185 damaged files (fuzzer and sanitizer cases) through the command line.

Every one must fail cleanly, in real processes: exit status 1 (0 only for a file that happens to be
readable), one line per failure that names the file, no traceback, no ``UnicodeDecodeError`` (the
OpenImageIO binding decodes its messages and names as strict UTF-8: 29 of these files hold other bytes),
and no output or temporary file left behind. The files are tried under their own names (most have no
extension) and under ``NAME.exr`` (what a pipeline or the service's upload would call them, and what
makes OpenImageIO's EXR reader decode them). The service's side of the corpus is tested with the service.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

# shared/data lies beside the checkout (DESIGN.md: never an absolute path)
DAMAGED = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "openexr-images" / "Damaged"
FILES = sorted(p for p in DAMAGED.iterdir() if p.is_file() and p.name != "README.rst") if DAMAGED.is_dir() else []
pytestmark = pytest.mark.skipif(not FILES, reason=f"the damaged OpenEXR corpus is not at {DAMAGED}")
LIGHTS = ("--from", "D65", "--to", "A")


def test_the_corpus_is_complete():
    assert len(FILES) == 185, f"{len(FILES)} files in {DAMAGED}"


@pytest.fixture(scope="module")
def named_exr(tmp_path_factory) -> list[Path]:
    """Each damaged file as NAME.exr (a link to it, or a copy where links cannot be made)."""
    folder = tmp_path_factory.mktemp("damaged")
    links = []
    for path in FILES:
        link = folder / f"{path.name}.exr"
        try:
            link.symlink_to(path)
        except OSError:
            shutil.copyfile(path, link)
        links.append(link)
    return links


def _snapshot(folder: Path) -> dict:
    return {p.name: (p.stat().st_size, p.stat().st_mtime_ns) for p in folder.iterdir()}


def _failures(stderr: str, paths: list[Path]) -> dict[str, list[str]]:
    """The error lines of a batch, by the input they name (the longest name in the line)."""
    names = sorted((p.name for p in paths), key=len, reverse=True)
    found: dict[str, list[str]] = {}
    for line in stderr.splitlines():
        if line.startswith("relight: error: "):
            name = next((n for n in names if n in line), None)
            found.setdefault(name, []).append(line)
    return found


@pytest.mark.parametrize("naming", ["as is", "NAME.exr"])
def test_apply_fails_on_each_damaged_file_in_one_line_and_writes_nothing(naming, named_exr, tmp_path):
    inputs = FILES if naming == "as is" else named_exr
    source_folder = inputs[0].parent
    before = _snapshot(source_folder)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "relight.cli", "apply", *map(str, inputs), "-o", f"{out}/", *LIGHTS, "-q"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert "Traceback" not in res.stderr and "UnicodeDecodeError" not in res.stderr, res.stderr[-3000:]
    summary = res.stderr.strip().splitlines()[-1]
    failures = _failures(res.stderr, inputs)
    assert None not in failures, f"an error line names no input: {failures.get(None)}"
    assert all(len(lines) == 1 for lines in failures.values()), [v for v in failures.values() if len(v) > 1]
    done = sorted(p.name for p in inputs if p.name not in failures)
    assert summary.startswith(f"relight: {len(inputs)} frames: {len(done)} done, {len(inputs) - len(done)} failed")
    assert res.returncode == (1 if len(done) < len(inputs) else 0)
    # the frames relit (none, with OpenImageIO 3.2) have their output; nothing else is left, no temporary
    assert sorted(os.listdir(out)) == done if out.exists() else not done
    assert _snapshot(source_folder) == before
    assert not res.stdout


# One process runs `relight info` on every file in turn through relight.cli.main, each call's output
# captured on its own; a crash or a message OpenImageIO prints itself would show in the process's stderr.
INFO_DRIVER = r"""
import contextlib, io, json, sys
import OpenImageIO as oiio
from relight.cli import main

def header_opens(path):  # what OpenImageIO alone says of the header
    try:
        inp = oiio.ImageInput.open(path)
        if inp is None:
            oiio.geterror()
            return False
    except UnicodeDecodeError:  # the binding's strict decoding of a damaged file's text
        return False
    inp.close()
    return True

results = {}
for path in sys.argv[1:]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(["info", path])
    results[path] = [code, out.getvalue(), err.getvalue(), header_opens(path)]
print(json.dumps(results))
"""


def test_info_fails_on_each_damaged_file_in_one_line(named_exr):
    paths = [*map(str, FILES), *map(str, named_exr)]
    res = subprocess.run([sys.executable, "-c", INFO_DRIVER, *paths], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0 and res.stderr == "", res.stderr[-3000:]
    results = json.loads(res.stdout)
    readable = []
    for path, (code, out, err, header_opens) in results.items():
        name = Path(path).name
        assert "Traceback" not in err and "UnicodeDecodeError" not in err, (path, err)
        if code == 0:  # `relight info` reads headers only: a readable header is described, damaged pixels or not
            by_bindings = "(read by the OpenEXR bindings)" in out  # a header OpenImageIO refuses, the library reads
            assert header_opens or (by_bindings and ("not relit: " in out or "luminance/chroma" in out)), path
            readable.append(name) if header_opens else None
            assert out.startswith(f"{path}: ") and err == "", (path, out, err)
            continue
        lines = err.splitlines()
        assert code == 1 and out == "", (path, code, out)
        assert len(lines) == 1 and lines[0].startswith(f"relight: error: {path}: "), (path, err)
    # With OpenImageIO 3.2, 29 of the files have a header it reads (their damage is in the pixels, which
    # `relight apply` refuses: the test above); update if a reader learns more.
    assert len(readable) == 2 * 29, f"readable now: {readable}"


@pytest.mark.parametrize(
    "name",
    [
        "asan_heap-oob_7efd58fcbf3d_356_668b128c27c62e0d8314c503831fde88_exr",  # not-UTF-8 bytes in the message
        "NULL_pointer",  # a header with empty attribute names
    ],
)
def test_info_in_its_own_process(name, named_exr):
    path = next(p for p in named_exr if p.name == f"{name}.exr")
    res = subprocess.run(
        [sys.executable, "-m", "relight.cli", "info", str(path)], capture_output=True, text=True, timeout=60
    )
    assert res.returncode == 1 and res.stdout == ""
    assert res.stderr.startswith(f"relight: error: {path}: ") and len(res.stderr.splitlines()) == 1, res.stderr
    assert "UnicodeDecodeError" not in res.stderr
