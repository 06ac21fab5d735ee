"""relight's chart reading against colour-checker-detection's, on the same rendered plates (docs/light.md).

colour-checker-detection requires opencv-python, which installs a second ``cv2`` over relight's
opencv-contrib-python-headless, so it runs in an environment of its own::

    python -m venv /tmp/ccd_env && /tmp/ccd_env/bin/pip install colour-checker-detection==0.2.3
    python benchmarks/compare_checker_detection.py --python /tmp/ccd_env/bin/python [--plates 10]

This script renders the plates (:func:`relight.light.plates.render_plate`, as the light study does),
reads each with ``relight.light.measure(pixels, "chart")``, and hands colour-checker-detection
(``detect_colour_checkers_segmentation``) the same plate scaled by its maximum (nothing clipped) and
sRGB-encoded as floats, which it decodes (``apply_cctf_decoding=True``): its swatches are then linear
values of the plate. The light of both is taken from their neutral swatches the same way
(:func:`relight.light.chart.neutral_light`), so the comparison is of detection and sampling. Run with
``--worker DIR`` it is the other environment's side (numpy and colour_checker_detection only).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
LIGHTS = ["A", "FL2", "FL11", "D65", "3200K", "LED-B2", "LED-V1", "HP1", "Metal Halide", "Phosphor LED YAG"]


def worker(folder: Path) -> None:
    """In colour-checker-detection's environment: detect each plate, write results.json."""
    import colour_checker_detection as ccd

    out = {}
    for path in sorted(folder.glob("*.npy")):
        image = np.load(path)
        start = time.perf_counter()
        found = ccd.detect_colour_checkers_segmentation(image, apply_cctf_decoding=True, additional_data=True)
        seconds = time.perf_counter() - start
        out[path.stem] = {
            "seconds": seconds,
            "swatches": np.asarray(found[0].swatch_colours).tolist() if found else None,
        }
    (folder / "results.json").write_text(json.dumps(out))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--python", help="the interpreter of colour-checker-detection's environment")
    p.add_argument("--plates", type=int, default=len(LIGHTS), help=f"plates (default {len(LIGHTS)})")
    p.add_argument("--size", default="960x540")
    p.add_argument("--worker", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.worker:
        worker(Path(args.worker))
        return 0
    if not args.python:
        p.error("--python is needed (see the module's docstring)")
    sys.path.insert(0, str(ROOT))
    from benchmarks.study_light import plate_params
    from relight.colorimetry.spaces import working_space
    from relight.light import angle_deg, measure
    from relight.light.chart import neutral_light
    from relight.light.plates import render_plate

    ws = working_space("lin_rec709")
    size = tuple(int(v) for v in args.size.lower().split("x"))
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        plates = {}
        for i, light in enumerate((LIGHTS * 10)[: args.plates]):
            plate = render_plate(light, size=size, seed=100 + i, space=ws, **plate_params(100 + i))
            top = float(plate.pixels.max())
            x = np.clip(plate.pixels / top, 0, 1)
            np.save(
                Path(tmp) / f"plate{i:02d}.npy", np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)
            )
            start = time.perf_counter()
            ours = measure(plate.pixels, "chart", space=ws)
            plates[f"plate{i:02d}"] = (light, plate, top, ours, time.perf_counter() - start)
        res = subprocess.run([args.python, __file__, "--worker", tmp], capture_output=True, text=True, timeout=1800)
        if res.returncode:
            print(res.stderr, file=sys.stderr)
            return 1
        theirs = json.loads((Path(tmp) / "results.json").read_text())
    for key, (light, plate, top, ours, seconds) in plates.items():
        row = {"light": light, "relight_deg": float(angle_deg(ours.rgb, plate.light_rgb)), "relight_s": seconds}
        other = theirs[key]
        row["ccd_s"] = other["seconds"]
        if other["swatches"] is not None:
            swatches = np.asarray(other["swatches"]) * top
            light_rgb, _, _ = neutral_light(swatches, ws)
            row["ccd_deg"] = float(angle_deg(light_rgb, plate.light_rgb))
            row["ccd_patch_error"] = float(np.median(np.abs(swatches / plate.patches - 1)))
        row["relight_patch_error"] = float(np.median(np.abs(ours.chart.patches / plate.patches - 1)))
        rows.append(row)
        ours_text = (
            f"relight {row['relight_deg']:.3f}° in {seconds:.2f} s, patches ±{100 * row['relight_patch_error']:.2f}%"
        )
        if "ccd_deg" in row:
            other_text = (
                f"colour-checker-detection {row['ccd_deg']:.3f}° in {row['ccd_s']:.2f} s, "
                f"patches ±{100 * row['ccd_patch_error']:.2f}%"
            )
        else:
            other_text = f"colour-checker-detection: not found ({row['ccd_s']:.2f} s)"
        print(f"{light:18s} {ours_text} | {other_text}")
    found = [r for r in rows if "ccd_deg" in r]
    degs = [r["relight_deg"] for r in rows]
    line = (
        f"{len(rows)} plates {size[0]}x{size[1]}: relight median {np.median(degs):.3f}°, worst {max(degs):.3f}°, "
        f"median time {np.median([r['relight_s'] for r in rows]):.2f} s; colour-checker-detection found {len(found)}"
    )
    if found:
        other = [r["ccd_deg"] for r in found]
        line += (
            f", median {np.median(other):.3f}°, worst {max(other):.3f}°, "
            f"median time {np.median([r['ccd_s'] for r in rows]):.2f} s"
        )
    print(line + " (a loaded machine: compare the times with each other only)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
