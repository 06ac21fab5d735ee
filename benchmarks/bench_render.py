"""Bilinear vs classical fragment program at 400x400 (paper section 7.3: 170 vs 160 fps, ~6 % overhead),
and radiosity solve time against patch count.

    python benchmarks/bench_render.py [--frames 20] [--repeats 3]

The two programs are timed interleaved in one run on the same context; the ratio is what to compare.
"""

from __future__ import annotations

import argparse
import time

import relight
from relight.scenes.radiosity import geometry, hemicube, solve
from relight.scenes.render import context, direct, scene
from relight.scenes.render import representations as reps


def time_program(r, vao, frames):
    r.ctx.finish()
    t = time.perf_counter()
    for _ in range(frames):
        r.draw(vao)
    r.ctx.finish()
    return (time.perf_counter() - t) / frames


def shader_overhead(frames: int, repeats: int, light_samples: int) -> None:
    K = relight.coefficients("lin_rec709")
    r = direct.DirectRenderer(scene.cornell(), (400, 400), light_samples)
    sp = reps.scene_spectra(scene.cornell(), "cyan")
    vaos = {"classical": r.setup(reps.classical(sp)), "bilinear": r.setup(reps.bilinear(sp, K))}
    for vao in vaos.values():
        time_program(r, vao, 2)  # compile and warm up
    best = {m: float("inf") for m in vaos}
    for _ in range(repeats):
        for m, vao in vaos.items():
            best[m] = min(best[m], time_program(r, vao, frames))
    print(f"renderer: {context.renderer_name()}; 400x400, {light_samples}x{light_samples} light samples")
    for m, t in best.items():
        print(f"  {m:>9s}: {1000 * t:7.2f} ms/frame  {1 / t:7.1f} fps")
    print(f"  bilinear / classical time ratio: {best['bilinear'] / best['classical']:.3f}")


def radiosity_scaling() -> None:
    print("radiosity, cornell, hemicube 128, stop at 1e-4 of the power unshot (no refinement):")
    print("  patches  form factors (s)  solve classical + bilinear + 76 samples (s)  shots (classical)")
    K = relight.coefficients("lin_rec709")
    for size in (200.0, 140.0, 100.0, 70.0):
        patches = geometry.mesh(scene.cornell(), size)
        t = time.perf_counter()
        F = hemicube.hemicube(patches, 128)
        t_ff = time.perf_counter() - t
        sp = reps.scene_spectra(scene.cornell(), "white")
        t, shots = time.perf_counter(), {}
        for rep in (reps.classical(sp), reps.bilinear(sp, K), reps.full(sp)):
            R = (rep.diagonals if rep.diagonal else rep.reflect)[patches.material]
            shots[rep.name] = solve.progressive(F, patches.emission[:, None] * rep.emit, R, patches.area, 1e-4).shots
        print(f"  {len(patches):7d}  {t_ff:16.2f}  {time.perf_counter() - t:42.2f}  {shots['classical']:5d}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=20)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--light-samples", type=int, default=4)
    args = p.parse_args()
    shader_overhead(args.frames, args.repeats, args.light_samples)
    radiosity_scaling()


if __name__ == "__main__":
    main()
