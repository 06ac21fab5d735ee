"""chart-fit and chart-fit:rootpoly: the fit on the plate's chart, anchored against colour-science's
``matrix_colour_correction`` (Cheung 2004, Finlayson 2015); the request, the registry and the OCIO export."""

from __future__ import annotations

import itertools
import warnings

import numpy as np
import pytest

import relight
from relight.colorimetry.illuminants import resolve
from relight.errors import NotExportable, UsageError
from relight.methods import chart as cf
from relight.methods.chart import Chart, fit_chart, reference_colours, synthetic_chart
from relight.request import RelightRequest

colour = pytest.importorskip("colour")

CMFS = "CIE 1931 2 Degree Standard Observer"
REFERENCE = cf.DEFAULT_REFERENCE
#: Training lights only (the accuracy protocol): the pairs the anchor is checked on.
LIGHTS = ("A", "D65", "D50", "FL2", "FL7", "FL11")


@pytest.fixture(scope="module")
def ws():
    return relight.working_space("lin_rec709")


def _light(name, ws):
    return resolve(name, ws, cmfs=CMFS)


def _neutral_sum(values, used=None):
    rows = [i for i in cf.NEUTRAL if used is None or used[i]]
    return np.asarray(values)[rows].sum(0)


@pytest.mark.parametrize("model", ["3x3", "rootpoly"])
def test_the_neutral_row_lands_exactly_on_its_reference_at_the_plates_exposure(ws, model):
    old, new = _light("FL11", ws), _light("A", ws)
    measured = synthetic_chart(old, ws, CMFS, exposure=0.37, noise=0.01, seed=3)
    reference, _ = reference_colours(REFERENCE, new, ws, CMFS)
    fit = fit_chart(measured, reference, new.rgb, ws, model=model)
    relit_white = fit.apply(_neutral_sum(measured)[None])[0]
    np.testing.assert_allclose(relit_white, fit.exposure * _neutral_sum(reference), rtol=1e-9)
    # the exposure is the neutral row's luminance ratio: about the plate's 0.37
    assert fit.exposure == pytest.approx(0.37, rel=0.02)
    # the relit plate keeps its exposure: twice the plate, twice the relit pixels, the same matrix
    twice = fit_chart(2 * measured, reference, new.rgb, ws, model=model)
    np.testing.assert_allclose(twice.matrix, fit.matrix, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(twice.exposure, 2 * fit.exposure, rtol=1e-12)


@pytest.mark.parametrize("model", ["3x3", "rootpoly"])
def test_exact_on_noise_free_data_made_by_a_known_matrix(ws, model):
    """When the truth is a 3x3 (within both models), the fit recovers it: every patch exact."""
    new = _light("D50", ws)
    reference, _ = reference_colours(REFERENCE, new, ws, CMFS)
    truth = np.array([[0.92, 0.11, -0.03], [0.05, 0.97, -0.02], [0.01, -0.08, 1.07]])
    measured = 0.25 * reference @ np.linalg.inv(truth).T
    fit = fit_chart(measured, reference, new.rgb, ws, model=model)
    assert fit.max_de00 < 1e-4
    np.testing.assert_allclose(fit.apply(measured), fit.exposure * reference, rtol=1e-6, atol=1e-9)
    if model == "3x3":
        np.testing.assert_allclose(fit.matrix * 0.25 / fit.exposure, truth, rtol=1e-6, atol=1e-8)


def test_the_same_light_on_the_charts_own_reflectances_is_the_identity(ws):
    light = _light("FL11", ws)
    chart = Chart(synthetic_chart(light, ws, CMFS, surfaces=REFERENCE))
    plan = relight.plan_relight("FL11", "FL11", method="chart-fit", chart=chart)
    np.testing.assert_allclose(plan.matrix, np.eye(3), atol=1e-6)


@pytest.mark.parametrize("surfaces", [REFERENCE, "ColorChecker N Ohta"])
def test_no_worse_than_colour_sciences_fitted_3x3_on_the_plates_own_chart(ws, surfaces):
    """The anchor: on the chart it was fitted on, chart-fit's mean ΔE00 is at most colour-science's
    least-squares 3x3's (Cheung 2004) and chart-fit:rootpoly's at most its root-polynomial's (Finlayson
    2015, degree 2), over every ordered pair of training lights. Both of colour-science's fits are free;
    chart-fit keeps the neutral row exactly. On a chart whose surfaces are not its reference (a real one:
    ColorChecker N Ohta compared with BabelColor's average) that constraint costs a little on a few pairs,
    measured here so that the docs can state it."""
    gaps, gaps_rp = [], []
    for a, b in itertools.permutations(LIGHTS, 2):
        old, new = _light(a, ws), _light(b, ws)
        measured = synthetic_chart(old, ws, CMFS, surfaces=surfaces, exposure=0.3, noise=0.005, seed=7)
        reference, _ = reference_colours(REFERENCE, new, ws, CMFS)
        ours = fit_chart(measured, reference, new.rgb, ws)
        ours_rp = fit_chart(measured, reference, new.rgb, ws, model="rootpoly")
        ccm = colour.characterisation.matrix_colour_correction(measured, reference, method="Cheung 2004")
        theirs = cf.chart_de00(measured @ ccm.T, reference, new.rgb, ws).mean()
        ccm_rp = colour.characterisation.matrix_colour_correction(
            measured, reference, method="Finlayson 2015", degree=2
        )
        corrected = colour.characterisation.apply_matrix_colour_correction(
            measured, ccm_rp, method="Finlayson 2015", degree=2
        )
        theirs_rp = cf.chart_de00(corrected, reference, new.rgb, ws).mean()
        gaps.append(ours.mean_de00 - theirs)
        gaps_rp.append(ours_rp.mean_de00 - theirs_rp)
    gaps, gaps_rp = np.array(gaps), np.array(gaps_rp)
    if surfaces == REFERENCE:
        assert gaps.max() <= 1e-6 and gaps_rp.max() <= 1e-6
    else:
        assert gaps.mean() < 0 and gaps.max() < 0.1 and gaps_rp.mean() < 0


def test_rejected_patches_are_left_out_and_named(ws):
    old, new = _light("A", ws), _light("D65", ws)
    measured = synthetic_chart(old, ws, CMFS, exposure=0.5)
    full = fit_chart(measured, reference_colours(REFERENCE, new, ws, CMFS)[0], new.rgb, ws)
    measured[[2, 18]] = np.nan  # a clipped white and a noisy blue sky
    plan = relight.plan_relight(old.rgb, "D65", method="chart-fit", chart=Chart(measured))
    assert any("2 chart patches left out" in w and "3, 19" in w for w in plan.plan.warnings)
    assert "22 patches" in plan.plan.description
    assert np.isfinite(plan.matrix).all() and np.abs(plan.matrix - full.matrix).max() < 0.05


def test_what_it_cannot_fit_is_one_clear_line(ws):
    old, new = _light("A", ws), _light("D65", ws)
    reference, _ = reference_colours(REFERENCE, new, ws, CMFS)
    measured = synthetic_chart(old, ws, CMFS)
    no_neutral = measured.copy()
    no_neutral[list(cf.NEUTRAL)] = np.nan
    with pytest.raises(UsageError, match="no usable neutral patch"):
        fit_chart(no_neutral, reference, new.rgb, ws)
    few = np.full_like(measured, np.nan)
    few[[0, 1, 2, 3, 18, 19, 20]] = measured[[0, 1, 2, 3, 18, 19, 20]]
    fit_chart(few, reference, new.rgb, ws)  # seven patches: enough for the 3x3
    with pytest.raises(UsageError, match="7 usable patches; a rootpoly chart fit needs at least 12"):
        fit_chart(few, reference, new.rgb, ws, model="rootpoly")
    for bad in (np.ones((23, 3)), np.full((24, 3), np.inf), "white"):
        with pytest.raises(UsageError, match="chart"):
            Chart(bad)
    with pytest.raises(UsageError, match=r"unknown chart reference 'nowhere'.*ColorChecker N Ohta"):
        relight.plan_relight("A", "D65", method="chart-fit", chart=Chart(measured, "nowhere"))


@pytest.mark.parametrize("method", ["chart-fit", "chart-fit:rootpoly"])
def test_without_a_chart_it_refuses_and_says_how_to_give_one(method):
    pixels = np.full((2, 2, 3), 0.5, np.float32)
    with pytest.raises(UsageError, match=f"^{method} needs a chart: pass --from chart"):
        relight.relight(pixels, "A", "D65", method=method)
    with pytest.raises(UsageError, match=f"^{method} needs a chart: pass --from chart"):
        RelightRequest("A", "D65", method=method).checked()
    RelightRequest("A", "D65", method="bilinear", chart=np.ones((24, 3))).checked()  # ignored by the others


def test_the_reference_under_a_light_without_spd_is_adapted_and_says_so(ws):
    d65 = _light("D65", ws)
    spectral, how = reference_colours(REFERENCE, d65, ws, CMFS)
    assert "spectra under the new SPD" in how
    adapted, how = reference_colours(REFERENCE, resolve("1,1,1", ws), ws, CMFS)
    assert "adapted (CAT16)" in how and "no SPD" in how
    np.testing.assert_allclose(adapted, spectral, atol=1e-9)  # D65 to D65: nothing to adapt
    warm = resolve(",".join(map(str, _light("A", ws).rgb)), ws)  # A's RGB without its spectrum
    chroma, how = reference_colours("ColorChecker24 - After November 2014", warm, ws, CMFS)
    assert "chromaticities adapted" in how
    white = chroma[18] / chroma[18].sum()
    assert np.abs(white - warm.rgb / warm.rgb.sum()).max() < 0.01  # the white patch takes the new light's hue


@pytest.mark.parametrize("method", ["chart-fit", "chart-fit:rootpoly"])
def test_through_the_engine_the_chart_is_relit_onto_its_reference(ws, method):
    old = _light("FL2", ws)
    measured = synthetic_chart(old, ws, CMFS, surfaces=REFERENCE, exposure=0.8)
    reference, _ = reference_colours(REFERENCE, _light("A", ws), ws, CMFS)
    request = RelightRequest(",".join(f"{v:.6g}" for v in old.rgb), "A", method=method, chart=measured).checked()
    assert isinstance(request.chart, Chart) and hash(request) == hash(request)  # a request stays hashable
    out = relight.engine.plan_request(request).apply(measured.astype(np.float32)[None])[0]
    de = cf.chart_de00(out / 0.8, reference, _light("A", ws).rgb, ws)
    assert de.mean() < 1.5 and np.isfinite(de).all()


def test_listed_after_auto_with_what_they_need(capsys):
    listed = relight.list_methods()
    names = [m.name for m in listed]
    assert names[-3:] == ["auto", "chart-fit", "chart-fit:rootpoly"]
    assert {m.needs for m in listed if m.name.startswith("chart-fit")} == {"chart"}
    assert relight.get_method("Chart_Fit").name == "chart-fit"
    from relight.cli import main

    assert main(["methods"]) == 0
    lines = {line.split()[0]: line for line in capsys.readouterr().out.splitlines() if line.strip()}
    assert "needs chart" in lines["chart-fit"] and "ColorChecker" in lines["chart-fit:rootpoly"]


def test_chart_fit_exports_to_ocio_as_its_matrix_and_the_rootpoly_needs_a_bake(ws, tmp_path):
    pytest.importorskip("PyOpenColorIO")
    from relight import ocio as rocio

    old = _light("A", ws)
    chart = Chart(synthetic_chart(old, ws, CMFS, exposure=0.5, noise=0.005, seed=1))
    source = ",".join(f"{v:.6g}" for v in old.rgb)
    request = RelightRequest(source, "D65", method="chart-fit", chart=chart)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        export = rocio.build([rocio.Look(request, "plate_chart")])
    look = export.looks[0]
    planned = relight.engine.plan_request(request.checked())
    np.testing.assert_allclose(look.matrix, planned.matrix, rtol=1e-12)
    clf = rocio.write_clf(export, look.clf, tmp_path).read_text()
    assert clf.count("<Matrix") == 1 and "method chart-fit" in clf
    with pytest.raises(NotExportable, match="per pixel"):
        rocio.build([rocio.Look(RelightRequest(source, "D65", method="chart-fit:rootpoly", chart=chart), "rp")])
