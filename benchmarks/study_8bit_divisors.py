"""Where ⊘ fails on the 8-bit cube: the sign of det(sum_e C_e K_e) over all 256³ colours.

The paper (section 5.3) says that for 8-bit colours the divisor's matrix is singular only at (0,0,0).
This counts, for each set of coefficients, the 8-bit colours whose determinant is negative, zero or
positive, and those whose conditioning falls below thresholds, and lists the worst ones.

    python benchmarks/study_8bit_divisors.py            # markdown to stdout (docs/stability.md)
"""

from __future__ import annotations

import argparse

import numpy as np

import relight
from relight.maths.operators import operator_matrix

THRESHOLDS = (1e-2, relight.DEFAULT_THRESHOLD, 1e-4)


def study(k) -> dict:
    v = np.arange(256, dtype=np.float64) / 255.0
    g, b = (x.ravel() for x in np.meshgrid(v, v, indexing="ij"))
    counts = {"negative": 0, "zero": 0, "positive": 0, **{t: 0 for t in THRESHOLDS}}
    worst = []  # (conditioning, r, g, b) of the least conditioned colour per red level
    for r in range(256):
        cube = np.stack([np.full_like(g, v[r]), g, b], axis=-1)
        det = np.linalg.det(operator_matrix(cube, k))
        score = relight.conditioning(cube, k)
        counts["negative"] += int((det < 0).sum())
        counts["zero"] += int((det == 0).sum())
        counts["positive"] += int((det > 0).sum())
        for t in THRESHOLDS:
            counts[t] += int((score < t).sum())
        score[(g == 0) & (b == 0) & (r == 0)] = np.inf  # black is the expected singular point
        i = int(score.argmin())
        worst.append((float(score[i]), r, round(g[i] * 255), round(b[i] * 255)))
    worst.sort()
    return {"counts": counts, "worst": worst[:5]}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.parse_args(argv)
    sets = {
        "iso_rgb_rr5227 (the paper's table)": relight.coefficients("iso_rgb_rr5227"),
        "lin_rec709, CIE 1931 2°, D65 (computed)": relight.coefficients("lin_rec709"),
        "ACEScg, CIE 1931 2°, D65 (computed)": relight.coefficients("ACEScg"),
    }
    total = 256**3
    print("| coefficients | det < 0 | det = 0 | det > 0 | " + " | ".join(f"cond < {t:g}" for t in THRESHOLDS) + " |")
    print("|---|---:|---:|---:|" + "---:|" * len(THRESHOLDS))
    results = {}
    for name, k in sets.items():
        res = results[name] = study(k)
        c = res["counts"]
        cells = [f"{c[key]:,} ({100 * c[key] / total:.2f}%)" for key in ("negative", "zero", "positive", *THRESHOLDS)]
        print(f"| {name} | " + " | ".join(cells) + " |")
    print()
    print("Least conditioned 8-bit colours other than black (conditioning, r, g, b):")
    print()
    for name, res in results.items():
        listed = "; ".join(f"{s:.1e} at ({r}, {g}, {b})" for s, r, g, b in res["worst"])
        print(f"- {name}: {listed}")


if __name__ == "__main__":
    main()
