"""Bake a per-pixel relight of global lights into a LUT, and measure it against ``relight apply``.

A LUT maps a colour the same at every pixel, so it can hold any relight whose lights are global
(``spectral:smits1999``); a light map varies across the image and cannot be baked
(:func:`relight.ocio.looks.plan_look` refuses it). Two layouts, each measured, the better one kept:

- ``cone``, for a method that is linear on each of the six orderings of a known basis (Smits 1999 is: its
  reflectance ρ = P·(c/s) in linear Rec.709 picks white, a secondary and a primary by the order of ρ's
  channels). A matrix takes pixels to that basis, mixed with the grey axis (``I + β·11ᵀ``, which keeps
  the orderings) so that every working-space colour with channels down to -10 % of its sum lands in
  the positive octant, scaled so that half-float's largest value fits; a 2-point 3D LUT with tetrahedral
  interpolation then holds the function exactly, since its tetrahedra are exactly those orderings.
- ``log``, for any other per-pixel plan: a shaper (a per-channel log2 curve with a linear toe, ACEScct
  style: linear below 2^-12, down to -2^-12, log2 up to 2^16, past half-float's 65504) into a 65³ LUT
  of the relit linear values, tetrahedral.

:func:`measure` compares OCIO's processor of the baked transforms with the plan (the function ``relight
apply`` runs) on colours of every hue and saturation at HDR magnitudes 1/256..64 and 64..65504: the
largest error relative to each pixel's largest channel, and its 99th percentile.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: The shaper's log2 range (linear 2^-12 .. 2^16) and the LUT size of the ``log`` layout.
LOG2_RANGE = (-12.0, 16.0)
LOG_SIZE = 65
CONE_SIZE = 2
HALF_MAX = 65504.0
#: The HDR ranges a bake is measured over, and the samples per range.
RANGES = ((1 / 256, 64.0), (64.0, HALF_MAX))
SAMPLES = 50_000
#: Colours with channels down to -CONE_MARGIN of their sum stay inside the ``cone`` layout's domain.
CONE_MARGIN = 0.1


@dataclass(frozen=True, eq=False)
class Bake:
    """A baked relight: OCIO transforms (working space in and out) and its measured error."""

    transforms: tuple
    layout: str  # "cone" or "log"
    size: int  # the 3D LUT's points per side
    errors: tuple  # ((lo, hi, max_error, p99_error), ...) per range of RANGES

    @property
    def max_error(self) -> float:
        return max(e[2] for e in self.errors)

    def summary(self) -> str:
        parts = [f"{lo:g}..{hi:g}: max {mx:.2g}, 99% {p99:.2g}" for lo, hi, mx, p99 in self.errors]
        return f"{self.layout} layout, {self.size}³ LUT; error against relight apply " + "; ".join(parts)


LAYOUTS = ("auto", "cone", "log")


def bake(plan, *, size: int = LOG_SIZE, layout: str = "auto") -> Bake:
    """Bake ``plan`` (a :class:`relight.engine.RelightPlan` with a per-pixel plan and global lights):
    ``layout`` ``auto`` measures both layouts the method allows and keeps the better, or names one."""
    from ..errors import NotExportable, UsageError

    if layout not in LAYOUTS:
        raise UsageError(f"unknown bake layout {layout!r}: {', '.join(LAYOUTS)}")
    if not 2 <= size <= 129:
        raise UsageError(f"--bake-size must be 2..129 (OCIO's largest 3D LUT), got {size}")
    candidates = []
    basis = cone_basis(plan) if layout in ("auto", "cone") else None
    if basis is not None:
        candidates.append(("cone", CONE_SIZE, _cone(plan, basis)))
    elif layout == "cone":
        raise NotExportable(f"method {plan.method} has no cone layout (it is not linear per ordering of a known basis)")
    if layout in ("auto", "log"):
        candidates.append(("log", size, _log(plan, size)))
    best = None
    for layout, n, transforms in candidates:
        if transforms is None:
            continue
        found = Bake(tuple(transforms), layout, n, measure(transforms, plan))
        if best is None or found.max_error < best.max_error:
            best = found
    return best


def cone_basis(plan) -> np.ndarray | None:
    """The basis a method is linear in per ordering (3x3, working space -> basis), when known."""
    if plan.method == "spectral:smits1999":
        from ..methods.spectral import working_to_rec709

        return working_to_rec709(plan.space) / np.asarray(plan.source.rgb, float)[None, :]
    return None


def _cone(plan, basis: np.ndarray) -> list | None:
    from .clf import matrix_transform

    generators = np.eye(3) - CONE_MARGIN / (1 + 3 * CONE_MARGIN)  # the cone of colours to keep inside
    images = basis @ generators
    if (images.sum(axis=0) <= 0).any():  # a colour of the cone has no positive grey part: no such layout
        return None
    beta = max(0.0, float((-images / images.sum(axis=0)).max())) * (1 + 1e-6)
    to_octant = (np.eye(3) + beta) @ basis  # I + β·11ᵀ keeps every ordering plane ρ_i = ρ_j
    scale = HALF_MAX * np.abs(to_octant).sum(axis=1).max()
    pre = to_octant / scale
    grid = _lattice(CONE_SIZE, 0.0, 1.0) @ np.linalg.inv(pre).T
    lut = _lut3d(CONE_SIZE, plan.apply(grid) / scale)
    return [matrix_transform(pre), lut, matrix_transform(np.eye(3) * scale)]


def shaper(direction=None):
    """The ``log`` layout's shaper: log2 over 2^-12..2^16 onto [0.065, 1], a linear toe to -2^-12 at 0."""
    import PyOpenColorIO as ocio

    lo, hi = LOG2_RANGE
    slope = 1.0 / ((hi - lo) + 2.0 / np.log(2.0))  # the toe takes 2/ln 2 "stops": it ends at -2^lo
    toe = slope * 2.0 / np.log(2.0)
    return ocio.LogCameraTransform(
        base=2.0,
        logSideSlope=[slope] * 3,
        logSideOffset=[toe - lo * slope] * 3,
        linSideSlope=[1.0] * 3,
        linSideOffset=[0.0] * 3,
        linSideBreak=[2.0**lo] * 3,
        direction=direction if direction is not None else ocio.TRANSFORM_DIR_FORWARD,
    )


def _log(plan, size: int) -> list:
    import PyOpenColorIO as ocio

    inverse = ocio.Config.CreateRaw().getProcessor(shaper(ocio.TRANSFORM_DIR_INVERSE)).getDefaultCPUProcessor()
    grid = apply_cpu(inverse, _lattice(size, 0.0, 1.0)).astype(np.float64)
    return [shaper(), _lut3d(size, plan.apply(grid))]


def _lattice(n: int, lo: float, hi: float) -> np.ndarray:
    """The (n³, 3) lattice points in OCIO's Lut3D order (red slowest, blue fastest)."""
    g = np.linspace(lo, hi, n)
    return np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)


def _lut3d(n: int, values: np.ndarray):
    import PyOpenColorIO as ocio

    lut = ocio.Lut3DTransform(gridSize=n)
    lut.setData(np.ascontiguousarray(values, dtype=np.float32).reshape(-1))
    lut.setInterpolation(ocio.INTERP_TETRAHEDRAL)
    return lut


def apply_cpu(cpu, values: np.ndarray) -> np.ndarray:
    import PyOpenColorIO as ocio

    flat = np.ascontiguousarray(values, dtype=np.float32).reshape(-1, 3).copy()
    cpu.apply(ocio.PackedImageDesc(flat, flat.shape[0], 1, 3))
    return flat.reshape(np.shape(values))


def samples(lo: float, hi: float, n: int = SAMPLES, seed: int = 2004) -> np.ndarray:
    """``n`` colours of every hue and saturation (largest channel 1, others uniform), at magnitudes
    log-uniform in [lo, hi]: float32, as pixels are."""
    rng = np.random.default_rng(seed)
    chroma = rng.uniform(0.0, 1.0, (n, 3))
    chroma /= chroma.max(axis=1, keepdims=True)
    return (chroma * np.exp(rng.uniform(np.log(lo), np.log(hi), (n, 1)))).astype(np.float32)


def relative_errors(got: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Each pixel's largest channel error relative to its largest channel (a relight may cancel one)."""
    scale = np.maximum(np.abs(ref).max(axis=-1), 1e-30)
    return np.abs(np.asarray(got, np.float64) - ref).max(axis=-1) / scale


def measure(transforms, plan, ranges=RANGES, n: int = SAMPLES) -> tuple:
    """``((lo, hi, max, p99), ...)``: the baked transforms (OCIO's CPU processor) against ``plan.apply``."""
    import PyOpenColorIO as ocio

    cpu = ocio.Config.CreateRaw().getProcessor(ocio.GroupTransform(list(transforms))).getDefaultCPUProcessor()
    out = []
    for i, (lo, hi) in enumerate(ranges):
        x = samples(lo, hi, n, seed=2004 + i)
        err = relative_errors(apply_cpu(cpu, x), plan.apply(x.astype(np.float64)))
        out.append((lo, hi, float(err.max()), float(np.quantile(err, 0.99))))
    return tuple(out)
