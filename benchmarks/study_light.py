"""The light from the plate, validated on plates with a known light (docs/light.md).

Usage::

    python benchmarks/study_light.py [--plates N] [--size WxH] [--json OUT.json] [--sheet PNG] [--no-4k]

Each plate is rendered by :func:`relight.light.plates.render_plate` (the renderer the tests use): a
ColorChecker of measured reflectances (BabelColor Average) and a flat grey card in a cluttered scene of
measured reflectance mixtures, under a measured light, through the CIE 1931 observer into lin_rec709,
the chart in perspective, at a random exposure (0.05 to 20), with photon-like noise. Per plate:

- the light's angular error (degrees, against the light's own RGB) from the chart, from the grey card
  (``region``, its inner part) and from each estimator (``estimate:METHOD``, the whole plate);
- the relit chart: its true patches relit to a new light (D65; A for D65) with the measured light and with
  the true light, by ``bilinear`` and ``cat:bradford``; each one's mean ΔE00 against the chart rendered
  spectrally under the new light (Lab relative to the new light's white). The target is that the measured
  light's ΔE00 is within 10 % of the true light's.

Lights: training lights (CIE A, D50/D65/D75, FL1-FL12 picks, Planckian 2700/3200 K), and, for evaluation
only (DESIGN.md's protocol: nothing here is tuned on them), LED-B1-B5, LED-BH1, LED-RGB1, LED-V1/V2, HP1/HP3
and light sources colour-science ships. Plus: detection time on a 4K plate (absolute and as a multiple of a
plain copy of the plate, measured in the same run: the machine may be loaded), the neutral patches' spread
on evenly lit training plates (what the uneven-lighting tolerances rest on), and the estimators on the
bundled photograph MtTamWest.exr, which has no measured light: they are compared with the light the
example assumes (blue sky 0.4, 0.9, 1.0) and with each other.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

TRAINING = ["A", "D50", "D65", "D75", "FL1", "FL2", "FL4", "FL7", "FL9", "FL11", "FL12", "2700K", "3200K"]
EVALUATION = [
    "LED-B1", "LED-B2", "LED-B3", "LED-B4", "LED-B5", "LED-BH1", "LED-RGB1", "LED-V1", "LED-V2", "HP1", "HP3",
    "Luxeon WW 2880", "Phosphor LED YAG", "F32T8/TL841 (Triphosphor)", "Metal Halide", "Kinoton 75P",
    "4-LED Yellow", "3-LED-1 (457/540/605)",
]  # fmt: skip
RELIGHT_METHODS = ("bilinear", "cat:bradford")


def plate_params(seed: int) -> dict:
    rng = np.random.default_rng(1000 + seed)
    return {
        "exposure": float(np.exp(rng.uniform(np.log(0.05), np.log(20.0)))),
        "scale": float(rng.uniform(0.2, 0.4)),
        "tilt": float(rng.uniform(0.02, 0.1)),
        "noise": float(rng.uniform(0.002, 0.01)),
    }


def relit_de00(plate, measured_rgb, target: str, method: str, ws) -> tuple[float, float]:
    """Mean ΔE00 of the chart's true patches relit to ``target`` with the measured light and with the true
    light, against the chart rendered spectrally under ``target``."""
    import colour

    import relight
    from relight.illuminants import resolve
    from relight.light.reference import reference_rgb

    patches = plate.patches / plate.exposure  # noise-free: the light's error alone
    truth = reference_rgb(ws, target)
    white = ws.rgb_to_xyz @ resolve(target, ws).rgb
    wxy = colour.XYZ_to_xy(white)

    def de(rgb):
        lab = colour.XYZ_to_Lab(rgb @ ws.rgb_to_xyz.T, wxy)
        return float(np.mean(colour.delta_E(lab, colour.XYZ_to_Lab(truth @ ws.rgb_to_xyz.T, wxy), method="CIE 2000")))

    light = plate.meta["light"]
    measured = relight.relight(patches, tuple(measured_rgb), target, method=method)
    true = relight.relight(patches, light if isinstance(light, str) else plate.light_rgb, target, method=method)
    return de(measured), de(true)


def study_plate(light: str, seed: int, size, ws) -> dict:
    from relight.errors import LightNotMeasured
    from relight.light import angle_deg, measure
    from relight.light.estimate import ESTIMATORS
    from relight.light.plates import render_plate

    params = plate_params(seed)
    plate = render_plate(light, size=size, seed=seed, space=ws, **params)
    row = {"light": light, "seed": seed, **params}
    try:
        chart = measure(plate.pixels, "chart", space=ws)
    except LightNotMeasured as exc:
        row["chart_error"] = str(exc)
        chart = None
    if chart is not None:
        row["chart_deg"] = float(angle_deg(chart.rgb, plate.light_rgb))
        row["corner_px"] = float(np.linalg.norm(chart.chart.corners - plate.corners, axis=-1).max())
        row["neutral_spread_luminance"] = chart.details["neutral_spread_luminance"]
        row["neutral_spread_deg"] = chart.details["neutral_spread_deg"]
        row["detect_s"] = chart.details["detect_seconds"]
        row["warnings"] = list(chart.warnings)
        target = "A" if light == "D65" else "D65"
        for method in RELIGHT_METHODS:
            row[f"relit_{method}"] = relit_de00(plate, chart.rgb, target, method, ws)
    x, y, w, h = plate.grey_card
    region = measure(plate.pixels, f"region:{x + 2},{y + 2},{w - 4},{h - 4}", space=ws)
    row["region_deg"] = float(angle_deg(region.rgb, plate.light_rgb))
    for name in ESTIMATORS:
        row[f"estimate:{name}_deg"] = float(angle_deg(measure(plate.pixels, f"estimate:{name}", space=ws).rgb,
                                                      plate.light_rgb))  # fmt: skip
    return row


def summarise(rows: list[dict], key: str) -> tuple[float, float, int]:
    values = [r[key] for r in rows if key in r]
    return (float(np.median(values)), float(np.max(values)), len(values)) if values else (math.nan, math.nan, 0)


def detection_4k(ws, repeats: int = 3) -> dict:
    from relight.light import measure
    from relight.light.chart import detect
    from relight.light.plates import render_plate

    plate = render_plate("FL2", size=(3840, 2160), seed=77, scale=0.3, space=ws)
    copies, detects, measures = [], [], []
    for _ in range(repeats):
        t = time.perf_counter()
        np.copy(plate.pixels)
        copies.append(time.perf_counter() - t)
        t = time.perf_counter()
        detect(plate.pixels)
        detects.append(time.perf_counter() - t)
        t = time.perf_counter()
        measure(plate.pixels, "chart", space=ws)
        measures.append(time.perf_counter() - t)
    copy, det, mea = (float(np.median(v)) for v in (copies, detects, measures))
    return {
        "copy_s": copy,
        "detect_s": det,
        "measure_s": mea,
        "detect_x_copy": det / copy,
        "measure_x_copy": mea / copy,
    }


def photograph(ws) -> dict:
    from relight.cli.light import read_plate
    from relight.example import SOURCE
    from relight.light import angle_deg, measure
    from relight.light.estimate import ESTIMATORS

    path = ROOT / "relight" / "data" / "examples" / "MtTamWest.exr"
    pixels, _, _ = read_plate(path, space=ws.name)
    out = {}
    for name in ESTIMATORS:
        r = measure(pixels, f"estimate:{name}", space=ws)
        out[name] = {
            "rgb": [round(float(v), 4) for v in r.rgb],
            "cct": round(r.cct),
            "duv": round(r.duv, 4),
            "confidence": round(r.details["confidence"], 2),
            "deg_to_example_light": round(float(angle_deg(r.rgb, SOURCE)), 2),
        }
    return out


def sheet(path: str, rows: list[dict], size, ws) -> None:
    """Three plates as read (chart outlined), and each method's median and worst angular error."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from relight.cli.light import sheet_image
    from relight.light import measure
    from relight.light.plates import render_plate

    fig = plt.figure(figsize=(15, 8.5), dpi=100)
    for i, (light, seed) in enumerate((("A", 0), ("FL11", 1), ("LED-V1", 2))):
        params = plate_params(seed)
        plate = render_plate(light, size=size, seed=seed, space=ws, **params)
        image = sheet_image(plate.pixels, measure(plate.pixels, "chart", space=ws))
        ax = fig.add_subplot(2, 3, i + 1)
        ax.imshow(image[..., ::-1])
        ax.set_title(f"{light}, exposure {params['exposure']:.2g}, noise {params['noise']:.3f}", fontsize=9)
        ax.axis("off")
    ax = fig.add_subplot(2, 1, 2)
    keys = ["chart_deg", "region_deg"] + [k for k in rows[0] if k.startswith("estimate:")]
    labels = [k.removesuffix("_deg") for k in keys]
    x = np.arange(len(keys))
    for offset, (group, colour_) in zip(
        (-0.2, 0.2), (("training", "tab:blue"), ("evaluation", "tab:orange")), strict=True
    ):
        chosen = [r for r in rows if r["group"] == group]
        med = [summarise(chosen, k)[0] for k in keys]
        worst = [summarise(chosen, k)[1] for k in keys]
        ax.bar(x + offset, worst, 0.38, color=colour_, alpha=0.35, label=f"{group} lights: worst")
        ax.bar(x + offset, med, 0.38, color=colour_, label=f"{group} lights: median")
    ax.set_yscale("log")
    ax.set_xticks(x, labels, fontsize=9)
    ax.set_ylabel("angular error of the light (degrees, log)")
    ax.axhline(0.5, color="grey", lw=0.8, ls="--")
    ax.axhline(1.0, color="grey", lw=0.8, ls=":")
    ax.legend(fontsize=8, ncols=2)
    ax.grid(True, axis="y", which="both", alpha=0.3)
    fig.suptitle("relight light: rendered ColorChecker plates (benchmarks/study_light.py)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main(argv=None) -> int:
    os.environ.setdefault("COLOUR_SCIENCE__FILTER_USAGE_WARNINGS", "True")
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--plates", type=int, default=1, help="plates per light (default 1)")
    p.add_argument("--size", default="960x540", help="plate size WxH (default 960x540)")
    p.add_argument("--json", help="write every row and summary here")
    p.add_argument("--sheet", help="write the study's sheet PNG here")
    p.add_argument("--no-4k", action="store_true", help="skip the 4K detection timing")
    args = p.parse_args(argv)
    size = tuple(int(v) for v in args.size.lower().split("x"))

    from relight.spaces import working_space

    ws = working_space("lin_rec709")
    rows = []
    for group, lights in (("training", TRAINING), ("evaluation", EVALUATION)):
        for i, light in enumerate(lights):
            for k in range(args.plates):
                row = study_plate(light, seed=i * args.plates + k, size=size, ws=ws)
                row["group"] = group
                rows.append(row)
    keys = ["chart_deg", "corner_px", "region_deg"] + [k for k in rows[0] if k.startswith("estimate:")]
    summary = {}
    print(f"{len(rows)} plates {size[0]}x{size[1]}, lin_rec709; angular error of the light (degrees): median / worst")
    print(f"{'':24s} {'training':>18s} {'evaluation':>18s}")
    for key in keys:
        cells = []
        for group in ("training", "evaluation"):
            med, worst, n = summarise([r for r in rows if r["group"] == group], key)
            summary[f"{group}:{key}"] = {"median": med, "worst": worst, "n": n}
            cells.append(f"{med:8.3f} / {worst:7.3f}")
        print(f"{key.removesuffix('_deg'):24s} {cells[0]:>18s} {cells[1]:>18s}")
    missed = [f"{r['light']}#{r['seed']}" for r in rows if "chart_error" in r]
    print(f"chart not found: {', '.join(missed) or 'none'}")
    for method in RELIGHT_METHODS:
        pairs = np.array([r[f"relit_{method}"] for r in rows if f"relit_{method}" in r])
        ratio = pairs[:, 0] / pairs[:, 1]
        summary[f"relit:{method}"] = {
            "mean_de00_measured": float(pairs[:, 0].mean()),
            "mean_de00_true": float(pairs[:, 1].mean()),
            "ratio_of_means": float(pairs[:, 0].mean() / pairs[:, 1].mean()),
            "worst_ratio": float(ratio.max()),
            "worst_difference": float(np.max(pairs[:, 0] - pairs[:, 1])),
        }
        s = summary[f"relit:{method}"]
        print(
            f"relit chart, {method}: mean ΔE00 {s['mean_de00_measured']:.3f} with the chart's light vs "
            f"{s['mean_de00_true']:.3f} with the true light (ratio {s['ratio_of_means']:.3f}, worst plate "
            f"{s['worst_ratio']:.3f}, worst difference {s['worst_difference']:+.3f})"
        )
    even = [r for r in rows if r["group"] == "training" and "neutral_spread_luminance" in r]
    spread = {
        "luminance_max": max(r["neutral_spread_luminance"] for r in even),
        "deg_max": max(r["neutral_spread_deg"] for r in even),
        "plates_warned": sum(bool(r["warnings"]) for r in rows if "warnings" in r),
    }
    summary["neutral_spread_training"] = spread
    print(
        f"neutral patches on evenly lit training plates: level spread up to {100 * spread['luminance_max']:.1f}%, "
        f"colour up to {spread['deg_max']:.2f}°; plates with a warning: {spread['plates_warned']}"
    )
    if not args.no_4k:
        summary["detection_4k"] = d = detection_4k(ws)
        print(
            f"4K plate (3840x2160): detection {d['detect_s']:.2f} s ({d['detect_x_copy']:.0f}x a copy of the plate), "
            f"whole chart reading {d['measure_s']:.2f} s ({d['measure_x_copy']:.0f}x); a loaded machine"
        )
    summary["photograph"] = photo = photograph(ws)
    print("MtTamWest.exr (no measured light; the example assumes blue sky 0.4,0.9,1.0):")
    for name, r in photo.items():
        print(
            f"  {name:15s} rgb {r['rgb']}  CCT {r['cct']} K  Duv {r['duv']:+.4f}  confidence {r['confidence']:.2f}  "
            f"{r['deg_to_example_light']:.1f}° from the example's light"
        )
    if args.sheet:
        sheet(args.sheet, rows, size, ws)
        print(f"sheet: {args.sheet}")
    if args.json:
        Path(args.json).write_text(json.dumps({"rows": rows, "summary": summary}, indent=1, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
