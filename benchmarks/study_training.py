"""Model selection for the learned methods, on training data only (docs/methods.md, the protocol).

Usage::

    python benchmarks/study_training.py [--skip-rgb] [--skip-spectral] [--skip-auto | --only-auto] [--json OUT.json]

Nothing here fits, tunes or chooses on evaluation data; the evaluation column (the bench's relighting
pairs of evaluation lights and its evaluation reflectances) is printed only to report how each choice
does there.

- **Spectral fits** (both SPDs known): 1200 random ordered pairs of training lights; the 238 measured
  training reflectances in 4 folds (a ColorChecker patch and its other measurement in one fold): each
  variant is fitted on three folds and scored (mean / p95 ΔE00) on the fourth. Variants: root-polynomial
  degree 1 (a 3x3 matrix), 2 and 3; unweighted, CIELAB-weighted, or CIE94-weighted least squares; with
  or without the synthetic training reflectances (at a weight relative to the measured ones).
- **RGB-only methods**: the training lights split in two halves at random (seed 11): each idea is fitted
  on 400 pairs of half A and scored on 800 pairs of half B (lights it has not seen). Ideas: von Kries in
  learned sensors (3, 4 or 5), the bilinear operators with coefficients fitted for relighting (⊘ then
  ⊗, 27 numbers, from the CMF-derived ones; and kept coherent, 18 numbers), a relight matrix that also
  depends smoothly on the two lights' chromaticities (the 4-sensor von Kries times learned degree-2
  polynomial corrections), and a kernel regression of per-pair least-squares matrices over the bank.
- **auto's rule from RGB lights** (``--only-auto``): the same split; the candidates fitted on half A, the
  rule's nearest pairs and bank ranking taken from A, its choices scored on 800 pairs of half B; the
  shipped rule against the nearest pairs deciding alone, and against each candidate always.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from relight.bench import data
from relight.colorimetry.spaces import working_space
from relight.methods import rootpoly, spectral, training

CMFS = data.CMFS
LOSS_SCALE = 2.0


def de00(pred, truth, white_xy):
    import colour

    with np.errstate(all="ignore"):
        d = colour.delta_E(colour.XYZ_to_Lab(pred, white_xy), colour.XYZ_to_Lab(truth, white_xy), method="CIE 2000")
    return np.where(np.isfinite(d), d, 100.0)


class Bank:
    """XYZ of reflectances under the training lights (and the evaluation lights, for reporting)."""

    def __init__(self, ws, refl):
        import colour

        from relight.colorimetry.illuminants import resolve

        self.ws = ws
        lights = {n: spd for n, (_, spd) in training.training_lights(CMFS).items()}
        for name in data.evaluation_lights():
            lights[name] = spectral.light_on_grid(resolve(name, ws, cmfs=CMFS), CMFS)
        self.white, self.xyz = {}, {}
        for name, spd in lights.items():
            rgb = spectral.colours_under(np.vstack([np.ones(spd.size), refl]), spd, ws, CMFS)
            xyz = rgb @ ws.rgb_to_xyz.T
            self.white[name], self.xyz[name] = xyz[0], xyz[1:]
        self.xy = {n: colour.XYZ_to_xy(w) for n, w in self.white.items()}

    def stack(self, pairs, rows=None):
        rows = slice(None) if rows is None else rows
        s = np.stack([self.white[a] for a, _ in pairs])
        t = np.stack([self.white[b] for _, b in pairs])
        cs = np.stack([self.xyz[a][rows] for a, _ in pairs])
        ct = np.stack([self.xyz[b][rows] for _, b in pairs])
        wxy = np.repeat(np.stack([self.xy[b] for _, b in pairs])[:, None], ct.shape[1], 1)
        return s, t, cs, ct, wxy


def _pairs(names, k, rng):
    n = len(names)
    drawn = rng.choice(n * (n - 1), k, replace=False)
    src, dst = drawn // (n - 1), drawn % (n - 1)
    dst = dst + (dst >= src)
    return [(names[a], names[b]) for a, b in zip(src, dst, strict=True)]


def _report(name, d_val, d_eval=None, rows=None):
    line = f"{name:46} validation {d_val.mean():6.3f} / p95 {np.percentile(d_val, 95):6.2f}"
    if d_eval is not None:
        line += f"   evaluation {d_eval.mean():6.3f} / p95 {np.percentile(d_eval, 95):6.2f}"
    print(line, flush=True)
    if rows is not None:
        rows.append(
            dict(
                variant=name,
                validation_mean=float(d_val.mean()),
                validation_p95=float(np.percentile(d_val, 95)),
                evaluation_mean=None if d_eval is None else float(d_eval.mean()),
                evaluation_p95=None if d_eval is None else float(np.percentile(d_eval, 95)),
            )
        )


# --- spectral fits ---------------------------------------------------------------------------------


def terms(c, degree):
    if degree == 1:
        return c
    t = rootpoly.terms(c)
    if degree == 2:
        return t
    r, g, b = c[..., 0], c[..., 1], c[..., 2]
    extra = [
        np.cbrt(x * y * z) for x, y, z in ((r, g, g), (r, r, g), (g, b, b), (g, g, b), (r, b, b), (r, r, b), (r, g, b))
    ]
    return np.concatenate([t, np.stack(extra, -1)], -1)


def lab_jacobians(rgb, white, ws):
    """The CIELAB Jacobian alone (the CIE94 one without its chroma and hue weights)."""
    m = ws.rgb_to_xyz
    xyz, wn = rgb @ m.T, m @ white
    fx, fy, fz = (rootpoly._f_prime(xyz[:, i] / wn[i]) / wn[i] for i in range(3))
    j = np.zeros((len(rgb), 3, 3))
    j[:, 0, 1], j[:, 1, 0], j[:, 1, 1], j[:, 2, 1], j[:, 2, 2] = 116 * fy, 500 * fx, -500 * fy, 200 * fy, -200 * fz
    return j @ m


def fit_variant(x, y, w_s, w_t, weighting, ws):
    if weighting == "none":
        gram = x.T @ x
        m = np.linalg.solve(gram, x.T @ y).T
        u = np.linalg.solve(gram, w_s)
        return m + np.outer(w_t - m @ w_s, u) / (w_s @ u)
    jac = rootpoly.de94_jacobians(y, w_t, ws) if weighting == "CIE94" else lab_jacobians(y, w_t, ws)
    return rootpoly.fit_weighted(x, y, jac, w_s, w_t)


def spectral_study(ws, rows) -> None:
    rng = np.random.default_rng(5)
    measured = training.measured_reflectances(CMFS)
    synthetic = training.synthetic_reflectances(CMFS)
    names = list(training.training_lights(CMFS))
    pairs = _pairs(names, 1200, rng)
    spds = {n: s for n, (_, s) in training.training_lights(CMFS).items()}
    rgb = {n: spectral.colours_under(np.vstack([np.ones(s.size), measured]), s, ws, CMFS) for n, s in spds.items()}
    syn = {n: spectral.colours_under(synthetic, s, ws, CMFS) for n, s in spds.items()}
    patch = np.r_[np.arange(24), np.arange(24), np.arange(190)]
    folds = [np.flatnonzero(patch % 4 == k) for k in range(4)]
    print(f"\nspectral fits: {len(pairs)} pairs of training lights, 238 measured reflectances in 4 folds")
    for degree, weighting, syn_weight in [
        (1, "none", 0),
        (1, "CIE94", 0),
        (2, "none", 0),
        (2, "none", 0.1),
        (2, "none", 0.25),
        (2, "none", 1.0),
        (2, "CIELAB", 0),
        (2, "CIE94", 0),
        (2, "CIE94", 0.1),
        (3, "none", 0),
        (3, "none", 0.25),
        (3, "CIE94", 0),
    ]:
        des = []
        for fold in folds:
            train = np.setdiff1d(np.arange(238), fold)
            preds, truths, whites = [], [], []
            for s, t in pairs:
                x, y = rgb[s][1:][train], rgb[t][1:][train]
                if syn_weight:
                    k = np.sqrt(syn_weight * len(train) / len(synthetic))
                    x, y = np.r_[x, syn[s] * k], np.r_[y, syn[t] * k]
                m = fit_variant(terms(x, degree), y, terms(rgb[s][0], degree), rgb[t][0], weighting, ws)
                preds.append(terms(rgb[s][1:][fold], degree) @ m.T)
                truths.append(rgb[t][1:][fold])
                whites.append(np.broadcast_to(rgb[t][0], (len(fold), 3)))
            import colour

            white_xy = colour.XYZ_to_xy(np.concatenate(whites) @ ws.rgb_to_xyz.T)
            des.append(
                de00(np.concatenate(preds) @ ws.rgb_to_xyz.T, np.concatenate(truths) @ ws.rgb_to_xyz.T, white_xy)
            )
        label = f"degree {degree}, {weighting} weights, synthetic x{syn_weight:g}"
        _report(label, np.concatenate(des), rows=rows)
        rows[-1]["fold_means"] = [float(d.mean()) for d in des]
        print(f"{'':46} folds {', '.join(f'{d.mean():.3f}' for d in des)}")


# --- RGB-only methods --------------------------------------------------------------------------------


def von_kries(t, s_xyz, t_xyz):
    g = (t_xyz @ t.T) / (s_xyz @ t.T)
    return np.einsum("cd,pd,de->pce", np.linalg.pinv(t), g, t)


def predict(model, p, s, t, cs):
    return np.einsum("pcd,pnd->pnc", model(p, s, t), cs)


def fit(model, p0, pack, max_nfev=60):
    from scipy.optimize import least_squares

    s, t, cs, ct, wxy = pack
    res = least_squares(
        lambda p: de00(predict(model, p, s, t, cs), ct, wxy).ravel(),
        p0,
        loss="soft_l1",
        f_scale=LOSS_SCALE,
        max_nfev=max_nfev,
        x_scale="jac",
    )
    return res.x


def score(model, p, pack):
    s, t, cs, ct, wxy = pack
    return de00(predict(model, p, s, t, cs), ct, wxy).ravel()


def sensors_model(k):
    return lambda p, s, t: von_kries(p.reshape(k, 3), s, t)


def bilinear_model(ws):
    """(c ⊘ s) ⊗ t with 27 free coefficients, in XYZ around the working space's RGB."""
    m, mi = ws.rgb_to_xyz, np.linalg.inv(ws.rgb_to_xyz)

    def model(p, s, t):
        k = p.reshape(3, 3, 3)
        a_t = np.einsum("pe,ecd->pcd", t @ mi.T, k)
        a_s = np.einsum("pe,ecd->pcd", s @ mi.T, k)
        return m @ (a_t @ np.linalg.inv(a_s)) @ mi

    return model


def uv(xyz):
    d = xyz[..., 0] + 15 * xyz[..., 1] + 3 * xyz[..., 2]
    return np.stack([4 * xyz[..., 0] / d - 0.1978, 9 * xyz[..., 1] / d - 0.4683], -1) * 10


def chroma_model(sensors):
    """The sensors' von Kries, R(t) VK R(s)⁻¹ with R(L) = I + Σ_j f_j(u'v' of L) E_j (degree 2), white kept."""

    def r(e, light):
        u, v = uv(light).T
        f = np.stack([u, v, u * u, u * v, v * v], -1)
        return np.eye(3) + np.einsum("pk,kcd->pcd", f, e)

    def model(p, s, t):
        e = p.reshape(5, 3, 3)
        m = r(e, t) @ von_kries(sensors, s, t) @ np.linalg.inv(r(e, s))
        return m * (t / np.einsum("pcd,pd->pc", m, s))[:, :, None]

    return model


def kernel_model(sensors, bank, names, h):
    """Nadaraya-Watson average, over training pairs near in u'v', of the per-pair least-squares matrices
    relative to the sensors' von Kries; white kept."""
    white = np.stack([bank.white[n] for n in names])
    cs = np.stack([bank.xyz[n] for n in names])
    gram_inv = np.linalg.inv(np.einsum("lnc,lnd->lcd", cs, cs))
    cross = np.einsum("lnc,mnd->lmcd", cs, cs)
    m = np.einsum("lcd,lmde->lmce", gram_inv, cross).transpose(0, 1, 3, 2)
    u = np.einsum("lcd,ld->lc", gram_inv, white)
    r = white[None] - np.einsum("lmcd,ld->lmc", m, white)
    m = m + np.einsum("lmc,ld->lmcd", r, u) / np.einsum("lc,lc->l", white, u)[:, None, None, None]
    n = len(names)
    vk = von_kries(sensors, np.repeat(white, n, 0), np.tile(white, (n, 1))).reshape(n, n, 3, 3)
    resid = np.linalg.solve(vk, m)
    uv_bank = uv(white)

    def model(_, s, t):
        ks = np.exp(-0.5 * ((uv(s)[:, None] - uv_bank[None]) ** 2).sum(-1) / h**2)
        kt = np.exp(-0.5 * ((uv(t)[:, None] - uv_bank[None]) ** 2).sum(-1) / h**2)
        w = np.einsum("pi,pj->pij", ks, kt)
        np.einsum("pii->pi", w)[:] = 0
        w /= w.sum((1, 2), keepdims=True) + 1e-300
        out = von_kries(sensors, s, t) @ np.einsum("pij,ijcd->pcd", w, resid)
        return out * (t / np.einsum("pcd,pd->pc", out, s))[:, :, None]

    return model


def split_training_lights():
    """The RGB studies' split (seed 11): the training lights in halves A and B, 400 pairs of A to fit on
    and 800 pairs of B to validate on."""
    rng = np.random.default_rng(11)
    names = list(training.training_lights(CMFS))
    half = rng.random(len(names)) < 0.5
    a = [n for n, h in zip(names, half, strict=True) if h]
    b = [n for n, h in zip(names, half, strict=True) if not h]
    return a, b, _pairs(a, 400, rng), _pairs(b, 800, rng)


def rgb_study(ws, rows, only_bilinear: bool = False) -> None:
    import colour

    import relight

    bank = Bank(ws, training.measured_reflectances(CMFS))
    a, b, train_pairs, val_pairs = split_training_lights()
    train, val = bank.stack(train_pairs), bank.stack(val_pairs)
    ev = Bank(ws, data.evaluation_reflectances()).stack(data.relight_pairs())
    print(
        f"\nRGB-only methods: fitted on 400 pairs of {len(a)} training lights, validated on 800 pairs of the other "
        f"{len(b)}; evaluation: {len(data.relight_pairs())} pairs of evaluation lights, "
        f"{len(data.evaluation_reflectances())} evaluation reflectances"
    )
    bradford = np.asarray(colour.adaptation.CAT_BRADFORD, float)
    vk3 = sensors_model(3)
    _report("cat:bradford", score(vk3, bradford.ravel(), val), score(vk3, bradford.ravel(), ev), rows)
    computed = relight.coefficients(ws.name).K
    bil = bilinear_model(ws)
    _report(
        "bilinear (coefficients from CMFs)", score(bil, computed.ravel(), val), score(bil, computed.ravel(), ev), rows
    )
    t0 = time.perf_counter()
    p = fit(bil, computed.ravel(), train)
    _report(
        f"bilinear, coefficients fitted ({time.perf_counter() - t0:.0f} s)", score(bil, p, val), score(bil, p, ev), rows
    )
    from relight.methods import learned_bilinear

    coherent = lambda p, s, t: bil(learned_bilinear.coherent(p, computed).ravel(), s, t)  # noqa: E731
    t0 = time.perf_counter()
    p = fit(coherent, np.zeros(18), train)
    label = f"bilinear, coefficients fitted, coherent ({time.perf_counter() - t0:.0f} s)"
    _report(label, score(coherent, p, val), score(coherent, p, ev), rows)
    if only_bilinear:
        return
    sensors = bradford
    fitted = {}
    for k in (3, 4, 5):
        start = (
            sensors if k == 3 else np.vstack([fitted[k - 1], np.random.default_rng(0).normal(size=3) * 0.3 + (0, 1, 0)])
        )
        t0 = time.perf_counter()
        fitted[k] = fit(sensors_model(k), start.ravel(), train).reshape(k, 3)
        model = sensors_model(k)
        label = f"von Kries in {k} learned sensors ({time.perf_counter() - t0:.0f} s)"
        _report(label, score(model, fitted[k].ravel(), val), score(model, fitted[k].ravel(), ev), rows)
    chroma = chroma_model(fitted[4])
    t0 = time.perf_counter()
    p = fit(chroma, np.zeros(45), train, max_nfev=30)
    label = f"4 sensors x chromaticity polynomials ({time.perf_counter() - t0:.0f} s)"
    _report(label, score(chroma, p, val), score(chroma, p, ev), rows)
    for h in (0.05, 0.2):
        model = kernel_model(fitted[4], bank, a, h)
        _report(f"4 sensors x kernel regression, h {h:g}", score(model, None, val), score(model, None, ev), rows)


def classical_model(ws):
    """diag(t / s) in the working space's RGB, in XYZ around it."""
    m, mi = ws.rgb_to_xyz, np.linalg.inv(ws.rgb_to_xyz)
    return lambda p, s, t: m @ (((t @ mi.T) / (s @ mi.T))[:, :, None] * np.eye(3)) @ mi


def auto_study(ws, rows) -> None:
    """auto's rule from RGB lights, validated on training lights alone: the candidates fitted on half A of
    the training lights (as in the RGB study), the rule's nearest pairs and bank ranking taken from A,
    its choices scored on 800 pairs of half B. Compares the shipped rule (the nearest pairs decide only
    within tolerance, else the ranking over the bank) with the nearest pairs deciding alone."""
    import colour

    import relight
    from relight.methods import auto, learned_bilinear

    bank = Bank(ws, training.measured_reflectances(CMFS))
    a, b, train_pairs, val_pairs = split_training_lights()
    train = bank.stack(train_pairs)
    computed = relight.coefficients(ws.name).K
    bil = bilinear_model(ws)
    coherent = lambda p, s, t: bil(learned_bilinear.coherent(p, computed).ravel(), s, t)  # noqa: E731
    bradford = np.asarray(colour.adaptation.CAT_BRADFORD, float)
    t3 = fit(sensors_model(3), bradford.ravel(), train).reshape(3, 3)
    t4 = fit(
        sensors_model(4), np.vstack([t3, np.random.default_rng(0).normal(size=3) * 0.3 + (0, 1, 0)]).ravel(), train
    )
    candidates = {  # auto's RGB candidates, cheapest first, each fitted on half A where it learns
        "classical": (classical_model(ws), None),
        "bilinear": (bil, computed.ravel()),
        "bilinear:learned": (coherent, fit(coherent, np.zeros(18), train)),
        "cat:bradford": (sensors_model(3), bradford.ravel()),
        "cat:learned": (sensors_model(4), t4),
    }

    def per_pair(pairs):  # {candidate: ΔE00 (P, N)}
        pack = bank.stack(pairs)
        return {n: score(m, p, pack).reshape(len(pairs), -1) for n, (m, p) in candidates.items()}

    uv_of = {n: uv(bank.white[n]) for n in (*a, *b)}
    uv_a = np.stack([uv_of[n] for n in a])
    near = []
    for s, t in val_pairs:  # auto.neighbour_errors' rule: both lights' u'v' distances summed, over A x A
        joint = np.linalg.norm(uv_a - uv_of[s], axis=1)[:, None] + np.linalg.norm(uv_a - uv_of[t], axis=1)[None, :]
        near.append([divmod(int(k), len(a)) for k in np.argsort(joint, axis=None, kind="stable")[: auto.NEIGHBOURS]])
    needed = sorted({ij for pairs in near for ij in pairs})
    index = {ij: k for k, ij in enumerate(needed)}
    near_de = {n: d.mean(axis=1) for n, d in per_pair([(a[i], a[j]) for i, j in needed]).items()}
    ranking = {
        n: d.mean() for n, d in per_pair(_pairs(a, auto.BANK_PAIRS, np.random.default_rng(auto.BANK_SEED))).items()
    }
    bank_best = min(ranking, key=ranking.get)
    val = per_pair(val_pairs)
    tolerance = auto.DEFAULT_TOLERANCE
    picks = {"nearest pairs alone": [], "nearest within tolerance, else the bank's best (shipped)": []}
    for pairs in near:
        errs = {n: float(np.mean([near_de[n][index[ij]] for ij in pairs])) for n in candidates}
        within = [n for n, e in errs.items() if e <= tolerance]
        bound = (1 + auto.MARGIN) * min(errs.values())
        alone = within[0] if within else next(n for n, e in errs.items() if e <= bound)
        picks["nearest pairs alone"].append(alone)
        picks["nearest within tolerance, else the bank's best (shipped)"].append(within[0] if within else bank_best)
    print(
        f"\nauto from RGB lights: candidates fitted on 400 pairs of {len(a)} training lights, rules scored on 800 "
        f"pairs of the other {len(b)}; the bank's best (200 pairs of A): {bank_best}"
    )
    for name in candidates:
        _report(f"always {name}", val[name].ravel(), rows=rows)
    for rule, chosen in picks.items():
        d = np.stack([val[n][k] for k, n in enumerate(chosen)])
        counts = ", ".join(f"{n} {chosen.count(n)}" for n in candidates if chosen.count(n))
        _report(f"rule: {rule}", d.ravel(), rows=rows)
        print(f"    chose: {counts}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--skip-rgb", action="store_true")
    parser.add_argument("--skip-spectral", action="store_true")
    parser.add_argument("--only-bilinear", action="store_true", help="of the RGB ideas, only the bilinear ones")
    parser.add_argument("--skip-auto", action="store_true", help="skip the validation of auto's RGB rule")
    parser.add_argument("--only-auto", action="store_true", help="only the validation of auto's RGB rule")
    parser.add_argument("--json", help="write the rows to this file")
    args = parser.parse_args(argv)
    print(f"python {sys.version.split()[0]}, numpy {np.__version__}; command: python benchmarks/study_training.py")
    ws = working_space(data.SPACE)
    rows: dict[str, list] = {"spectral": [], "rgb": [], "auto": []}
    if not (args.skip_spectral or args.only_auto):
        spectral_study(ws, rows["spectral"])
    if not (args.skip_rgb or args.only_auto):
        rgb_study(ws, rows["rgb"], args.only_bilinear)
    if not args.skip_auto:
        auto_study(ws, rows["auto"])
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
