"""Frames/s of `relight apply` over a 2K EXR sequence: in process, the local pool (relight.batch.pool), Dask.

    python benchmarks/bench_batch.py [--frames 40] [--width 2048 --height 1080] [--folder /tmp/bench_batch]

Each configuration relights the same generated sequence (half-float RGBA EXR, ZIP, noise-like content) into
a fresh output folder through :func:`relight.batch.runner.run`, with the manifest on (the default of a batch), and
prints a markdown table: elapsed seconds (including starting the pool or the cluster), frames/s, and the
scheduler's per-frame overhead: worker-seconds per frame (elapsed x workers / frames) minus the time of one
frame relit in process. Also: the cost of the manifest's checksum (XXH3-128) of one frame.
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import tempfile
import time

import numpy as np


def make_sequence(folder, frames, width, height):
    import OpenImageIO as oiio

    os.makedirs(folder, exist_ok=True)
    rng = np.random.default_rng(5)
    base = rng.random((height, width, 4), dtype=np.float32)
    for k in range(frames):
        path = os.path.join(folder, f"plate.{1001 + k}.exr")
        if os.path.exists(path):
            continue
        spec = oiio.ImageSpec(width, height, 4, "half")
        spec.channelnames = ("R", "G", "B", "A")
        spec.attribute("compression", "zip")
        out = oiio.ImageOutput.create(path)
        out.open(path, spec)
        out.write_image(np.roll(base, k * 7, axis=1) * 4)
        out.close()
    return os.path.join(folder, "plate.####.exr")


def one_frame_seconds(pattern, out, settings, repeat=5):
    from relight.batch import frames
    from relight.files import pipeline

    todo, _ = frames.tasks([pattern], out + "/", "1001")
    planner = pipeline.Planner(settings)
    times = []
    for _ in range(repeat + 1):
        if os.path.exists(todo[0].output):
            os.unlink(todo[0].output)
        start = time.perf_counter()
        pipeline.relight_file(todo[0], planner, make_folders=True)
        times.append(time.perf_counter() - start)
    return min(times[1:]), todo[0].source  # the first one compiles and plans


def hash_seconds(path, repeat=5):
    from relight.batch import manifest

    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        manifest.file_checksum(path)
        times.append(time.perf_counter() - start)
    return min(times)


def run_batch(pattern, out, settings, jobs, scheduler, count):
    from relight.batch import frames
    from relight.batch import runner as batch
    from relight.batch.manifest import Manifest

    shutil.rmtree(out, ignore_errors=True)
    todo, _ = frames.tasks([pattern], out + "/", f"1001-{1000 + count}")
    manifest = Manifest.for_tasks(todo)
    options = batch.BatchOptions(jobs=jobs, scheduler=scheduler, make_folders=True)
    summary = batch.run(todo, settings, options, manifest=manifest)
    assert summary.done == count, summary.line()
    return summary.seconds


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--frames", type=int, default=40)
    parser.add_argument("--width", type=int, default=2048)
    parser.add_argument("--height", type=int, default=1080)
    parser.add_argument("--folder", default=os.path.join(tempfile.gettempdir(), "relight_bench_batch"))
    parser.add_argument("--no-dask", action="store_true")
    args = parser.parse_args()

    from relight.batch.pool import cores
    from relight.request import RelightRequest

    settings = RelightRequest(source="D65", target="A")
    pattern = make_sequence(os.path.join(args.folder, "in"), args.frames, args.width, args.height)
    t1, first = one_frame_seconds(pattern, os.path.join(args.folder, "single"), settings)
    th = hash_seconds(first)
    size = os.path.getsize(first) / 2**20
    rows = []
    configs = [("in process (`--jobs 1`)", 1, None), ("local pool (`--jobs 2`)", 2, None)]
    if not args.no_dask:
        configs += [("Dask LocalCluster, 1 worker", 1, "dask"), ("Dask LocalCluster, 2 workers", 2, "dask")]
    for name, jobs, scheduler in configs:
        seconds = run_batch(pattern, os.path.join(args.folder, "out"), settings, jobs, scheduler, args.frames)
        per_frame = seconds * jobs / args.frames
        rows.append((name, jobs, seconds, args.frames / seconds, per_frame, per_frame - t1))
    machine = platform.processor() or platform.machine()
    print(f"machine: {machine}, {cores()} cores, Python {platform.python_version()}")
    print(f"{args.frames} frames {args.width}x{args.height} half RGBA EXR (ZIP, {size:.1f} MiB each)")
    print(f"one frame in process: {1000 * t1:.1f} ms; the manifest's checksum (size, mtime, XXH3-128) of one "
          f"input: {1000 * th:.1f} ms")  # fmt: skip
    print()
    print("| executor | workers | elapsed s | frames/s | worker-s per frame | overhead per frame |")
    print("|---|---:|---:|---:|---:|---:|")
    for name, jobs, seconds, rate, per_frame, overhead in rows:
        print(
            f"| {name} | {jobs} | {seconds:.2f} | {rate:.2f} | {1000 * per_frame:.0f} ms | {1000 * overhead:+.0f} ms |"
        )


if __name__ == "__main__":
    main()
