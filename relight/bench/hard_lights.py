"""The hard-light study: what every method does with hard lights, in every working space, through the engine.

``relight bench --stability-only -o DIR`` (and the stability part of ``relight bench``; both write
hard_lights.csv, .md and .png, :func:`write`) plans, with
:func:`relight.engine.plan_relight` (what :func:`relight.relight`, the command line and the service run),
every method between each light of :data:`CLASSES` and D65, both ways, and from each light to itself, in
each working space of :data:`SPACES`, and counts per method, light class and space:

- ``cases``: the pairs a method was asked (a spectral method and a light without SPD: left out, "n/a");
- ``refused``: a one-line :class:`relight.errors.UsageError` (for these lights: the guard's refusals);
- ``warned``: planned with at least one warning;
- ``gain_over_100``: planned with a grey gain (:func:`relight.colorimetry.guard.grey_gain`) over
  :data:`relight.colorimetry.guard.GAIN_LIMIT`; ``silent_over_100``: those without a warning (must be 0);
- ``white_not_mapped``: planned, but the old light's white does not land on the new light's, to 1e-3 of
  its largest channel; ``silent_white_not_mapped``: those without a warning;
- ``identity_broken``: a light to itself that is not exactly the identity (must be 0);
- ``round_trip_off``: both ways planned, and D65 -> light -> D65 moves a colour of :data:`PROBE` by more
  than 1e-3 of the largest (a grey alone would hide cat:learned's, whose round trip keeps D65's white);
- ``raw_errors``: an exception that is not a relight error (must be 0).

Lights (:func:`light_classes`): ordinary (CIE and Planckian), saturated (the working space's primaries as
r,g,b, 40 nm LEDs), narrow-band (LPS, 1 nm lasers, a 10 nm LED), out-of-locus (r,g,b of chromaticities
outside the spectral locus), near-zero cone response (r,g,b lights with one Bradford or CAT16 cone
response of 1e-4 of the others) and invisible (lines at 360 and 820 nm). Nothing is fitted or tuned on
them: this is a stability study, not an accuracy one.
"""

from __future__ import annotations

import time
import warnings

import numpy as np

#: The working spaces of the study (the full run); the quick run (tests, ``relight bench --quick``) takes
#: the first, two lights per class, and no :data:`SLOW` method.
SPACES = ("lin_rec709", "lin_p3d65", "lin_rec2020", "ACEScg", "ACES2065-1")
QUICK_SPACES = SPACES[:1]
#: The light every hard light is relit to and from.
REFERENCE = "D65"
#: White mapped, grey round trip: relative tolerances.
WHITE_TOLERANCE, ROUND_TRIP_TOLERANCE = 1e-3, 1e-3
CLASSES = ("ordinary", "saturated", "narrow-band", "out-of-locus", "near-zero cone", "invisible")
#: Methods left out of the quick run (a least-squares fit per pair, a second or so each).
SLOW = ("spectral-fit:de2000",)
COUNTS = (
    "cases",
    "refused",
    "warned",
    "gain_over_100",
    "silent_over_100",
    "white_not_mapped",
    "silent_white_not_mapped",
    "identity_broken",
    "round_trip_off",
    "raw_errors",
)


def line(nm: float, name: str | None = None):
    """A 1 nm line (a laser) at ``nm`` on 360-830 nm."""
    import colour

    wl = np.arange(360.0, 831.0)
    return colour.SpectralDistribution(dict(zip(wl, (wl == nm).astype(float), strict=True)), name=name or f"{nm:g} nm")


def _xy_rgb(xy, ws) -> tuple[float, float, float]:
    x, y = xy
    xyz = np.array([x / y, 1.0, (1 - x - y) / y])
    return tuple(float(v) for v in ws.xyz_to_rgb @ xyz)


def _cone_rgb(transform: str, cone: int, ws) -> tuple[float, float, float]:
    """A light of luminance 1 whose ``cone`` response under ``transform`` is 1e-4 of the others'."""
    import colour

    cones = np.ones(3)
    cones[cone] = 1e-4
    xyz = np.linalg.solve(colour.adaptation.CHROMATIC_ADAPTATION_TRANSFORMS[transform], cones)
    return tuple(float(v) for v in ws.xyz_to_rgb @ (xyz / xyz[1]))


def light_classes(ws, quick: bool = False) -> dict[str, dict[str, object]]:
    """{class: {label: light}} for a working space (r,g,b lights are in it)."""
    from .data import gaussian

    classes = {
        "ordinary": {n: n for n in ("A", "FL2", "3200K", "10000K")},
        "saturated": {
            "red primary": (1.0, 0.0, 0.0),
            "green primary": (0.0, 1.0, 0.0),
            "blue primary": (0.0, 0.0, 1.0),
            "LED 460 nm, 40 nm": gaussian(460, 40, name="LED 460/40"),
            "LED 620 nm, 40 nm": gaussian(620, 40, name="LED 620/40"),
        },
        "narrow-band": {
            "LPS": "LPS",
            "laser 450 nm": line(450, "laser 450"),
            "laser 532 nm": line(532, "laser 532"),
            "laser 638 nm": line(638, "laser 638"),
            "LED 590 nm, 10 nm": gaussian(590, 10, name="LED 590/10"),
        },
        "out-of-locus": {f"xy {x:g},{y:g}": _xy_rgb((x, y), ws) for x, y in ((0.05, 0.3), (0.6, 0.1), (0.3, 0.75))},
        "near-zero cone": {
            f"{t} cone {i + 1} at 1e-4": _cone_rgb(t, i, ws) for t in ("Bradford", "CAT16") for i in (0, 2)
        },
        "invisible": {"line 360 nm": line(360, "line 360"), "line 820 nm": line(820, "line 820")},
    }
    if quick:
        classes = {c: dict(list(lights.items())[:2]) for c, lights in classes.items()}
    return classes


def _outcome(method: str, source, target, space: str) -> tuple[str, object, str]:
    """("refused" | "planned" | "n/a" | "raw", plan or None, message) of one relight through the engine."""
    from relight.engine import plan_relight
    from relight.errors import UsageError

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return "planned", plan_relight(source, target, space=space, method=method), ""
    except UsageError as exc:
        return "refused", None, str(exc)
    except ValueError as exc:  # the engine's own one-line errors (a method that needs SPDs, ...)
        text = str(exc)
        return ("n/a" if "needs SPDs" in text else "refused"), None, text
    except Exception as exc:  # counted: no raw error may reach a user
        return "raw", None, f"{type(exc).__name__}: {exc}"


def _apply(plan, colours: np.ndarray) -> np.ndarray:
    with np.errstate(all="ignore"):
        return np.asarray(plan.apply(np.asarray(colours, np.float64)), np.float64)


def _white_mapped(plan) -> bool:
    t = np.asarray(plan.target.rgb, float)
    out = _apply(plan, np.asarray(plan.source.rgb, float)[None])[0]
    return bool(np.all(np.isfinite(out)) and np.abs(out - t).max() <= WHITE_TOLERANCE * np.abs(t).max())


#: The colours a round trip and an identity are tested on: a grey and two chromatic colours.
PROBE = np.array([[0.18, 0.18, 0.18], [0.5, 0.2, 0.1], [0.05, 0.3, 0.6]])


def _identity(plan) -> bool:
    if plan.matrix is not None:
        return bool(np.array_equal(plan.matrix, np.eye(3)))
    return bool(np.array_equal(_apply(plan, PROBE), PROBE))


def study_pair(method: str, label: str, light, space: str, gain) -> dict:
    """Counts for one method and one hard light in one space: light -> D65, D65 -> light, light -> light."""
    from relight.colorimetry import guard

    row = dict.fromkeys(COUNTS, 0)
    plans = {}
    for key, (s, t) in (("to", (light, REFERENCE)), ("from", (REFERENCE, light)), ("self", (light, light))):
        kind, plan, _ = _outcome(method, s, t, space)
        if kind == "n/a":
            continue
        row["cases"] += 1
        if kind == "raw":
            row["raw_errors"] += 1
            continue
        if kind == "refused":
            row["refused"] += 1
            continue
        plans[key] = plan
        notes = plan.plan.warnings
        row["warned"] += bool(notes)
        g = gain(plan.plan, plan.source, plan.target, plan.space)
        if g > guard.GAIN_LIMIT:
            row["gain_over_100"] += 1
            row["silent_over_100"] += not notes
        if key == "self":
            row["identity_broken"] += not _identity(plan)
        elif not _white_mapped(plan):
            row["white_not_mapped"] += 1
            row["silent_white_not_mapped"] += not notes
    if "to" in plans and "from" in plans:
        back = _apply(plans["to"], _apply(plans["from"], PROBE))
        off = ~np.all(np.isfinite(back)) or np.abs(back - PROBE).max() > ROUND_TRIP_TOLERANCE * np.abs(PROBE).max()
        row["round_trip_off"] += bool(off)
    return row


def text_cases(space: str = "lin_rec709") -> list[tuple[str, str, str, str]]:
    """The quick study's cases that a command line or the service takes as text (names, CCTs, r,g,b), each
    light to D65 with every method but :data:`SLOW`: ``(light, "D65", space, method)``."""
    import relight

    texts = [
        light if isinstance(light, str) else ",".join(repr(float(v)) for v in light)
        for lights in light_classes(relight.working_space(space), quick=True).values()
        for light in lights.values()
        if isinstance(light, (str, tuple))
    ]
    methods = [m.name for m in relight.list_methods() if m.name not in SLOW]
    return [(text, "D65", space, m) for text in texts for m in methods]


def run(quick: bool = False, log=print) -> dict:
    """The study: rows per (method, light class, space) with :data:`COUNTS`, and the totals per method and class."""
    import relight
    from relight.colorimetry import guard
    from relight.colorimetry.spaces import working_space

    t0 = time.perf_counter()
    spaces = QUICK_SPACES if quick else SPACES
    # a per-plate fit (chart-fit) needs a chart in an image: it has no plan for lights alone
    methods = [m.name for m in relight.list_methods() if m.needs != "chart" and not (quick and m.name in SLOW)]
    rows = []
    for space in spaces:
        ws = working_space(space)
        for cls, lights in light_classes(ws, quick).items():
            for method in methods:
                total = dict(method=method, light_class=cls, space=space, **dict.fromkeys(COUNTS, 0))
                for label, light in lights.items():
                    for k, v in study_pair(method, label, light, space, guard.grey_gain).items():
                        total[k] += v
                rows.append(total)
        log(f"  hard lights: {space} done ({time.perf_counter() - t0:.0f} s)")
    seconds = time.perf_counter() - t0
    return dict(rows=rows, totals=totals(rows), spaces=list(spaces), methods=methods, quick=quick, seconds=seconds)


def totals(rows: list[dict]) -> list[dict]:
    """The rows summed over working spaces: one per (method, light class)."""
    out: dict[tuple, dict] = {}
    for r in rows:
        key = (r["method"], r["light_class"])
        acc = out.setdefault(key, dict(method=r["method"], light_class=r["light_class"], **dict.fromkeys(COUNTS, 0)))
        for k in COUNTS:
            acc[k] += r[k]
    return list(out.values())


def write(result: dict, outdir: str, command: str) -> list[str]:
    """hard_lights.csv (a row per method, class and space), hard_lights.md (:func:`table`) and
    hard_lights.png (:func:`figure`) into ``outdir``; their names."""
    import csv
    import os

    with open(os.path.join(outdir, "hard_lights.csv"), "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=["method", "light_class", "space", *COUNTS])
        w.writeheader()
        w.writerows(result["rows"])
    spaces = ", ".join(result["spaces"])
    with open(os.path.join(outdir, "hard_lights.md"), "w", encoding="utf-8") as f:
        f.write(f"`{command}`; working spaces: {spaces}; cells: refused/warned/cases\n\n{table(result)}\n")
    figure(result, os.path.join(outdir, "hard_lights.png"), f"{command}  (working spaces: {spaces})")
    return ["hard_lights.csv", "hard_lights.md", "hard_lights.png"]


def table(result: dict) -> str:
    """Markdown: per method, per light class ``refused/warned/cases``, then the must-be-zero columns' sums."""
    by = {(r["method"], r["light_class"]): r for r in result["totals"]}
    methods = list(dict.fromkeys(r["method"] for r in result["totals"]))
    lines = [
        "| method | " + " | ".join(CLASSES) + " | gain > 100 (silent) | white not mapped (silent) | round trip off | "
        "identity broken | raw errors |",
        "|---|" + "---:|" * (len(CLASSES) + 5),
    ]
    for m in methods:
        cells, sums = [], dict.fromkeys(COUNTS, 0)
        for c in CLASSES:
            r = by.get((m, c))
            if r is None or not r["cases"]:
                cells.append("n/a")
                continue
            cells.append(f"{r['refused']}/{r['warned']}/{r['cases']}")
            for k in COUNTS:
                sums[k] += r[k]
        lines.append(
            f"| {m} | " + " | ".join(cells) + f" | {sums['gain_over_100']} ({sums['silent_over_100']}) | "
            f"{sums['white_not_mapped']} ({sums['silent_white_not_mapped']}) | {sums['round_trip_off']} | "
            f"{sums['identity_broken']} | {sums['raw_errors']} |"
        )
    return "\n".join(lines)


def figure(result: dict, path: str, title: str) -> None:
    """Method x light class: the share of cases refused, warned, and planned without a word (three panels)."""
    from .chart import _pyplot

    plt = _pyplot()
    by = {(r["method"], r["light_class"]): r for r in result["totals"]}
    methods = list(dict.fromkeys(r["method"] for r in result["totals"]))
    shares = {
        "refused": lambda r: r["refused"],
        "warned": lambda r: r["warned"],
        "planned, no warning": lambda r: r["cases"] - r["refused"] - r["warned"] - r["raw_errors"],
    }
    fig, axes = plt.subplots(1, 3, figsize=(15, 0.42 * len(methods) + 2.2), sharey=True)
    for ax, (name, count) in zip(axes, shares.items(), strict=True):
        grid = np.full((len(methods), len(CLASSES)), np.nan)
        for i, m in enumerate(methods):
            for j, c in enumerate(CLASSES):
                r = by.get((m, c))
                if r is not None and r["cases"]:
                    grid[i, j] = count(r) / r["cases"]
        ax.imshow(grid, vmin=0, vmax=1, cmap="viridis", aspect="auto")
        for (i, j), v in np.ndenumerate(grid):
            ax.text(j, i, "n/a" if np.isnan(v) else f"{v:.0%}", ha="center", va="center", fontsize=7,
                    color="white" if np.isnan(v) or v < 0.5 else "black")  # fmt: skip
        ax.set_xticks(range(len(CLASSES)), CLASSES, rotation=35, ha="right", fontsize=8)
        ax.set_yticks(range(len(methods)), methods, fontsize=8)
        ax.set_title(name, fontsize=10)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


__all__ = ["CLASSES", "COUNTS", "SPACES", "figure", "light_classes", "run", "table", "totals", "write"]
