"""Every number of docs/validation.md: direct-lighting and radiosity ΔE00 against the spectral reference,
the band count chosen by an error bound, and the test of "four well-chosen spectral samples".

    python benchmarks/validation_scenes.py
"""

from __future__ import annotations

import relight
from relight.radiosity import solve, study
from relight.render import direct, scene, sheet, spectra


def row(name, s):
    return f"| {name} | {s['mean']:.2f} | {s['p95']:.2f} | {s['max']:.2f} |"


def direct_lighting(K):
    print("## Direct lighting, Cornell box, 400x400, 4x4 light samples (ΔE00 vs 76-band spectral, lit pixels)")
    print("| light / method | mean | p95 | max |\n|---|---:|---:|---:|")
    for light in ("white", "cyan"):
        out = direct.render(scene.cornell(), light, K=K, size=(400, 400))
        ref = out["spectral"]
        mask = (ref["material"] >= 0) & (ref["emission"] == 0)
        images = {m: out[m]["rgb"] for m in direct.METHODS}
        _, stats = sheet.compare(images, "spectral", mask, spectra.colorimetry())
        for m, s in stats.items():
            print(row(f"{light} / {m}", s))
        red = out["inputs"].materials.index("red")
        wall = (ref["material"] == red) & (ref["g"] > 0)
        r = {m: images[m][wall].mean(axis=0) for m in images}
        print(
            f"| {light}: red wall mean RGB | "
            + "; ".join(f"{m} ({v[0]:.4f}, {v[1]:.4f}, {v[2]:.4f})" for m, v in r.items())
            + " | | |"
        )


def radiosity(K):
    print("\n## Radiosity (hemicube 128, threshold 1e-4, refine tol 1, 2 levels; ΔE00 per patch vs 76 bands)")
    print("| scene / method | mean (area-weighted) | p95 | max |\n|---|---:|---:|---:|")
    setups = {}
    for name in ("cornell", "lounge"):
        s = study.Setup(name)
        setups[name] = s
        ref, sol = s.spectral(76)
        e_spec = solve.energy_balance(s.F, sol, s.emission[:, None] * s.spd, s.rho_spectral, s.area)
        for label, method, k in (
            ("classical", "classical", None),
            ("bilinear", "bilinear", K),
            ("bilinear alpha=(0,0,1) (fig. 6)", "bilinear", K.with_transfer((0, 0, 1))),
        ):
            print(row(f"{name} ({len(s.patches)} patches) / {label}", s.stats(s.delta_e(s.rgb(method, k)[0], ref))))
        print(f"| {name}: energy balance error (76-band spectral) | {e_spec:.4f} | | |")
    print("\n## Spectral band count (max ΔE00 over patches vs 76 bands; bound 1.0)")
    for name, s in setups.items():
        fine = s.spectral(76)[0]
        n, errors = study.choose_bands(s, 1.0, fine)
        print(f"- {name}: chosen n = {n}; " + ", ".join(f"{k}: {v:.2f}" for k, v in errors.items()))
        edges, best = study.best_four_bands(s, fine)
        nm = [float(spectra.GRID[e]) if e < len(spectra.GRID) else 704.0 for e in edges]
        u4 = s.delta_e(s.spectral(4)[0], fine)
        b4 = s.delta_e(s.spectral(edges)[0], fine)
        print(
            f"  - 4 equal bands: mean {s.stats(u4)['mean']:.2f}, max {u4.max():.2f}; 4 optimised bands "
            f"(edges at {nm} nm): mean {s.stats(b4)['mean']:.2f}, max {best:.2f}"
        )


def main():
    K = relight.coefficients("lin_rec709")
    print(f"coefficients: {K.name}")
    direct_lighting(K)
    radiosity(K)


if __name__ == "__main__":
    main()
