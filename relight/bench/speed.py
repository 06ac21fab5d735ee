"""Speed: Mpixel/s on a 4K float32 image (3840x2160; smaller with --quick), all in one run.

- global path: for every variant, a relight of :data:`PAIR` planned by ``relight.plan_relight`` with the
  per-pair caches emptied (spectral-fit's fits, auto's decisions: the cost of a new light pair; the
  coefficients and colour-science's import are warm), then applied into an existing output, best of N.
  ``frame_mpix_s`` counts plan + apply for one frame; ``apply_mpix_s`` the apply alone. ``auto`` has a
  second row, mode "rgb": the same lights given as r,g,b triples, where it decides between training lights.
- per-pixel path: 4K light maps (gradients) for both lights, classical and bilinear only.
- side by side, in memory: the engine's matrix apply vs OCIO's CPU processor (PackedImageDesc, in
  place), ``cv2.transform(dst=)``, ``np.matmul(out=)`` and colour-science's ``chromatic_adaptation``
  (Bradford von Kries on an XYZ image, which users would call instead of cat:bradford).
"""

from __future__ import annotations

import os
import platform
import time

import numpy as np

from . import data

PAIR = ("A", "FL11")


def best_of(fn, n: int) -> float:
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def _clear_pair_caches() -> None:
    from relight.methods import auto, spectral

    spectral.FITS.clear()  # spectral-fit's and rootpoly's fits
    auto.DECISIONS.clear()


def machine() -> dict:
    import numba

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return dict(
        cpu=cpu,
        cores=os.cpu_count(),
        usable_cores=len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count(),
        numba_threads=numba.config.NUMBA_NUM_THREADS,
        python=platform.python_version(),
        numpy=np.__version__,
    )


def run(variants: list[dict], quick: bool = False, log=print) -> dict:
    from relight.engine import plan_relight

    h, w = (540, 960) if quick else (2160, 3840)
    n = 5
    mpix = h * w / 1e6
    image = np.random.default_rng(2004).random((h, w, 3), dtype=np.float32)
    out = np.empty_like(image)
    src, dst = PAIR
    from relight.colorimetry.illuminants import resolve
    from relight.colorimetry.spaces import working_space

    ws = working_space(data.SPACE)
    rgb_pair = tuple(tuple(resolve(x, ws, cmfs=data.CMFS).rgb) for x in PAIR)  # the same lights as r,g,b
    rows = []
    for v in variants:
        opts = dict(space=data.SPACE, method=v["method"], cmfs=data.CMFS)
        if v.get("coefficients") is not None:
            opts["coefficients"] = v["coefficients"]
        if v.get("needs") == "chart":  # the plate's chart under the old light (relight.bench.accuracy)
            from .accuracy import plate_chart

            opts["chart"] = plate_chart(resolve(src, ws, cmfs=data.CMFS), ws)

        def plan(opts=opts):
            _clear_pair_caches()
            return plan_relight(src, dst, **opts)

        modes = [("spectral", plan)]
        if v["method"] == "auto":  # auto decides differently from RGB triples: its own row for that mode

            def plan_rgb(opts=opts):
                _clear_pair_caches()
                return plan_relight(*rgb_pair, **opts)

            modes.append(("rgb", plan_rgb))
        for mode, planner in modes:
            p = planner()
            p.apply(image[:2])  # compile / warm up the kernel
            plan_s = best_of(planner, n)
            apply_s = best_of(lambda p=p: p.apply(image, out=out), n)
            rows.append(
                dict(
                    method=v["label"],
                    mode=mode,
                    path="global",
                    kind="matrix" if p.matrix is not None else "per-pixel kernel",
                    plan_s=plan_s,
                    apply_s=apply_s,
                    apply_mpix_s=mpix / apply_s,
                    frame_mpix_s=mpix / (plan_s + apply_s),
                )
            )
            log(
                f"  {v['label'] + (' (RGB only)' if mode == 'rgb' else ''):36} plan {plan_s * 1e3:8.2f} ms  "
                f"apply {apply_s * 1e3:7.2f} ms  {mpix / (plan_s + apply_s):8.1f} Mpix/s"
            )
    ramp = np.linspace(0, 1, w, dtype=np.float32)[None, :, None]
    a, b = np.array([0.4, 0.9, 1.0], np.float32), np.array([1.0, 0.9, 0.1], np.float32)
    old = np.ascontiguousarray(np.broadcast_to(a * (1 - ramp) + b * ramp, image.shape))
    new = np.ascontiguousarray(old[:, ::-1])
    per_pixel = []
    for method in ("classical", "bilinear"):
        p = plan_relight(old, new, space=data.SPACE, method=method)
        p.apply(image, out=out)  # compile / warm up
        s = best_of(lambda p=p: p.apply(image, out=out), n)
        per_pixel.append(dict(method=method, path="per-pixel", apply_s=s, apply_mpix_s=mpix / s))
        log(f"  {method:36} per-pixel light maps          {s * 1e3:7.2f} ms  {mpix / s:8.1f} Mpix/s")
    return dict(
        image=f"{w}x{h} float32 RGB",
        pair=f"{src} -> {dst}",
        best_of=n,
        machine=machine(),
        global_path=rows,
        per_pixel_path=per_pixel,
        side_by_side=side_by_side(image, out, n, log),
    )


def side_by_side(image, out, n: int, log=print) -> list[dict]:
    """The engine vs what users would pick instead, on the same image, one matrix (bilinear A -> FL11)."""
    import colour
    import cv2
    import PyOpenColorIO as ocio

    from relight.colorimetry.spaces import working_space
    from relight.engine import plan_relight
    from relight.maths.operators import apply_matrix

    mpix = image.shape[0] * image.shape[1] / 1e6
    m = plan_relight(*PAIR, space=data.SPACE).matrix
    m32 = m.astype(np.float32)
    rows = []

    def add(name, fn, k=n):
        fn()
        s = best_of(fn, k)
        rows.append(dict(engine=name, s=s, mpix_s=mpix / s))

    add("relight.apply_matrix (numba), out=", lambda: apply_matrix(image, m, out=out))
    buf = image.copy()
    add("relight.apply_matrix (numba), in place", lambda: apply_matrix(buf, np.eye(3), out=buf))
    add("cv2.transform(dst=)", lambda: cv2.transform(image, m32, dst=out))
    add("np.matmul(out=)", lambda: np.matmul(image, m32.T, out=out))
    cfg = ocio.Config.CreateRaw()
    flat = [*np.c_[m, np.zeros(3)].ravel().tolist(), 0.0, 0.0, 0.0, 1.0]
    cpu = cfg.getProcessor(ocio.MatrixTransform(matrix=flat)).getDefaultCPUProcessor()
    buf2 = image.copy()
    h, w = image.shape[:2]
    add("OCIO CPU processor, PackedImageDesc, in place", lambda: cpu.apply(ocio.PackedImageDesc(buf2, w, h, 3)))
    ws = working_space(data.SPACE)
    xyz = image @ ws.rgb_to_xyz.T.astype(np.float32)
    from relight.colorimetry.illuminants import resolve

    xyz_s = ws.rgb_to_xyz @ resolve(PAIR[0], ws).rgb
    xyz_t = ws.rgb_to_xyz @ resolve(PAIR[1], ws).rgb
    p = plan_relight(*PAIR, space=data.SPACE, method="cat:bradford")
    add("relight cat:bradford plan.apply, out=", lambda: p.apply(image, out=out))
    add(
        "colour.adaptation.chromatic_adaptation (Bradford, XYZ image)",
        lambda: colour.adaptation.chromatic_adaptation(xyz, xyz_s, xyz_t, method="Von Kries", transform="Bradford"),
        k=min(n, 2),
    )
    base = rows[0]["s"]
    for r in rows:
        r["time_vs_engine"] = r["s"] / base
        log(f"  {r['engine']:62} {r['s'] * 1e3:9.2f} ms  {r['time_vs_engine']:6.2f}x")
    return rows
