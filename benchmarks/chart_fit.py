"""chart-fit against colour-science's fitted colour corrections, on the chart and off it.

    python benchmarks/chart_fit.py

1. On the chart it is fitted on (the issue's anchor): a ColorChecker under the old light (colour-science's
   reflectances through the observer, exposure 0.3, 0.5 % relative noise, :func:`synthetic_chart`) mapped
   onto the chart's reference (BabelColor Average) under the new light, every ordered pair of training
   lights (CIE A, D50, D65, D75, FL2, FL7, FL11, 3200 K). Mean ΔE00 over the 24 patches (CIELAB relative to
   the new light), averaged over the pairs: chart-fit and chart-fit:rootpoly (neutral row kept exactly)
   against colour-science's ``matrix_colour_correction`` (Cheung 2004: the free least-squares 3x3; Finlayson
   2015: the free degree-2 root-polynomial), and how many pairs chart-fit is worse. Two charts: one made of
   the reference's own reflectances, and a ColorChecker N Ohta (a real chart is never its reference).
2. Off the chart (what a relight is for): ``relight bench --quick``'s relighting task, the evaluation
   reflectances (CIE 1995 TCS, NIST CQS 9.0 VS) relit between every ordered pair of its evaluation lights,
   the plate's chart a ColorChecker N Ohta under the old light (as in the bench); chart-fit against methods
   that know both lights' SPDs (spectral-fit) or their RGB only (cat:cat16, bilinear).
"""

from __future__ import annotations

import itertools
import time
import warnings

import numpy as np

import relight
from relight.bench import accuracy, data
from relight.colorimetry.illuminants import resolve
from relight.methods import chart as cf

TRAINING_LIGHTS = ("A", "D50", "D65", "D75", "FL2", "FL7", "FL11", "3200K")
CMFS = data.CMFS


def on_the_chart(ws) -> None:
    import colour

    print("1. on the chart it is fitted on: mean ΔE00 over the 24 patches, averaged over", end=" ")
    pairs = list(itertools.permutations(TRAINING_LIGHTS, 2))
    print(f"{len(pairs)} ordered pairs of training lights")
    head = ("chart-fit", "cs 3x3", "worse", "chart-fit:rp", "cs rootpoly", "worse")
    print(f"   {'chart':22} " + " ".join(f"{h:>{w}}" for h, w in zip(head, (10, 8, 6, 13, 12, 6), strict=True)))
    for surfaces in (cf.DEFAULT_REFERENCE, "ColorChecker N Ohta"):
        rows = []
        for a, b in pairs:
            old, new = resolve(a, ws, cmfs=CMFS), resolve(b, ws, cmfs=CMFS)
            measured = cf.synthetic_chart(old, ws, CMFS, surfaces=surfaces, exposure=0.3, noise=0.005, seed=7)
            reference, _ = cf.reference_colours(cf.DEFAULT_REFERENCE, new, ws, CMFS)
            ours = cf.fit_chart(measured, reference, new.rgb, ws).mean_de00
            ours_rp = cf.fit_chart(measured, reference, new.rgb, ws, model="rootpoly").mean_de00
            ccm = colour.characterisation.matrix_colour_correction(measured, reference, method="Cheung 2004")
            cs = cf.chart_de00(measured @ ccm.T, reference, new.rgb, ws).mean()
            ccm = colour.characterisation.matrix_colour_correction(
                measured, reference, method="Finlayson 2015", degree=2
            )
            fitted = colour.characterisation.apply_matrix_colour_correction(
                measured, ccm, method="Finlayson 2015", degree=2
            )
            cs_rp = cf.chart_de00(fitted, reference, new.rgb, ws).mean()
            rows.append((ours, cs, ours_rp, cs_rp))
        r = np.array(rows)
        print(
            f"   {surfaces:22} {r[:, 0].mean():10.3f} {r[:, 1].mean():8.3f} {int((r[:, 0] > r[:, 1]).sum()):6d} "
            f"{r[:, 2].mean():13.3f} {r[:, 3].mean():12.3f} {int((r[:, 2] > r[:, 3]).sum()):6d}"
            f"   (worst chart-fit - cs 3x3: {np.max(r[:, 0] - r[:, 1]):+.3f})"
        )


def off_the_chart(ws) -> None:
    from relight.methods import Context, get

    refl = data.evaluation_reflectances(quick=True)
    pairs = data.relight_pairs(quick=True)
    lights = {n: resolve(n, ws, cmfs=CMFS) for n in {x for p in pairs for x in p}}
    truths = {n: data.truth(refl, light, ws) for n, light in lights.items()}
    print(f"\n2. off the chart: {len(refl)} evaluation reflectances, {len(pairs)} ordered pairs of evaluation lights")
    print(f"   {'method':22} {'given':12} {'mean ΔE00':>10} {'p95':>7} {'plan ms':>8}")
    runs = (
        ("chart-fit", "chart + RGB"), ("chart-fit:rootpoly", "chart + RGB"), ("chart-fit", "chart + SPDs"),
        ("spectral-fit", "SPDs"), ("cat:cat16", "RGB"), ("bilinear", "RGB"),
    )  # fmt: skip
    for method, given in runs:
        des, seconds = [], 0.0
        for s, t in pairs:
            src, dst = lights[s], lights[t]
            if "SPDs" not in given:
                src, dst = accuracy.rgb_only(src), accuracy.rgb_only(dst)
            chart = accuracy.plate_chart(lights[s], ws) if method.startswith("chart-fit") else None
            t0 = time.perf_counter()
            plan = get(method).plan(src, dst, Context(ws, cmfs=CMFS, chart=chart, options={"kernel": "numpy"}))
            seconds += time.perf_counter() - t0
            pred = truths[s] @ plan.matrix.T if plan.matrix is not None else plan.per_pixel(truths[s].copy())
            des.append(accuracy.delta_e(pred, truths[t], lights[t].rgb, ws))
        de = np.concatenate(des)
        ms = 1e3 * seconds / len(pairs)
        print(f"   {method:22} {given:12} {de.mean():10.3f} {np.percentile(de, 95):7.3f} {ms:8.1f}")


def main() -> None:
    warnings.simplefilter("ignore")
    ws = relight.working_space(data.SPACE)
    t0 = time.perf_counter()
    on_the_chart(ws)
    off_the_chart(ws)
    print(f"\n({time.perf_counter() - t0:.0f} s; plan times on a loaded 2-core machine: compare them as ratios)")


if __name__ == "__main__":
    main()
