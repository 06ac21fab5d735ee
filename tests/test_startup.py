"""What a one-file ``relight apply`` loads, and where numba keeps its cache.

A one-file apply with a shipped matrix (bilinear, the default config's spaces) must not import
colour-science, scipy, numba or OpenCV at all: each costs more start-up than the frame's own work
(docs/benchmarks.md); nor fileseq, whose parser (30 ms to import) only a pattern or --frames needs.
Checked by the modules present in a fresh process, never by time. numba's cache (``cache=True``
kernels) goes to a user folder, never beside the package's modules, where an editable install would
shadow it.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import OpenImageIO as oiio
import pytest

ROOT = Path(__file__).resolve().parents[1]
LAZY = ("colour", "scipy", "numba", "cv2", "matplotlib", "moderngl", "fileseq")

APPLY = r"""
import json, sys
from relight.cli import main
try:
    code = main(sys.argv[1:])
except SystemExit as exc:
    code = exc.code
print(json.dumps({"code": code, "modules": sorted({m.split(".")[0] for m in sys.modules})}))
"""


def write(path: Path, ptype: str = "half", compression: str = "none", channels=("R", "G", "B")) -> Path:
    spec = oiio.ImageSpec(32, 24, len(channels), ptype)
    spec.channelnames = channels
    spec.attribute("compression", compression)
    out = oiio.ImageOutput.create(str(path))
    pixels = np.random.default_rng(1).uniform(0, 2, (24, 32, len(channels))).astype(np.float32)
    assert out.open(str(path), spec) and out.write_image(pixels)
    out.close()
    return path


def modules_of_apply(*args) -> set[str]:
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    res = subprocess.run([sys.executable, "-c", APPLY, "apply", *map(str, args)], capture_output=True, text=True,
                         timeout=120, env=env)  # fmt: skip
    assert res.returncode == 0, res.stderr
    report = json.loads(res.stdout.strip().splitlines()[-1])
    assert report["code"] == 0, res.stderr
    return set(report["modules"])


@pytest.mark.parametrize(
    "kind",
    [("half", "none", ("R", "G", "B")), ("half", "zip", ("R", "G", "B", "A")), ("float", "piz", ("R", "G", "B"))],
    ids=["half-none", "half-zip-rgba", "float-piz"],
)
def test_a_one_file_apply_imports_no_colour_scipy_or_numba(tmp_path, kind):
    ptype, compression, channels = kind
    src = write(tmp_path / "in.exr", ptype, compression, channels)
    loaded = modules_of_apply(src, "-o", tmp_path / "out.exr", "--from", "0.4,0.9,1.0", "--to", "1.0,0.9,0.1")
    assert (tmp_path / "out.exr").is_file()
    assert not loaded & set(LAZY), sorted(loaded & set(LAZY))
    assert "OpenImageIO" in loaded  # the check sees what the apply imported


@pytest.mark.parametrize("method", ["classical", "bilinear:learned", "cat:learned"])
def test_methods_with_shipped_tables_need_no_colour_science_either(tmp_path, method):
    """Lights as RGB triples: these methods' matrices come from relight's shipped tables. (Lights by name,
    cat:bradford and auto load colour-science for its spectra and adaptation: docs/benchmarks.md.)"""
    src = write(tmp_path / "in.exr")
    loaded = modules_of_apply(src, "-o", tmp_path / "out.exr", "--from", "0.4,0.9,1.0", "--to", "1.0,0.9,0.1",
                              "--method", method)  # fmt: skip
    assert not loaded & set(LAZY), sorted(loaded & set(LAZY))


@pytest.mark.parametrize("ptype", ["float", "half"])
def test_a_batch_loads_numba_for_half_frames_only(tmp_path, ptype):
    """A batch long enough for the compiled half kernel loads numba at its first half frame: a batch of
    float frames (relit by numpy in float32) never pays numba's start or memory."""
    from relight.batch.executors import COMPILE_FROM_FRAMES

    for n in range(1, COMPILE_FROM_FRAMES + 1):
        write(tmp_path / f"in.{n:04d}.exr", ptype)
    loaded = modules_of_apply(tmp_path / "in.####.exr", "-o", tmp_path / "out.####.exr", "--from", "0.4,0.9,1.0",
                              "--to", "1.0,0.9,0.1", "--jobs", "1", "-q")  # fmt: skip
    assert len(list(tmp_path.glob("out.*.exr"))) == COMPILE_FROM_FRAMES
    assert ("numba" in loaded) == (ptype == "half")


def test_numba_caches_outside_the_package(tmp_path):
    """With no NUMBA_CACHE_DIR, relight's kernels cache under the user's cache folder, and nothing new
    appears beside relight's modules."""
    pytest.importorskip("numba")
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["XDG_CACHE_HOME"] = str(tmp_path / "cache")
    package = ROOT / "relight"
    before = {p for p in package.rglob("*") if p.suffix in (".nbi", ".nbc")}
    code = (
        "import os, numpy as np\n"
        "from relight.maths import kernels\n"  # a cached kernel any CPU compiles (the half one needs F16C)
        "kernels.apply_matrix(np.ones((4, 3)), np.eye(3), np.empty((4, 3)))\n"
        "import numba\n"
        "print(os.environ['NUMBA_CACHE_DIR'], numba.config.CACHE_DIR)\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, env=env)
    assert res.returncode == 0, res.stderr
    folder = str(tmp_path / "cache" / "relight" / "numba")
    assert res.stdout.split() == [folder, folder]
    assert list((tmp_path / "cache").rglob("*.nbi"))  # the kernels' index is in the user folder
    after = {p for p in package.rglob("*") if p.suffix in (".nbi", ".nbc")}
    assert after == before


def test_a_set_numba_cache_dir_is_kept(tmp_path):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "mine"))
    code = "import os; from relight.maths import numba_cache; print(numba_cache.configure())"
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, env=env)
    assert res.returncode == 0 and res.stdout.strip() == str(tmp_path / "mine")
