"""Fit the sensors of ``cat:learned`` and write relight/data/learned_cat.json (a few minutes).

    python scripts/make_learned_cat.py

The fit uses training data only (relight.methods.training: training lights, measured training
reflectances; docs/methods.md, the protocol). tests/test_learned.py recomputes the objective at the
shipped sensors and checks that they are a minimum.
"""

import json
import time

import numpy as np

from relight.methods import learned

if __name__ == "__main__":
    import colour

    t0 = time.perf_counter()
    data = learned.TrainingData()
    bradford = learned.objective(colour.adaptation.CAT_BRADFORD, data)
    sensors = learned.fit(data)
    result_sensors = len(sensors)
    result = {
        "method": "cat:learned",
        "sensors": result_sensors,
        "matrix_xyz": np.round(sensors, 12).tolist(),
        "objective": learned.objective(np.round(sensors, 12), data),
        "objective_bradford": bradford,
        "objective_is": "mean CIEDE2000 over the training relights (Lab relative to the new light)",
        "training": {
            "pairs": learned.PAIRS,
            "pair_seed": learned.PAIR_SEED,
            "lights": "relight.methods.training.training_lights",
            "reflectances": "relight.methods.training.measured_reflectances (238)",
            "cmfs": learned.CMFS,
            "loss": f"scipy least_squares soft_l1, f_scale {learned.LOSS_SCALE} (ΔE00)",
            "start": "Bradford's matrix; a fourth sensor warm-started on a subsample (relight.methods.learned.fit)",
        },
        "command": "python scripts/make_learned_cat.py",
    }
    with open(learned.DATA, "w", encoding="utf-8") as f:
        json.dump(result, f, indent=1, ensure_ascii=False)
        f.write("\n")
    print(
        f"wrote {learned.DATA}: training mean ΔE00 {result['objective']:.4f} (Bradford {bradford:.4f}) "
        f"in {time.perf_counter() - t0:.0f} s"
    )
