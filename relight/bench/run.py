"""``relight bench``: accuracy, speed, stability; JSON, CSV and PNGs in one output folder."""

from __future__ import annotations

import csv
import json
import os
import sys
import time

import numpy as np

from . import accuracy, chart, data, hard_lights, speed, stability


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items() if k != "coefficients"}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return None if not np.isfinite(x) else float(x)
    if isinstance(x, np.integer):
        return int(x)
    return x


def _csv(path: str, rows: list[dict]) -> None:
    keys = [k for k in rows[0] if not isinstance(rows[0][k], dict)]
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k) for k in keys})


def chart_points(acc: dict, spd: dict) -> dict[str, list[dict]]:
    """Per mode, each method's speed (a frame with a new light pair) and relighting error in that mode."""
    by = {(r["method"], r["mode"], r["task"]): r for r in acc["results"]}
    out = {}
    for mode in accuracy.MODES:
        speeds = {s["method"]: s for s in spd["global_path"] if s.get("mode", "spectral") == "spectral"}
        speeds.update({s["method"]: s for s in spd["global_path"] if s.get("mode") == mode})
        out[mode] = [
            dict(
                method=name,
                frame_mpix_s=s["frame_mpix_s"],
                apply_mpix_s=s["apply_mpix_s"],
                mean_de00=by[(name, mode, "relighting")]["mean_de00"],
                reflection_mean_de00=by[(name, mode, "reflection")]["mean_de00"],
            )
            for name, s in speeds.items()
            if (name, mode, "relighting") in by
        ]
    return out


def run_stability(outdir: str, quick: bool = False, log=print) -> dict:
    """``relight bench --stability-only``: the stability study and the hard-light study alone, into
    ``outdir`` (created): stability.json, stability.csv and :func:`relight.bench.hard_lights.write`'s files."""
    os.makedirs(outdir, exist_ok=True)
    t0 = time.perf_counter()
    command = "relight bench --stability-only" + (" --quick" if quick else "") + f" -o {outdir}"
    log("stability")
    stab = stability.run(quick, log)
    log("hard lights")
    hard = hard_lights.run(quick, log)
    written = hard_lights.write(hard, outdir, command)
    result = dict(command=command, quick=quick, stability=stab, hard_lights=hard, seconds=time.perf_counter() - t0)
    with open(os.path.join(outdir, "stability.json"), "w") as f:
        json.dump(_jsonable(result), f, indent=1, ensure_ascii=False)
    _csv(os.path.join(outdir, "stability.csv"), stab["rows"])
    log(f"wrote {outdir}/stability.json, stability.csv, {', '.join(written)} in {result['seconds']:.1f} s")
    return result


def run(outdir: str, quick: bool = False, log=print) -> dict:
    """Run everything and write bench.json, accuracy.csv, speed.csv, stability.csv, hard_lights.{csv,md,png},
    speed_vs_error.png and conditioning_xy.png into ``outdir`` (created). Returns the JSON's content."""
    os.makedirs(outdir, exist_ok=True)
    t0 = time.perf_counter()
    command = "relight bench" + (" --quick" if quick else "") + f" -o {outdir}"
    log(f"accuracy ({'quick: ' if quick else ''}{', '.join(data.evaluation_sets(quick))})")
    acc = accuracy.run(quick, log)
    log("speed")
    spd = speed.run(accuracy.variants(), quick, log)
    log("stability")
    stab = stability.run(quick, log)
    log("hard lights")
    hard = hard_lights.run(quick, log)
    hard_lights.write(hard, outdir, command)
    points = chart_points(acc, spd)
    chart_path = os.path.join(outdir, "speed_vs_error.png")
    fronts = chart.speed_vs_error(
        {f"{accuracy.MODE_TITLES[mode]}: relighting, evaluation lights": pts for mode, pts in points.items()},
        chart_path,
        f"{command}  ({spd['image']}, {data.SPACE}; error: relighting task, evaluation lights and reflectances)",
    )
    front = dict(zip(points, fronts.values(), strict=True))
    chart.conditioning_map(os.path.join(outdir, "conditioning_xy.png"), n=80 if quick else 240)
    result = dict(
        command=command,
        quick=quick,
        python=sys.version.split()[0],
        accuracy=acc,
        speed=spd,
        stability=stab,
        hard_lights=hard,
        chart=dict(points=points, pareto_front=front),  # per mode
        seconds=time.perf_counter() - t0,
    )
    with open(os.path.join(outdir, "bench.json"), "w") as f:
        json.dump(_jsonable(result), f, indent=1, ensure_ascii=False)
    _csv(os.path.join(outdir, "accuracy.csv"), acc["results"])
    _csv(os.path.join(outdir, "speed.csv"), spd["global_path"] + spd["per_pixel_path"])
    _csv(os.path.join(outdir, "side_by_side.csv"), spd["side_by_side"])
    _csv(os.path.join(outdir, "stability.csv"), stab["rows"])
    for mode, methods in front.items():
        log(f"Pareto front ({accuracy.MODE_TITLES[mode]}): {', '.join(methods)}")
    log(
        f"wrote {outdir}/bench.json, accuracy.csv, speed.csv, side_by_side.csv, stability.csv, "
        f"hard_lights.csv, hard_lights.md, hard_lights.png, speed_vs_error.png, conditioning_xy.png in "
        f"{result['seconds']:.1f} s"
    )
    return result
