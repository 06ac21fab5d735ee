"""The accuracy tasks against spectral ground truth: two tasks, two modes, per evaluation set and light family.

Tasks (the lights are evaluation lights only, :mod:`relight.bench.data`):

- *reflection*: the colour of a surface under a light L, predicted from its colour under the reference
  white and L's colour: a relight from D65 to L. The reference white is D65, not the equal-energy E,
  because relight's working spaces put D65 at (1, 1, 1) and the bilinear coefficients are normalised so
  that (1, 1, 1) is the neutral element of ⊗: a surface's colour under D65 is its RGB albedo and
  ``albedo ⊗ L`` is the renderer's product. D65 is a training light; L never is.
- *relighting*: the colour under L2 predicted from the colour under L1, over the ordered pairs of
  :func:`relight.bench.data.relight_pairs`, as ``relight apply`` does.

Modes:

- *spectral* ("SPDs known"): the lights are given by name, with their spectra; every method runs.
- *rgb* ("RGB only"): the lights are given as their r,g,b triples alone (``--from 0.4,0.9,1.0``), the
  paper's case; the methods that need SPDs cannot run, and ``auto`` decides from the RGB.

The chart fits (``chart-fit``, ``chart-fit:rootpoly``) run in both modes with a chart in the plate: a
ColorChecker of :data:`CHART_SURFACES` under the old light, with :data:`CHART_NOISE` relative noise
(:func:`relight.methods.chart.synthetic_chart`), compared with the method's default reference (BabelColor's
average), as a real chart never is its reference. Both are training sets; the evaluation reflectances are
what is scored, never the chart. In the RGB-only mode the new light has no SPD, so the reference is adapted.

Errors: CIEDE2000 with CIELAB relative to the target light's white (its RGB, luminance 1); mean, p95 and
max over all (reflectance, light) samples, and the same per evaluation set and per family of the target
light; share of non-finite results and of blown-up ones (a channel above :data:`BLOWN_UP`; true colours
here are below 2). ``spectral-fit:de2000`` (:data:`SLOW`) is scored on a tenth of the pairs.
"""

from __future__ import annotations

import collections

import numpy as np

from . import data

BLOWN_UP = 10.0
#: Methods whose plan is an iterative fit of a second or more per light pair: scored on every
#: :data:`SLOW_STRIDE`-th pair of each task only (the row's ``pairs`` says how many), and not in quick runs.
SLOW = ("spectral-fit:de2000",)
SLOW_STRIDE = 10
#: Methods that fit per plate in a tenth of a second or more (chart-fit's ΔE00 refinement): every pair in
#: quick runs, every :data:`SLOW_STRIDE`-th pair in full ones (the row's ``pairs`` says how many).
STRIDED = ("chart-fit",)
#: The chart in the plate for the chart fits: its reflectances and its relative noise (seeded).
CHART_SURFACES, CHART_NOISE, CHART_SEED = "ColorChecker N Ohta", 0.005, 2004
MODES = ("spectral", "rgb")
MODE_TITLES = {"spectral": "SPDs of both lights known", "rgb": "RGB triples only"}


def variants() -> list[dict]:
    """Every registered method, then bilinear variants: the paper's preset and blends toward classical."""
    import relight

    out = [dict(label=m.name, method=m.name, needs=m.needs) for m in relight.list_methods()]
    computed = relight.coefficients(data.SPACE)
    paper = relight.coefficients("iso_rgb_rr5227")
    out += [
        dict(label="bilinear[iso_rgb_rr5227]", method="bilinear", needs="RGB", coefficients=paper),
        dict(label="bilinear blend=0.5", method="bilinear", needs="RGB", coefficients=computed.blend(0.5)),
        dict(label="bilinear blend=0.75", method="bilinear", needs="RGB", coefficients=computed.blend(0.75)),
        dict(label="bilinear[iso_rgb_rr5227] blend=0.5", method="bilinear", needs="RGB", coefficients=paper.blend(0.5)),
    ]
    return out


def plate_chart(light, ws):
    """The chart a plate lit by ``light`` shows, for the chart fits (None for a light without SPD)."""
    from relight.methods.chart import Chart, synthetic_chart

    if light.sd is None:
        return None
    return Chart(synthetic_chart(light, ws, data.CMFS, surfaces=CHART_SURFACES, noise=CHART_NOISE, seed=CHART_SEED))


def predict(variant: dict, source, target, colours: np.ndarray, ws, chart=None) -> tuple[np.ndarray, str]:
    """(prediction (N, 3), plan description) of a variant for colours under ``source`` (``chart``: the
    plate's, for the chart fits)."""
    from relight.methods import Context, get

    ctx = Context(
        ws, coefficients=variant.get("coefficients"), cmfs=data.CMFS, options={"kernel": "numpy"}, chart=chart
    )
    plan = get(variant["method"]).plan(source, target, ctx)
    if plan.matrix is not None:
        return colours @ plan.matrix.T, plan.description
    return plan.per_pixel(colours.copy()), plan.description


def delta_e(pred: np.ndarray, truth: np.ndarray, white_rgb, ws) -> np.ndarray:
    """ΔE00 of predictions against the truth, CIELAB relative to ``white_rgb`` (one white, or one per row)."""
    import colour

    white_xy = colour.XYZ_to_xy(np.asarray(white_rgb, float) @ ws.rgb_to_xyz.T)
    with np.errstate(all="ignore"):
        lab_pred = colour.XYZ_to_Lab(pred @ ws.rgb_to_xyz.T, white_xy)
        lab_truth = colour.XYZ_to_Lab(truth @ ws.rgb_to_xyz.T, white_xy)
        return np.asarray(colour.delta_E(lab_pred, lab_truth, method="CIE 2000"))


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
        nonfinite_share=float(1 - finite.mean()) if de.size else 0.0,
        blown_up_share=float(blown.mean()) if de.size else 0.0,
    )


def _grouped(de: np.ndarray, labels: np.ndarray) -> dict[str, dict]:
    out = {}
    for label in dict.fromkeys(labels.tolist()):
        d = de[labels == label]
        d = d[np.isfinite(d)]
        out[label] = dict(n=int(d.size), mean_de00=float(d.mean()), p95_de00=float(np.percentile(d, 95)))
    return out


def rgb_only(light):
    """The same light without its spectrum: what a method sees when it is given as r,g,b."""
    from relight.colorimetry.illuminants import Illuminant

    return Illuminant(",".join(f"{v:.6g}" for v in light.rgb), light.rgb)


def _task(v: dict, mode: str, pairs, lights, truths, set_labels, ws, choices: collections.Counter) -> dict | None:
    preds, truth, whites, families, per_pair, refused = [], [], [], [], {}, 0
    for s, t in pairs:
        src, dst = (lights[s], lights[t]) if mode == "spectral" else (rgb_only(lights[s]), rgb_only(lights[t]))
        chart = plate_chart(lights[s], ws) if v["needs"] == "chart" else None  # the plate has its true light
        try:
            pred, desc = predict(v, src, dst, truths[s], ws, chart)
        except ValueError:
            refused += 1
            continue
        if v["label"] == "auto":
            choices[desc.split(": ")[0].removeprefix("auto chose ")] += 1
        preds.append(pred)
        truth.append(truths[t])
        whites.append(np.broadcast_to(lights[t].rgb, pred.shape))
        families += [data.family(t)] * len(pred)
        per_pair[f"{s} -> {t}"] = len(preds) - 1
    if not preds:
        return None
    pred, truth, whites = np.concatenate(preds), np.concatenate(truth), np.concatenate(whites)
    de = delta_e(pred, truth, whites, ws)
    n = len(set_labels)
    row = summarise(de, pred)
    row.update(
        refused_pairs=refused,
        per_set=_grouped(de, np.tile(set_labels, len(preds))),
        per_family=_grouped(de, np.asarray(families)),
        per_pair_mean_de00={k: float(np.nanmean(de[i * n : (i + 1) * n])) for k, i in per_pair.items()},
    )
    return row


def run(quick: bool = False, log=print) -> dict:
    """Both tasks in both modes for every variant: {"results": [row, ...], "auto_choices": {...}, ...}."""
    from relight.colorimetry.illuminants import resolve
    from relight.colorimetry.spaces import working_space

    ws = working_space(data.SPACE)
    sets = data.evaluation_sets(quick)
    refl = np.concatenate(list(sets.values()))
    set_labels = np.concatenate([[name] * len(x) for name, x in sets.items()])
    tasks = {"reflection": [("D65", n) for n in data.reflect_lights(quick)], "relighting": data.relight_pairs(quick)}
    names = {"D65"} | {x for pairs in tasks.values() for p in pairs for x in p}
    lights = {n: resolve(n, ws, cmfs=data.CMFS) for n in names}
    truths = {n: data.truth(refl, light, ws) for n, light in lights.items()}
    rows, choices = [], {}
    for v in variants():
        for mode in MODES:
            if mode == "rgb" and v["needs"] == "SPDs":
                continue
            for task, pairs in tasks.items():
                if v["label"] in SLOW:
                    if quick:
                        continue
                    pairs = pairs[::SLOW_STRIDE]
                elif v["label"] in STRIDED and not quick:
                    pairs = pairs[::SLOW_STRIDE]
                counter = collections.Counter()
                row = _task(v, mode, pairs, lights, truths, set_labels, ws, counter)
                if row is None:
                    continue
                row = dict(method=v["label"], base_method=v["method"], needs=v["needs"], mode=mode, task=task,
                           pairs=len(pairs), **row)  # fmt: skip
                rows.append(row)
                if counter:
                    choices[f"{mode} {task}"] = dict(counter.most_common())
            done = [r for r in rows if r["method"] == v["label"] and r["mode"] == mode]
            log(
                f"  {v['label']:36} {mode:8} "
                + "  ".join(f"{r['task']} {r['mean_de00']:5.2f} / p95 {r['p95_de00']:5.2f}" for r in done)
            )
    return dict(
        space=data.SPACE,
        cmfs=data.CMFS,
        training_sets=list(data.TRAINING),
        evaluation_sets={name: len(x) for name, x in sets.items()},
        reflectances=len(refl),
        evaluation_lights={n: data.family(n) for n in data.evaluation_lights(quick)},
        relighting_pairs=[f"{s} -> {t}" for s, t in tasks["relighting"]],
        modes=MODE_TITLES,
        results=rows,
        auto_choices=choices,
    )
