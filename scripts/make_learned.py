"""Fit the learned RGB-only methods and write their parameters into relight/data/ (minutes each).

    python scripts/make_learned.py cat        # cat:learned's sensors -> relight/data/learned_cat.json
    python scripts/make_learned.py bilinear   # bilinear:learned's coefficients -> relight/data/learned_bilinear.json

Both fits use training data only (relight.methods.training: training lights, measured training
reflectances; docs/methods.md, the protocol). tests/test_learned.py recomputes the objectives at the
shipped parameters.
"""

import argparse
import json
import time

import numpy as np

from relight.methods import learned, learned_bilinear

TRAINING = {
    "pairs": learned.PAIRS,
    "pair_seed": learned.PAIR_SEED,
    "warm_start": f"{learned.WARM_PAIRS} pairs, seed {learned.WARM_SEED}",
    "lights": "relight.methods.training.training_lights",
    "reflectances": "relight.methods.training.measured_reflectances (238)",
    "cmfs": learned.CMFS,
    "loss": f"scipy least_squares soft_l1, f_scale {learned.LOSS_SCALE} (ΔE00)",
}


def write(path, result) -> None:
    with open(path, "w", encoding="utf-8") as f:
        json.dump(result, f, indent=1, ensure_ascii=False)
        f.write("\n")


def main() -> None:
    import colour

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("which", choices=("cat", "bilinear"))
    args = parser.parse_args()
    t0 = time.perf_counter()
    data = learned.TrainingData()
    bradford = learned.objective(colour.adaptation.CAT_BRADFORD, data)
    common = {
        "objective_bradford": bradford,
        "objective_is": "mean CIEDE2000 over the training relights (Lab relative to the new light)",
        "training": TRAINING,
        "command": f"python scripts/make_learned.py {args.which}",
    }
    if args.which == "cat":
        sensors = np.round(learned.fit(data), 12)
        result = {"method": "cat:learned", "sensors": len(sensors), "matrix_xyz": sensors.tolist()}
        result["objective"] = learned.objective(sensors, data)
        path = learned.DATA
    else:
        from relight.methods import Context
        from relight.methods.bilinear import coefficients_for
        from relight.methods.learned_bilinear import _fit_space

        k = np.round(learned_bilinear.fit(data), 12)
        result = {"method": "bilinear:learned", "space": learned.FIT_SPACE, "K": k.tolist()}
        result["objective"] = learned_bilinear.objective(k, data)
        computed = coefficients_for(Context(_fit_space(), cmfs=learned.CMFS)).K
        result["objective_cmf_coefficients"] = learned_bilinear.objective(computed, data)
        path = learned_bilinear.DATA
    result.update(common)
    write(path, result)
    print(
        f"wrote {path}: training mean ΔE00 {result['objective']:.4f} (Bradford {bradford:.4f}) "
        f"in {time.perf_counter() - t0:.0f} s"
    )


if __name__ == "__main__":
    main()
