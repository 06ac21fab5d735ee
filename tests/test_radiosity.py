"""Radiosity: form factors (analytic vs hemicube), the stopping rule, the energy balance of what was shot,
transfers against the spectral solution, working spaces."""

import numpy as np
import pytest

import relight
from relight.scenes.radiosity import formfactors, geometry, hemicube, solve, study, subdivision
from relight.scenes.render import representations as reps
from relight.scenes.render import scene

#: Energy balance tolerance: light lost by the discretised form factors, as a share of the emitted power.
ENERGY_TOL = 0.015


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


def test_point_to_emitter_is_exact_where_the_receiver_plane_cuts_the_emitter():
    """Against brute-force integration of cosθ cosθ' / (π r²) over a fine grid of the emitter."""
    down = np.array([[0.5, -0.5, 1], [-0.5, -0.5, 1], [-0.5, 0.5, 1], [0.5, 0.5, 1]])  # a square facing -z
    n_e, x = np.array([0, 0, -1.0]), np.zeros(3)
    t = (np.arange(400) + 0.5) / 400 - 0.5
    grid = np.stack(np.meshgrid(t, t), axis=-1).reshape(-1, 2)
    pts = np.c_[grid, np.ones(len(grid))]
    for n in (np.array([0, 0, 1.0]), np.array([1.0, 0, 0.5]) / np.sqrt(1.25), np.array([1.0, 0.3, 0])):
        n = n / np.linalg.norm(n)
        d = pts - x
        r2 = (d**2).sum(axis=1)
        kernel = np.maximum(d @ n, 0) * np.maximum(-(d @ n_e), 0) / (np.pi * r2**2)
        brute = kernel.sum() / len(pts)
        assert formfactors.point_to_emitter(x, n, down, n_e) == pytest.approx(brute, rel=1e-4)
    assert formfactors.point_to_emitter(np.array([0, 0, 2.0]), np.array([0, 0, -1.0]), down, n_e) == 0  # behind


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


def shot_loss(setup, sol, weights):
    """Light lost by the form factors, counted shot by shot: what patch j shot, A_j (B_j - unshot_j), less
    what the others received of it, Σ_i A_i F_ij (B_j - unshot_j)."""
    shot = (sol.B - sol.unshot) @ weights
    received = setup.area @ setup.F  # Σ_i A_i F_ij
    return float(((setup.area - received) * shot).sum())


@pytest.mark.parametrize("name", ["cornell", "lounge"])
def test_energy_balance_counts_only_what_was_shot(name, cornell, lounge):
    s = {"cornell": cornell, "lounge": lounge}[name]
    full = reps.full(s.spectra)
    y = s.cm.xyz(full.to_rgb)[:, 1]
    for threshold in (s.threshold, 0.05):  # converged, and stopped early with 5 % of the light unshot
        E = s.emission[:, None] * full.emit
        sol = solve.progressive(s.F, E, s.operators(full), s.area, threshold)
        b = s.balance(full, sol)
        unshot = (np.abs(sol.unshot).sum(axis=1) * s.area).sum() / (np.abs(E).sum(axis=1) * s.area).sum()
        assert threshold / 10 < unshot <= threshold  # the stopping rule: all the unshot power
        assert b.lost == pytest.approx(shot_loss(s, sol, y), rel=1e-6, abs=1e-9 * b.emitted)
        assert b.error < ENERGY_TOL  # unshot light is not counted as delivered, early stop or not


def test_every_representation_conserves_energy_as_the_full_solve(cornell, rec709):
    full = reps.full(cornell.spectra)
    bound = cornell.balance(full, cornell.solve(full)[1]).error
    for spec in ("classical", "bilinear", "samples:4", "bands:13", "basis:4"):
        rep = cornell.representation(spec, rec709)
        _, sol = cornell.solve(rep)
        b = cornell.balance(rep, sol)
        assert b.error <= max(ENERGY_TOL, 1.25 * bound), spec
        assert b.lost == pytest.approx(shot_loss(cornell, sol, cornell.cm.xyz(rep.to_rgb)[:, 1]), rel=1e-6), spec
        assert b.absorbed > 0.9 * b.emitted and b.unshot < 10 * cornell.threshold * b.emitted, spec


def test_solver_stops_when_the_unshot_power_is_below_the_threshold(cornell):
    rep = reps.classical(cornell.spectra)
    _, sol = cornell.solve(rep)
    E = cornell.emission[:, None] * rep.emit
    emitted = (np.abs(E).sum(axis=1) * cornell.area).sum()
    assert (np.abs(sol.unshot).sum(axis=1) * cornell.area).sum() <= cornell.threshold * emitted
    assert sol.shots > len(cornell.area)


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
        B = lounge.solve(reps.bilinear(lounge.spectra, K))[0][mask]
        blue[name] = B[:, 2].sum() / B.sum()
    assert blue["blue"] > blue["iso"] + 0.01


def test_radiosity_spectral_reference_agrees_across_working_spaces(cornell):
    other = study.Setup("cornell", size=280.0, levels=0, resolution=64, space="ACEScg")
    here = study.Setup("cornell", size=280.0, levels=0, resolution=64)
    a, b = study.full_solution(here)[0], study.full_solution(other)[0]
    np.testing.assert_allclose(other.cm.to_space(b, here.cm), a, rtol=1e-9, atol=1e-12)
    assert other.cm.space == "ACEScg" and not np.allclose(a, b, rtol=1e-2)


def test_radiosity_command_honours_the_space(tmp_path):
    import OpenImageIO as oiio

    from relight.scenes.figures import radiosity

    images = {}
    for space in ("lin_rec709", "ACEScg"):
        out = tmp_path / f"{space}.exr"
        radiosity(out, scene="cornell", method="spectral", space=space, mesh=280.0, tol=1e9, width=24, height=24,
                  quiet=True)  # fmt: skip
        images[space] = oiio.ImageBuf(str(out)).get_pixels(oiio.FLOAT)
    from relight.scenes.render import spectra

    a, b = (spectra.colorimetry(s) for s in images)
    m = images["lin_rec709"].sum(axis=-1) > 0
    np.testing.assert_allclose(b.to_space(images["ACEScg"][m], a), images["lin_rec709"][m], rtol=1e-4, atol=1e-7)


def test_refinement_splits_only_where_direct_light_varies():
    s = scene.cornell()
    coarse, fine = geometry.mesh(s, 140.0), subdivision.refine(s, 140.0, tol=1.0, levels=1)
    assert len(coarse) < len(fine) < 4 * len(coarse)
    assert subdivision.refine(s, 140.0, tol=1e9, levels=1).area.size == len(coarse)


def test_radiosity_adaptive_says_what_it_chose_and_what_it_cost(tmp_path, capsys):
    from relight.cli import build_parser

    argv = ["radiosity", "cornell", "--light", "cornell", "--method", "adaptive", "--tolerance", "1", "-v", "-q"]
    args = build_parser().parse_args([*argv, "--mesh", "280", "--tol", "1e9", "--width", "24", "--height", "24",
                                      "-o", str(tmp_path / "r.exr")])  # fmt: skip
    assert args.run(args) == 0
    err = capsys.readouterr()
    assert "chosen for radiosity at tolerance 1 dE00" in err.err and "coarse mesh" in err.err
    assert "for the full model; memory" in err.err and "KiB of radiosity" in err.err
    line = next(s for s in err.out.splitlines() if s.strip().startswith("adaptive ("))
    assert float(line.split("max")[1]) <= 1.0
