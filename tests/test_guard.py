"""The one light check (relight/colorimetry/guard.py): every failure class of issue 22 through the API and
the command line, refused with one line, warned, or bounded; the same outcome on both (the service:
server/tests/test_guard_service.py)."""

from __future__ import annotations

import numpy as np
import pytest

import relight
from relight.colorimetry import guard
from relight.engine import plan_relight
from relight.errors import RelightWarning, UnstableRelight, UsageError

GREY = np.full((1, 1, 3), 0.18, np.float32)


def line(nm: float, name: str):
    import colour

    wl = np.arange(360.0, 831.0)
    return colour.SpectralDistribution(dict(zip(wl, (wl == nm).astype(float), strict=True)), name=name)


def gain(p) -> float:
    return guard.grey_gain(p.plan, p.source, p.target, p.space)


def refused(match: str, *args, **kwargs) -> str:
    with pytest.raises(UnstableRelight, match=match) as info:
        plan_relight(*args, **kwargs)
    text = str(info.value)
    assert "\n" not in text
    return text


# --- the cases the issue lists ---------------------------------------------------------------------


@pytest.mark.parametrize("method", ["cat:bradford", "cat:cat02", "cat:cat16", "cat:learned"])
def test_a_cat_refuses_a_light_outside_the_locus_naming_it(method):
    text = refused("outside the spectral locus", (0.2, -0.05, 0.1), "D65", method=method)
    assert method in text and "0.2,-0.05,0.1" in text and "bilinear" in text


def test_an_out_of_locus_light_is_warned_for_the_algebraic_methods():
    with pytest.warns(RelightWarning, match="outside the spectral locus"):
        out = relight.relight(GREY, (0.2, -0.05, 0.1), "D65", method="bilinear")
    assert np.isfinite(out).all()


def test_a_saturated_primary_is_warned_where_it_amplifies_a_grey():
    p = plan_relight((0, 0, 1), "D65", method="cat:cat02")  # grey -> (-179, 161, -17) before, in silence
    assert gain(p) > guard.GAIN_LIMIT and any("amplifies a grey" in w for w in p.plan.warnings)
    assert np.abs(p.matrix @ (0, 0, 1) - 1).max() < 1e-9  # still maps white to white


@pytest.mark.parametrize(
    ("lights", "kwargs", "words"),
    [
        (
            ("1000K", "D65"),
            dict(space="lin_p3d65", method="classical"),
            "divides channel by channel by the light '1000K'",
        ),
        (("1000K", "D65"), dict(space="lin_p3d65", method="spectral:smits1999"), "amplifies a grey"),
        ((None, "D65"), dict(space="lin_rec2020", method="spectral:mallett2019"), "nearly indistinguishable"),
    ],
)
def test_hard_lights_given_as_names_ccts_or_spds_are_refused_by_the_method(lights, kwargs, words):
    lights = (line(638, "laser 638") if lights[0] is None else lights[0], lights[1])
    text = refused(words, *lights, **kwargs)
    assert kwargs["method"] in text or "classical" in text


@pytest.mark.parametrize("method", ["spectral-fit", "spectral-fit:rootpoly", "auto"])
def test_a_narrow_band_light_stays_bounded_with_white_kept(method):
    p = plan_relight("LPS", "D65", method=method)  # grey -> (2.4e5, 4.3e5, 6.0e5) before
    g = gain(p)
    assert g <= guard.GAIN_LIMIT or (g <= guard.REFUSED_GAIN and any("amplifies a grey" in w for w in p.plan.warnings))
    assert g <= guard.GAIN_LIMIT or method != "auto"
    white = p.apply(np.asarray(p.source.rgb, float)[None])[0]
    np.testing.assert_allclose(white, p.target.rgb, rtol=1e-6, atol=1e-9)
    if method != "auto":
        assert any("Tikhonov-regularised" in w for w in p.plan.warnings)


def test_auto_never_picks_an_unbounded_plan_and_says_what_it_dropped():
    for pair, space in ((("LPS", "D65"), "lin_rec709"), ((line(638, "l638"), "D65"), "lin_rec2020")):
        p = plan_relight(*pair, space=space, method="auto")
        assert gain(p) <= guard.GAIN_LIMIT, p.plan.description
    p = plan_relight("LPS", "D65", method="auto")
    assert "dropped:" in p.plan.description and "cat:learned cannot plan" in p.plan.description
    # 1000 K in P3: no candidate stays within 100; auto keeps the least and the plan warns
    p = plan_relight("1000K", "D65", space="lin_p3d65", method="auto")
    assert "so the least, bilinear, was kept" in p.plan.description
    assert any("amplifies a grey" in w for w in p.plan.warnings)
    others = [plan_relight("1000K", "D65", space="lin_p3d65", method=m) for m in ("bilinear:learned", "spectral-fit")]
    assert all(gain(o) > gain(p) for o in others)


def test_auto_drops_a_candidate_whose_cross_validated_fit_cannot_be_made(monkeypatch):
    from relight.methods import auto, spectral

    def singular(*args, **kwargs):
        raise np.linalg.LinAlgError("Singular matrix")

    from relight.colorimetry.illuminants import resolve
    from relight.methods import Context, methods

    monkeypatch.setattr(spectral, "fit_matrix", singular)
    ctx = Context(relight.working_space("lin_rec709"))
    pool = [m for m in methods() if m.name in auto.CANDIDATES]
    errors = auto.expected_errors(resolve("A", ctx.space), resolve("FL11", ctx.space), ctx, pool)
    assert errors["spectral-fit"] == float("inf") and np.isfinite(errors["bilinear"])


@pytest.mark.parametrize("method", [m.name for m in relight.list_methods()])
def test_a_light_to_itself_is_exactly_the_identity_for_every_method(method):
    for light, space in ((line(532, "laser 532"), "lin_rec709"), ("LPS", "ACES2065-1"), ((1, 1, 1e-9), "lin_rec709")):
        p = plan_relight(light, light, space=space, method=method)
        np.testing.assert_array_equal(p.matrix, np.eye(3))
        assert p.plan.description.startswith("identity")


@pytest.mark.parametrize("method", ["bilinear", "spectral-fit", "spectral-fit:de2000", "auto"])
def test_an_spd_with_no_visible_energy_is_refused_naming_it(method):
    text = refused("almost no energy the observer sees", line(820, "line 820"), "D65", method=method)
    assert "'line 820'" in text and text.startswith("from:")


def test_visible_share_marks_what_the_observer_sees():
    cmfs = "CIE 1931 2 Degree Standard Observer"
    assert guard.visible_share(line(380, "380"), cmfs) > guard.MIN_VISIBLE_SHARE
    assert guard.visible_share(line(700, "700"), cmfs) > guard.MIN_VISIBLE_SHARE
    import colour

    assert guard.visible_share(colour.sd_blackbody(1000), cmfs) > guard.MIN_VISIBLE_SHARE
    for nm in (360, 780, 820):
        assert guard.visible_share(line(nm, str(nm)), cmfs) < guard.MIN_VISIBLE_SHARE


def test_the_api_runs_the_check_the_command_line_runs():
    with pytest.raises(UnstableRelight, match="classical divides channel by channel"):
        relight.relight(GREY, (1, 1, 1e-9), "D65", method="classical")  # grey -> 1.8e8 before
    with pytest.raises(UnstableRelight, match="luminance -1"):
        relight.relight(GREY, (-1, -1, -1), "D65")  # negated the image before


def test_a_near_zero_cone_response_is_refused():
    import colour

    ws = relight.working_space("lin_rec709")
    for transform, method in (("Bradford", "cat:bradford"), ("CAT16", "cat:cat16")):
        xyz = np.linalg.solve(colour.adaptation.CHROMATIC_ADAPTATION_TRANSFORMS[transform], [1.0, 1.0, 1e-9])
        light = tuple(ws.xyz_to_rgb @ (xyz / xyz[1]))
        with pytest.raises(UnstableRelight, match=method):
            plan_relight(light, "D65", method=method)  # a gain of 7e14-1e15 in silence before


def test_classical_refuses_a_map_with_a_dark_channel_and_auto_takes_bilinear():
    light = np.ones((2, 2, 3), np.float32)
    light[0, 0, 2] = 0.0
    with pytest.raises(UnstableRelight, match="1 of 4 pixels"):
        plan_relight(light, np.ones_like(light), method="classical", shape=(2, 2))
    p = plan_relight(light, np.ones_like(light), method="auto", shape=(2, 2))
    assert p.plan.description.startswith("auto chose bilinear")


@pytest.mark.parametrize(
    "control", [dict(blend=-1.0), dict(blend=2.0), dict(alpha=(-1, -1, -1)), dict(alpha=(2, 2, 2))]
)
def test_blend_and_alpha_outside_zero_one_are_refused(control):
    with pytest.raises(UsageError, match="within \\[0, 1\\]"):
        relight.relight(GREY, "D65", "A", **control)
    with pytest.raises(UsageError, match="within \\[0, 1\\]"):
        relight.request.RelightRequest("D65", "A", **control).checked()


def test_the_luminance_range_is_inclusive_and_says_what_it_found():
    plan_relight((1e-6, 1e-6, 1e-6), "D65")  # refused as "luminance 1e-06 needs from 1e-06" before
    text = refused("luminance 1e-07", (1e-7, 1e-7, 1e-7), "D65")
    assert "from 1e-06 to 1e+06" in text


def test_no_raw_linalg_error_reaches_a_user():
    from relight.colorimetry.illuminants import resolve
    from relight.engine import guarded_plan
    from relight.methods import Context, Method

    def broken(source, target, ctx):
        raise np.linalg.LinAlgError("Singular matrix")

    ws = relight.working_space("lin_rec709")
    with pytest.raises(UnstableRelight, match=r"broken cannot relight from 'A' to 'FL11'.*Singular"):
        guarded_plan(Method("broken", "RGB", "", broken), resolve("A", ws), resolve("FL11", ws), Context(ws))


def test_cat_learned_round_trip_is_off_as_documented():
    """docs/methods.md: D65 -> A -> D65 keeps a grey, its matrix off the identity by 0.013; 3200 K ->
    10000 K -> 3200 K by 0.12 (T T⁺ is a projection, not the identity)."""
    for (a, b), expected in ((("D65", "A"), 0.013), (("3200K", "10000K"), 0.12)):
        m = plan_relight(b, a, method="cat:learned").matrix @ plan_relight(a, b, method="cat:learned").matrix
        assert abs(np.abs(m - np.eye(3)).max() - expected) < 0.1 * expected
    m = plan_relight("A", "D65", method="cat:bradford").matrix @ plan_relight("D65", "A", method="cat:bradford").matrix
    np.testing.assert_allclose(m, np.eye(3), atol=1e-12)


def test_the_shipped_locus_is_colour_sciences():
    cmfs = "CIE 1931 2 Degree Standard Observer"
    np.testing.assert_allclose(guard._locus(cmfs), guard.computed_locus(cmfs), atol=1e-8)


def test_a_light_check_of_rgb_lights_imports_no_colour_science():
    import subprocess
    import sys

    code = (
        "import sys\nfrom relight.colorimetry import guard\nfrom relight.colorimetry.spaces import working_space\n"
        "ws = working_space('lin_rec709')\nfrom relight.colorimetry.illuminants import resolve\n"
        "print(guard.check_light(resolve((0.2, -0.05, 0.1), ws), ws, 'CIE 1931 2 Degree Standard Observer', 'from'))\n"
        "print('colour' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert "outside the spectral locus" in out.stdout and out.stdout.strip().endswith("False")


# --- the command line: its messages, and the API's outcome --------------------------------------------


@pytest.fixture(scope="module")
def exr(tmp_path_factory):
    oiio = pytest.importorskip("OpenImageIO")
    path = tmp_path_factory.mktemp("guard") / "grey.exr"
    buf = oiio.ImageBuf(oiio.ImageSpec(4, 4, 3, "float"))
    oiio.ImageBufAlgo.fill(buf, [0.18, 0.18, 0.18])
    assert buf.write(str(path))
    return path


def run_cli(capsys, *argv) -> tuple[int, str]:
    from relight.cli import main

    try:
        rc = main(list(argv))
    except SystemExit as exc:  # argparse's own errors
        rc = exc.code
    return rc, capsys.readouterr().err


def test_an_attached_negative_value_is_what_the_error_asks_for(capsys, exr, tmp_path):
    rc, err = run_cli(capsys, "apply", str(exr), "-o", str(tmp_path / "o.exr"), "--from", "-1,-1,-1", "--to", "D65")
    assert rc == 2 and "write --from=-1,-1,-1" in err


def test_a_non_finite_triple_is_said_to_be_one(capsys, exr, tmp_path):
    rc, err = run_cli(capsys, "apply", str(exr), "-o", str(tmp_path / "o.exr"), "--from", "inf,1,1", "--to", "D65")
    assert rc == 2 and "not finite" in err and "FL11" not in err


#: (from, to, space, method): one case per failure class, in forms every front accepts.
CASES = [
    ("0.2,-0.05,0.1", "D65", "lin_rec709", "cat:cat16"),  # out of the locus: refused
    ("0.2,-0.05,0.1", "D65", "lin_rec709", "bilinear"),  # out of the locus: warned
    ("0,0,1", "D65", "lin_rec709", "cat:cat02"),  # a saturated primary: warned (gain)
    ("1000K", "D65", "lin_p3d65", "classical"),  # a CCT classical cannot divide by: refused
    ("LPS", "D65", "lin_rec709", "spectral-fit"),  # narrow band: regularised, warned, bounded
    ("LPS", "D65", "lin_rec709", "spectral:mallett2019"),  # narrow band: refused
    ("1,1,1e-9", "D65", "lin_rec709", "classical"),  # a near-zero channel: refused
    ("1e-7,1e-7,1e-7", "D65", "lin_rec709", "bilinear"),  # luminance out of range: refused
    ("LPS", "LPS", "ACES2065-1", "spectral-fit:rootpoly"),  # a light to itself: the identity
    ("D65", "A", "lin_rec709", "auto"),  # ordinary: planned, no warning
]


def api_outcome(source, target, space, method) -> tuple[str, tuple[str, ...]]:
    """("refused", (message,)) or ("planned", warnings) through the API."""
    try:
        return "planned", plan_relight(source, target, space=space, method=method).plan.warnings
    except ValueError as exc:  # UsageError, and the engine's own one-line ValueErrors (a method needs SPDs)
        return "refused", (str(exc),)


@pytest.mark.parametrize("case", CASES, ids=[f"{c[3]}:{c[0]}" for c in CASES])
def test_the_command_line_gives_the_apis_outcome(case, capsys, exr, tmp_path):
    source, target, space, method = case
    kind, texts = api_outcome(*case)
    out = tmp_path / "o.exr"
    rc, err = run_cli(
        capsys, "apply", str(exr), "-o", str(out), f"--from={source}", "--to", target, "--space", space,
        "--method", method, "--input-space", space,
    )  # fmt: skip
    if kind == "refused":
        assert rc == 2 and err.strip() == f"relight: error: {texts[0]}" and not out.exists()
    else:
        assert rc == 0, err
        assert [line for line in err.splitlines() if "warning" in line] == [f"relight: warning: {t}" for t in texts]


def test_every_text_case_of_the_study_has_the_apis_outcome_on_the_command_line(capsys, exr, tmp_path):
    from relight.bench.hard_lights import text_cases

    cases = text_cases()
    assert len(cases) > 100
    for source, target, space, method in cases:
        kind, texts = api_outcome(source, target, space, method)
        out = tmp_path / "o.exr"
        argv = ["apply", str(exr), "-o", str(out), "--overwrite", f"--from={source}", "--to", target]
        rc, err = run_cli(capsys, *argv, "--space", space, "--method", method, "--input-space", space)
        case = (source, method)
        if kind == "refused":
            assert rc == 2 and err.strip() == f"relight: error: {texts[0]}", case
        else:
            assert rc == 0, (case, err)
            assert [x for x in err.splitlines() if "warning" in x] == [f"relight: warning: {t}" for t in texts], case


def test_the_ocio_export_refuses_what_the_api_refuses(capsys, tmp_path):
    """It wrote a CLF with entries down to -7720 for this CAT16 relight before."""
    kind, texts = api_outcome("0.2,-0.05,0.1", "D65", "lin_rec709", "cat:cat16")
    rc, err = run_cli(
        capsys,
        "ocio",
        "export",
        "--from=0.2,-0.05,0.1",
        "--to",
        "D65",
        "--method",
        "cat:cat16",
        "-o",
        str(tmp_path / "x"),
    )
    assert kind == "refused" and rc == 2 and err.strip() == f"relight: error: {texts[0]}"
    assert not (tmp_path / "x").exists() or not any((tmp_path / "x").iterdir())


def test_no_training_pair_is_regularised():
    """The fits' condition limits are past every training pair's (the protocol's lights): regularisation
    touches only lights the accuracy study never fits on (narrow-band, 1 nm lasers)."""
    from relight.methods import rootpoly, spectral
    from relight.methods.training import measured_reflectances, training_lights

    cmfs = "CIE 1931 2 Degree Standard Observer"
    refl, lights = measured_reflectances(cmfs), training_lights(cmfs)
    names = list(lights)
    rng = np.random.default_rng(22)
    for space in ("lin_rec709", "ACES2065-1"):
        ws = relight.working_space(space)
        colours = {
            n: spectral.colours_under(np.vstack([np.ones(refl.shape[1]), refl]), lights[n][1], ws, cmfs) for n in names
        }
        pairs = [tuple(rng.choice(len(names), 2, replace=False)) for _ in range(40)] + [
            (names.index("Planckian 1500K"), names.index("A"))
        ]
        fit, poly = [], []
        for a, b in pairs:
            cs, ct = colours[names[a]], colours[names[b]]
            spectral.fit_matrix(cs[1:], ct[1:], cs[0], ct[0], report=fit)
            jac = rootpoly.de94_jacobians(ct[1:], ct[0], ws)
            rootpoly.fit_weighted(rootpoly.terms(cs[1:]), ct[1:], jac, rootpoly.terms(cs[0]), ct[0], report=poly)
        assert max(fit) < guard.FIT_CONDITION_LIMIT / 10 and max(poly) < guard.ROOTPOLY_CONDITION_LIMIT / 5, (
            max(fit),
            max(poly),
        )
    lps = spectral.colours_under(
        refl, spectral.light_on_grid(relight.engine.plan_relight("LPS", "LPS").source, cmfs), ws, cmfs
    )
    assert guard.regularised_normal(lps.T @ lps)[1] > guard.FIT_CONDITION_LIMIT  # and LPS is past it
