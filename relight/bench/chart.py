"""The PNGs: speed against error with the Pareto front (a panel per mode: SPDs known, RGB only), and
⊘'s conditioning on a chromaticity diagram.

matplotlib is an optional dependency (``pip install relight[bench]``), imported here only, Agg backend.
"""

from __future__ import annotations

import numpy as np


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def pareto(points: list[tuple[float, float]]) -> list[int]:
    """Indices of the points no other point beats on both speed (higher) and error (lower), by speed."""
    front = [
        i
        for i, (s, e) in enumerate(points)
        if not any((s2 >= s and e2 <= e) and (s2 > s or e2 < e) for s2, e2 in points)
    ]
    return sorted(front, key=lambda i: points[i][0])


def _panel(ax, rows: list[dict], title: str) -> list[str]:
    rows = [r for r in rows if np.isfinite(r["mean_de00"]) and np.isfinite(r["frame_mpix_s"])]
    pts = [(r["frame_mpix_s"], r["mean_de00"]) for r in rows]
    front = pareto(pts)
    for i, r in enumerate(rows):
        auto = r["method"] == "auto"
        ax.scatter(
            *pts[i],
            s=90 if auto else 36,
            marker="*" if auto else "o",
            color="crimson" if auto else ("tab:blue" if i in front else "grey"),
            zorder=3,
        )
        ax.annotate(r["method"], pts[i], textcoords="offset points", xytext=(5, 4), fontsize=7)
    ax.plot([pts[i][0] for i in front], [pts[i][1] for i in front], "-", color="tab:blue", lw=1.2, label="Pareto front")
    ax.scatter([], [], marker="*", color="crimson", s=90, label="auto")
    ax.set_xscale("log")
    ax.set_xlabel("speed: one frame incl. planning a new light pair (Mpixel/s, log)")
    ax.set_ylabel("relighting error: mean ΔE00 vs spectral ground truth")
    ax.set_title(title, fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="upper left", fontsize=8)
    return [rows[i]["method"] for i in front]


def speed_vs_error(panels: dict[str, list[dict]], path: str, title: str) -> dict[str, list[str]]:
    """One panel per mode ({panel title: rows of method, frame_mpix_s, mean_de00}), side by side; returns
    each panel's Pareto front (methods, by speed)."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(panels), figsize=(8 * len(panels), 6), dpi=100, squeeze=False)
    fronts = {name: _panel(ax, rows, name) for ax, (name, rows) in zip(axes[0], panels.items(), strict=True)}
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return fronts


def conditioning_map(path: str, n: int = 200) -> None:
    """log10 conditioning of the bilinear divisor over an xy grid at Y = 1, for three coefficient sets."""
    import colour

    import relight
    from relight.colorimetry.spaces import working_space

    from . import data
    from .stability import divisor_rgb, xy_grid

    plt = _pyplot()
    xy, inside = xy_grid(n)
    locus = colour.XYZ_to_xy(colour.MSDS_CMFS[data.CMFS].values)
    panels = (
        ("lin_rec709, computed", "lin_rec709", relight.coefficients("lin_rec709")),
        ("lin_rec709 pixels, the paper's iso_rgb_rr5227", "lin_rec709", relight.coefficients("iso_rgb_rr5227")),
        ("ACEScg, computed", "ACEScg", relight.coefficients("ACEScg")),
    )
    fig, axes = plt.subplots(1, 3, figsize=(15, 5.2), dpi=100)
    for ax, (title, space, k) in zip(axes, panels, strict=True):
        ws = working_space(space)
        cond = np.full(len(xy), np.nan)
        cond[inside] = relight.conditioning(divisor_rgb(xy[inside], ws), k)
        img = np.log10(np.maximum(cond, 1e-8)).reshape(n, n)
        im = ax.imshow(img, origin="lower", extent=(0, 0.8, 0, 0.9), vmin=-6, vmax=0, cmap="viridis", aspect="auto")
        ax.contour(np.linspace(0, 0.8, n), np.linspace(0, 0.9, n), img, levels=[-3], colors="red", linewidths=1)
        ax.plot(*np.r_[locus, locus[:1]].T, "k-", lw=0.8)
        prim = colour.XYZ_to_xy(ws.rgb_to_xyz.T)
        ax.plot(*np.r_[prim, prim[:1]].T, "w--", lw=0.8)
        ax.set_title(f"{title}\nred: conditioning = 1e-3 (regularised inside)", fontsize=9)
        ax.set_xlabel("x")
        ax.set_ylabel("y")
    fig.colorbar(im, ax=axes, label="log10 conditioning of Σ a_e K_e (divisor at Y = 1)", shrink=0.85)
    fig.savefig(path)
    plt.close(fig)
