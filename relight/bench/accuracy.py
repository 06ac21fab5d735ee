"""The two accuracy tasks against spectral ground truth, for every method and bilinear variant.

- *reflection*: the colour of a surface under a light L, predicted from its colour under the reference
  white and L's colour: a relight from D65 to L. The reference white is D65, not the equal-energy E the
  issue names, because relight's working spaces put D65 at (1, 1, 1) and the bilinear coefficients are
  normalised so that (1, 1, 1) is the neutral element of ⊗: a surface's colour under D65 is its RGB albedo
  and ``albedo ⊗ L`` is the renderer's product. Under E a white reflector is not (1, 1, 1).
- *relighting*: the colour under L2 predicted from the colour under L1 (every ordered pair of
  :data:`relight.bench.data.RELIGHT_LIGHTS`), as ``relight apply`` does.

Errors: CIEDE2000 with CIELAB relative to the target light's white (its RGB, luminance 1); mean, p95
and max over all (reflectance, light) samples; share of non-finite results and of blown-up ones (a
channel above :data:`BLOWN_UP`; true colours here are below 2).
"""

from __future__ import annotations

import numpy as np

from . import data

BLOWN_UP = 10.0


def variants() -> list[dict]:
    """Every registered method, then bilinear variants: the paper's preset and blends toward classical."""
    import relight

    out = [dict(label=m.name, method=m.name, needs=m.needs) for m in relight.methods()]
    computed = relight.coefficients(data.SPACE)
    paper = relight.coefficients("iso_rgb_rr5227")
    out += [
        dict(label="bilinear[iso_rgb_rr5227]", method="bilinear", needs="RGB", coefficients=paper),
        dict(label="bilinear blend=0.5", method="bilinear", needs="RGB", coefficients=computed.blend(0.5)),
        dict(label="bilinear blend=0.75", method="bilinear", needs="RGB", coefficients=computed.blend(0.75)),
        dict(label="bilinear[iso_rgb_rr5227] blend=0.5", method="bilinear", needs="RGB", coefficients=paper.blend(0.5)),
    ]
    return out


def predict(variant: dict, source, target, colours: np.ndarray, ws) -> tuple[np.ndarray, str]:
    """(prediction (N, 3), plan description) of a variant for colours under ``source``."""
    from relight.methods import Context, get

    ctx = Context(ws, coefficients=variant.get("coefficients"), cmfs=data.CMFS, options={"kernel": "numpy"})
    plan = get(variant["method"]).plan(source, target, ctx)
    if plan.matrix is not None:
        return colours @ plan.matrix.T, plan.description
    return plan.per_pixel(colours.copy()), plan.description


def delta_e(pred: np.ndarray, truth: np.ndarray, white_rgb, ws) -> np.ndarray:
    import colour

    from relight.methods import spectral

    with np.errstate(all="ignore"):
        return np.asarray(
            colour.delta_E(spectral.lab(pred, white_rgb, ws), spectral.lab(truth, white_rgb, ws), method="CIE 2000")
        )


def summarise(de: np.ndarray, preds: np.ndarray) -> dict:
    finite = np.isfinite(preds).all(-1)
    blown = finite & (np.abs(preds) > BLOWN_UP).any(-1)
    good = finite & ~blown & np.isfinite(de)
    d = de[good]
    return dict(
        n=int(de.size),
        mean_de00=float(d.mean()) if d.size else float("nan"),
        p95_de00=float(np.percentile(d, 95)) if d.size else float("nan"),
        max_de00=float(d.max()) if d.size else float("nan"),
        nonfinite_share=float(1 - finite.mean()),
        blown_up_share=float(blown.mean()),
    )


def run(quick: bool = False, log=print) -> dict:
    """Both tasks for every variant: {"sets": ..., "results": [row, ...], "auto_choices": {...}}."""
    from relight.illuminants import resolve
    from relight.spaces import working_space

    ws = working_space(data.SPACE)
    refl = data.evaluation_reflectances(quick)
    lights = {
        n: resolve(n, ws, cmfs=data.CMFS)
        for n in {*data.reflect_lights(quick), "D65"} | {x for p in data.relight_pairs(quick) for x in p}
    }
    truths = {n: data.truth(refl, light, ws) for n, light in lights.items()}
    tasks = {
        "reflection": [("D65", n) for n in data.reflect_lights(quick)],
        "relighting": data.relight_pairs(quick),
    }
    rows, choices = [], {}
    for v in variants():
        for task, pairs in tasks.items():
            des, preds, refused, per_light = [], [], 0, {}
            for s, t in pairs:
                try:
                    pred, desc = predict(v, lights[s], lights[t], truths[s], ws)
                except ValueError:
                    refused += 1
                    continue
                if v["label"] == "auto":
                    choices[f"{s} -> {t}"] = desc.split(": ")[0].removeprefix("auto chose ")
                de = delta_e(pred, truths[t], lights[t].rgb, ws)
                des.append(de)
                preds.append(pred)
                per_light[f"{s} -> {t}"] = float(np.nanmean(de))
            row = dict(method=v["label"], base_method=v["method"], needs=v["needs"], task=task, pairs=len(pairs))
            row.update(
                summarise(np.concatenate(des), np.concatenate(preds))
                if des
                else summarise(np.zeros(0), np.zeros((0, 3)))
            )
            row["refused_pairs"] = refused
            row["per_pair_mean_de00"] = per_light
            rows.append(row)
        r, g = rows[-2], rows[-1]
        log(f"  {v['label']:36} reflection {r['mean_de00']:6.2f}  relighting {g['mean_de00']:6.2f} (mean ΔE00)")
    sets = {name: len(x) for name, x in data.evaluation_sets(quick).items()}
    return dict(
        space=data.SPACE,
        cmfs=data.CMFS,
        training_sets=list(data.TRAINING),
        auto_decision_sets=["ColorChecker N Ohta", "BabelColor Average"],
        evaluation_sets=sets,
        reflectances=len(refl),
        reflection_lights=data.reflect_lights(quick),
        relighting_pairs=[f"{s} -> {t}" for s, t in data.relight_pairs(quick)],
        results=rows,
        auto_choices=choices,
    )
