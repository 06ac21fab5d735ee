"""File-to-file benchmark: `relight apply` against `ocioconvert --lut` (the exported CLF) and `oiiotool
--ccmatrix` on 3840x2160 RGB EXRs, half and float, uncompressed, ZIP and PIZ.

    python benchmarks/bench_files.py [--repeats 5] [--workdir DIR] [--phases] [--streaming] [--deep]
        [--sequence N] [--studies-only]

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
- `relight apply IN -o OUT --from ... --to ... --overwrite` (the whole CLI process; durable: the output is
  fsynced before its rename and its folder after);
- the same with `--no-fsync` (what the two fsyncs cost);
- `ocioconvert --bitdepth half|float --lut relight.clf IN OUT`;
- `oiiotool IN --ccmatrix M -o OUT`.
ocioconvert and oiiotool are their own executables, not the Python scripts pip's wheels put on PATH
(:func:`native`). Neither oiiotool nor ocioconvert syncs its output. Python children run from compiled bytecode, as an
installed package does (PYTHONPYCACHEPREFIX in the work folder; the checkout is editable and this
environment may forbid writing bytecode). Peak memory is each child's resident high-water mark (GNU
time %M), against the decoded image (3840*2160*3 float32). The load average is printed before and after:
compare only runs made on a quiet machine. With --phases, a child also times the steps of the
whole-image path (files that cannot be streamed: tiled, multi-part) in a fresh process; with
--streaming, one process times relight.files.stream.stream_image's band sizes and pipelining against a serial loop,
and two ways to relight half frames faster (half bands converted by numpy, half bands through OCIO);
with --deep, relight apply relights a 1920x1080 deep file (about 3.1 million samples); with --sequence N,
an N-frame shot is relit as a pipeline runs it: relight and oiiotool once over the sequence, ocioconvert
once per frame (it takes one file).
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
TOOLS = ("relight", "relight --no-fsync", "ocioconvert", "oiiotool")
MEMORY_TARGET = 1.3  # peak RSS of relight apply, times the decoded frame
PIXEL_TYPES = ("half", "float")
FRAMES = tuple(f"{t} {c}" for t in PIXEL_TYPES for c in COMPRESSIONS)  # "half zip", ...

PHASE_CHILD = r"""
import json, sys, time
t = [time.perf_counter()]
import numpy, OpenImageIO
t.append(time.perf_counter())
from relight.files.pipeline import Planner
from relight.request import RelightRequest
from relight.files.io import colour_channel_groups, read_image, write_image
t.append(time.perf_counter())
image = read_image(sys.argv[1])
t.append(time.perf_counter())
planner = Planner(RelightRequest(sys.argv[3], sys.argv[4]))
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


CHILD_ENV = dict(os.environ)  # set by main: bytecode cached in the work folder


def run_child(argv: list[str]) -> tuple[float, int, str]:
    """Run a process; return its wall time (s), its peak RSS (bytes) and its stdout.

    The peak RSS comes from GNU time (``/usr/bin/time -f %M``): a child forked from this (large) process
    inherits its high-water mark on Linux, so the rusage of a direct child would report ours. The wall
    time is that of the whole command including the small ``time`` wrapper.
    """
    with tempfile.NamedTemporaryFile("r", suffix=".rss") as rss:
        t = time.perf_counter()
        proc = subprocess.run(["/usr/bin/time", "-f", "%M", "-o", rss.name, *argv], capture_output=True, env=CHILD_ENV)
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


def cli_argv(src: Path, dst: Path, *flags: str) -> list[str]:
    exe = shutil.which("relight") or sys.executable
    pre = [] if exe != sys.executable else ["-m", "relight.cli"]
    return [exe, *pre, "apply", str(src), "-o", str(dst), "--from", SOURCE, "--to", TARGET, "--overwrite", *flags]


def export_clf(folder: Path) -> Path:
    """The same relight as an OCIO CLF, exported by relight itself."""
    out = folder / "ocio"
    subprocess.run(
        [*cli_argv(Path("x"), Path("y"))[:1], "ocio", "export", "--from", SOURCE, "--to", TARGET,
         "--space", "lin_rec709", "--name", "bench", "-o", str(out)],
        check=True, capture_output=True,
    )  # fmt: skip
    return out / "bench.clf"


def native(tool: str, package: str) -> str:
    """The tool's own executable. pip's OpenColorIO and OpenImageIO wheels put a Python script on PATH that
    starts Python, imports the package and runs the package's ``bin/TOOL`` in a child process: about 0.1 s
    more per run (the fixed-cost table times both). The peers are timed as their own executables, what a
    studio's build of either is."""
    import importlib.util

    found = shutil.which(tool) or tool
    try:
        with open(found, "rb") as f:
            script = f.read(2) == b"#!"
    except OSError:
        script = False
    spec = importlib.util.find_spec(package)
    binary = Path(spec.origin).parent / "bin" / tool if spec and spec.origin else None
    return str(binary) if script and binary is not None and os.access(binary, os.X_OK) else found


OCIOCONVERT = native("ocioconvert", "PyOpenColorIO")
OIIOTOOL = native("oiiotool", "OpenImageIO")


def ocioconvert_argv(src: Path, dst: Path, clf: Path, ptype: str, exe: str = OCIOCONVERT) -> list[str]:
    return [exe, "--bitdepth", ptype, "--lut", str(clf), str(src), str(dst)]


def oiio_argv(src: Path, dst: Path, m) -> list[str]:
    values = ",".join(repr(float(v)) for v in m.T.ravel())  # --ccmatrix: row vectors, so M transposed
    return [OIIOTOOL, str(src), "--ccmatrix", values, "-o", str(dst)]


def tool_argv(tool: str, src: Path, dst: Path, frame: str, m, clf: Path) -> list[str]:
    if tool.startswith("relight"):
        return cli_argv(src, dst, *tool.split()[1:])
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
            out = folder / f"check_{tool.replace(' ', '')}.exr"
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
        if not np.array_equal(ref, got["relight --no-fsync"]):
            raise SystemExit(f"{frame}: relight --no-fsync wrote other pixels than relight")
        for tool in ("ocioconvert", "oiiotool"):
            bad = int((np.abs(ref - got[tool]) > tol).sum())
            if bad:
                raise SystemExit(f"{frame}: relight and {tool} differ by more than the tolerance at {bad} values")
        what = "one half ulp" if ptype == "half" else "4 float ulps of each pixel's largest channel"
        notes.append(f"{frame}: every tool agrees with relight to {what}")
    return notes


def median(xs):
    return statistics.median(xs)


def streaming_study(paths: dict, folder: Path, m, repeats: int) -> None:
    """In one process (imports and plan paid once, no fsync): relight.files.stream.stream_image's band size and its
    pipelining (one band decoded and relit while the one before is encoded) against a serial loop."""
    import OpenImageIO as oiio

    from relight.files import commit as rcommit
    from relight.files import stream as rstream
    from relight.files.pipeline import apply_to_channels

    def relight(band):
        apply_to_channels(band, [0, 1, 2], m)

    def serial(src, dst, rows):
        inp = oiio.ImageInput.open(str(src))
        spec = inp.spec()
        out = oiio.ImageOutput.create(str(dst))
        out.open(str(dst), spec, "Create")
        for y in range(0, spec.height, rows):
            end = min(y + rows, spec.height)
            band = inp.read_scanlines(0, 0, y, end, 0, 0, spec.nchannels, "float").reshape(end - y, spec.width, -1)
            relight(band)
            out.write_scanlines(y, end, 0, band)
        out.close()
        inp.close()

    variants = {
        "serial, 64 rows": lambda s, d: serial(s, d, 64),
        "serial, 256 rows": lambda s, d: serial(s, d, 256),
        "stream_image, 64 rows": lambda s, d: rstream.stream_image(s, d, relight, overwrite=True, rows=64),
        "stream_image, 256 rows": lambda s, d: rstream.stream_image(s, d, relight, overwrite=True, rows=256),
    }
    os.environ["RELIGHT_NO_FSYNC"] = "1"
    print()
    print(f"Streaming, in one process (median / best of {repeats} interleaved rounds, s; no fsync):")
    print()
    print("| frame | " + " | ".join(variants) + " |")
    print("|---|" + "---:|" * len(variants))
    for frame, src in paths.items():
        times = {name: [] for name in variants}
        for rep in range(repeats + 1):  # the first round warms up
            for name in variants if rep % 2 == 0 else list(variants)[::-1]:
                t = time.perf_counter()
                variants[name](src, folder / "study.exr")
                if rep:
                    times[name].append(time.perf_counter() - t)
        print(f"| {frame} | " + " | ".join(f"{median(v):.3f} / {min(v):.3f}" for v in times.values()) + " |")
    del os.environ["RELIGHT_NO_FSYNC"]
    print()
    print(f"What the two fsyncs of a durable write cost (median of {repeats}, s): the output written without")
    print("them, then fsync of the file, then of its folder, each timed on its own:")
    print()
    print("| frame | fsync(file) | fsync(folder) |")
    print("|---|---:|---:|")
    for frame, src in paths.items():
        costs = ([], [])
        for _ in range(repeats):
            out = folder / "durable.exr"
            serial(src, out, 64)  # dirty in the page cache, as a write leaves it
            for k, (target, directory) in enumerate(((out, False), (folder, True))):
                t = time.perf_counter()
                rcommit._fsync(target, directory=directory)
                costs[k].append(time.perf_counter() - t)
            out.unlink()
        print(f"| {frame} | {median(costs[0]):.3f} | {median(costs[1]):.3f} |")


def pipelined(src: Path, dst: Path, read_type: str, relight_band, rows: int = 64) -> tuple[float, float]:
    """stream_image's loop on its own (band k + 1 read and relit while a thread writes band k), bands read as
    ``read_type`` and written as ``relight_band`` returns them; (wall s, s the writer thread spent writing)."""
    from concurrent.futures import ThreadPoolExecutor

    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(str(src))
    spec = oiio.ImageSpec(inp.spec())
    out = oiio.ImageOutput.create(str(dst))
    out.open(str(dst), spec, "Create")
    writing = [0.0]

    def put(y, end, band):
        t = time.perf_counter()
        out.write_scanlines(y, end, 0, band)
        writing[0] += time.perf_counter() - t

    t = time.perf_counter()
    with ThreadPoolExecutor(1) as encoder:
        pending = None
        for y in range(0, spec.height, rows):
            end = min(y + rows, spec.height)
            band = inp.read_scanlines(0, 0, y, end, 0, 0, spec.nchannels, read_type)
            band = relight_band(band.reshape(end - y, spec.width, -1))
            if pending is not None:
                pending.result()
            pending = encoder.submit(put, y, end, band)
        pending.result()
    out.close()
    inp.close()
    return time.perf_counter() - t, writing[0]


def half_band_study(paths: dict, folder: Path, m, repeats: int) -> None:
    """Two ways to relight half frames faster, against relight's float bands, in one process: half bands
    converted by numpy around relight's product, and half bands through OCIO's CPU processor (half in, half
    out, the matrix fused with the conversions); with how many values each writes that relight's does not."""
    import numpy as np
    import OpenImageIO as oiio
    import PyOpenColorIO as ocio

    from relight.files.pipeline import apply_to_channels

    m44 = np.eye(4)
    m44[:3, :3] = m
    processor = ocio.Config.CreateRaw().getProcessor(ocio.MatrixTransform(m44.ravel().tolist()))
    cpu = processor.getOptimizedCPUProcessor(ocio.BIT_DEPTH_F16, ocio.BIT_DEPTH_F16, ocio.OPTIMIZATION_DEFAULT)

    def floats(band):
        apply_to_channels(band, [0, 1, 2], m)
        return band

    def numpy_half(band):
        f = band.astype(np.float32)
        apply_to_channels(f, [0, 1, 2], m)
        return f.astype(np.float16)

    def ocio_half(band):
        h, w, n = band.shape
        out = np.empty_like(band)
        desc = [ocio.PackedImageDesc(a, w, h, n, ocio.BIT_DEPTH_F16, 2, 2 * n, 2 * n * w) for a in (band, out)]
        cpu.apply(*desc)
        return out

    def bits(path):
        inp = oiio.ImageInput.open(str(path))
        try:
            return inp.read_image(0, 0, 0, -1, "half").view(np.uint16)
        finally:
            inp.close()

    variants = {"float bands (relight's)": ("float", floats), "half bands, numpy": ("half", numpy_half),
                "half bands, OCIO": ("half", ocio_half)}  # fmt: skip
    output = {name: folder / f"half_{k}.exr" for k, name in enumerate(variants)}
    print()
    print(f"Half frames in one process (median of {repeats} interleaved rounds: wall s, of which the writer thread "
          "writing; values unlike relight's):")  # fmt: skip
    print()
    print("| frame | " + " | ".join(variants) + " |")
    print("|---|" + "---:|" * len(variants))
    for frame, src in paths.items():
        if not frame.startswith("half"):
            continue
        times = {name: [] for name in variants}
        for rep in range(repeats + 1):  # the first round warms up
            for name in variants if rep % 2 == 0 else list(variants)[::-1]:
                wall, writing = pipelined(src, output[name], *variants[name])
                if rep:
                    times[name].append((wall, writing))
        reference = bits(output["float bands (relight's)"])
        cells = []
        for name, runs in times.items():
            unlike = int(np.count_nonzero(bits(output[name]) != reference))
            cells.append(f"{median([r[0] for r in runs]):.3f} ({median([r[1] for r in runs]):.3f}), {unlike}")
        print(f"| {frame} | " + " | ".join(cells) + " |")


def deep_study(folder: Path, width: int = 1920, height: int = 1080) -> None:
    """`relight apply` on a deep scanline EXR (0-3 samples a pixel, RGBA half + Z float, ZIPS) written with
    the OpenEXR bindings, alone (OpenImageIO's DeepData path) and as the first part of a file whose second
    part is flat RGB half with uint32 IDs (the bindings' path): wall time and peak RSS of the child."""
    import numpy as np
    import OpenEXR

    rng = np.random.default_rng(2004)
    counts = rng.integers(0, 4, size=width * height)
    ends = np.cumsum(counts)
    cuts = list(map(slice, (ends - counts).tolist(), ends.tolist()))
    channels = {}
    for name, dtype in (("R", np.float16), ("G", np.float16), ("B", np.float16), ("A", np.float16), ("Z", np.float32)):
        values = rng.random(int(ends[-1])).astype(dtype)
        pixels = np.fromiter((values[c] if c.stop > c.start else None for c in cuts), dtype=object, count=counts.size)
        channels[name] = pixels.reshape(height, width)
    flat = {c: rng.random((height, width)).astype(np.float16) for c in "RGB"}
    flat["id"] = rng.integers(2**24, 2**32, size=(height, width), dtype=np.uint64).astype(np.uint32)
    deep_header = {"compression": OpenEXR.ZIPS_COMPRESSION, "type": OpenEXR.deepscanline}
    flat_header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    files = {
        "deep only (OpenImageIO DeepData)": [OpenEXR.Part(deep_header, dict(channels), "deep")],
        "deep + flat part with IDs (OpenEXR bindings)": [
            OpenEXR.Part(deep_header, dict(channels), "deep"),
            OpenEXR.Part(flat_header, dict(flat), "flat"),
        ],
    }
    print()
    print(f"Deep: {width}x{height}, {int(ends[-1])} samples; relight apply, one run each:")
    print()
    print("| file | size MiB | wall s | peak RSS MiB | peak RSS / samples (bytes) |")
    print("|---|---:|---:|---:|---:|")
    for name, parts in files.items():
        src = folder / "deep.exr"
        OpenEXR.File(parts).write(str(src))
        wall, peak, _ = run_child(cli_argv(src, folder / "deep_out.exr"))
        print(
            f"| {name} | {src.stat().st_size / 2**20:.1f} | {wall:.2f} | {peak / 2**20:.0f} | {peak / ends[-1]:.0f} |"
        )


def sequence_study(paths: dict, folder: Path, m, clf: Path, frames: int, repeats: int) -> None:
    """A shot of ``frames`` frames as a pipeline runs it: `relight apply` once over the sequence (one
    process, --jobs 1), ocioconvert once per frame (it takes one file), oiiotool once over the sequence
    (its frame-range syntax). Per-frame wall time, medians of interleaved rounds."""
    first, last = 1001, 1000 + frames
    print()
    print(
        f"A {frames}-frame shot (hard links of one 4K frame; medians of {repeats} interleaved rounds, s per frame; "
        "ratios are the other tool's time over relight's):"
    )
    print()
    print("| frame | relight apply (one process) | --no-fsync | ocioconvert per frame | oiiotool (one process) "
          "| ocioconvert / relight | oiiotool / relight |")  # fmt: skip
    print("|---|---:|---:|---:|---:|---:|---:|")
    for frame, src in paths.items():
        seq = folder / "seq"
        shutil.rmtree(seq, ignore_errors=True)
        seq.mkdir()
        for n in range(first, last + 1):
            os.link(src, seq / f"shot.{n}.exr")
        out = folder / "seq_out"
        rng = f"{first}-{last}"
        pattern_in, pattern_out = seq / "shot.####.exr", out / "shot.####.exr"
        each = [ocioconvert_argv(seq / f"shot.{n}.exr", out / f"shot.{n}.exr", clf, frame.split()[0])
                for n in range(first, last + 1)]  # fmt: skip
        tools = {
            "relight": [cli_argv(pattern_in, pattern_out, "--frames", rng)],
            "no-fsync": [cli_argv(pattern_in, pattern_out, "--frames", rng, "--no-fsync")],
            "ocioconvert": each,
            "oiiotool": [oiio_argv(seq / f"shot.{rng}#.exr", out / f"shot.{rng}#.exr", m)],
        }
        times = {t: [] for t in tools}
        for rep in range(repeats):
            for name in tools if rep % 2 == 0 else list(tools)[::-1]:
                shutil.rmtree(out, ignore_errors=True)
                out.mkdir()
                times[name].append(sum(run_child(argv)[0] for argv in tools[name]) / frames)
        r, nf, c, o = (median(times[t]) for t in tools)
        print(f"| {frame} | {r:.3f} | {nf:.3f} | {c:.3f} | {o:.3f} | {c / r:.2f} | {o / r:.2f} |")
    shutil.rmtree(folder / "seq", ignore_errors=True)
    shutil.rmtree(folder / "seq_out", ignore_errors=True)


def tiny_frame(folder: Path) -> Path:
    """A 16x16 RGB half EXR: `relight apply` on it is the fixed cost of a run (start, imports, plan, exit)."""
    import numpy as np
    import OpenImageIO as oiio

    path = folder / "tiny.exr"
    spec = oiio.ImageSpec(16, 16, 3, "half")
    out = oiio.ImageOutput.create(str(path))
    if not (out.open(str(path), spec) and out.write_image(np.full((16, 16, 3), 0.5, np.float32))):
        raise RuntimeError(out.geterror())
    out.close()
    return path


def studies(args, paths: dict, folder: Path, m, clf: Path) -> None:
    """The studies asked for beside (or, with --studies-only, instead of) the one-file rounds."""
    if args.sequence:
        sequence_study(paths, folder, m, clf, args.sequence, args.repeats)
    if args.streaming:
        streaming_study(paths, folder, m, args.repeats)
        half_band_study(paths, folder, m, args.repeats)
    if args.deep:
        deep_study(folder)
    if args.shot:
        import bench_shot

        bench_shot.shot_study(paths, folder, clf, args.shot, args.repeats, tiny_frame(folder))
    if args.io:
        import bench_shot

        bench_shot.io_study(paths, folder, m, args.repeats)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--workdir", help="where the frames go (default: a temporary folder, removed after)")
    ap.add_argument("--phases", action="store_true", help="also time the steps of the whole-image path")
    ap.add_argument("--streaming", action="store_true", help="also compare band sizes and pipelining in-process")
    ap.add_argument("--deep", action="store_true", help="also time relight apply on a 1920x1080 deep EXR")
    ap.add_argument("--sequence", type=int, metavar="N", help="also time an N-frame shot (one relight process)")
    ap.add_argument("--studies-only", action="store_true", help="skip the one-file rounds: only the studies asked for")
    ap.add_argument(
        "--shot",
        type=int,
        metavar="N",
        help="also relight an N-frame shot two at a time against "
        "xargs -P 2 ocioconvert and cp, --jobs 1 against 2, and one file above the start-up floor",
    )
    ap.add_argument(
        "--io",
        action="store_true",
        help="also time OpenImageIO's and the OpenEXR bindings' reads and writes and the products, in one process",
    )
    ap.add_argument("--frames", default=",".join(FRAMES), help="the frames to run, e.g. 'half none,half zip'")
    args = ap.parse_args()

    import numpy as np
    import OpenImageIO as oiio

    folder = Path(args.workdir or tempfile.mkdtemp(prefix="relight-bench-"))
    folder.mkdir(parents=True, exist_ok=True)
    CHILD_ENV.pop("PYTHONDONTWRITEBYTECODE", None)
    CHILD_ENV["PYTHONPYCACHEPREFIX"] = str(folder / "pycache")
    try:
        load_before = os.getloadavg()
        paths = {k: v for k, v in make_frame(folder).items() if k in args.frames.split(",")}
        tiny = tiny_frame(folder)
        m = relight_matrix()
        clf = export_clf(folder)
        decoded = W * H * 3 * 4
        oiio_version = subprocess.run([OIIOTOOL, "--version"], capture_output=True, text=True).stdout.strip()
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
        print(f"ocioconvert: {OCIOCONVERT}; oiiotool: {OIIOTOOL}")
        print("Matrix (column vectors):", np.array2string(m, precision=6, separator=", ").replace("\n", ""))
        for note in verify(paths, folder, m, clf):  # also the warm-up: bytecode compiled, files cached
            print("check:", note)

        if args.studies_only:
            studies(args, paths, folder, m, clf)
            return 0
        base_wall, base_rss, _ = run_child([sys.executable, "-c", "import numpy, OpenImageIO, relight.cli"])
        runs = {f: {t: [] for t in TOOLS} for f in paths}
        rss = {f: {t: [] for t in TOOLS} for f in paths}
        floor = "python -c 'import numpy, OpenImageIO' (the start-up floor)"
        wrapped = "ocioconvert through the script on PATH, 16x16 frame"
        script = shutil.which("ocioconvert") or OCIOCONVERT
        fixed = {name: ([], []) for name in ("relight apply, 16x16 frame", "ocioconvert, 16x16 frame", wrapped, floor)}
        phases = {f: [] for f in paths}
        for rep in range(args.repeats):
            for frame in paths:
                src = paths[frame]
                for tool in TOOLS if rep % 2 == 0 else TOOLS[::-1]:
                    out = folder / "out.exr"  # a new file each time: no tool pays for replacing one
                    wall, peak, _ = run_child(tool_argv(tool, src, out, frame, m, clf))
                    out.unlink()
                    runs[frame][tool].append(wall)
                    rss[frame][tool].append(peak)
                if args.phases:
                    child = [sys.executable, "-c", PHASE_CHILD, str(src), str(folder / "out_phase.exr"), SOURCE, TARGET]
                    phases[frame].append(json.loads(run_child(child)[2]))
            for name, argv in (
                ("relight apply, 16x16 frame", cli_argv(tiny, folder / "tiny_out.exr")),  # replaced each time
                ("ocioconvert, 16x16 frame", ocioconvert_argv(tiny, folder / "tiny_out.exr", clf, "half")),
                (wrapped, ocioconvert_argv(tiny, folder / "tiny_out.exr", clf, "half", script)),
                (floor, [sys.executable, "-c", "import numpy, OpenImageIO"]),
            ):
                wall, peak, _ = run_child(argv)
                fixed[name][0].append(wall)
                fixed[name][1].append(peak)
        load_after = os.getloadavg()

        print()
        print(f"Medians of {args.repeats} interleaved rounds (s); ratios are the other tool's time over relight's:")
        print()
        print(
            "| frame | relight apply | --no-fsync | ocioconvert --lut (CLF) | oiiotool --ccmatrix "
            "| ocioconvert / relight | oiiotool / relight | fsync cost | peak RSS relight (× decoded) "
            "| ocioconvert | oiiotool |"
        )
        print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
        verdicts = []
        for frame in paths:
            r, nf, c, o = (median(runs[frame][t]) for t in TOOLS)
            pr, _, pc, po = (max(rss[frame][t]) for t in TOOLS)
            print(
                f"| {frame} | {r:.3f} | {nf:.3f} | {c:.3f} | {o:.3f} | {c / r:.2f} | {o / r:.2f} | {r - nf:+.3f} "
                f"| {pr / 2**20:.0f} MiB ({pr / decoded:.2f}×) | {pc / 2**20:.0f} MiB | {po / 2**20:.0f} MiB |"
            )
            verdicts.append((frame, c / r, o / r, pr / decoded))
        print()
        print(
            f"Decoded image {decoded / 2**20:.1f} MiB (float32 RGB); import-only child peak RSS "
            f"{base_rss / 2**20:.0f} MiB (python -c 'import numpy, OpenImageIO, relight.cli', {base_wall:.3f} s)."
        )
        print()
        print("Fixed cost of a run (medians; wall s of the whole child, peak RSS):")
        print()
        print("| child | wall s | peak RSS MiB |")
        print("|---|---:|---:|")
        for name, (walls, peaks) in fixed.items():
            print(f"| {name} | {median(walls):.3f} | {max(peaks) / 2**20:.0f} |")
        print()
        print(f"Load average (1, 5, 15 min): before {load_before[0]:.2f} {load_before[1]:.2f} {load_before[2]:.2f}, "
              f"after {load_after[0]:.2f} {load_after[1]:.2f} {load_after[2]:.2f}")  # fmt: skip
        print()
        for name, target, key in (("ocioconvert / relight", 1.0, 1), ("oiiotool / relight", 1.0, 2)):
            worst = min(verdicts, key=lambda v: v[key])
            ok = "PASS" if worst[key] >= target else "FAIL"
            print(f"{ok}: {name} >= {target:.1f} on every frame (worst {worst[key]:.2f}, {worst[0]})")
        worst = max(verdicts, key=lambda v: v[3])
        ok = "PASS" if worst[3] <= MEMORY_TARGET else "FAIL"
        print(
            f"{ok}: peak RSS of relight apply <= {MEMORY_TARGET}x the decoded frame (worst {worst[3]:.2f}x, {worst[0]})"
        )
        studies(args, paths, folder, m, clf)
        if args.phases:
            print()
            print("Where the time goes on the whole-image path (phase child: a fresh process, medians, s):")
            print()
            keys = list(phases[next(iter(paths))][0])
            print("| frame | " + " | ".join(keys) + " | sum |")
            print("|---|" + "---:|" * (len(keys) + 1))
            for frame in paths:
                meds = [median([p[k] for p in phases[frame]]) for k in keys]
                print(f"| {frame} | " + " | ".join(f"{v:.3f}" for v in meds) + f" | {sum(meds):.3f} |")
    finally:
        if not args.workdir:
            shutil.rmtree(folder, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
