"""The direct-lighting renderer on llvmpipe: images, GPU vs CPU operators, spectral vs numpy, fig. 4."""

import subprocess
import sys

import numpy as np
import pytest

import relight
from relight.render import context, direct, scene, sheet, spectra

SIZE = (64, 64)


@pytest.fixture(scope="module")
def K():
    return relight.coefficients("lin_rec709")


@pytest.fixture(scope="module", params=["white", "cyan"])
def frames(request, K):
    return direct.render(scene.cornell(), request.param, K=K, size=SIZE, light_samples=2)


def lit(frame):
    """Pixels of a surface that is not the light and receives some of it."""
    return (frame["material"] >= 0) & (frame["emission"] == 0) & (frame["g"] > 0)


def test_egl_context_exists():
    # No skip: without EGL the renderer cannot work, and CI must say so.
    assert context.context().version_code >= 330
    assert context.renderer_name()


def test_images_are_produced_and_finite(frames):
    for m in direct.METHODS:
        rgb = frames[m]["rgb"]
        assert rgb.shape == (*SIZE[::-1], 3)
        assert np.isfinite(rgb).all()
        assert lit(frames[m]).mean() > 0.5  # the box fills the view
        assert (rgb[lit(frames[m])].sum(axis=-1) > 0).mean() > 0.9


def test_shadows_are_cast(frames):
    f = frames["classical"]
    floor = f["material"] == frames["inputs"].materials.index("white")
    assert ((f["g"] == 0) & floor).any() and (f["g"][floor] > 0).any()


@pytest.mark.parametrize("method", ["classical", "bilinear"])
def test_gpu_reflection_matches_relight_multiply(frames, K, method):
    f, inp = frames[method], frames["inputs"]
    m = lit(f)
    rho = inp.rho_rgb[f["material"][m]]
    light = f["g"][m, None] * inp.light_rgb
    coeffs = K if method == "bilinear" else relight.coefficients("classical")
    expected = relight.multiply(rho, light, coeffs)
    np.testing.assert_allclose(f["rgb"][m], expected, rtol=2e-4, atol=1e-6 * np.abs(expected).max())


def test_spectral_reference_matches_numpy(frames):
    """An independent colorimetric computation with colour-science's own sRGB matrix and CMF table."""
    import colour

    f, inp = frames["spectral"], frames["inputs"]
    wl = np.arange(400, 701, 4)
    cmfs = colour.MSDS_CMFS["CIE 1931 2 Degree Standard Observer"].copy().align(colour.SpectralShape(400, 700, 4))
    d65 = colour.SDS_ILLUMINANTS["D65"].copy().align(colour.SpectralShape(400, 700, 4)).values
    to_rgb = colour.RGB_COLOURSPACES["sRGB"].matrix_XYZ_to_RGB
    light = spectra.light_spd(inp.light)
    radiance = next(q.emission for q in scene.cornell().quads if q.emission > 0)
    white = to_rgb @ (cmfs.values.T @ d65)
    rng = np.random.default_rng(5)
    ys, xs = np.nonzero(lit(f))
    pick = rng.choice(len(ys), 20, replace=False)
    for y, x in zip(ys[pick], xs[pick], strict=True):
        rho = spectra.reflectance(inp.materials[f["material"][y, x]])
        assert rho.shape == wl.shape
        expected = f["g"][y, x] * radiance * (to_rgb @ (cmfs.values.T @ (rho * light))) / white
        np.testing.assert_allclose(f["rgb"][y, x], expected, rtol=2e-3, atol=1e-5)


def test_white_light_all_methods_agree(K):
    """Coherence (eq. 9): under the white, bilinear = classical = the spectral colour of each material."""
    out = direct.render(scene.cornell(), "white", K=K, size=SIZE, light_samples=1)
    m = lit(out["spectral"])
    images = {k: out[k]["rgb"] for k in direct.METHODS}
    _, stats = sheet.compare(images, "spectral", m, spectra.colorimetry())
    assert stats["classical"]["max"] < 0.01 and stats["bilinear"]["max"] < 0.01


def test_cyan_light_red_wall_keeps_more_red_with_bilinear(K):
    out = direct.render(scene.cornell(), "cyan", K=K, size=SIZE, light_samples=1)
    red = out["inputs"].materials.index("red")
    wall = (out["spectral"]["material"] == red) & lit(out["spectral"])
    r = {k: out[k]["rgb"][wall, 0].mean() for k in direct.METHODS}
    # share of the spectral reference's red that each RGB method keeps
    assert r["bilinear"] / r["spectral"] > r["classical"] / r["spectral"]


def test_bands_reduce_to_the_fine_sum():
    cm = spectra.colorimetry()
    s = spectra.reflectance("red") * spectra.light_spd("cyan")
    fine = spectra.bands(76, cm)
    np.testing.assert_allclose((fine.average @ s) @ fine.weights, cm.rgb(s), rtol=1e-12)
    assert not np.allclose((spectra.bands(3, cm).average @ s) @ spectra.bands(3, cm).weights, cm.rgb(s), rtol=1e-3)
    with pytest.raises(ValueError):
        spectra.bands(0, cm)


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


def test_render_command_rejects_bad_input(tmp_path):
    from relight.cli import build_parser
    from relight.errors import UsageError

    for argv in (["render", "-o", str(tmp_path / "x.png")], ["render", "-o", str(tmp_path / "no" / "x.exr")]):
        args = build_parser().parse_args(argv)
        with pytest.raises(UsageError):
            args.run(args)
    args = build_parser().parse_args(["render", "-o", str(tmp_path / "x.exr"), "--bands", "0", "--width", "8"])
    with pytest.raises(UsageError):
        args.run(args)
    assert not list(tmp_path.iterdir())


def test_render_is_a_plain_function_refusing_bad_input_before_it_renders(tmp_path):
    from relight import render
    from relight.errors import OutputExists, UnknownName, UsageError

    (tmp_path / "x.exr").write_bytes(b"keep")
    with pytest.raises(OutputExists):
        render.render(tmp_path / "x.exr", width=8, height=8)
    with pytest.raises(UnknownName):
        render.render(tmp_path / "y.exr", space="lin_nowhere", width=8, height=8)
    with pytest.raises(UsageError, match="light must be one of"):
        render.radiosity(tmp_path / "y.exr", light="purple")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.exr"]


def test_commands_module_imports_nothing_heavy():
    code = "import sys, relight.render, relight.cli.scenes, relight.radiosity; "
    code += "print(' '.join(m for m in ('moderngl', 'colour', 'OpenImageIO', 'matplotlib') if m in sys.modules))"
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert res.stdout.strip() == ""
