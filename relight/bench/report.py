"""Markdown tables from a bench.json (``python -m relight.bench.report DIR/bench.json``), for docs/."""

from __future__ import annotations

import json
import sys


def _f(x, fmt="{:.2f}"):
    return "—" if x is None else fmt.format(x)


def tables(result: dict) -> str:
    acc = {(r["method"], r["task"]): r for r in result["accuracy"]["results"]}
    spd = {r["method"]: r for r in result["speed"]["global_path"]}
    out = [
        "| method | reflection mean / p95 / max ΔE00 | relighting mean / p95 / max ΔE00 | blown-up (refl. / relight.) "
        "| plan ms | apply ms | Mpix/s (frame) |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for name, s in spd.items():
        a, b = acc[(name, "reflection")], acc[(name, "relighting")]
        out.append(
            f"| {name} | {_f(a['mean_de00'])} / {_f(a['p95_de00'])} / {_f(a['max_de00'])} "
            f"| {_f(b['mean_de00'])} / {_f(b['p95_de00'])} / {_f(b['max_de00'])} "
            f"| {_f(a['blown_up_share'], '{:.1%}')} / {_f(b['blown_up_share'], '{:.1%}')} "
            f"| {s['plan_s'] * 1e3:.2f} | {s['apply_s'] * 1e3:.2f} | {s['frame_mpix_s']:.1f} |"
        )
    out += ["", "| per-pixel path (light maps) | apply ms | Mpix/s |", "|---|---:|---:|"]
    out += [
        f"| {r['method']} | {r['apply_s'] * 1e3:.2f} | {r['apply_mpix_s']:.1f} |"
        for r in result["speed"]["per_pixel_path"]
    ]
    out += ["", "| in memory, same image | ms | Mpix/s | × engine |", "|---|---:|---:|---:|"]
    out += [
        f"| {r['engine']} | {r['s'] * 1e3:.2f} | {r['mpix_s']:.1f} | {r['time_vs_engine']:.2f} |"
        for r in result["speed"]["side_by_side"]
    ]
    rows = result["stability"]["rows"]
    methods = list(dict.fromkeys(r["method"] for r in rows if r["condition"] != "conditioning"))
    conds = list(dict.fromkeys(r["condition"] for r in rows if r["condition"] != "conditioning"))
    out += [
        "",
        "| condition | " + " | ".join(methods) + " | what the engine does |",
        "|---|" + "---:|" * len(methods) + "---|",
    ]
    for c in conds:
        cells = []
        for m in methods:
            rs = [r for r in rows if r["condition"] == c and r["method"] == m]
            if not rs:
                cells.append("n/a")
                continue
            fail = sum(r["failure_rate"] or 0 for r in rs) / len(rs)
            refused = sum(r.get("refused", 0) for r in rs)
            cell = f"{fail:.1%}"
            if c == "near-monochromatic light":
                cell += f" ({sum(r['gross_rate'] or 0 for r in rs) / len(rs):.0%})"
            if refused:
                cell += f" r{refused}"
            cells.append(cell)
        out.append(f"| {c} | " + " | ".join(cells) + f" | {result['stability']['engine'].get(c, '')} |")
    return "\n".join(out)


if __name__ == "__main__":
    with open(sys.argv[1]) as f:
        print(tables(json.load(f)))
