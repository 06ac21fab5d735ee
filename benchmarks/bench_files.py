"""File-to-file benchmark: `relight apply` against `oiiotool --ccmatrix` on a 3840x2160 half RGB EXR.

    python benchmarks/bench_files.py [--repeats 5] [--workdir DIR] [--markdown]

The frame is the bundled example photograph (relight/data/examples/MtTamWest.exr) cropped to 16:9 and
upscaled to 3840x2160 (OIIO's default resize filter), with 1% multiplicative Gaussian grain (seed 2004)
so that it compresses like a real 4K plate rather than a smooth upscale; written as half RGB with no
compression, ZIP and PIZ.

Both tools get the same 3x3 matrix, the paper's section 7.2 relight (bilinear, lin_rec709, blue sky
0.4,0.9,1.0 to yellow 1.0,0.9,0.1); oiiotool takes it transposed (row vectors). Before anything is
timed the two outputs are compared to half precision and their compression and pixel type checked.

Timed, interleaved (tool order alternates every round), each a fresh process:
- `relight apply IN -o OUT --from ... --to ... --overwrite` (the whole CLI process);
- `oiiotool IN --ccmatrix M -o OUT`;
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
    for comp in COMPRESSIONS:
        out_spec = oiio.ImageSpec(W, H, 3, "half")
        out_spec.channelnames = ("R", "G", "B")
        out_spec.attribute("compression", comp)
        path = folder / f"frame_{comp}.exr"
        out = oiio.ImageOutput.create(str(path))
        if not (out.open(str(path), out_spec) and out.write_image(px)):
            raise RuntimeError(out.geterror())
        out.close()
        paths[comp] = path
    return paths


def relight_matrix():
    from relight.engine import plan_relight

    return plan_relight(SOURCE, TARGET, space="lin_rec709", method="bilinear", input_space="lin_rec709").matrix


def cli_argv(src: Path, dst: Path) -> list[str]:
    exe = shutil.which("relight") or sys.executable
    pre = [] if exe != sys.executable else ["-m", "relight.cli"]
    return [exe, *pre, "apply", str(src), "-o", str(dst), "--from", SOURCE, "--to", TARGET, "--overwrite"]


def oiio_argv(src: Path, dst: Path, m) -> list[str]:
    values = ",".join(repr(float(v)) for v in m.T.ravel())  # --ccmatrix: row vectors, so M transposed
    return ["oiiotool", str(src), "--ccmatrix", values, "-o", str(dst)]


def verify(paths: dict, folder: Path, m) -> list[str]:
    import numpy as np
    import OpenImageIO as oiio

    notes = []
    for comp, src in paths.items():
        a, b = folder / f"check_relight_{comp}.exr", folder / f"check_oiio_{comp}.exr"
        run_child(cli_argv(src, a))
        run_child(oiio_argv(src, b, m))
        got = {}
        for name, path in (("relight", a), ("oiiotool", b)):
            inp = oiio.ImageInput.open(str(path))
            s = inp.spec()
            got[name] = inp.read_image(0, 0, 0, 3, "float").reshape(H, W, 3)
            fmt, c = str(s.format), s.getattribute("compression")
            inp.close()
            if fmt != "half" or c != comp:
                raise SystemExit(f"{name} wrote {fmt} {c} for a half {comp} input")
        ra, rb = got["relight"], got["oiiotool"]
        tol = np.maximum(np.abs(rb), 2**-14) * 2**-10  # one half ulp (relative 2^-10; subnormal floor)
        bad = np.abs(ra - rb) > tol
        if bad.any():
            raise SystemExit(f"{comp}: relight and oiiotool differ by more than one half ulp at {bad.sum()} values")
        same = float(np.mean(ra == rb))
        notes.append(f"{comp}: outputs agree within one half ulp everywhere; bit-identical values {same:.2%}")
        a.unlink()
        b.unlink()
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
        decoded = W * H * 3 * 4
        oiio_version = subprocess.run(["oiiotool", "--version"], capture_output=True, text=True).stdout.strip()
        print(
            f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} logical cores, "
            f"Python {platform.python_version()}, numpy {np.__version__}, OpenImageIO {oiio.__version__}, "
            f"oiiotool {oiio_version}; OIIO threads {oiio.get_int_attribute('threads')}, "
            f"exr_threads {oiio.get_int_attribute('exr_threads')}"
        )
        print(
            f"Frame: {W}x{H} half RGB; sizes "
            + ", ".join(f"{c} {p.stat().st_size / 2**20:.1f} MiB" for c, p in paths.items())
        )
        git = subprocess.run(
            ["git", "-C", str(Path(__file__).parent), "describe", "--always", "--dirty"], capture_output=True, text=True
        )
        print(f"relight: {shutil.which('relight')} (git {git.stdout.strip() or 'unknown'})")
        print("Matrix (column vectors):", np.array2string(m, precision=6, separator=", ").replace("\n", ""))
        for note in verify(paths, folder, m):
            print("check:", note)

        base_wall, base_rss, _ = run_child([sys.executable, "-c", "import numpy, OpenImageIO, relight.cli"])
        _, help_rss, _ = run_child([*cli_argv(paths["none"], folder / "x.exr")[:1], "--help"])

        fixed = {code: ([], []) for code in FIXED_CHILDREN}
        runs = {c: {"relight": [], "oiiotool": [], "phases": []} for c in COMPRESSIONS}
        rss = {c: {"relight": [], "oiiotool": []} for c in COMPRESSIONS}
        for rep in range(args.repeats):
            for comp in COMPRESSIONS:
                src = paths[comp]
                order = ("relight", "oiiotool") if (rep % 2 == 0) else ("oiiotool", "relight")
                for tool in order:
                    argv = (
                        cli_argv(src, folder / f"out_relight_{comp}.exr")
                        if tool == "relight"
                        else oiio_argv(src, folder / f"out_oiio_{comp}.exr", m)
                    )
                    wall, peak, _ = run_child(argv)
                    runs[comp][tool].append(wall)
                    rss[comp][tool].append(peak)
                _, _, out = run_child(
                    [sys.executable, "-c", PHASE_CHILD, str(src), str(folder / f"out_phase_{comp}.exr"), SOURCE, TARGET]
                )
                runs[comp]["phases"].append(json.loads(out))
            for code in FIXED_CHILDREN:
                wall, peak, _ = run_child([sys.executable, "-c", code])
                fixed[code][0].append(wall)
                fixed[code][1].append(peak)

        print()
        print(f"Medians of {args.repeats} interleaved rounds (s):")
        print()
        print(
            "| compression | relight apply (CLI) | oiiotool --ccmatrix | ratio oiiotool / relight "
            "| peak RSS relight (× decoded) | peak RSS oiiotool |"
        )
        print("|---|---:|---:|---:|---:|---:|")
        for comp in COMPRESSIONS:
            r, o = median(runs[comp]["relight"]), median(runs[comp]["oiiotool"])
            ratios = [b / a for a, b in zip(runs[comp]["relight"], runs[comp]["oiiotool"], strict=True)]
            pr, po = max(rss[comp]["relight"]), max(rss[comp]["oiiotool"])
            print(
                f"| {comp} | {r:.3f} | {o:.3f} | {o / r:.2f} (per-round median {median(ratios):.2f}) "
                f"| {pr / 2**20:.0f} MiB ({pr / decoded:.2f}×; "
                f"{(pr - base_rss) / decoded:.2f}× above imports) | {po / 2**20:.0f} MiB |"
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
        keys = list(runs[COMPRESSIONS[0]]["phases"][0])
        print("| compression | " + " | ".join(keys) + " | sum |")
        print("|---|" + "---:|" * (len(keys) + 1))
        for comp in COMPRESSIONS:
            ph = runs[comp]["phases"]
            meds = [median([p[k] for p in ph]) for k in keys]
            print(f"| {comp} | " + " | ".join(f"{v:.3f}" for v in meds) + f" | {sum(meds):.3f} |")
    finally:
        if not args.workdir:
            shutil.rmtree(folder, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
