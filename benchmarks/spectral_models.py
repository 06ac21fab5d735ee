"""The spectral-model study of docs/validation.md: every representation against the full 76-sample
solution, its cost, and where the chooser lands.

    python benchmarks/spectral_models.py [--chart docs/images/spectral_models.png] [--size 400] [--repeats 3]

For the Cornell box under white (D65), cyan and the measured luminaire, and for the lounge (white lamps):

- **radiosity** (the default mesh of `relight radiosity`, hemicube form factors, threshold 1e-4): ΔE00 per
  visible patch against the 76-sample solution on the same patches (max, area-weighted mean, the worst
  surface); cost: values per radiance k, multiply-adds per reflection, the solve's time (best of
  ``--repeats``, the full model timed in the same run) and memory (B and unshot, float64), one solve each;
- **direct lighting** (Cornell box only: the renderer takes one emitter), at ``--size``, 4x4 light samples:
  ΔE00 over the lit pixels (max, mean, the worst surface) and the GPU time of one frame against the full
  model's (best of ``--repeats``, interleaved);
- **the chooser** (:mod:`relight.scenes.chooser`) at tolerances 0.5, 1 and 2: its pick, its estimate, the
  measured error, and what deciding cost (time, coarse solves).

Samples and bases are fitted on the scene's own spectra: that is what "chosen for the scene" means (the
scene is the input, as in Zeghers et al.); the measured error is always against the full solution.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import relight
from relight.scenes import chooser
from relight.scenes.radiosity import study
from relight.scenes.render import direct, scene, sheet
from relight.scenes.render import representations as reps

SCENES = (("cornell", "white"), ("cornell", "cyan"), ("cornell", "cornell"), ("lounge", "white"))
TOLERANCES = (0.5, 1.0, 2.0)


def candidates(sp, K, fit):
    build = chooser.builder(sp, K, fit)
    return [r for r in map(build, chooser.CANDIDATES) if r is not None]


def radiosity_study(name, light, K, repeats):
    s = study.Setup(name, light=light)
    full = reps.full(s.spectra)
    ref, _ = s.solve(full)
    rows = []
    for rep in candidates(s.spectra, K, s.paths(2)):
        best, best_full = np.inf, np.inf
        for _ in range(repeats):
            for r, which in ((rep, "rep"), (full, "full")):
                t = time.perf_counter()
                rgb, sol = s.solve(r)
                dt = time.perf_counter() - t
                if which == "rep":
                    best, out, shots = min(best, dt), rgb, sol.shots
                else:
                    best_full = min(best_full, dt)
        de = s.delta_e(out, ref)
        surfaces = s.per_surface(de)
        worst = max(surfaces, key=lambda k: surfaces[k]["max"])
        rows.append(dict(rep=rep, max=float(de.max()), mean=s.stats(de)["mean"], worst=worst, time=best,
                         ratio=best / best_full, shots=shots, memory=2 * len(s.patches) * rep.k * 8))  # fmt: skip
    every = chooser.choose_radiosity(s.scene, s.spectra, 0.0, K)  # tolerance 0: every candidate estimated
    estimates = {e.rep.name: e.error for e in every.tried}
    for r in rows:
        r["estimate"] = estimates[r["rep"].name]
    picks = []
    for tol in TOLERANCES:
        c = chooser.choose_radiosity(s.scene, s.spectra, tol, K)
        measured = float(s.delta_e(s.solve(c.rep)[0], ref).max())
        picks.append(dict(tol=tol, choice=c, measured=measured))
    return s, rows, picks


def direct_study(light, K, size, repeats):
    sc = scene.cornell()
    sp = reps.scene_spectra(sc, light)
    r = direct.DirectRenderer(sc, (size, size), 4)
    full = reps.full(sp)
    ref = r.render(full)
    mask = direct.lit(ref)

    def frame_time(rep):
        vao = r.setup(rep)
        r.draw(vao)
        r.ctx.finish()
        t = time.perf_counter()
        r.draw(vao)
        r.ctx.finish()
        return time.perf_counter() - t

    rows = []
    for rep in candidates(sp, K, reps.paths(sp, 1)):
        frame = r.render(rep)
        _, stats = sheet.compare({"x": frame["rgb"], "ref": ref["rgb"]}, "ref", mask, sp.cm)
        maps, _ = sheet.compare({"x": frame["rgb"], "ref": ref["rgb"]}, "ref", mask, sp.cm)
        surfaces = sheet.per_surface(maps["x"], ref["surface"], mask, sc.surfaces)
        worst = max(surfaces, key=lambda k: surfaces[k]["max"])
        times = [(frame_time(rep), frame_time(full)) for _ in range(repeats)]
        t_rep, t_full = min(t for t, _ in times), min(t for _, t in times)
        rows.append(dict(rep=rep, max=stats["x"]["max"], mean=stats["x"]["mean"], worst=worst, time=t_rep,
                         ratio=t_rep / t_full))  # fmt: skip
    every = chooser.choose_direct(sc, sp, 0.0, K, frame=ref)
    estimates = {e.rep.name: e.error for e in every.tried}
    for row in rows:
        row["estimate"] = estimates[row["rep"].name]
    picks = []
    for tol in TOLERANCES:
        c = chooser.choose_direct(sc, sp, tol, K, frame=ref)
        frame = r.render(c.rep)
        _, stats = sheet.compare({"x": frame["rgb"], "ref": ref["rgb"]}, "ref", mask, sp.cm)
        picks.append(dict(tol=tol, choice=c, measured=stats["x"]["max"]))
    return rows, picks


def print_rows(rows, radiosity: bool) -> None:
    if radiosity:
        print("| model | k | mult-adds | max ΔE00 | estimated | mean | worst surface | solve (s) | / full | shots | "
              "memory (KiB) |\n|---|---:|---:|---:|---:|---:|---|---:|---:|---:|---:|")  # fmt: skip
        for r in rows:
            kib, name = r["memory"] / 1024, r["rep"].name
            print(f"| {name} | {r['rep'].k} | {r['rep'].cost} | {r['max']:.2f} | {r['estimate']:.2f} | {r['mean']:.2f} "
                  f"| {r['worst']} | {r['time']:.3f} | {r['ratio']:.2f} | {r['shots']} | {kib:.0f} |")  # fmt: skip
    else:
        print("| model | k | mult-adds | max ΔE00 | estimated | mean | worst surface | frame (ms) | / full |")
        print("|---|---:|---:|---:|---:|---:|---|---:|---:|")
        for r in rows:
            print(f"| {r['rep'].name} | {r['rep'].k} | {r['rep'].cost} | {r['max']:.2f} | {r['estimate']:.2f} | "
                  f"{r['mean']:.2f} | {r['worst']} | {1000 * r['time']:.1f} | {r['ratio']:.2f} |")  # fmt: skip


def print_picks(picks) -> None:
    print("\n| tolerance | chooser's pick | estimated max ΔE00 | measured max ΔE00 | decided in (s) | coarse solves |")
    print("|---:|---|---:|---:|---:|---:|")
    for p in picks:
        c = p["choice"]
        print(f"| {p['tol']:g} | {c.rep.name} ({c.rep.detail}) | {c.estimate:.2f} | {p['measured']:.2f} | "
              f"{c.seconds:.2f} | {c.coarse_solves} |")  # fmt: skip


def underestimates(results) -> None:
    print("\n## Where the estimate was below the measured error by more than 0.005 (every scene, every candidate)")
    for key, rows in results.items():
        below = [r for r in rows if r["estimate"] < r["max"] - 0.005]  # beyond float32 rounding of the render
        under = [f"{r['rep'].name} {r['estimate']:.2f} < {r['max']:.2f}" for r in below]
        print(f"- {key}: {'; '.join(under) or 'none'} (of {len(rows)})")


def four_samples(results) -> None:
    print("\n## Four values per radiance (max ΔE00 against the full solution)")
    print("| scene | samples:4 | bands:4 | basis:4 (16 mult-adds) | fewest samples within 1.0 |")
    print("|---|---:|---:|---:|---:|")
    for key, rows in results.items():
        by = {r["rep"].name: r for r in rows}
        ok = [r["rep"].k for r in rows if r["rep"].family == "samples" and r["max"] <= 1.0]
        print(f"| {key} | {by['samples:4']['max']:.2f} | {by['bands:4']['max']:.2f} | {by['basis:4']['max']:.2f} "
              f"| {min(ok) if ok else '> 16'} |")  # fmt: skip


def chart(path, results, picks) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    fig, axes = plt.subplots(2, 4, figsize=(16, 7.5), sharey=True)
    marks = {"classical": "s", "bilinear": "D", "samples": "o", "bands": "^", "basis": "P"}
    for ax, (key, rows) in zip(axes.ravel(), results.items(), strict=False):
        for fam, m in marks.items():
            pts = [(r["rep"].cost, max(r["max"], 1e-3)) for r in rows if r["rep"].family == fam]
            if pts:
                ax.plot(*zip(*sorted(pts), strict=True), marker=m, ls="-" if fam in ("samples", "bands", "basis")
                        else "", label=fam)  # fmt: skip
        pick = next(p for p in picks[key] if p["tol"] == 1.0)
        ax.plot(pick["choice"].rep.cost, max(pick["measured"], 1e-3), "o", ms=14, mfc="none", mec="k",
                label="chooser (tol 1)")  # fmt: skip
        ax.axhline(1.0, color="grey", lw=0.8, ls=":")
        ax.set(xscale="log", yscale="log", title=key, xlabel="multiply-adds per reflection")
        ax.xaxis.set_major_locator(matplotlib.ticker.FixedLocator([3, 4, 6, 10, 16, 25, 40, 76]))
        ax.xaxis.set_major_formatter(matplotlib.ticker.ScalarFormatter())
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.grid(alpha=0.3)
    for ax in axes[:, 0]:
        ax.set_ylabel("max ΔE00 vs 76 samples (0 at 1e-3)")
    axes[0, 0].legend(fontsize=7)
    for ax in axes.ravel()[len(results) :]:
        ax.axis("off")
    fig.suptitle("Spectral models: cost against error (benchmarks/spectral_models.py)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--chart", help="write the cost-against-error chart to this PNG")
    p.add_argument("--size", type=int, default=400)
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args()
    K = relight.coefficients("lin_rec709")
    results, picks = {}, {}
    for name, light in SCENES:
        s, rows, pk = radiosity_study(name, light, K, args.repeats)
        key = f"radiosity {name}/{light}"
        results[key], picks[key] = rows, pk
        print(f"\n## {key}: {len(s.patches)} patches; full solve as the reference")
        print_rows(rows, True)
        print_picks(pk)
    for light in ("white", "cyan", "cornell"):
        rows, pk = direct_study(light, K, args.size, args.repeats)
        key = f"direct cornell/{light}"
        results[key], picks[key] = rows, pk
        print(f"\n## {key}: {args.size}x{args.size}, 4x4 light samples, lit pixels")
        print_rows(rows, False)
        print_picks(pk)
    underestimates(results)
    four_samples(results)
    if args.chart:
        chart(args.chart, results, picks)
        print(f"\nchart: {args.chart}")


if __name__ == "__main__":
    main()
