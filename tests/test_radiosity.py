"""Radiosity: form factors (analytic vs hemicube), energy balance, transfers against the spectral solution."""

import numpy as np
import pytest

import relight
from relight.radiosity import formfactors, geometry, hemicube, solve, study, subdivision
from relight.render import scene

#: Energy balance tolerance: light lost by the discretised form factors, as a share of the emitted power.
ENERGY_TOL = 0.03


@pytest.fixture(scope="module")
def cornell():
    return study.Setup("cornell", size=140.0, tol=1.0, levels=1, resolution=96)


@pytest.fixture(scope="module")
def lounge():
    return study.Setup("lounge", size=1.0, tol=1.0, levels=1, resolution=96)


def test_point_to_polygon_known_value():
    # a unit square at height 1 with a corner above the point: F = (1/2π)·2·atan(1/√2)/√2 = 0.13853
    square = np.array([[0, 0, 1], [0, 1, 1], [1, 1, 1], [1, 0, 1]], float)
    f = formfactors.point_to_polygon(np.zeros((1, 3)), np.array([[0.0, 0, 1]]), square[None])
    assert f[0, 0] == pytest.approx(np.arctan(1 / np.sqrt(2)) / (np.pi * np.sqrt(2)), rel=1e-9)


def test_hemicube_rows_sum_to_one_in_a_closed_box(cornell):
    rows = cornell.F.sum(axis=1)
    seen = rows > 0.5  # floor patches under the blocks see nothing
    assert np.median(np.abs(rows[seen] - 1)) < 0.01
    assert (~seen).sum() < 0.05 * len(rows)


def test_the_two_form_factor_methods_agree():
    patches = geometry.mesh(scene.cornell(), 140.0)
    Fa, Fh = formfactors.analytic(patches, k=2), hemicube.hemicube(patches, 96)
    seen = Fh.sum(axis=1) > 0.5
    rel = np.abs(Fa - Fh)[seen].sum(axis=1) / Fh[seen].sum(axis=1)
    assert np.median(rel) < 0.12  # per-row L1 difference; the worst rows are next to the blocks' edges
    # and the solutions they give agree
    rho = np.full((len(patches), 1), 0.7)
    E = patches.emission[:, None]
    Ba, Bh = (solve.progressive(F, E, solve.operators(rho, "classical"), patches.area).B for F in (Fa, Fh))
    a = patches.area * (patches.emission == 0)
    assert abs((a * Ba[:, 0]).sum() / (a * Bh[:, 0]).sum() - 1) < 0.05


@pytest.mark.parametrize("name", ["cornell", "lounge"])
def test_energy_is_conserved(name, cornell, lounge):
    s = {"cornell": cornell, "lounge": lounge}[name]
    _, sol = s.spectral(76)
    assert solve.energy_balance(s.F, sol, s.emission[:, None] * s.spd, s.rho_spectral, s.area) < ENERGY_TOL
    _, sol = s.rgb("classical")
    assert solve.energy_balance(s.F, sol, s.E_rgb, s.rho_rgb, s.area) < ENERGY_TOL


def test_solver_stops_at_the_threshold(cornell):
    _, sol = cornell.rgb("classical")
    emitted = (np.abs(cornell.E_rgb).sum(axis=1) * cornell.area).sum()
    assert (np.abs(sol.unshot).sum(axis=1) * cornell.area).max() <= cornell.threshold * emitted
    assert sol.shots > len(cornell.area) // 4


def test_bilinear_operator_is_relight_multiply(rec709):
    rng = np.random.default_rng(3)
    rho, light = rng.random((10, 3)), rng.random((10, 3))
    R = solve.operators(rho, "bilinear", rec709)
    np.testing.assert_allclose(np.einsum("pcd,pd->pc", R, light), relight.multiply(rho, light, rec709), rtol=1e-12)


def test_transfer_to_blue_makes_the_lounge_bluer(lounge, rec709):
    """Fig. 6: alpha = (0, 0, 1) sends the transferable energy to blue."""
    mask = lounge.mask
    blue = {}
    for name, K in (("iso", rec709), ("blue", rec709.with_transfer((0, 0, 1)))):
        B = lounge.rgb("bilinear", K)[0][mask]
        blue[name] = B[:, 2].sum() / B.sum()
    assert blue["blue"] > blue["iso"] + 0.01


def test_band_count_meets_its_bound(cornell):
    fine = cornell.spectral(76)[0]
    n, errors = study.choose_bands(cornell, bound=1.0, fine=fine)
    assert errors[n] <= 1.0
    assert all(e > 1.0 for m, e in errors.items() if m < n)


def test_refinement_splits_only_where_direct_light_varies():
    s = scene.cornell()
    coarse, fine = geometry.mesh(s, 140.0), subdivision.refine(s, 140.0, tol=1.0, levels=1)
    assert len(coarse) < len(fine) < 4 * len(coarse)
    assert subdivision.refine(s, 140.0, tol=1e9, levels=1).area.size == len(coarse)
