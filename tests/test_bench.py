"""The quick benchmark runs in the test suite and checks its own invariants (issue 7)."""

import json

import numpy as np
import pytest

pytest.importorskip("matplotlib")


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    from relight.bench.run import run

    out = tmp_path_factory.mktemp("bench")
    return out, run(str(out), quick=True, log=lambda *a: None)


def test_every_method_is_finite_on_the_well_conditioned_set(quick):
    _, result = quick
    rows = result["accuracy"]["results"]
    assert {r["method"] for r in rows} >= {"classical", "bilinear", "auto", "spectral-fit", "bilinear[iso_rgb_rr5227]"}
    for r in rows:
        assert r["nonfinite_share"] == 0 and r["refused_pairs"] == 0 and np.isfinite(r["mean_de00"]), r["method"]
        # measured finding (docs/benchmarks.md): Smits' ρ = c/s blows up relighting *from* HPS (tiny blue)
        if (r["method"], r["task"]) != ("spectral:smits1999", "relighting"):
            assert r["blown_up_share"] == 0, r["method"]
    smits = next(r for r in rows if (r["method"], r["task"]) == ("spectral:smits1999", "relighting"))
    assert smits["blown_up_share"] < 0.02 and max(
        smits["per_pair_mean_de00"], key=smits["per_pair_mean_de00"].get
    ).startswith("HPS")


def _by(result):
    return {(r["method"], r["mode"], r["task"]): r for r in result["accuracy"]["results"]}


def test_both_modes_per_set_and_per_family(quick):
    from relight.bench import data

    _, result = quick
    by = _by(result)
    assert ("spectral-fit", "rgb", "relighting") not in by  # a method that needs SPDs has no RGB-only row
    for method in ("classical", "bilinear", "cat:learned", "auto"):
        for mode in ("spectral", "rgb"):
            row = by[(method, mode, "relighting")]
            assert set(row["per_set"]) == set(data.evaluation_sets(quick=True))
            assert set(row["per_family"]) == {data.family(n) for n in data.QUICK_LIGHTS}
            # the groups partition the samples
            assert sum(g["n"] for g in row["per_family"].values()) == row["n"]
            pooled = sum(g["n"] * g["mean_de00"] for g in row["per_set"].values()) / row["n"]
            assert pooled == pytest.approx(row["mean_de00"], rel=1e-9)
    # an RGB method sees only the RGB: both modes agree for it, but not for auto, which decides differently
    assert (
        by[("cat:learned", "rgb", "relighting")]["mean_de00"]
        == by[("cat:learned", "spectral", "relighting")]["mean_de00"]
    )


def test_auto_is_within_ten_percent_of_the_best_in_both_modes(quick):
    _, result = quick
    by = _by(result)
    for mode in ("spectral", "rgb"):
        for task in ("reflection", "relighting"):
            rows = [r for (m, md, t), r in by.items() if md == mode and t == task and m != "auto"]
            best = min(r["mean_de00"] for r in rows)
            assert by[("auto", mode, task)]["mean_de00"] <= 1.1 * best, (mode, task)


def test_bilinear_beats_classical_on_reflection(quick):
    _, result = quick
    by = _by(result)
    for task in ("reflection", "relighting"):
        assert by[("bilinear", "spectral", task)]["mean_de00"] < by[("classical", "spectral", task)]["mean_de00"]
        assert by[("bilinear", "spectral", task)]["p95_de00"] < by[("classical", "spectral", task)]["p95_de00"]


def test_training_and_evaluation_sets_are_apart(quick):
    from relight.bench import data
    from relight.methods import training

    _, result = quick
    train = training.training_reflectances(data.CMFS)
    ev = data.evaluation_reflectances(quick=True)
    assert data.nearest_distance(ev, train).min() >= data.MIN_DISTANCE
    assert set(result["accuracy"]["evaluation_sets"]).isdisjoint(result["accuracy"]["training_sets"])


def test_outputs_are_written(quick):
    out, result = quick
    for name in ("speed_vs_error.png", "conditioning_xy.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    saved = json.loads((out / "bench.json").read_text())
    assert set(saved["chart"]["pareto_front"]) == {"spectral", "rgb"}
    for mode, points in saved["chart"]["points"].items():
        assert saved["chart"]["pareto_front"][mode] and "auto" in {p["method"] for p in points}
    assert "spectral-fit" not in {p["method"] for p in saved["chart"]["points"]["rgb"]}
    for name in ("accuracy.csv", "speed.csv", "side_by_side.csv", "stability.csv"):
        assert len((out / name).read_text().splitlines()) > 2
    assert {r["path"] for r in result["speed"]["global_path"] + result["speed"]["per_pixel_path"]} == {
        "global",
        "per-pixel",
    }


def test_stability_never_leaks_nan_and_hdr_scales_exactly(quick):
    _, result = quick
    for r in result["stability"]["rows"]:
        if r["condition"] in ("NaN/Inf pixels", "HDR 1e6 pixels", "HDR 1e6 light map", "near-black pixels (1e-30)"):
            assert r["failure_rate"] == 0, r


def test_hard_lights_are_refused_warned_or_bounded(quick):
    """The hard-light study (issue 22): no plan amplifies a grey past the limit or misses white without a
    warning, a light to itself is the identity, no raw error; its table and figure are written."""
    out, result = quick
    rows = result["hard_lights"]["rows"]
    assert {r["light_class"] for r in rows} >= {"narrow-band", "out-of-locus", "near-zero cone", "invisible"}
    for r in rows:
        assert r["silent_over_100"] == r["silent_white_not_mapped"] == 0, r
        assert r["identity_broken"] == r["raw_errors"] == 0, r
        if r["light_class"] == "invisible":
            assert r["refused"] == r["cases"] > 0, r
    assert sum(r["refused"] for r in rows) and sum(r["warned"] for r in rows)
    assert (out / "hard_lights.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "refused/warned/cases" in (out / "hard_lights.md").read_text()
    assert len((out / "hard_lights.csv").read_text().splitlines()) == len(rows) + 1


def test_pareto_front():
    from relight.bench.chart import pareto

    assert pareto([(1, 5), (10, 6), (2, 1), (3, 3), (2.5, 4)]) == [2, 3, 1]  # (1,5) and (2.5,4) are beaten


def test_auto_explains_its_choice_from_rgb_lights():
    from relight.engine import plan_relight

    p = plan_relight((1, 1, 1), (1.0, 1.0, 1.001), method="auto")
    assert p.plan.description.startswith("auto chose classical") and "tolerance" in p.plan.description
    p = plan_relight((0.4, 0.9, 1.0), (1.0, 0.9, 0.1), method="auto")  # the paper's lights, far apart
    assert p.plan.description.startswith("auto chose bilinear:learned") and "training lights" in p.plan.description
    assert "auto chose" in p.describe()  # what relight apply -v prints
    maps = plan_relight(np.ones((2, 2, 3)), np.full((2, 2, 3), 0.5), method="auto", shape=(2, 2))
    assert maps.plan.description.startswith("auto chose classical: light maps")


def test_auto_decides_on_training_data_with_spds():
    from relight.engine import plan_relight

    far = plan_relight("D65", "HPS", method="auto")
    assert far.plan.description.startswith("auto chose spectral-fit:rootpoly:")
    assert "238 measured training reflectances (fits cross-validated)" in far.plan.description
    near = plan_relight("D65", "D50", method="auto", method_options={"tolerance": 2.0})
    assert near.plan.description.startswith("auto chose classical")  # cheapest within a loose tolerance


def test_auto_rule():
    from relight.methods import auto

    errors = {"classical": 5.0, "bilinear": 2.2, "cat:bradford": 2.1, "spectral-fit": 2.0}
    assert auto.choose(errors, tolerance=0.5)[0] == "cat:bradford"  # within 5% of the best: the cheaper wins
    assert auto.choose(errors, tolerance=0.5, margin=0.0)[0] == "spectral-fit"
    assert auto.choose(errors, tolerance=3.0)[0] == "bilinear"
    assert auto.choose({"classical": 0.5, "spectral-fit": 0.1}, tolerance=1.0)[0] == "classical"


def test_auto_decisions_are_reproducible():
    """The same pair gives the same decision, word for word, with the caches emptied and in a new process."""
    import subprocess
    import sys

    from relight.engine import plan_relight
    from relight.methods import auto

    pairs = [("FL11", "LED-B3"), ((0.4, 0.9, 1.0), (1.0, 0.9, 0.1))]
    first = [plan_relight(*p, method="auto").plan.description for p in pairs]
    auto.DECISIONS.clear()
    auto.BANKS.clear()
    auto.RANKINGS.clear()
    assert [plan_relight(*p, method="auto").plan.description for p in pairs] == first
    code = (
        "from relight.engine import plan_relight\n"
        f"for p in {pairs!r}: print(plan_relight(*p, method='auto').plan.description)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=True)
    assert out.stdout.splitlines() == first


def test_bench_command_refuses_a_bad_output(tmp_path):
    from relight.cli import build_parser
    from relight.errors import UsageError

    parser = build_parser()
    args = parser.parse_args(["bench", "--quick", "-o", str(tmp_path / "missing" / "deeper")])
    with pytest.raises(UsageError, match="does not exist"):
        args.run(args)
    afile = tmp_path / "f"
    afile.write_text("x")
    args = parser.parse_args(["bench", "-o", str(afile)])
    with pytest.raises(UsageError, match="not a folder"):
        args.run(args)
    from relight.bench import benchmark  # the front's plain function, what the command calls

    with pytest.raises(UsageError, match="not a folder"):
        benchmark(afile, quick=True)
