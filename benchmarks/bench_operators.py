"""Benchmark of the colour operators ⊗ and ⊘ on a 4K float32 RGB image.

Usage::

    python benchmarks/bench_operators.py [--quick] [--json OUT.json]

Every timing is also given relative to a plain copy of the same image (``np.copyto(out, img)``),
measured in the same run: the memory-bandwidth bound. "% of copy" is ``copy_time / time``.

Constant operand (one 3x3 matrix for every pixel): the library's numba kernel against OpenCV,
numpy and OCIO, each checked against the numba result (to 1e-5) before it is timed, and
``relight.multiply`` / ``relight.divide`` end to end with a constant light. Per-pixel operands:
``multiply``, ``divide`` and ``divide_multiply`` with smooth per-pixel light images.

Peak memory is the extra memory a call allocates, as a multiple of the image size: tracemalloc
(numpy arrays) and the growth of the process's resident high-water mark (everything, including
OpenCV / OCIO / numba allocations; Linux only).

The targets (the issue's) are printed as PASS/FAIL; a miss does not change the exit status.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import platform
import statistics
import sys
import time
import tracemalloc

import numpy as np

import relight
from relight.maths.operators import as_tensor, operator_matrix

HEIGHT, WIDTH = 2160, 3840
SEED = 2004
HDR_MAX = 4.0
CONST_LIGHT = (0.4, 0.9, 1.0)
LIGHT_LEFT, LIGHT_RIGHT = (0.4, 0.9, 1.0), (1.0, 0.9, 0.1)
TOLERANCE = 1e-5  # engines against the numba result
PER_PIXEL_TOLERANCE = 1e-4  # relative, per-pixel operators against float64 on a sample of pixels
TARGET_COPY_FRACTION = 0.6  # constant path: copy_time / time >= 0.6
TARGET_RELIGHT_RATIO = 4.0  # divide_multiply within 4x the constant path
TARGET_MEMORY = 3.0  # peak extra memory <= 3x the image


# ------------------------------------------------------------------------------------------ machine
def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def _cpu_flags() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("flags"):
                    flags = set(line.split(":", 1)[1].split())
                    return ", ".join(x for x in ("avx2", "fma", "avx512f") if x in flags) or "no AVX2"
    except OSError:
        pass
    return "unknown"


def machine() -> dict:
    import cv2
    import numba
    import PyOpenColorIO as ocio

    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return {
        "cpu": _cpu_model(),
        "isa": _cpu_flags(),
        "logical_cores": os.cpu_count(),
        "usable_cores": usable,
        "numba_threads": numba.get_num_threads(),
        "cv2_threads": cv2.getNumThreads(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
        "cv2": cv2.__version__,
        "ocio": ocio.__version__,
    }


def machine_line(m: dict) -> str:
    return (
        f"{m['cpu']} ({m['isa']}), {m['logical_cores']} logical cores ({m['usable_cores']} usable), "
        f"numba threads {m['numba_threads']}, cv2 threads {m['cv2_threads']}; Python {m['python']}, "
        f"numpy {m['numpy']}, numba {m['numba']}, cv2 {m['cv2']}, OCIO {m['ocio']}"
    )


# ------------------------------------------------------------------------------------------- inputs
def make_inputs():
    rng = np.random.default_rng(SEED)
    img = rng.uniform(0.0, HDR_MAX, size=(HEIGHT, WIDTH, 3)).astype(np.float32)
    t = np.linspace(0.0, 1.0, WIDTH, dtype=np.float64)[None, :, None]
    s = np.linspace(0.0, 1.0, HEIGHT, dtype=np.float64)[:, None, None]
    left, right = np.asarray(LIGHT_LEFT), np.asarray(LIGHT_RIGHT)
    old = np.ascontiguousarray(np.broadcast_to((1 - t) * left + t * right, img.shape), np.float32)  # left to right
    new = np.ascontiguousarray(np.broadcast_to((1 - s) * right + s * left, img.shape), np.float32)  # top to bottom
    return img, old, new


# ------------------------------------------------------------------------------------- measurement
def _status_bytes(key: str) -> int | None:
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(key + ":"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


def _reset_rss_peak() -> bool:
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return True
    except OSError:
        return False


def time_call(fn, setup, repeats: int) -> list[float]:
    """Warm up once (numba compiles, pages are touched), then ``repeats`` timed calls."""
    setup()
    fn()
    times = []
    for _ in range(repeats):
        setup()
        gc.collect()
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return times


def peak_memory(fn, setup) -> tuple[int, int | None]:
    """Extra bytes at the peak of one call: (tracemalloc, resident high-water mark growth or None)."""
    setup()
    gc.collect()
    rss_ok = _reset_rss_peak()
    rss0 = _status_bytes("VmRSS")
    tracemalloc.start()
    result = fn()
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    hwm = _status_bytes("VmHWM")
    del result
    rss = hwm - rss0 if (rss_ok and hwm is not None and rss0 is not None) else None
    return peak, rss


def _max_abs(a, b) -> float:
    return float(np.max(np.abs(np.asarray(a, np.float64) - np.asarray(b, np.float64))))


def _max_rel(a, b) -> float:
    b = np.asarray(b, np.float64)
    return float(np.max(np.abs(np.asarray(a, np.float64) - b) / np.maximum(np.abs(b), 1.0)))


# --------------------------------------------------------------------------------------- engines
def constant_engines(img, m, out, work):
    """(name, fn, setup, result) for every engine applying the 3x3 matrix m to img."""
    import cv2
    import PyOpenColorIO as ocio

    def nothing():
        pass

    def refill():
        np.copyto(work, img)

    m32 = m.astype(np.float32)
    m32t = np.ascontiguousarray(m32.T)
    m44 = np.eye(4)
    m44[:3, :3] = m
    cpu = ocio.Config.CreateRaw().getProcessor(ocio.MatrixTransform(matrix=m44.ravel().tolist()))
    cpu = cpu.getDefaultCPUProcessor()

    def ocio_src_dst():
        cpu.apply(ocio.PackedImageDesc(img, WIDTH, HEIGHT, 3), ocio.PackedImageDesc(out, WIDTH, HEIGHT, 3))
        return out

    def ocio_in_place():
        cpu.apply(ocio.PackedImageDesc(work, WIDTH, HEIGHT, 3))
        return work

    def ocio_apply_rgb():
        cpu.applyRGB(work)
        return work

    return [
        ("relight.apply_matrix (numba), out=", lambda: relight.apply_matrix(img, m, out=out), nothing, out),
        ("relight.apply_matrix (numba), in place", lambda: relight.apply_matrix(work, m, out=work), refill, work),
        ("cv2.transform, float64 M, dst=", lambda: cv2.transform(img, m, dst=out), nothing, out),
        ("cv2.transform, float32 M, dst=", lambda: cv2.transform(img, m32, dst=out), nothing, out),
        ("np.matmul(img, M.T, out=)", lambda: np.matmul(img, m32t, out=out), nothing, out),
        ("OCIO apply(PackedImageDesc src, dst)", ocio_src_dst, nothing, out),
        ("OCIO apply(PackedImageDesc), in place", ocio_in_place, refill, work),
        ("OCIO applyRGB, in place", ocio_apply_rgb, refill, work),
    ]


def parallel_copy_kernel():
    import numba

    @numba.njit(parallel=True)
    def copy(src, dst):  # pragma: no cover - compiled
        for i in numba.prange(src.shape[0]):
            dst[i] = src[i]

    return copy


# ------------------------------------------------------------------------------------------- main
def run(repeats: int) -> dict:
    K = relight.coefficients("lin_rec709")
    k = as_tensor(K)
    img, old, new = make_inputs()
    image_bytes = img.nbytes
    out = np.empty_like(img)
    work = np.empty_like(img)
    rows = []

    def record(name, path, fn, setup, check="", note=""):
        times = time_call(fn, setup, repeats)
        traced, rss = peak_memory(fn, setup)
        rows.append(
            {
                "engine": name,
                "path": path,
                "best_ms": min(times) * 1e3,
                "median_ms": statistics.median(times) * 1e3,
                "times_ms": [t * 1e3 for t in times],
                "peak_traced_bytes": traced,
                "peak_rss_bytes": rss,
                "peak_traced_x_image": traced / image_bytes,
                "peak_rss_x_image": None if rss is None else rss / image_bytes,
                "check": check,
                "note": note,
            }
        )
        print(f"  {name}: {min(times) * 1e3:.2f} ms", file=sys.stderr, flush=True)

    def nothing():
        pass

    # Baselines.
    record("np.copyto(out, img)", "bound", lambda: np.copyto(out, img), nothing)
    pcopy = parallel_copy_kernel()
    flat_src, flat_out = img.reshape(-1), out.reshape(-1)
    record("copy, numba prange (reference)", "reference", lambda: pcopy(flat_src, flat_out), nothing)

    # Constant operand: one matrix for every pixel.
    m = relight.multiplication_matrix(CONST_LIGHT, K)
    reference = relight.apply_matrix(img, m)
    sample = slice(None, None, 997)
    exact = img.reshape(-1, 3)[sample].astype(np.float64) @ m.T
    check = f"max abs Δ vs float64 {_max_abs(reference.reshape(-1, 3)[sample], exact):.1e}"
    skipped = []
    for i, (name, fn, setup, result) in enumerate(constant_engines(img, m, out, work)):
        setup()
        result.fill(np.nan)
        setup()
        fn()
        err = _max_abs(result, reference)
        if not err <= TOLERANCE:  # NaN fails too
            skipped.append((name, err))
            print(f"  {name}: differs from numba by {err:.3g} > {TOLERANCE:g}, not timed", file=sys.stderr)
            continue
        record(name, "constant", fn, setup, check if i == 0 else f"max abs Δ vs numba {err:.1e}")

    light = np.asarray(CONST_LIGHT)
    exact_div = img.reshape(-1, 3)[sample].astype(np.float64) @ np.linalg.inv(operator_matrix(light, k)).T
    err_mul = _max_rel(relight.multiply(img, light, K).reshape(-1, 3)[sample], exact)
    err_div = _max_rel(relight.divide(img, light, K).reshape(-1, 3)[sample], exact_div)
    record(
        "relight.multiply(img, light, K)",
        "constant",
        lambda: relight.multiply(img, light, K),
        nothing,
        f"max rel Δ vs float64 {err_mul:.1e}",
        "end to end, new output",
    )
    record(
        "relight.divide(img, light, K)",
        "constant",
        lambda: relight.divide(img, light, K),
        nothing,
        f"max rel Δ vs float64 {err_div:.1e}",
        "end to end, new output",
    )

    # Per-pixel operands: a different matrix for every pixel.
    c64 = img.reshape(-1, 3)[sample].astype(np.float64)
    a_old = operator_matrix(old.reshape(-1, 3)[sample], k)
    a_new = operator_matrix(new.reshape(-1, 3)[sample], k)
    exact_mul = np.einsum("ncd,nd->nc", a_old, c64)
    exact_div = np.linalg.solve(a_old, c64[..., None])[..., 0]
    exact_rel = np.einsum("ncd,nd->nc", a_new, exact_div)
    got_div, mask = relight.divide(img, old, K, return_mask=True)
    n_regularised = int(mask.sum())
    got_rel = relight.divide_multiply(img, old, new, K)
    errors = {
        "multiply": _max_rel(relight.multiply(img, old, K).reshape(-1, 3)[sample], exact_mul),
        "divide": _max_rel(got_div.reshape(-1, 3)[sample], exact_div),
        "divide_multiply": _max_rel(got_rel.reshape(-1, 3)[sample], exact_rel),
    }
    del got_div, got_rel, mask
    record(
        "relight.multiply(img, lights, K)",
        "per-pixel",
        lambda: relight.multiply(img, old, K),
        nothing,
        f"max rel Δ vs float64 {errors['multiply']:.1e}",
        "new output",
    )
    record(
        "relight.divide(img, lights, K)",
        "per-pixel",
        lambda: relight.divide(img, old, K),
        nothing,
        f"max rel Δ vs float64 {errors['divide']:.1e}",
        f"new output; {n_regularised} pixels regularised",
    )
    record(
        "relight.divide_multiply(img, old, new, K)",
        "per-pixel",
        lambda: relight.divide_multiply(img, old, new, K),
        nothing,
        f"max rel Δ vs float64 {errors['divide_multiply']:.1e}",
        "fused ⊘ then ⊗, new output",
    )
    record(
        "relight.divide_multiply(img, old, new, K, out=)",
        "per-pixel",
        lambda: relight.divide_multiply(img, old, new, K, out=out),
        nothing,
        "",
        "fused ⊘ then ⊗, into an existing output",
    )
    record(
        "relight.multiply(relight.divide(img, old, K), new, K)",
        "per-pixel",
        lambda: relight.multiply(relight.divide(img, old, K), new, K),
        nothing,
        "",
        "two calls, two new outputs",
    )

    by_name = {r["engine"]: r for r in rows}
    copy_ms = by_name["np.copyto(out, img)"]["best_ms"]
    numba_ms = by_name["relight.apply_matrix (numba), out="]["best_ms"]
    for r in rows:
        r["pct_of_copy"] = 100.0 * copy_ms / r["best_ms"]
        r["x_apply_matrix"] = r["best_ms"] / numba_ms

    const_e2e = by_name["relight.multiply(img, light, K)"]
    relight_row = by_name["relight.divide_multiply(img, old, new, K, out=)"]
    relight_e2e = by_name["relight.divide_multiply(img, old, new, K)"]
    library = [r for r in rows if r["engine"].startswith("relight.")]
    worst = max(library, key=lambda r: max(r["peak_traced_x_image"], r["peak_rss_x_image"] or 0.0))
    worst_x = max(worst["peak_traced_x_image"], worst["peak_rss_x_image"] or 0.0)
    targets = [
        {
            "target": f"constant path (apply_matrix, out=) >= {TARGET_COPY_FRACTION:.0%} of the copy bound",
            "value": f"{copy_ms / numba_ms:.0%}",
            "pass": copy_ms / numba_ms >= TARGET_COPY_FRACTION,
        },
        {
            "target": f"constant path end to end (multiply, new output) >= {TARGET_COPY_FRACTION:.0%} of copy bound",
            "value": f"{copy_ms / const_e2e['best_ms']:.0%}",
            "pass": copy_ms / const_e2e["best_ms"] >= TARGET_COPY_FRACTION,
        },
        {
            "target": f"per-pixel divide_multiply, out= <= {TARGET_RELIGHT_RATIO:g}x constant apply_matrix, out=",
            "value": f"{relight_row['best_ms'] / numba_ms:.2f}x",
            "pass": relight_row["best_ms"] / numba_ms <= TARGET_RELIGHT_RATIO,
        },
        {
            "target": "like for like: divide_multiply vs constant multiply end to end (both allocate their output)",
            "value": f"{relight_e2e['best_ms'] / const_e2e['best_ms']:.2f}x",
            "pass": None,  # informative, not one of the targets
        },
        {
            "target": f"peak extra memory <= {TARGET_MEMORY:g}x image (worst relight call)",
            "value": f"{worst_x:.2f}x ({worst['engine']})",
            "pass": worst_x <= TARGET_MEMORY,
        },
    ]
    return {
        "command": "python benchmarks/bench_operators.py" + (" --quick" if repeats < 7 else ""),
        "machine": machine(),
        "image": {"shape": list(img.shape), "dtype": str(img.dtype), "bytes": image_bytes, "range": [0.0, HDR_MAX]},
        "repeats": repeats,
        "coefficients": "lin_rec709",
        "constant_light": list(CONST_LIGHT),
        "lights": {"old": "left to right " + str(LIGHT_LEFT) + " -> " + str(LIGHT_RIGHT), "new": "top to bottom"},
        "not_timed": [{"engine": n, "max_abs_diff": e} for n, e in skipped],
        "results": rows,
        "targets": targets,
    }


def _mem(r) -> str:
    rss = "n/a" if r["peak_rss_x_image"] is None else f"{r['peak_rss_x_image']:.2f}"
    return f"{r['peak_traced_x_image']:.2f} / {rss}"


def markdown(report: dict) -> str:
    img = report["image"]
    lines = [
        f"Machine: {machine_line(report['machine'])}",
        "",
        f"Image: {img['shape'][0]}x{img['shape'][1]}x{img['shape'][2]} {img['dtype']} interleaved "
        f"({img['bytes'] / 2**20:.1f} MiB), uniform in [0, {img['range'][1]:g}], seed {SEED}; "
        f"coefficients {report['coefficients']}; best and median of {report['repeats']} runs after one warm-up.",
        "",
        "| engine | path | best ms | median ms | % of copy | × apply_matrix | peak extra mem × image "
        "(tracemalloc / RSS) | check | note |",
        "|---|---|---:|---:|---:|---:|---:|---|---|",
    ]
    for r in report["results"]:
        lines.append(
            f"| {r['engine']} | {r['path']} | {r['best_ms']:.2f} | {r['median_ms']:.2f} | {r['pct_of_copy']:.0f}% "
            f"| {r['x_apply_matrix']:.2f} | {_mem(r)} | {r['check']} | {r['note']} |"
        )
    for s in report["not_timed"]:
        lines.append(f"| {s['engine']} | constant | not timed: differs from numba by {s['max_abs_diff']:.3g} |")
    lines += ["", "Targets:", ""]
    for t in report["targets"]:
        verdict = "INFO" if t["pass"] is None else "PASS" if t["pass"] else "FAIL"
        lines.append(f"- {verdict}: {t['target']}: {t['value']}")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="3 repeats instead of 7")
    parser.add_argument("--json", metavar="OUT.json", help="also write the results as JSON")
    args = parser.parse_args(argv)
    report = run(3 if args.quick else 7)
    print(markdown(report))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(report, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
