"""The direct-lighting renderer on llvmpipe: images, GPU vs CPU operators, the exact geometry term, spaces."""

import subprocess
import sys

import numpy as np
import pytest

import relight
from relight.scenes.radiosity.formfactors import point_to_emitter
from relight.scenes.render import context, direct, scene, sheet, spectra
from relight.scenes.render import representations as reps

SIZE = (64, 64)
MODELS = ("classical", "bilinear", "samples:4", "basis:4", "full")


def models_for(sc, light, K, space="lin_rec709", specs=MODELS):
    sp = reps.scene_spectra(sc, light, space)
    fit = reps.paths(sp, 1)
    return sp, {s: reps.build(s, sp, K=K, fit=fit) for s in specs}


@pytest.fixture(scope="module")
def K():
    return relight.coefficients("lin_rec709")


@pytest.fixture(scope="module", params=["white", "cyan"])
def frames(request, K):
    sc = scene.cornell()
    sp, models = models_for(sc, request.param, K)
    return direct.render(sc, models, size=SIZE, light_samples=2) | {"models": models, "spectra": sp}


def test_egl_context_exists():
    # No skip: without EGL the renderer cannot work, and CI must say so.
    assert context.context().version_code >= 330
    assert context.renderer_name()


def test_images_are_produced_and_finite(frames):
    for m in MODELS:
        rgb = frames[m]["rgb"]
        assert rgb.shape == (*SIZE[::-1], 3)
        assert np.isfinite(rgb).all()
        assert direct.lit(frames[m]).mean() > 0.5  # the box fills the view
        assert (rgb[direct.lit(frames[m])].sum(axis=-1) > 0).mean() > 0.9


def test_shadows_are_cast(frames):
    f = frames["classical"]
    floor = f["surface"] == scene.cornell().surfaces.index("floor")
    assert ((f["g"] == 0) & floor).any() and (f["g"][floor] > 0).any()


@pytest.mark.parametrize("method", ["classical", "bilinear"])
def test_gpu_reflection_matches_relight_multiply(frames, K, method):
    f, (rho_rgb, light_rgb, _) = frames[method], frames["models"][method].rgb_inputs
    m = direct.lit(f)
    rho = rho_rgb[f["material"][m]]
    light = f["g"][m, None] * light_rgb * scene.LIGHT_RADIANCE["cornell"]
    coeffs = K if method == "bilinear" else relight.coefficients("classical")
    expected = relight.multiply(rho, light, coeffs)
    np.testing.assert_allclose(f["rgb"][m], expected, rtol=2e-4, atol=1e-6 * np.abs(expected).max())


@pytest.mark.parametrize("spec", ["samples:4", "basis:4", "full"])
def test_gpu_linear_models_match_numpy(frames, spec):
    """The fragment program's G (R_m e) @ W, against the same product in numpy."""
    f, rep = frames[spec], frames["models"][spec]
    m = direct.lit(f)
    colour = np.einsum("mij,j->mi", rep.reflect, rep.emit) @ rep.to_rgb * scene.LIGHT_RADIANCE["cornell"]
    expected = f["g"][m, None] * colour[f["material"][m]]
    np.testing.assert_allclose(f["rgb"][m], expected, rtol=1e-4, atol=1e-6 * np.abs(expected).max())


def test_spectral_reference_matches_numpy(frames):
    """An independent colorimetric computation with colour-science's own sRGB matrix and CMF table."""
    import colour

    f, sp = frames["full"], frames["spectra"]
    wl = np.arange(400, 701, 4)
    cmfs = colour.MSDS_CMFS["CIE 1931 2 Degree Standard Observer"].copy().align(colour.SpectralShape(400, 700, 4))
    d65 = colour.SDS_ILLUMINANTS["D65"].copy().align(colour.SpectralShape(400, 700, 4)).values
    to_rgb = colour.RGB_COLOURSPACES["sRGB"].matrix_XYZ_to_RGB
    light = spectra.light_spd(sp.light_name)
    radiance = scene.LIGHT_RADIANCE["cornell"]
    white = to_rgb @ (cmfs.values.T @ d65)
    rng = np.random.default_rng(5)
    ys, xs = np.nonzero(direct.lit(f))
    pick = rng.choice(len(ys), 20, replace=False)
    for y, x in zip(ys[pick], xs[pick], strict=True):
        rho = spectra.reflectance(sp.materials[f["material"][y, x]])
        assert rho.shape == wl.shape
        expected = f["g"][y, x] * radiance * (to_rgb @ (cmfs.values.T @ (rho * light))) / white
        np.testing.assert_allclose(f["rgb"][y, x], expected, rtol=2e-3, atol=1e-5)


def pixel_points(sc, frame, quad, size):
    """World points of the pixels that show ``quad`` (camera rays through pixel centres meet its plane)."""
    w, h = size
    inv = np.linalg.inv(direct.camera_matrix(sc, w / h))
    rows, cols = np.nonzero(frame["surface"] == sc.surfaces.index(quad.surface))
    ndc = np.stack([(cols + 0.5) / w * 2 - 1, 1 - (rows + 0.5) / h * 2], axis=1)
    ends = [np.c_[ndc, np.full(len(ndc), z), np.ones(len(ndc))] @ inv.T for z in (-1.0, 1.0)]
    a, b = (e[:, :3] / e[:, 3:] for e in ends)
    t = ((quad.corners[0] - a) @ quad.normal) / ((b - a) @ quad.normal)
    x = a + t[:, None] * (b - a)
    p0, p1, _, p3 = quad.corners
    uv = np.linalg.lstsq(np.stack([p1 - p0, p3 - p0], axis=1), (x - p0).T, rcond=None)[0].T
    inside = ((uv > 0.02) & (uv < 0.98)).all(axis=1)  # off the edges, and not another face of the block
    return rows[inside], cols[inside], x[inside]


def test_geometry_term_is_exact_where_the_plane_cuts_the_light(K):
    """The tall block's front face: its plane cuts the luminaire, so half the light is behind it. G must be
    the exact form factor to the part in front (shadow rays start off the surface, the integrand does not)."""
    sc = scene.cornell()
    light = next(q for q in sc.quads if q.emission > 0)
    front = next(q for q in sc.quads if q.surface == "tall block" and q.normal[2] < -0.9)
    assert 0 < len(light.corners) and {np.sign((c - front.corners[0]) @ front.normal) for c in light.corners} == {-1, 1}
    size = (96, 96)
    _, models = models_for(sc, "white", K, specs=("classical",))
    f = direct.render(sc, models, size=size, light_samples=4)["classical"]
    rows, cols, x = pixel_points(sc, f, front, size)
    high = x[:, 1] > 200  # above the short block: nothing occludes the light there
    exact = np.array([point_to_emitter(p, front.normal, light.corners, light.normal) for p in x[high]])
    assert high.sum() > 50 and exact.min() > 0
    np.testing.assert_allclose(f["g"][rows[high], cols[high]], exact, rtol=1e-3)


def test_white_light_all_methods_agree(K):
    """Coherence (eq. 9): under the white, bilinear = classical = the spectral colour of each material."""
    sc = scene.cornell()
    _, models = models_for(sc, "white", K, specs=("classical", "bilinear", "full"))
    out = direct.render(sc, models, size=SIZE, light_samples=1)
    m = direct.lit(out["full"])
    _, stats = sheet.compare({k: v["rgb"] for k, v in out.items()}, "full", m, spectra.colorimetry())
    assert stats["classical"]["max"] < 0.01 and stats["bilinear"]["max"] < 0.01


def test_cyan_light_red_wall_keeps_more_red_with_bilinear(K):
    sc = scene.cornell()
    _, models = models_for(sc, "cyan", K, specs=("classical", "bilinear", "full"))
    out = direct.render(sc, models, size=SIZE, light_samples=1)
    wall = (out["full"]["surface"] == sc.surfaces.index("red wall")) & direct.lit(out["full"])
    r = {k: out[k]["rgb"][wall, 0].mean() for k in models}
    # share of the spectral reference's red that each RGB method keeps
    assert r["bilinear"] / r["full"] > r["classical"] / r["full"]


@pytest.mark.parametrize("light", ["white", "cyan"])
def test_scenes_agree_across_working_spaces(light):
    """Inputs, coefficients and the ΔE00 conversion all follow the space: the spectral reference rendered in
    ACEScg is the lin_rec709 one once converted, and each RGB method's error is measured the same way."""
    sc = scene.cornell()
    out, cms = {}, {}
    for space in ("lin_rec709", "ACEScg"):
        K = relight.coefficients(space)
        sp, models = models_for(sc, light, K, space, specs=("classical", "full"))
        out[space], cms[space] = direct.render(sc, models, size=SIZE, light_samples=1), sp.cm
        rho_rgb = models["classical"].rgb_inputs[0]
        np.testing.assert_allclose(rho_rgb, sp.cm.rgb(sp.reflectance * spectra.light_spd("white")))
    ref709, refaces = out["lin_rec709"]["full"]["rgb"], out["ACEScg"]["full"]["rgb"]
    m = direct.lit(out["lin_rec709"]["full"])
    converted = cms["ACEScg"].to_space(refaces[m], cms["lin_rec709"])
    np.testing.assert_allclose(converted, ref709[m], rtol=2e-4, atol=1e-6)
    assert not np.allclose(refaces[m], ref709[m], rtol=1e-2)  # the spaces do differ
    # the RGB method differs between spaces (it is a product in the space's primaries), but moderately
    de = {s: cms[s].delta_e00(out[s]["classical"]["rgb"][m], out[s]["full"]["rgb"][m], 1.0) for s in out}
    assert abs(de["ACEScg"].mean() - de["lin_rec709"].mean()) < 1.0 + 0.5 * de["lin_rec709"].mean()


def test_render_command_writes_exr_and_sheet(tmp_path):
    import OpenImageIO as oiio

    from relight.cli import build_parser

    out, png = tmp_path / "c.exr", tmp_path / "c.png"
    args = build_parser().parse_args(
        ["render", "cornell", "--light", "cyan", "-o", str(out), "--sheet", str(png), "--width", "48", "--height", "32"]
    )
    assert args.run(args) == 0
    img = oiio.ImageBuf(str(out))
    assert (img.spec().width, img.spec().height, img.spec().nchannels) == (48, 32, 3)
    assert np.isfinite(img.get_pixels(oiio.FLOAT)).all()
    assert oiio.ImageBuf(str(png)).spec().width == 5 * 48 + 4 * 4
    assert not list(tmp_path.glob("*.partial*"))


def test_render_adaptive_says_what_it_chose(tmp_path, capsys):
    from relight.cli import build_parser

    out = tmp_path / "a.exr"
    argv = ["render", "cornell", "--light", "cornell", "--method", "adaptive", "-v", "-q", "-o", str(out)]
    args = build_parser().parse_args([*argv, "--width", "32", "--height", "32", "--space", "ACEScg"])
    assert args.run(args) == 0
    captured = capsys.readouterr()
    assert "spectral model: " in captured.err and "estimated max dE00" in captured.err
    assert "measured against the full solution" in captured.err and "ms for the full model" in captured.err
    line = next(s for s in captured.out.splitlines() if s.strip().startswith("adaptive ("))
    assert float(line.split("max")[1]) <= 1.0
    assert "per surface" in captured.out and "red wall" in captured.out
    assert out.exists()


def test_render_command_rejects_bad_input(tmp_path):
    from relight.cli import build_parser
    from relight.errors import UsageError

    for argv in (
        ["render", "-o", str(tmp_path / "x.png")],
        ["render", "-o", str(tmp_path / "no" / "x.exr")],
        ["render", "-o", str(tmp_path / "x.exr"), "--bands", "0", "--width", "8"],
        ["render", "-o", str(tmp_path / "x.exr"), "--method", "adaptive", "--tolerance", "-1"],
        ["render", "-o", str(tmp_path / "x.exr"), "--light-samples", "0", "--width", "8"],
    ):
        args = build_parser().parse_args(argv)
        with pytest.raises(UsageError):
            args.run(args)
    assert not list(tmp_path.iterdir())


def test_render_is_a_plain_function_refusing_bad_input_before_it_renders(tmp_path):
    from relight.errors import OutputExists, UnknownName, UsageError
    from relight.scenes import figures as render

    (tmp_path / "x.exr").write_bytes(b"keep")
    with pytest.raises(OutputExists):
        render.render(tmp_path / "x.exr", width=8, height=8)
    with pytest.raises(UnknownName):
        render.render(tmp_path / "y.exr", space="lin_nowhere", width=8, height=8)
    with pytest.raises(UsageError, match="light must be one of"):
        render.radiosity(tmp_path / "y.exr", light="purple")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.exr"]


def test_commands_module_imports_nothing_heavy():
    code = "import sys, relight.scenes.render, relight.cli.scenes, relight.scenes.radiosity; "
    code += "print(' '.join(m for m in ('moderngl', 'colour', 'OpenImageIO', 'matplotlib') if m in sys.modules))"
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert res.stdout.strip() == ""
