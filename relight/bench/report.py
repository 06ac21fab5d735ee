"""Markdown tables from a bench.json (``python -m relight.bench.report DIR/bench.json``), or the stability
table alone from a stability.json (``relight bench --stability-only``), for docs/."""

from __future__ import annotations

import json
import sys


def _f(x, fmt="{:.2f}"):
    return "—" if x is None else fmt.format(x)


def _speed(result: dict, mode: str) -> dict:
    rows = result["speed"]["global_path"]
    out = {r["method"]: r for r in rows if r.get("mode", "spectral") == "spectral"}
    out.update({r["method"]: r for r in rows if r.get("mode") == mode})
    return out


def _grouped_table(acc: dict, mode: str, task: str, key: str, methods) -> list[str]:
    """Methods x groups (evaluation sets or light families): mean ΔE00 (p95)."""
    groups = list(dict.fromkeys(g for m in methods if (m, mode, task) in acc for g in acc[(m, mode, task)][key]))
    sizes = {g: next(acc[(m, mode, task)][key][g]["n"] for m in methods if (m, mode, task) in acc) for g in groups}
    out = [
        "| method | " + " | ".join(f"{g} ({sizes[g]})" for g in groups) + " |",
        "|---|" + "---:|" * len(groups),
    ]
    for m in methods:
        if (m, mode, task) not in acc:
            continue
        cells = acc[(m, mode, task)][key]
        out.append(
            f"| {m} | "
            + " | ".join(f"{_f(cells[g]['mean_de00'])} ({_f(cells[g]['p95_de00'], '{:.1f}')})" for g in groups)
            + " |"
        )
    return out


def tables(result: dict) -> str:
    acc = {(r["method"], r.get("mode", "spectral"), r["task"]): r for r in result["accuracy"]["results"]}
    out = []
    for mode, title in result["accuracy"].get("modes", {"spectral": "SPDs of both lights known"}).items():
        spd = _speed(result, mode)
        methods = [m for m in spd if (m, mode, "relighting") in acc]
        out += [
            f"**{title}** (mode {mode})",
            "",
            "| method | reflection mean / p95 / max ΔE00 | relighting mean / p95 / max ΔE00 | blown-up (refl. / "
            "relight.) | plan ms | apply ms | Mpix/s (frame) |",
            "|---|---:|---:|---:|---:|---:|---:|",
        ]
        for name in methods:
            a, b, s = acc[(name, mode, "reflection")], acc[(name, mode, "relighting")], spd[name]
            out.append(
                f"| {name} | {_f(a['mean_de00'])} / {_f(a['p95_de00'])} / {_f(a['max_de00'])} "
                f"| {_f(b['mean_de00'])} / {_f(b['p95_de00'])} / {_f(b['max_de00'])} "
                f"| {_f(a['blown_up_share'], '{:.1%}')} / {_f(b['blown_up_share'], '{:.1%}')} "
                f"| {s['plan_s'] * 1e3:.2f} | {s['apply_s'] * 1e3:.2f} | {s['frame_mpix_s']:.1f} |"
            )
        registered = [m for m in methods if not m.startswith("bilinear[") and " blend=" not in m]
        out += ["", f"Relighting, mean ΔE00 (p95) per family of the new light ({title}):", ""]
        out += _grouped_table(acc, mode, "relighting", "per_family", registered)
        out += ["", f"Relighting, mean ΔE00 (p95) per evaluation set ({title}):", ""]
        out += _grouped_table(acc, mode, "relighting", "per_set", registered)
        out += [""]
    choices = result["accuracy"].get("auto_choices", {})
    if choices:
        out += ["| auto chose | " + " | ".join(choices) + " |", "|---|" + "---:|" * len(choices)]
        names = list(dict.fromkeys(n for c in choices.values() for n in c))
        out += [f"| {n} | " + " | ".join(str(c.get(n, 0)) for c in choices.values()) + " |" for n in names]
        out += [""]
    out += ["| per-pixel path (light maps) | apply ms | Mpix/s |", "|---|---:|---:|"]
    out += [
        f"| {r['method']} | {r['apply_s'] * 1e3:.2f} | {r['apply_mpix_s']:.1f} |"
        for r in result["speed"]["per_pixel_path"]
    ]
    out += ["", "| in memory, same image | ms | Mpix/s | × engine |", "|---|---:|---:|---:|"]
    out += [
        f"| {r['engine']} | {r['s'] * 1e3:.2f} | {r['mpix_s']:.1f} | {r['time_vs_engine']:.2f} |"
        for r in result["speed"]["side_by_side"]
    ]
    return "\n".join([*out, "", stability_table(result)])


def stability_table(result: dict) -> str:
    """The stability study's table: failure rate per condition and method (``rN``: refused N times)."""
    rows = result["stability"]["rows"]
    methods = list(dict.fromkeys(r["method"] for r in rows if r["condition"] != "conditioning"))
    conds = list(dict.fromkeys(r["condition"] for r in rows if r["condition"] != "conditioning"))
    out = [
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
            fail = sum(r.get("failure_rate") or 0 for r in rs) / len(rs)
            refused = sum(r.get("refused", 0) for r in rs)
            cell = f"{fail:.1%}"
            if c == "near-monochromatic light":
                cell += f" ({sum(r.get('gross_rate') or 0 for r in rs) / len(rs):.0%})"
            if refused:
                cell += f" r{refused}"
            cells.append(cell)
        out.append(f"| {c} | " + " | ".join(cells) + f" | {result['stability']['engine'].get(c, '')} |")
    return "\n".join(out)


if __name__ == "__main__":
    with open(sys.argv[1]) as f:
        result = json.load(f)
    # a stability.json (relight bench --stability-only) has the stability study alone
    print(tables(result) if "accuracy" in result else stability_table(result))
