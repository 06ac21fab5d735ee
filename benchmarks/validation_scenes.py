"""Every number of docs/validation.md's first sections: classical and bilinear against the full 76-sample
spectral solution, for direct lighting and radiosity, per surface and over the lit pixels or patches;
the same scene in two working spaces; and the energy balance of the radiosity actually shot.

    python benchmarks/validation_scenes.py [--size 400]

(The spectral models and the chooser: benchmarks/spectral_models.py; the check against Mitsuba 3:
benchmarks/validate_mitsuba.py.)
"""

from __future__ import annotations

import argparse

import relight
from relight.scenes.radiosity import study
from relight.scenes.render import direct, scene, sheet
from relight.scenes.render import representations as reps

LIGHTS = ("white", "cyan", "cornell")


def row(name, s, surfaces=None):
    text = f"| {name} | {s['mean']:.2f} | {s['p95']:.2f} | {s['max']:.2f} |"
    if surfaces is not None:
        text += " " + "; ".join(f"{k} {v['mean']:.2f}" for k, v in surfaces.items()) + " |"
    return text


def direct_lighting(size: int, space: str) -> dict:
    K = relight.coefficients(space)
    sc = scene.cornell()
    print(f"\n## Direct lighting, Cornell box, {size}x{size}, 4x4 light samples, {space}")
    print("ΔE00 against the 76-sample render over the lit pixels (G > 0, not the light); per surface: mean\n")
    print("| light / method | mean | p95 | max | per surface (mean) |\n|---|---:|---:|---:|---|")
    means = {}
    for light in LIGHTS:
        sp = reps.scene_spectra(sc, light, space)
        models = {"classical": reps.classical(sp), "bilinear": reps.bilinear(sp, K), "spectral": reps.full(sp)}
        out = direct.render(sc, models, size=(size, size))
        mask = direct.lit(out["spectral"])
        maps, stats = sheet.compare({m: f["rgb"] for m, f in out.items()}, "spectral", mask, sp.cm)
        for m, s in stats.items():
            surfaces = sheet.per_surface(maps[m], out["spectral"]["surface"], mask, sc.surfaces)
            print(row(f"{light} / {m}", s, surfaces))
            means[(light, m)] = s["mean"]
    return means


def radiosity() -> None:
    K = relight.coefficients("lin_rec709")
    print("\n## Radiosity (hemicube 128, stop at 1e-4 of the emitted power unshot, refine tol 1, 2 levels)")
    print("ΔE00 per visible patch against the 76-sample solution; mean area-weighted; per surface: mean\n")
    print("| scene / light / method | mean | p95 | max | per surface (mean) |\n|---|---:|---:|---:|---|")
    balances = []
    for name, light in (("cornell", "white"), ("cornell", "cyan"), ("cornell", "cornell"), ("lounge", "white")):
        s = study.Setup(name, light=light)
        full = reps.full(s.spectra)
        ref, sol = s.solve(full)
        balances.append((f"{name} / {light} ({len(s.patches)} patches)", s.balance(full, sol), sol.shots))
        for label, rep in (
            ("classical", reps.classical(s.spectra)),
            ("bilinear", reps.bilinear(s.spectra, K)),
            ("bilinear alpha=(0,0,1) (fig. 6)", reps.bilinear(s.spectra, K.with_transfer((0, 0, 1)))),
        ):
            de = s.delta_e(s.solve(rep)[0], ref)
            print(row(f"{name} / {light} / {label}", s.stats(de), s.per_surface(de)))
    print("\n### Energy balance of the 76-sample solutions (luminance; absorbed from what was shot)\n")
    print("| scene | emitted | absorbed | unshot | lost by the form factors | shots |\n|---|---:|---:|---:|---:|---:|")
    for label, b, shots in balances:
        print(f"| {label} | 100% | {b.absorbed / b.emitted:.2%} | {b.unshot / b.emitted:.4%} | "
              f"{b.lost / b.emitted:.2%} | {shots} |")  # fmt: skip


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--size", type=int, default=400)
    args = p.parse_args()
    a = direct_lighting(args.size, "lin_rec709")
    b = direct_lighting(args.size, "ACEScg")
    print("\n### Mean ΔE00 in the two working spaces (inputs, coefficients and ΔE00 in the same space)\n")
    print("| light / method | lin_rec709 | ACEScg |\n|---|---:|---:|")
    for key in a:
        print(f"| {key[0]} / {key[1]} | {a[key]:.2f} | {b[key]:.2f} |")
    radiosity()


if __name__ == "__main__":
    main()
