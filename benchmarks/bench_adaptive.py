"""What the adaptive spectral model costs against what it saves (`relight render|radiosity --method adaptive`).

    python benchmarks/bench_adaptive.py [--repeats 5] [--tolerance 1]

Radiosity (the scenes as `relight radiosity` meshes them, hemicube form factors): the chooser's decision
(`chooser.choose_radiosity`, given the scene's patches and form factors, as the command gives them) plus
the progressive solve in the model it picks, against the solve in the full 76-sample model. The form
factors are computed once and shared by both sides, as in the command. Direct lighting (Cornell box,
400x400, 4x4 light samples, programs compiled beforehand): the adaptive image is the chooser's decision on
a G-buffer plus the image composed from it (`direct.compose`); counted with and without drawing that
G-buffer (the command draws it anyway: it is the classical image), against drawing the full model.

Each side is timed interleaved, best of ``--repeats``; the ratio is full / adaptive (above 1: the adaptive
model saves time). The measured ΔE00 of the pick against the full solution is printed beside its
estimate: the tolerance the chooser promises.
"""

from __future__ import annotations

import argparse
import os
import time

RADIOSITY = [("lounge", None), ("cornell", "white"), ("cornell", "cyan"), ("cornell", "cornell")]
DIRECT = ["white", "cyan", "cornell"]


def best(fn, repeats: int) -> tuple[float, object]:
    times, out = [], None
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return min(times), out


def radiosity(repeats: int, tolerance: float, K) -> list[tuple]:
    from relight.scenes import chooser
    from relight.scenes.radiosity import study
    from relight.scenes.render import representations as reps

    rows = []
    for name, light in RADIOSITY:
        s = study.Setup(name, light=light)
        full = reps.full(s.spectra)
        ref, _ = s.solve(full)
        t_choose, t_solve, t_full = [], [], []
        for _ in range(repeats):  # interleaved
            t = time.perf_counter()
            choice = chooser.choose_radiosity(s.scene, s.spectra, tolerance, K, fine=(s.patches, s.F))
            t_choose.append(time.perf_counter() - t)
            t = time.perf_counter()
            B, _ = s.solve(choice.rep)
            t_solve.append(time.perf_counter() - t)
            t = time.perf_counter()
            s.solve(full)
            t_full.append(time.perf_counter() - t)
        measured = float(s.delta_e(B, ref).max())
        c, v, f = min(t_choose), min(t_solve), min(t_full)
        rows.append((f"radiosity {name} ({s.light}, {len(s.patches)} patches)", choice.rep.name, choice.rep.k,
                     choice.estimate, measured, c, v, f, f / (c + v)))  # fmt: skip
    return rows


def direct_rows(repeats: int, tolerance: float, K) -> list[tuple]:
    from relight.scenes import chooser
    from relight.scenes.render import direct, scene
    from relight.scenes.render import representations as reps

    rows = []
    sc = scene.cornell()
    for light in DIRECT:
        sp = reps.scene_spectra(sc, light)
        r = direct.DirectRenderer(sc, (400, 400), 4)
        full = reps.full(sp)
        for rep in (reps.classical(sp), full):
            r.render(rep)  # compile both programs first
        t_g, t_c, t_x, t_f = [], [], [], []
        for _ in range(repeats):
            t = time.perf_counter()
            gbuffer = r.render(reps.classical(sp))
            t_g.append(time.perf_counter() - t)
            t = time.perf_counter()
            choice = chooser.choose_direct(sc, sp, tolerance, K, frame=gbuffer)
            t_c.append(time.perf_counter() - t)
            t = time.perf_counter()
            image = direct.compose(gbuffer, choice.rep, r.light_quad.emission)
            t_x.append(time.perf_counter() - t)
            t = time.perf_counter()
            reference = r.render(full)
            t_f.append(time.perf_counter() - t)
        from relight.scenes.render import sheet

        mask = direct.lit(reference)
        _, stats = sheet.compare({"pick": image, "full": reference["rgb"]}, "full", mask, sp.cm)
        g, c, x, f = min(t_g), min(t_c), min(t_x), min(t_f)
        rows.append((f"direct cornell ({light}), G-buffer shared", choice.rep.name, choice.rep.k, choice.estimate,
                     stats["pick"]["max"], c, x, f, f / (c + x)))  # fmt: skip
        rows.append((f"direct cornell ({light}), G-buffer drawn", choice.rep.name, choice.rep.k, choice.estimate,
                     stats["pick"]["max"], g + c, x, f, f / (g + c + x)))  # fmt: skip
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--tolerance", type=float, default=1.0)
    args = ap.parse_args()
    import relight

    K = relight.coefficients("lin_rec709")
    print(f"{os.cpu_count()} logical cores; load average before {' '.join(f'{v:.2f}' for v in os.getloadavg())}; "
          f"best of {args.repeats} interleaved; tolerance {args.tolerance:g} ΔE00")  # fmt: skip
    rows = radiosity(args.repeats, args.tolerance, K) + direct_rows(args.repeats, args.tolerance, K)
    print()
    print("| scene | pick | k | estimated / measured max ΔE00 | choose s | solve or compose s | full s "
          "| full / adaptive |")  # fmt: skip
    print("|---|---|---:|---:|---:|---:|---:|---:|")
    for name, pick, k, est, measured, c, v, f, ratio in rows:
        print(f"| {name} | {pick} | {k} | {est:.2f} / {measured:.2f} | {c:.3f} | {v:.3f} | {f:.3f} | {ratio:.2f} |")
    print()
    print(f"load average after {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    for name, pick, k, _, measured, *_, ratio in rows:
        fewer = k < 76
        need = 2.0 if k <= 8 else 1.0  # 8 values per radiance or fewer: at least twice as fast
        ok = (not fewer or ratio >= need) and measured <= args.tolerance
        print(f"{'PASS' if ok else 'FAIL'}: {name}: {pick} ({k} values) {ratio:.2f}x faster than the full model "
              f"(target {need:g}x), measured {measured:.2f} ΔE00 within {args.tolerance:g}")  # fmt: skip


if __name__ == "__main__":
    main()
