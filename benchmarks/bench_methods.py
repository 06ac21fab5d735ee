"""Speed and held-out accuracy of every relight method, spectral ones included.

Usage::

    python benchmarks/bench_methods.py [--quick] [--skip-speed] [--skip-accuracy] [--json OUT.json]

Speed: a relight of a 3840x2160 float32 RGB image (960x540 with ``--quick``) from D65 to A in lin_rec709,
for each method: the planning time (the first call, which fits spectral-fit, and a second, cached one)
and the time to apply the plan (best of 3), as Mpixel/s and as a ratio to classical's apply time
measured in the same run (classical is one 3x3 matrix: the bound for any global method).

Accuracy, on evaluation data only (the protocol, docs/methods.md): the bench's evaluation reflectances
(``relight.bench.data.evaluation_sets``: TCS, VS and PMC spectra that no method was fitted on), lit by D65
and relit to one evaluation light of each family (:data:`TARGETS`). Ground truth is the spectral colour
of each reflectance under the new light with the project's normalisation
(``relight.methods.spectral.colours_under``: D65 white = (1, 1, 1), a white reflector under a light = that
light's RGB). Errors: RMS over the RGB values, and mean / max CIEDE2000 with Lab relative to the new
light's white. "spectral-fit (free)" is the same fit without the white constraint, for comparison. The
whole benchmark over every evaluation light and pair is ``relight bench`` (docs/benchmarks.md).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

import relight
from relight.bench.speed import best_of
from relight.colorimetry.illuminants import resolve
from relight.engine import plan_relight
from relight.methods import spectral

SPACE = "lin_rec709"
CMFS = "CIE 1931 2 Degree Standard Observer"
METHODS = (
    "classical",
    "bilinear",
    "bilinear:learned",
    "cat:bradford",
    "cat:learned",
    "spectral:smits1999",
    "spectral:mallett2019",
    "spectral-fit",
    "spectral-fit:de2000",
    "spectral-fit:rootpoly",
)
#: One evaluation light per family (relight.bench.data.FAMILIES).
TARGETS = ("ISO 7589 Studio Tungsten", "FL3.8", "HPS", "LED-B3", "3-LED-1 (457/540/605)", "ID65")


def speed(height: int, width: int) -> list[dict]:
    image = np.random.default_rng(2004).random((height, width, 3), dtype=np.float32)
    mpix = height * width / 1e6
    rows = []
    for method in METHODS:
        t0 = time.perf_counter()
        plan = plan_relight("D65", "A", space=SPACE, method=method)
        first = time.perf_counter() - t0
        cached = best_of(lambda method=method: plan_relight("D65", "A", space=SPACE, method=method), 3)
        plan.apply(image[:4])  # compile / warm up
        out = np.empty_like(image)
        applied = best_of(lambda plan=plan, out=out: plan.apply(image, out=out), 3)
        rows.append(dict(method=method, plan_first_s=first, plan_cached_s=cached, apply_s=applied))
    base = rows[0]["apply_s"]
    print(f"speed: D65 -> A on {width}x{height} float32 ({SPACE}); apply = best of 3")
    print(f"{'method':22} {'plan 1st':>9} {'plan again':>10} {'apply':>9} {'Mpix/s':>8} {'x classical':>11}")
    for r in rows:
        r["mpix_per_s"] = mpix / r["apply_s"]
        r["time_vs_classical"] = r["apply_s"] / base
        print(
            f"{r['method']:22} {r['plan_first_s'] * 1e3:7.1f}ms {r['plan_cached_s'] * 1e3:8.2f}ms "
            f"{r['apply_s'] * 1e3:7.1f}ms {r['mpix_per_s']:8.1f} {r['time_vs_classical']:10.2f}x"
        )
    return rows


def smits_checks(ws, grid) -> None:
    """Why spectral:smits1999 relights the residual c - F_S(ρ̂) classically (docs/methods.md)."""
    refl = np.random.default_rng(1999).random((200, 3))
    wl, spectra = spectral.smits_spectra(refl @ spectral.working_to_rec709(ws).T)
    d65, a = resolve("D65", ws), resolve("A", ws)
    raw = spectral.colours_under(spectral.on_grid(wl, spectra, grid), spectral.light_on_grid(d65, CMFS), ws, CMFS)
    white = relight.relight(np.ones((1, 3)), "D65", "A", space=SPACE, method="spectral:smits1999")[0]
    print(
        f"Smits 1999: its spectra of 200 random in-gamut reflectances miss their RGB under D65 by up to "
        f"{np.abs(raw - refl).max():.3f}; a white pixel relit D65 -> A misses A's RGB by "
        f"{np.abs(white / a.rgb - 1).max():.1e} (relative)"
    )


def accuracy() -> list[dict]:
    import colour

    from relight.bench import data
    from relight.methods import training

    ws = relight.working_space(SPACE)
    grid, _ = spectral.observer(CMFS)
    refl = data.evaluation_reflectances()
    train = spectral.training_reflectances(CMFS)
    nearest = data.nearest_distance(refl, training.training_reflectances(CMFS))
    source = resolve("D65", ws)
    c_s = spectral.colours_under(refl, spectral.light_on_grid(source, CMFS), ws, CMFS)
    sets = ", ".join(f"{k} {len(v)}" for k, v in data.evaluation_sets().items())
    print(
        f"\naccuracy: {len(refl)} evaluation reflectances ({sets}), D65 -> target; nearest evaluation/training "
        f"spectra (measured and synthetic) differ by >= {nearest.min():.3f}"
    )
    smits_checks(ws, grid)
    print(f"{'target':24} {'method':22} {'RMS RGB':>8} {'mean ΔE00':>9} {'max ΔE00':>9}")
    rows = []
    for name in TARGETS:
        target = resolve(name, ws)
        c_t = spectral.colours_under(refl, spectral.light_on_grid(target, CMFS), ws, CMFS)
        lab_t = spectral.lab(c_t, target.rgb, ws)
        c_s_train = spectral.colours_under(train, spectral.light_on_grid(source, CMFS), ws, CMFS)
        c_t_train = spectral.colours_under(train, spectral.light_on_grid(target, CMFS), ws, CMFS)
        free = spectral.fit_matrix(c_s_train, c_t_train)
        outs = {m: relight.relight(c_s, "D65", name, space=SPACE, method=m) for m in METHODS}
        outs["spectral-fit (free)"] = c_s @ free.T
        for method, out in outs.items():
            de = colour.delta_E(spectral.lab(out, target.rgb, ws), lab_t, method="CIE 2000")
            rms = float(np.sqrt(((out - c_t) ** 2).mean()))
            rows.append(
                dict(target=name, method=method, rms_rgb=rms, mean_de00=float(de.mean()), max_de00=float(de.max()))
            )
            print(f"{name:24} {method:22} {rms:8.4f} {de.mean():9.2f} {de.max():9.2f}")
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a 960x540 image instead of 3840x2160")
    parser.add_argument("--skip-speed", action="store_true")
    parser.add_argument("--skip-accuracy", action="store_true")
    parser.add_argument("--json", help="write the results to this file")
    args = parser.parse_args(argv)
    print(f"python {sys.version.split()[0]}, numpy {np.__version__}; command: python benchmarks/bench_methods.py")
    result = {}
    if not args.skip_speed:
        result["speed"] = speed(*((540, 960) if args.quick else (2160, 3840)))
    if not args.skip_accuracy:
        result["accuracy"] = accuracy()
    if args.json:
        with open(args.json, "w") as f:
            json.dump(result, f, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
