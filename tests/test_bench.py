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


def test_bilinear_beats_classical_on_reflection(quick):
    _, result = quick
    by = {(r["method"], r["task"]): r for r in result["accuracy"]["results"]}
    for task in ("reflection", "relighting"):
        assert by[("bilinear", task)]["mean_de00"] < by[("classical", task)]["mean_de00"]
        assert by[("bilinear", task)]["p95_de00"] < by[("classical", task)]["p95_de00"]


def test_training_and_evaluation_sets_are_apart(quick):
    from relight.bench import data
    from relight.methods import spectral

    _, result = quick
    train = spectral.training_reflectances(data.CMFS)
    ev = data.evaluation_reflectances(quick=True)
    assert np.abs(ev[:, None] - train[None]).max(-1).min() >= data.MIN_DISTANCE
    assert set(result["accuracy"]["evaluation_sets"]).isdisjoint(result["accuracy"]["training_sets"])


def test_outputs_are_written(quick):
    out, result = quick
    for name in ("speed_vs_error.png", "conditioning_xy.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    saved = json.loads((out / "bench.json").read_text())
    assert saved["chart"]["pareto_front"] and "auto" in {p["method"] for p in saved["chart"]["points"]}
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


def test_pareto_front():
    from relight.bench.chart import pareto

    assert pareto([(1, 5), (10, 6), (2, 1), (3, 3), (2.5, 4)]) == [2, 3, 1]  # (1,5) and (2.5,4) are beaten


def test_auto_picks_classical_for_near_white_and_explains():
    from relight.engine import plan_relight

    p = plan_relight((1, 1, 1), (1.0, 1.0, 1.001), method="auto")
    assert p.plan.description.startswith("auto chose classical") and "white" in p.plan.description
    p = plan_relight((0.4, 0.9, 1.0), (1.0, 0.9, 0.1), method="auto")
    assert p.plan.description.startswith("auto chose bilinear")
    assert "auto chose" in p.describe()


def test_auto_uses_spectra_only_when_the_gain_is_real():
    from relight.engine import plan_relight
    from relight.methods import auto

    near = plan_relight("D65", "D50", method="auto", method_options={"tolerance": 1.0})
    assert near.plan.description.startswith("auto chose classical")
    far = plan_relight("D65", "HPS", method="auto")
    assert far.plan.description.split(":")[0] == "auto chose spectral-fit"
    errors = {"classical": 5.0, "bilinear": 2.2, "cat:bradford": 2.1, "spectral-fit": 2.0}
    assert auto.choose(errors, tolerance=1.0)[0] == "bilinear"  # within GAIN of the best: the cheaper wins
    assert auto.choose(errors, tolerance=3.0)[0] == "bilinear"
    assert auto.choose({"classical": 0.5, "spectral-fit": 0.1}, tolerance=1.0)[0] == "classical"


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
