"""spectral-fit:rootpoly: root-polynomial terms, the weighted white-preserving fit, exposure invariance, the
compiled kernel, and its path through the engine, the file pipeline and the OCIO export (per pixel)."""

import numpy as np
import OpenImageIO as oiio
import pytest

import relight
from relight.colorimetry.illuminants import resolve
from relight.engine import plan_relight
from relight.methods import Context, rootpoly, spectral, training

CMFS = "CIE 1931 2 Degree Standard Observer"
METHOD = "spectral-fit:rootpoly"
SAMPLE = "ScanLines_Carrots.exr"  # ACES2065-1 chromaticities, RGBA half


@pytest.fixture(scope="module")
def ws():
    return relight.working_space("lin_rec709")


def test_terms_are_homogeneous_of_degree_one_for_any_sign(rng):
    c = rng.normal(size=(500, 3)) * 3
    for k in (1e-6, 0.5, 2.0, 1e6):
        np.testing.assert_allclose(rootpoly.terms(k * c), k * rootpoly.terms(c), rtol=1e-12)
    t = rootpoly.terms(np.array([[4.0, 9.0, -1.0]]))[0]
    np.testing.assert_allclose(t, [4, 9, -1, 6, -3, -2])  # √(rg), -√|gb|, -√|rb|


@pytest.mark.parametrize(("old", "new", "space"), [("D65", "HPS", "lin_rec709"), ("FL11", "3200K", "ACEScg")])
def test_white_is_preserved_and_exposure_scales_exactly(rng, old, new, space):
    ws = relight.working_space(space)
    s, t = resolve(old, ws), resolve(new, ws)
    pixels = (rng.random((64, 64, 3)) * 2 - 0.2).astype(np.float32)  # HDR values and a few negatives
    plan = plan_relight(old, new, space=space, method=METHOD)
    assert plan.matrix is None and plan.plan.per_pixel is not None  # per pixel, not one matrix
    np.testing.assert_allclose(plan.apply(s.rgb[None].copy())[0], t.rgb, rtol=1e-12)  # white -> new light
    once = plan.apply(pixels)
    for k in (2.0, 16.0, 1 / 64):
        # float32: equal to rounding of the largest terms (a small channel can come from a cancellation)
        np.testing.assert_allclose(plan.apply(pixels * np.float32(k)), once * np.float32(k), rtol=2e-6, atol=1e-6 * k)


def test_the_same_light_is_the_identity(rng):
    pixels = rng.random((100, 3))
    np.testing.assert_allclose(relight.relight(pixels, "FL2", "FL2", method=METHOD), pixels, atol=1e-12)


def test_fit_is_the_constrained_weighted_least_squares_minimum(ws, rng):
    """fit_weighted solves min Σ ||J (M x - y)||² s.t. M x_white = y_white: nudging M along the constraint
    only raises the objective, and the constraint holds."""
    refl = training.measured_reflectances(CMFS)
    s, t = resolve("A", ws), resolve("HPS", ws)
    c_s = spectral.colours_under(refl, spectral.light_on_grid(s, CMFS), ws, CMFS)
    c_t = spectral.colours_under(refl, spectral.light_on_grid(t, CMFS), ws, CMFS)
    x, jac = rootpoly.terms(c_s), rootpoly.de94_jacobians(c_t, t.rgb, ws)
    m = rootpoly.fit_weighted(x, c_t, jac, rootpoly.terms(s.rgb), t.rgb)
    np.testing.assert_allclose(m @ rootpoly.terms(s.rgb), t.rgb, atol=1e-12)

    def cost(m):
        return (np.einsum("kij,kj->ki", jac, x @ m.T - c_t) ** 2).sum()

    w = rootpoly.terms(s.rgb)
    for _ in range(5):
        d = rng.normal(size=(3, 6))
        d -= np.outer(d @ w, w) / (w @ w)  # keeps M w = t
        assert cost(m + 1e-4 * d) > cost(m)


def test_weighting_follows_cie94(ws):
    """The Jacobian's rows measure ΔL, ΔC/S_C, ΔH/S_H: checked against colour-science's ΔE94."""
    import colour

    c = np.array([[0.3, 0.2, 0.05], [0.05, 0.2, 0.4]])
    jac = rootpoly.de94_jacobians(c, np.ones(3), ws)
    step = np.array([[1e-6, -2e-6, 1.5e-6]] * 2)
    lab = spectral.lab(c, np.ones(3), ws)
    lab2 = spectral.lab(c + step, np.ones(3), ws)
    expected = colour.delta_E(lab, lab2, method="CIE 1994", textiles=False)
    np.testing.assert_allclose(np.linalg.norm(np.einsum("kij,kj->ki", jac, step), axis=1), expected, rtol=1e-3)


def test_compiled_kernel_equals_numpy_with_nan_kept_local(rng):
    ws = relight.working_space("ACEScg")
    s, t = resolve("LED-B3", ws), resolve("A", ws)
    pixels = (rng.random((5000, 3)) * 4 - 0.5).astype(np.float32)
    pixels[7, 2] = np.nan
    fast = rootpoly._rootpoly(s, t, Context(ws)).per_pixel(pixels)
    slow = rootpoly._rootpoly(s, t, Context(ws, options={"kernel": "numpy"})).per_pixel(pixels)
    assert fast.dtype == np.float32 and np.isnan(fast[7]).any()
    ok = np.ones(len(pixels), bool)
    ok[7] = False
    assert np.isfinite(fast[ok]).all()
    np.testing.assert_allclose(fast[ok], slow[ok], rtol=1e-5, atol=1e-5)


def test_beats_spectral_fit_on_held_out_reflectances(ws):
    """On evaluation reflectances (TCS, VS, PMC) and evaluation lights: lower mean ΔE00 than the 3x3 fit."""
    from relight.bench import accuracy, data

    refl = data.evaluation_reflectances()
    for old, new in (("HPS", "LED-B3"), ("FL3.8", "Mercury"), ("4-LED Yellow", "ID65")):
        s, t = resolve(old, ws), resolve(new, ws)
        c_s, c_t = data.truth(refl, s, ws), data.truth(refl, t, ws)
        errors = {m: accuracy.delta_e(relight.relight(c_s, old, new, method=m), c_t, t.rgb, ws).mean()
                  for m in ("spectral-fit", METHOD)}  # fmt: skip
        assert errors[METHOD] < errors["spectral-fit"], (old, new, errors)


def test_a_file_relights_per_pixel_and_the_ocio_export_refuses(tmp_path, rng):
    from pathlib import Path

    from relight.errors import NotExportable
    from relight.files.pipeline import Planner, relight_file
    from relight.files.task import Task
    from relight.ocio import build
    from relight.request import RelightRequest

    src = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "openexr-images" / SAMPLE
    request = RelightRequest("D65", "HPS", method=METHOD)
    recipe = relight_file(Task(0, str(src), str(tmp_path / "out.exr")), Planner(request))
    assert recipe.matrix is None and recipe.portable() is None  # a plan, not a matrix: workers plan it again
    before, after = (oiio.ImageBuf(str(p)) for p in (src, tmp_path / "out.exr"))
    a, b = before.get_pixels(oiio.FLOAT), after.get_pixels(oiio.FLOAT)
    np.testing.assert_array_equal(b[..., 3], a[..., 3])  # alpha untouched
    expected = plan_relight("D65", "HPS", method=METHOD, input_space="ACES2065-1").apply(a[..., :3])
    np.testing.assert_allclose(b[..., :3], expected, rtol=2e-3, atol=2e-3)  # half-float output
    with pytest.raises(NotExportable, match="works per pixel"):
        build([request])


def test_a_batch_in_worker_processes_equals_one_process(tmp_path):
    """The per-pixel plan is not sent to the workers as a matrix: each plans it, to the same pixels."""
    import subprocess
    import sys
    from pathlib import Path

    from relight.files.pipeline import Planner, relight_file
    from relight.files.task import Task
    from relight.request import RelightRequest

    images = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "openexr-images"
    inputs = [images / n for n in ("ScanLines_Carrots.exr", "Chromaticities_Rec709.exr")]
    args = ["apply", *map(str, inputs), "-o", f"{tmp_path}/jobs2/", "--from", "D65", "--to", "HPS", "--method", METHOD]
    res = subprocess.run(
        [sys.executable, "-m", "relight.cli", *args, "--jobs", "2", "-q"], capture_output=True, text=True
    )
    assert res.returncode == 0, res.stderr
    planner = Planner(RelightRequest("D65", "HPS", method=METHOD))
    for i, path in enumerate(inputs):
        relight_file(Task(i, str(path), str(tmp_path / path.name)), planner)
        here, there = (
            oiio.ImageBuf(str(p)).get_pixels(oiio.FLOAT) for p in (tmp_path / path.name, tmp_path / "jobs2" / path.name)
        )
        np.testing.assert_array_equal(here, there)
