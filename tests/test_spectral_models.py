"""The spectral representations and the chooser: exactness where a model must be exact, the chooser's pick
against the full 76-sample solution (measured, not assumed), and its two ends."""

import numpy as np
import pytest

from relight.scenes import chooser
from relight.scenes.radiosity import study
from relight.scenes.render import direct, scene
from relight.scenes.render import representations as reps

LIGHTS = [("cornell", "white"), ("cornell", "cyan"), ("cornell", "cornell"), ("lounge", "white")]


@pytest.fixture(scope="module")
def setups():
    return {key: study.Setup(key[0], light=key[1], levels=1, resolution=96) for key in LIGHTS}


def test_the_full_model_is_every_sample_and_k_samples_fit_k_spectra():
    sp = reps.scene_spectra(scene.cornell(), "cornell")
    fit, full = reps.paths(sp, 1), reps.full(sp)
    np.testing.assert_allclose(full.path_rgb(fit), sp.cm.rgb(fit.spectra), rtol=1e-12)
    np.testing.assert_allclose(full.to_rgb, sp.cm.sample_weights, rtol=1e-12)
    # as many point samples as the scene has direct spectra: their weights reproduce every one of them
    exact = reps.samples(sp, len(fit.spectra), fit)
    assert reps.errors(exact, fit).max() < 1e-6
    assert reps.errors(reps.samples(sp, 2, fit), fit).max() > 1.0


def test_linear_basis_reproduces_spectra_in_its_span_exactly():
    sp = reps.scene_spectra(scene.lounge(), "white")
    fit = reps.paths(sp, 2)
    rep = reps.basis(sp, 5, fit)
    phi, w = rep.extra["phi"], rep.extra["weight"]
    np.testing.assert_allclose(phi.T @ (w[:, None] * phi), np.eye(5), atol=1e-10)  # orthonormal in <.,.>_w
    rng = np.random.default_rng(7)
    s = phi @ rng.normal(size=(5, 20))  # spectra in the span: projection and colour are exact
    np.testing.assert_allclose(phi @ (phi.T @ (w[:, None] * s)), s, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose((phi.T @ (w[:, None] * s)).T @ rep.to_rgb, sp.cm.rgb(s.T), rtol=1e-9, atol=1e-12)
    # a basis spanning the light and every direct product carries direct lighting exactly
    direct_paths = reps.paths(sp, 1)
    exact = reps.basis(sp, len(direct_paths.spectra), direct_paths)
    np.testing.assert_allclose(exact.path_rgb(direct_paths), sp.cm.rgb(direct_paths.spectra), rtol=1e-8, atol=1e-12)
    assert reps.errors(exact, direct_paths).max() < 1e-6
    # and a spectrum out of the span is not reproduced (the test can fail)
    assert reps.errors(reps.basis(sp, 2, direct_paths), direct_paths).max() > 1.0


def test_representations_by_name(rec709):
    sp = reps.scene_spectra(scene.cornell(), "cyan")
    fit = reps.paths(sp, 2)
    for spec, k, diagonal in [("classical", 3, True), ("bilinear:0.5", 3, False), ("samples:4", 4, True),
                              ("bands:19", 19, True), ("basis:4", 4, False), ("full", 76, True)]:  # fmt: skip
        rep = reps.build(spec, sp, K=rec709, fit=fit)
        assert (rep.k, rep.diagonal, rep.cost) == (k, diagonal, reps.cost_of(spec))
    for bad in ("samples", "bands:0", "basis:x", "rgb", "samples:77"):
        with pytest.raises(ValueError):
            reps.build(bad, sp, K=rec709, fit=fit)


@pytest.mark.parametrize("key", LIGHTS, ids=lambda k: "-".join(k))
def test_radiosity_chooser_meets_its_tolerance_against_the_full_solution(setups, key, rec709):
    s = setups[key]
    ref, _ = study.full_solution(s)
    for tolerance in (1.0, 0.5):
        choice = chooser.choose_radiosity(s.scene, s.spectra, tolerance, rec709)
        measured = s.delta_e(s.solve(choice.rep)[0], ref).max()
        assert choice.estimate <= tolerance
        assert measured <= tolerance, (choice.rep.name, choice.estimate, measured)
        assert choice.rep.cost < 76  # never the full model at these tolerances: no more than the scene needs


@pytest.mark.parametrize("light", ["white", "cyan", "cornell"])
def test_direct_chooser_meets_its_tolerance_against_the_full_render(light, rec709):
    sc = scene.cornell()
    sp = reps.scene_spectra(sc, light)
    choice = chooser.choose_direct(sc, sp, 1.0, rec709)
    out = direct.render(sc, {"pick": choice.rep, "full": reps.full(sp)}, size=(48, 48), light_samples=1)
    m = direct.lit(out["full"])
    from relight.scenes.render import sheet

    _, stats = sheet.compare({k: v["rgb"] for k, v in out.items()}, "full", m, sp.cm)
    assert stats["pick"]["max"] <= 1.0, (choice.rep.name, choice.estimate, stats)


def test_tolerance_zero_picks_the_full_model_and_a_loose_one_rgb(setups, rec709):
    s = setups[("cornell", "cyan")]
    assert chooser.choose_radiosity(s.scene, s.spectra, 0.0, rec709).rep.name == reps.FULL
    assert chooser.choose_direct(s.scene, s.spectra, 0.0, rec709).rep.name == reps.FULL
    assert chooser.choose_radiosity(s.scene, s.spectra, 100.0, rec709).rep.family == "classical"
    assert chooser.choose_direct(s.scene, s.spectra, 100.0, rec709).rep.family == "classical"
    choice = chooser.choose_radiosity(s.scene, s.spectra, 1.0, rec709)
    assert [e.cost for e in choice.tried] == sorted(e.cost for e in choice.tried)
    assert "estimated max dE00" in choice.describe()[0]


# --- what the adaptive model costs: the chooser reuses the scene's own form factors and G-buffer ----------


def test_coarse_benches_aggregate_the_fine_form_factors(setups):
    """Each coarse cell's form factors are the area-weighted mean of its fine patches': what leaves a cell
    is what left its patches (row sums kept), and reciprocity A_I F_IJ = A_J F_JI holds as for the fine."""
    s = setups[("lounge", "white")]
    cells, F = chooser.aggregate(s.scene, 3.0, s.patches, s.F)
    assert 1 < len(cells) < len(s.patches) and F.shape == (len(cells), len(cells))
    fine_rows = s.F.sum(axis=1)
    assert F.sum(axis=1).min() >= fine_rows.min() - 1e-12 and F.sum(axis=1).max() <= fine_rows.max() + 1e-12
    # the area of every fine patch went to one cell
    assert np.isclose(cells.area.sum(), s.patches.area.sum(), rtol=0.05)
    af, ac = s.patches.area[:, None] * s.F, cells.area[:, None] * F
    assert np.abs(ac - ac.T).max() <= 1.5 * np.abs(af - af.T).sum() + 1e-9  # no worse than the fine asymmetry
    with pytest.raises(ValueError):
        chooser.aggregate(scene.cornell(), 3.0, s.patches, s.F)  # another scene's patches


@pytest.mark.parametrize("key", LIGHTS, ids=lambda k: "-".join(k))
def test_the_chooser_on_the_scenes_own_form_factors_meets_its_tolerance(setups, key, rec709):
    s = setups[key]
    ref, _ = study.full_solution(s)
    choice = chooser.choose_radiosity(s.scene, s.spectra, 1.0, rec709, fine=(s.patches, s.F))
    measured = s.delta_e(s.solve(choice.rep)[0], ref).max()
    assert choice.estimate <= 1.0 and measured <= 1.0, (choice.rep.name, choice.estimate, measured)
    assert choice.rep.cost < 76


@pytest.mark.parametrize("light", ["white", "cornell"])
def test_a_model_composed_from_a_g_buffer_is_the_model_rendered(light, rec709):
    sc = scene.cornell()
    sp = reps.scene_spectra(sc, light)
    r = direct.DirectRenderer(sc, (48, 48), light_samples=1)
    gbuffer = r.render(reps.classical(sp))
    for rep in (reps.full(sp), reps.bilinear(sp, rec709), reps.samples(sp, 5, reps.paths(sp, 1))):
        drawn = r.render(rep)["rgb"]
        composed = direct.compose(gbuffer, rep, r.light_quad.emission)
        np.testing.assert_allclose(composed, drawn, rtol=1e-5, atol=1e-5 * float(drawn.max()))
