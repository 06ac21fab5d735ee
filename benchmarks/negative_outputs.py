"""Negative outputs of the bilinear relight from non-negative inputs: how often, how large, and what the
``negative=`` policies (keep / clamp / soft-clip) do to the error against spectral ground truth.

    python benchmarks/negative_outputs.py [--quick]

1. The bundled example photograph relit as in `relight example` (blue sky 0.4,0.9,1.0 -> yellow
   1.0,0.9,0.1, bilinear, lin_rec709): the share of pixels, all of whose channels are >= 0, that come out
   with a negative channel, and how negative (relative to the pixel's luminance).
2. The soft-clip knee (a multiple of the pixel's luminance), chosen on training data only (DESIGN.md's
   protocol): the training reflectances (ColorChecker N Ohta, BabelColor Average, rawtoaces 190) relit
   between training lights (CIE A, D50, D75, FL2, FL7, FL11, 3200 K Planckian), every ordered pair.
3. The effect of each policy on ΔE00 against spectral truth on `relight bench`'s relighting task
   (evaluation reflectances, every ordered pair of its lights, the lights as RGB), over every sample and
   over the samples whose relight has a negative channel (the only ones a policy changes).
"""

from __future__ import annotations

import argparse

import numpy as np

import relight
from relight import engine
from relight.bench import accuracy, data

TRAINING_LIGHTS = ("A", "D50", "D75", "FL2", "FL7", "FL11", "3200K")
KNEES = (0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2)


def example_photo() -> None:
    from importlib import resources

    import OpenImageIO as oiio

    from relight.colorimetry.spaces import working_space
    from relight.example import SOURCE, TARGET

    path = resources.files("relight").joinpath("data/examples/MtTamWest.exr")
    px = oiio.ImageBuf(str(path)).get_pixels(oiio.FLOAT)[..., :3].reshape(-1, 3)
    out = relight.relight(px, SOURCE, TARGET, space="lin_rec709", method="bilinear")
    y = out @ working_space("lin_rec709").rgb_to_xyz[1]
    ok = (px >= 0).all(axis=1)
    neg = ok & (out < 0).any(axis=1)
    depth = -out[neg].min(axis=1) / np.maximum(y[neg], 1e-12)
    print("## 1. The example photograph (607x366, bilinear, blue sky -> yellow)")
    print(f"- pixels with every channel >= 0: {ok.sum()} of {len(px)}")
    print(f"- of those, with a negative channel after the relight: {neg.sum()} ({neg.sum() / ok.sum():.2%})")
    print(f"- which channel: R {(out[neg, 0] < 0).mean():.0%}, G {(out[neg, 1] < 0).mean():.0%}, "
          f"B {(out[neg, 2] < 0).mean():.0%} of them")  # fmt: skip
    print(f"- how negative, as -min(channel) / Y: median {np.median(depth):.3f}, p95 {np.percentile(depth, 95):.3f}, "
          f"max {depth.max():.3f}")  # fmt: skip


def relit(reflectances, pairs, lights, ws, policy, knee=None):
    """(prediction, truth, target white) stacked over the pairs, the lights given to bilinear as RGB."""
    preds, truths, whites = [], [], []
    for s, t in pairs:
        src = data.truth(reflectances, lights[s], ws)
        old = engine.SOFT_CLIP_KNEE
        engine.SOFT_CLIP_KNEE = knee if knee is not None else old
        try:
            pred = relight.relight(src, lights[s].rgb, lights[t].rgb, space=data.SPACE, method="bilinear",
                                   negative=policy)  # fmt: skip
        finally:
            engine.SOFT_CLIP_KNEE = old
        preds.append(pred)
        truths.append(data.truth(reflectances, lights[t], ws))
        whites.append(np.broadcast_to(lights[t].rgb, pred.shape))
    return np.concatenate(preds), np.concatenate(truths), np.concatenate(whites)


def delta_e(pred, truth, whites, ws) -> np.ndarray:
    out = np.empty(len(pred))
    for w in np.unique(whites, axis=0):
        at = (whites == w).all(axis=1)
        out[at] = accuracy.delta_e(pred[at], truth[at], w, ws)
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="the bench's quick sets and lights")
    args = p.parse_args()
    from relight.colorimetry.illuminants import resolve
    from relight.colorimetry.spaces import working_space
    from relight.methods import spectral

    ws = working_space(data.SPACE)
    example_photo()

    train = spectral.training_reflectances(data.CMFS)
    train_pairs = [(a, b) for a in TRAINING_LIGHTS for b in TRAINING_LIGHTS if a != b]
    lights = {n: resolve(n, ws, cmfs=data.CMFS) for n in TRAINING_LIGHTS}
    keep, truth, whites = relit(train, train_pairs, lights, ws, "keep")
    affected = (keep < 0).any(axis=1)
    print(f"\n## 2. The soft-clip knee, on training data ({len(train)} reflectances x {len(train_pairs)} light pairs)")
    print(f"- samples with a negative channel under keep: {affected.mean():.2%}")
    print("| knee (x Y) | mean ΔE00, affected samples |\n|---:|---:|")
    scores = {}
    for knee in KNEES:
        pred, _, _ = relit(train, train_pairs, lights, ws, "soft-clip", knee)
        scores[knee] = float(delta_e(pred[affected], truth[affected], whites[affected], ws).mean())
        print(f"| {knee:g} | {scores[knee]:.3f} |")
    clamp, _, _ = relit(train, train_pairs, lights, ws, "clamp")
    for name, pred in (("(clamp)", clamp), ("(keep)", keep)):
        print(f"| {name} | {delta_e(pred[affected], truth[affected], whites[affected], ws).mean():.3f} |")
    best = min(scores, key=scores.get)
    print(f"- best knee on training: {best:g} (engine.SOFT_CLIP_KNEE = {engine.SOFT_CLIP_KNEE:g})")

    refl = data.evaluation_reflectances(args.quick)
    pairs = data.relight_pairs(args.quick)
    lights = {n: resolve(n, ws, cmfs=data.CMFS) for p_ in pairs for n in p_}
    print(f"\n## 3. Evaluation: relight bench's relighting task ({len(refl)} reflectances x {len(pairs)} pairs, "
          "RGB lights)")  # fmt: skip
    results = {}
    for policy in ("keep", "clamp", "soft-clip"):
        pred, truth, whites = relit(refl, pairs, lights, ws, policy)
        results[policy] = (pred, delta_e(pred, truth, whites, ws))
    affected = (results["keep"][0] < 0).any(axis=1)
    print(f"- samples with a negative channel under keep: {affected.sum()} of {len(affected)} ({affected.mean():.2%})")
    print("| policy | mean ΔE00 (all) | p95 (all) | mean ΔE00 (affected) | p95 (affected) | negative channels left |")
    print("|---|---:|---:|---:|---:|---:|")
    for policy, (pred, de) in results.items():
        print(f"| {policy} | {de.mean():.3f} | {np.percentile(de, 95):.3f} | {de[affected].mean():.3f} | "
              f"{np.percentile(de[affected], 95):.3f} | {(pred < 0).any(axis=1).mean():.2%} |")  # fmt: skip


if __name__ == "__main__":
    main()
