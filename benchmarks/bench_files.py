"""File-to-file benchmark: `relight apply` against `oiiotool --ccmatrix` and `ocioconvert --lut` (the
exported CLF) on 3840x2160 RGB EXRs, half and float, uncompressed, ZIP and PIZ.

    python benchmarks/bench_files.py [--repeats 5] [--workdir DIR]

The frame is the bundled example photograph (relight/data/examples/MtTamWest.exr) cropped to 16:9 and
upscaled to 3840x2160 (OIIO's default resize filter), with 1% multiplicative Gaussian grain (seed 2004)
so that it compresses like a real 4K plate rather than a smooth upscale; written as half and as float
RGB, with no compression, ZIP and PIZ.

Every tool applies the same relight, the paper's section 7.2 (bilinear, lin_rec709, blue sky
0.4,0.9,1.0 to yellow 1.0,0.9,0.1): oiiotool as its 3x3 matrix transposed (it multiplies row vectors),
ocioconvert as the CLF that `relight ocio export` writes. Before anything is timed every output is
compared with relight's to one ulp of the pixel type, and its pixel type and compression checked (a
tool that changes them is named in a "check" line).

Timed, interleaved (tool order reverses every round), each a fresh process:
- `relight apply IN -o OUT --from ... --to ... --overwrite` (the whole CLI process);
- `oiiotool IN --ccmatrix M -o OUT`;
- `ocioconvert --bitdepth half|float --lut relight.clf IN OUT`;
- a phase child: the steps of `relight apply`'s whole-image path (relight.batch: read, plan, relight,
  write; the path of files that cannot be streamed) in a fresh process with a clock around each.
Peak memory is each child's resident high-water mark (GNU time %M), against the decoded image
(3840*2160*3 float32, the array relight holds) and against an import-only child's baseline.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

W, H = 3840, 2160
SOURCE, TARGET = "0.4,0.9,1.0", "1.0,0.9,0.1"
COMPRESSIONS = ("none", "zip", "piz")
TOOLS = ("relight", "oiiotool", "ocioconvert")
PIXEL_TYPES = ("half", "float")
FRAMES = tuple(f"{t} {c}" for t in PIXEL_TYPES for c in COMPRESSIONS)  # "half zip", ...

PHASE_CHILD = r"""
import json, sys, time
t = [time.perf_counter()]
import numpy, OpenImageIO
t.append(time.perf_counter())
from relight.batch import Planner, Settings
from relight.io import colour_channel_groups, read_image, write_image
t.append(time.perf_counter())
image = read_image(sys.argv[1])
t.append(time.perf_counter())
planner = Planner(Settings(sys.argv[3], sys.argv[4]))
space, reason = planner.space_of(image.parts[0].spec, image.format_name, sys.argv[1])
recipe = planner.recipe(space, reason, image.parts[0].pixels.shape[:2])
t.append(time.perf_counter())
for part in image.parts:
    for _, idx in colour_channel_groups(part.spec):
        recipe.apply(part.pixels, idx)
t.append(time.perf_counter())
write_image(sys.argv[2], image, overwrite=True, color_interop_id=recipe.interop, attributes=recipe.attributes)
t.append(time.perf_counter())
names = ["import numpy+oiio", "import relight", "read", "plan", "relight", "write"]
print(json.dumps({k: t[i + 1] - t[i] for i, k in enumerate(names)}))
"""

# Fresh-process costs that do not depend on the frame; the last two are what relight apply avoids paying
# for RGB lights (coefficients from the shipped table; the matrix applied with numpy).
FIXED_CHILDREN = (
    "import numpy, OpenImageIO, relight.cli",
    "import colour",
    "import numba",
)


def run_child(argv: list[str]) -> tuple[float, int, str]:
    """Run a process; return its wall time (s), its peak RSS (bytes) and its stdout.

    The peak RSS comes from GNU time (``/usr/bin/time -f %M``): a child forked from this (large) process
    inherits its high-water mark on Linux, so the rusage of a direct child would report ours. The wall
    time is that of the whole command including the small ``time`` wrapper.
    """
    with tempfile.NamedTemporaryFile("r", suffix=".rss") as rss:
        t = time.perf_counter()
        proc = subprocess.run(["/usr/bin/time", "-f", "%M", "-o", rss.name, *argv], capture_output=True)
        wall = time.perf_counter() - t
        if proc.returncode:
            raise RuntimeError(f"{argv[0]} failed ({proc.returncode}): {proc.stderr.decode(errors='replace').strip()}")
        peak_kib = int(rss.read().split()[-1])
    return wall, peak_kib * 1024, proc.stdout.decode()


def make_frame(folder: Path) -> dict[str, Path]:
    import numpy as np
    import OpenImageIO as oiio

    from relight.example import example_file

    buf = oiio.ImageBuf(str(example_file()))
    spec = buf.spec()
    crop_h = round(spec.width * 9 / 16)
    y0 = (spec.height - crop_h) // 2
    roi = oiio.ROI(0, spec.width, y0, y0 + crop_h, 0, 1, 0, 3)
    cropped = oiio.ImageBufAlgo.cut(buf, roi=roi)
    big = oiio.ImageBufAlgo.resize(cropped, roi=oiio.ROI(0, W, 0, H, 0, 1, 0, 3))
    px = big.get_pixels(oiio.FLOAT).reshape(H, W, 3)
    rng = np.random.default_rng(2004)
    px = np.maximum(px, 0) * (1 + 0.01 * rng.standard_normal(px.shape, dtype=np.float32))
    px = np.ascontiguousarray(px, dtype=np.float32)
    paths = {}
    for frame in FRAMES:
        ptype, comp = frame.split()
        out_spec = oiio.ImageSpec(W, H, 3, ptype)
        out_spec.channelnames = ("R", "G", "B")
        out_spec.attribute("compression", comp)
        path = folder / f"frame_{ptype}_{comp}.exr"
        out = oiio.ImageOutput.create(str(path))
        if not (out.open(str(path), out_spec) and out.write_image(px)):
            raise RuntimeError(out.geterror())
        out.close()
        paths[frame] = path
    return paths


def relight_matrix():
    from relight.engine import plan_relight

    return plan_relight(SOURCE, TARGET, space="lin_rec709", method="bilinear", input_space="lin_rec709").matrix


def cli_argv(src: Path, dst: Path) -> list[str]:
    exe = shutil.which("relight") or sys.executable
    pre = [] if exe != sys.executable else ["-m", "relight.cli"]
    return [exe, *pre, "apply", str(src), "-o", str(dst), "--from", SOURCE, "--to", TARGET, "--overwrite"]


def export_clf(folder: Path) -> Path:
    """The same relight as an OCIO CLF, exported by relight itself."""
    out = folder / "ocio"
    subprocess.run(
        [*cli_argv(Path("x"), Path("y"))[:1], "ocio", "export", "--from", SOURCE, "--to", TARGET,
         "--space", "lin_rec709", "--name", "bench", "-o", str(out)],
        check=True, capture_output=True,
    )  # fmt: skip
    return out / "bench.clf"


def ocioconvert_argv(src: Path, dst: Path, clf: Path, ptype: str) -> list[str]:
    return ["ocioconvert", "--bitdepth", ptype, "--lut", str(clf), str(src), str(dst)]


def oiio_argv(src: Path, dst: Path, m) -> list[str]:
    values = ",".join(repr(float(v)) for v in m.T.ravel())  # --ccmatrix: row vectors, so M transposed
    return ["oiiotool", str(src), "--ccmatrix", values, "-o", str(dst)]


def tool_argv(tool: str, src: Path, dst: Path, frame: str, m, clf: Path) -> list[str]:
    if tool == "relight":
        return cli_argv(src, dst)
    if tool == "oiiotool":
        return oiio_argv(src, dst, m)
    return ocioconvert_argv(src, dst, clf, frame.split()[0])


def verify(paths: dict, folder: Path, m, clf: Path) -> list[str]:
    """Every tool's output agrees with relight's to one ulp of the pixel type; pixel type and compression."""
    import numpy as np
    import OpenImageIO as oiio

    notes = []
    for frame, src in paths.items():
        ptype, comp = frame.split()
        got = {}
        for tool in TOOLS:
            out = folder / f"check_{tool}.exr"
            run_child(tool_argv(tool, src, out, frame, m, clf))
            inp = oiio.ImageInput.open(str(out))
            spec = inp.spec()
            got[tool] = inp.read_image(0, 0, 0, 3, "float").reshape(H, W, 3)
            kept = str(spec.format) == ptype and spec.getattribute("compression") == comp
            inp.close()
            out.unlink()
            if not kept:
                notes.append(f"{frame}: {tool} wrote {spec.format} {spec.getattribute('compression')}")
        # half: one ulp of the value; float: float32 rounding of a 3-term sum, 4 ulps of the pixel's largest
        # channel (the tools sum in different orders, and near-zero results come from cancellation)
        ref = got["relight"]
        scale = np.abs(ref) if ptype == "half" else np.abs(ref).max(axis=-1, keepdims=True)
        tol = np.maximum(scale, 2**-14) * (2**-10 if ptype == "half" else 2**-21)
        for tool in TOOLS[1:]:
            bad = int((np.abs(ref - got[tool]) > tol).sum())
            if bad:
                raise SystemExit(f"{frame}: relight and {tool} differ by more than the tolerance at {bad} values")
        what = "one half ulp" if ptype == "half" else "4 float ulps of each pixel's largest channel"
        notes.append(f"{frame}: every tool agrees with relight to {what}")
    return notes


def median(xs):
    return statistics.median(xs)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--workdir", help="where the frames go (default: a temporary folder, removed after)")
    args = ap.parse_args()

    import numpy as np
    import OpenImageIO as oiio

    folder = Path(args.workdir or tempfile.mkdtemp(prefix="relight-bench-"))
    folder.mkdir(parents=True, exist_ok=True)
    try:
        paths = make_frame(folder)
        m = relight_matrix()
        clf = export_clf(folder)
        decoded = W * H * 3 * 4
        oiio_version = subprocess.run(["oiiotool", "--version"], capture_output=True, text=True).stdout.strip()
        print(
            f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} logical cores, "
            f"Python {platform.python_version()}, numpy {np.__version__}, OpenImageIO {oiio.__version__}, "
            f"oiiotool {oiio_version}; OIIO threads {oiio.get_int_attribute('threads')}, "
            f"exr_threads {oiio.get_int_attribute('exr_threads')}"
        )
        print(
            f"Frames: {W}x{H} RGB; sizes "
            + ", ".join(f"{c} {p.stat().st_size / 2**20:.1f} MiB" for c, p in paths.items())
        )
        git = subprocess.run(
            ["git", "-C", str(Path(__file__).parent), "describe", "--always", "--dirty"], capture_output=True, text=True
        )
        print(f"relight: {shutil.which('relight')} (git {git.stdout.strip() or 'unknown'})")
        print("Matrix (column vectors):", np.array2string(m, precision=6, separator=", ").replace("\n", ""))
        for note in verify(paths, folder, m, clf):
            print("check:", note)

        base_wall, base_rss, _ = run_child([sys.executable, "-c", "import numpy, OpenImageIO, relight.cli"])
        _, help_rss, _ = run_child([*cli_argv(Path("x"), Path("y"))[:1], "--help"])

        fixed = {code: ([], []) for code in FIXED_CHILDREN}
        runs = {f: {**{t: [] for t in TOOLS}, "phases": []} for f in FRAMES}
        rss = {f: {t: [] for t in TOOLS} for f in FRAMES}
        for rep in range(args.repeats):
            for frame in FRAMES:
                src = paths[frame]
                order = TOOLS if rep % 2 == 0 else TOOLS[::-1]
                for tool in order:
                    wall, peak, _ = run_child(tool_argv(tool, src, folder / f"out_{tool}.exr", frame, m, clf))
                    runs[frame][tool].append(wall)
                    rss[frame][tool].append(peak)
                _, _, out = run_child(
                    [sys.executable, "-c", PHASE_CHILD, str(src), str(folder / "out_phase.exr"), SOURCE, TARGET]
                )
                runs[frame]["phases"].append(json.loads(out))
            for code in FIXED_CHILDREN:
                wall, peak, _ = run_child([sys.executable, "-c", code])
                fixed[code][0].append(wall)
                fixed[code][1].append(peak)

        print()
        print(f"Medians of {args.repeats} interleaved rounds (s):")
        print()
        print(
            "| frame | relight apply (CLI) | oiiotool --ccmatrix | ocioconvert --lut (CLF) "
            "| oiiotool / relight | ocioconvert / relight | peak RSS relight (× decoded) | oiiotool | ocioconvert |"
        )
        print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
        for frame in FRAMES:
            r, o, c = (median(runs[frame][t]) for t in TOOLS)
            pr, po, pc = (max(rss[frame][t]) for t in TOOLS)
            print(
                f"| {frame} | {r:.3f} | {o:.3f} | {c:.3f} | {o / r:.2f} | {c / r:.2f} "
                f"| {pr / 2**20:.0f} MiB ({pr / decoded:.2f}×; {(pr - base_rss) / decoded:.2f}× above imports) "
                f"| {po / 2**20:.0f} MiB | {pc / 2**20:.0f} MiB |"
            )
        print()
        print(
            f"Decoded image {decoded / 2**20:.1f} MiB (float32 RGB); import-only child peak RSS "
            f"{base_rss / 2**20:.0f} MiB (python -c 'import numpy, OpenImageIO, relight.cli', {base_wall:.3f} s); "
            f"`relight --help` peak RSS {help_rss / 2**20:.0f} MiB."
        )
        print()
        print("Fixed costs of a fresh process (medians over the rounds; wall s of the whole child, peak RSS):")
        print()
        print("| child | wall s | peak RSS MiB |")
        print("|---|---:|---:|")
        for name, (walls, peaks) in fixed.items():
            print(f"| `{name}` | {median(walls):.3f} | {max(peaks) / 2**20:.0f} |")
        print()
        print(
            "Where the time goes on the whole-image path (files that cannot be streamed; "
            "phase child: a fresh process, medians, s):"
        )
        print()
        keys = list(runs[FRAMES[0]]["phases"][0])
        print("| frame | " + " | ".join(keys) + " | sum |")
        print("|---|" + "---:|" * (len(keys) + 1))
        for frame in FRAMES:
            ph = runs[frame]["phases"]
            meds = [median([p[k] for p in ph]) for k in keys]
            print(f"| {frame} | " + " | ".join(f"{v:.3f}" for v in meds) + f" | {sum(meds):.3f} |")
    finally:
        if not args.workdir:
            shutil.rmtree(folder, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
