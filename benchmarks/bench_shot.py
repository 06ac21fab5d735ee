"""A shot relit two frames at a time, as `python benchmarks/bench_files.py --shot N` runs it (see there).

Every row is a fresh command over the same N-frame shot (hard links of one 4K frame), timed interleaved
(the order reverses every round), medians of the rounds; ratios are measured in the same run:

- `relight apply SHOT --jobs 2` (durable: each frame fsynced; and `--no-fsync`) against
  `xargs -P 2 ocioconvert --lut relight.clf` (ocioconvert's own executable, one process per frame; it
  never syncs) and the copy bound, `xargs -P 2 cp` of the same frames;
- `--jobs 1` against `--jobs 2`: the scaling;
- per frame: wall, CPU (user + sys of the whole process tree) and the peak RSS of the largest process
  (GNU time's %M: relight's parent or one of its workers, whichever is larger) against the decoded float32
  frame;
- one file: `relight apply` of one frame, and of a 16x16 frame, above the interpreter floor
  (`python -c "import numpy, OpenImageIO, PyOpenColorIO"`) against ocioconvert's whole run; and relight's own
  imports for a one-file apply above the same floor.

A 16-core model follows from the per-frame CPU measured here: frames/s = min(cores / CPU s per frame,
the copy bound's frames/s scaled by cores), for relight with one thread per worker and for ocioconvert.
"""

from __future__ import annotations

import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import bench_files as bf

FIRST = 1001


def run_timed(argv: list[str]) -> tuple[float, float, int]:
    """(wall s, CPU s of the whole process tree, peak RSS bytes of its largest process) of one command."""
    with tempfile.NamedTemporaryFile("r", suffix=".time") as out:
        t = time.perf_counter()
        proc = subprocess.run(["/usr/bin/time", "-f", "%M %U %S", "-o", out.name, *argv], capture_output=True,
                              env=bf.CHILD_ENV)  # fmt: skip
        wall = time.perf_counter() - t
        if proc.returncode:
            raise RuntimeError(f"{argv[0]} failed ({proc.returncode}): {proc.stderr.decode(errors='replace')[-400:]}")
        kib, user, system = out.read().split()[-3:]
    return wall, float(user) + float(system), int(kib) * 1024


def xargs(prefix: list[str], pairs, listing: Path, jobs: int = 2) -> list[str]:
    """``xargs -P jobs -n 2 PREFIX... < listing``: ``PREFIX SRC DST`` for each pair, ``jobs`` at a time, as a
    pipeline's shell loop runs a one-file tool (the work folder's paths have no spaces)."""
    listing.write_text("".join(f"{s} {d}\n" for s, d in pairs))
    return ["sh", "-c", f"xargs -P {jobs} -n 2 {' '.join(prefix)} < {listing}"]


def shot_commands(seq: Path, out: Path, frames: int, clf: Path, ptype: str) -> dict[str, list[str]]:
    last = FIRST + frames - 1
    pattern_in, pattern_out = seq / "s.####.exr", out / "s.####.exr"
    pairs = [(seq / f"s.{n}.exr", out / f"s.{n}.exr") for n in range(FIRST, last + 1)]
    relight = bf.cli_argv(pattern_in, pattern_out, "--frames", f"{FIRST}-{last}", "-q")
    return {
        "relight --jobs 2": [*relight, "--jobs", "2"],
        "relight --jobs 2 --no-fsync": [*relight, "--jobs", "2", "--no-fsync"],
        "relight --jobs 1 --no-fsync": [*relight, "--jobs", "1", "--no-fsync"],
        "xargs -P 2 ocioconvert": xargs(bf.ocioconvert_argv(Path(), Path(), clf, ptype)[:-2], pairs, seq / "pairs"),
        "xargs -P 2 cp": xargs(["cp"], pairs, seq / "pairs"),
    }


def one_file(paths: dict, folder: Path, clf: Path, tiny: Path, repeats: int) -> None:
    """One frame per process, above the interpreter floor, against ocioconvert's whole run."""
    floor_argv = [sys.executable, "-c", "import numpy, OpenImageIO, PyOpenColorIO"]
    rows = {}
    for frame, src in [*paths.items(), ("16x16 half", tiny)]:
        ptype = frame.split()[0]
        argvs = {
            "floor": floor_argv,
            "relight": bf.cli_argv(src, folder / "one.exr", "--no-fsync"),
            "ocioconvert": bf.ocioconvert_argv(
                src, folder / "one_ocio.exr", clf, ptype if ptype != "16x16" else "half"
            ),
        }
        times = {k: [] for k in argvs}
        for rep in range(repeats):
            for name in argvs if rep % 2 == 0 else list(argvs)[::-1]:
                times[name].append(run_timed(argvs[name])[0])
        rows[frame] = {k: statistics.median(v) for k, v in times.items()}
    print()
    print(f"One file per process, no fsync (medians of {repeats} interleaved rounds, s):")
    print()
    print("| frame | floor | relight apply | above the floor | ocioconvert | above the floor / ocioconvert |")
    print("|---|---:|---:|---:|---:|---:|")
    for frame, r in rows.items():
        above = r["relight"] - r["floor"]
        print(f"| {frame} | {r['floor']:.3f} | {r['relight']:.3f} | {above:.3f} | {r['ocioconvert']:.3f} "
              f"| {above / r['ocioconvert']:.2f} |")  # fmt: skip
    print()
    ms = 1000 * imports_above_floor(tiny, folder)
    print(f"relight's own imports for a one-file apply, above the floor: {ms:.1f} ms (median of 9; target 50 ms)")


IMPORTS = r"""
import sys
import numpy, OpenImageIO, PyOpenColorIO
floor = set(sys.modules)
from relight.cli import main
try:
    main(sys.argv[1:])
except SystemExit:
    pass
print(repr([m for m in sys.modules if m not in floor]))
"""


def imports_above_floor(tiny: Path, folder: Path) -> float:
    """Seconds a fresh process takes to import, after numpy, OpenImageIO and OCIO, every module a one-file
    apply ends up with (relight's and the standard library's it pulls in): median of 9."""
    argv = ["apply", str(tiny), "-o", str(folder / "tiny_imports.exr"), "--from", bf.SOURCE, "--to", bf.TARGET,
            "--overwrite"]  # fmt: skip
    res = subprocess.run([sys.executable, "-c", IMPORTS, *argv], capture_output=True, text=True,
                         env=bf.CHILD_ENV, check=True)  # fmt: skip
    mods = eval(res.stdout.strip().splitlines()[-1])  # a list of module names this script printed
    timer = "import time, importlib\nimport numpy, OpenImageIO, PyOpenColorIO\nt = time.perf_counter()\n"
    timer += "".join(f"importlib.import_module({m!r})\n" for m in mods) + "print(time.perf_counter() - t)"
    runs = [float(subprocess.run([sys.executable, "-c", timer], capture_output=True, text=True, env=bf.CHILD_ENV,
                                 check=True).stdout) for _ in range(9)]  # fmt: skip
    return statistics.median(runs)


def shot_study(paths: dict, folder: Path, clf: Path, frames: int, repeats: int, tiny: Path) -> None:
    decoded = bf.W * bf.H * 3 * 4
    cores = os.cpu_count() or 1
    load = os.getloadavg()
    results = {}
    for frame, src in paths.items():
        seq, out = folder / "shot", folder / "shot_out"
        shutil.rmtree(seq, ignore_errors=True)
        seq.mkdir()
        for n in range(FIRST, FIRST + frames):
            os.link(src, seq / f"s.{n}.exr")
        commands = shot_commands(seq, out, frames, clf, frame.split()[0])
        runs = {name: [] for name in commands}
        for rep in range(repeats):
            for name in commands if rep % 2 == 0 else list(commands)[::-1]:
                shutil.rmtree(out, ignore_errors=True)
                out.mkdir()
                runs[name].append(run_timed(commands[name]))
        results[frame] = {name: [statistics.median(x) for x in zip(*r, strict=True)] for name, r in runs.items()}
    shutil.rmtree(folder / "shot", ignore_errors=True)
    shutil.rmtree(folder / "shot_out", ignore_errors=True)
    print()
    print(f"A {frames}-frame 4K shot, two at a time ({cores} cores; medians of {repeats} interleaved rounds; "
          f"load average before {load[0]:.1f}): per frame, wall s / CPU s, and peak RSS of the largest "
          "process:")  # fmt: skip
    print()
    names = list(next(iter(results.values())))
    print("| frame | " + " | ".join(names) + " |")
    print("|---|" + "---:|" * len(names))
    for frame, r in results.items():
        cells = [f"{w / frames:.3f} / {c / frames:.3f}, {m / 2**20:.0f} MiB" for w, c, m in r.values()]
        print(f"| {frame} | " + " | ".join(cells) + " |")
    print()
    print("Ratios (frame rate of relight over the other; same run):")
    print()
    print("| frame | --no-fsync vs ocioconvert | durable vs ocioconvert | --jobs 2 / --jobs 1 | relight / copy bound "
          "| peak RSS × decoded frame |")  # fmt: skip
    print("|---|---:|---:|---:|---:|---:|")
    verdicts = []
    for frame, r in results.items():
        durable, nofsync, one = (
            r["relight --jobs 2"],
            r["relight --jobs 2 --no-fsync"],
            r["relight --jobs 1 --no-fsync"],
        )
        ocio, cp = r["xargs -P 2 ocioconvert"], r["xargs -P 2 cp"]
        row = (ocio[0] / nofsync[0], ocio[0] / durable[0], one[0] / nofsync[0], cp[0] / nofsync[0],
               max(durable[2], nofsync[2]) / decoded)  # fmt: skip
        verdicts.append((frame, *row))
        print(f"| {frame} | " + " | ".join(f"{v:.2f}" for v in row) + " |")
    print()
    print("Model of 16 cores from the per-frame CPU measured here (frames/s = cores / CPU s per frame, one thread "
          "per worker;")  # fmt: skip
    print("storage and memory bandwidth not modelled: the copy bound here is the page cache's):")
    print()
    print("| frame | relight CPU s/frame | ocioconvert CPU s/frame | relight frames/s on 16 cores | ocioconvert | "
          "copy bound frames/s here |")  # fmt: skip
    print("|---|---:|---:|---:|---:|---:|")
    for frame, r in results.items():
        rc, oc = r["relight --jobs 2 --no-fsync"][1] / frames, r["xargs -P 2 ocioconvert"][1] / frames
        print(
            f"| {frame} | {rc:.3f} | {oc:.3f} | {16 / rc:.1f} | {16 / oc:.1f} | {frames / r['xargs -P 2 cp'][0]:.1f} |"
        )
    print()
    for name, key, target in (("relight --no-fsync / ocioconvert frame rate", 1, 1.2),
                              ("relight durable / ocioconvert frame rate", 2, 1.0),
                              ("--jobs 2 / --jobs 1", 3, 1.6)):  # fmt: skip
        worst = min(verdicts, key=lambda v: v[key])
        print(f"{'PASS' if worst[key] >= target else 'FAIL'}: {name} >= {target} on every frame "
              f"(worst {worst[key]:.2f}, {worst[0]})")  # fmt: skip
    worst = max(verdicts, key=lambda v: v[5])
    print(f"{'PASS' if worst[5] <= bf.MEMORY_TARGET else 'FAIL'}: peak RSS per process <= {bf.MEMORY_TARGET}x the "
          f"decoded frame (worst {worst[5]:.2f}x, {worst[0]})")  # fmt: skip
    one_file(paths, folder, clf, tiny, repeats)


def _io_row(src: Path, folder: Path, m, timed) -> dict:
    """One frame's row of :func:`io_study`."""
    import numpy as np
    import OpenEXR
    import OpenImageIO as oiio

    from relight.files.pipeline import apply_to_channels
    from relight.maths import half_product
    from relight.maths.float_product import relight_float_channels

    def read(ptype):
        inp = oiio.ImageInput.open(str(src))
        spec = inp.spec()
        bands = [
            inp.read_scanlines(0, 0, y, min(y + 64, spec.height), 0, 0, 3, ptype) for y in range(0, spec.height, 64)
        ]
        inp.close()
        return spec, bands

    def write(spec, bands, dst=folder / "io.exr"):
        out = oiio.ImageOutput.create(str(dst))
        out.open(str(dst), spec)
        y = 0
        for band in bands:
            out.write_scanlines(y, y + band.shape[0], 0, band)
            y += band.shape[0]
        out.close()

    def product(bands):
        for b in bands:
            apply_to_channels(b.reshape(b.shape[0], -1, 3), [0, 1, 2], m)

    spec, floats = read("float")
    _, halves = read("half")
    exr = OpenEXR.File(str(src), separate_channels=True)
    planes = [exr.parts[0].channels[c].pixels for c in "RGB"]
    row = {
        "OIIO read, float bands": timed(lambda: read("float")),
        "OIIO read, half bands": timed(lambda: read("half")),
        "OpenEXR read": timed(lambda: OpenEXR.File(str(src), separate_channels=True)),
        "OIIO write, float bands": timed(lambda: write(spec, floats)),
        "OIIO write, half bands": timed(lambda: write(spec, halves)),
        "OpenEXR write": timed(lambda: exr.write(str(folder / "io_bindings.exr"))),
        "float32 product, OIIO's bands": timed(lambda: product(floats)),
    }
    if planes[0].dtype == np.float32:  # the bindings' planes, as relight relights a float frame held whole
        row["float32 product, the bindings' planes"] = timed(
            lambda: relight_float_channels([p.copy() for p in planes], m)
        )
    if planes[0].dtype == np.float16:
        from relight.maths.half_kernels import available

        forms = ((False, "half product, numpy"), (True, "half product, numba (1 thread)"))
        for on, name in forms if available() else forms[:1]:  # the compiled form needs F16C
            half_product.use_compiled(on)
            if on:
                import numba

                numba.set_num_threads(1)
            row[name] = timed(lambda: half_product.relight_half_channels(*(p.copy() for p in planes), m))
        half_product.use_compiled(False)
    return row


def io_study(paths: dict, folder: Path, m, repeats: int) -> None:
    """In one process: where a 4K frame's time goes. OpenImageIO's reads (bands of 64 rows as float and as
    half) and writes against the OpenEXR bindings' (the whole part), and the products: float32 on OpenImageIO's
    interleaved bands and on the bindings' planes, and the half product's two forms (numpy, and the numba
    kernel on one thread). Best of
    ``repeats``: wall / CPU ms (CPU above wall: OpenImageIO's codec threads)."""

    def timed(fn):
        best = None
        for _ in range(repeats):
            w, c = time.perf_counter(), time.process_time()
            fn()
            w, c = time.perf_counter() - w, time.process_time() - c
            best = (w, c) if best is None or w < best[0] else best
        return f"{1000 * best[0]:.0f} / {1000 * best[1]:.0f}"

    rows = {frame: _io_row(src, folder, m, timed) for frame, src in paths.items()}
    names = list(dict.fromkeys(k for r in rows.values() for k in r))
    print()
    print(f"Where a frame's time goes, in one process (best of {repeats}: wall ms / CPU ms; the products on "
          "planes include copying the three planes):")  # fmt: skip
    print()
    print("| step | " + " | ".join(rows) + " |")
    print("|---|" + "---:|" * len(rows))
    for name in names:
        print(f"| {name} | " + " | ".join(r.get(name, "") for r in rows.values()) + " |")
