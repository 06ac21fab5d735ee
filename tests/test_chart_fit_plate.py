"""chart-fit on a rendered plate: the chart found by relight.light, fitted, and ``relight apply --from chart
--method chart-fit`` end to end."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

colour = pytest.importorskip("colour")
oiio = pytest.importorskip("OpenImageIO")
pytest.importorskip("cv2")

import relight  # noqa: E402
from relight.colorimetry.illuminants import resolve  # noqa: E402
from relight.light import measure  # noqa: E402
from relight.light.plates import render_plate  # noqa: E402
from relight.methods import chart as cf  # noqa: E402
from relight.methods.chart import Chart, fit_chart, reference_colours  # noqa: E402


@pytest.fixture(scope="module")
def plate():
    return render_plate("FL11", size=(960, 540), seed=5, scale=0.45, exposure=2.0)


@pytest.fixture(scope="module")
def reading(plate):
    return measure(plate.pixels, "chart")


def test_on_the_plates_own_chart_no_worse_than_colour_sciences_3x3(reading):
    """The issue's target, on a detected chart: chart-fit's mean ΔE00 on the chart it was fitted on is at
    most colour-science's fitted 3x3's (Cheung 2004), though chart-fit keeps the neutral row exactly."""
    ws = relight.working_space("lin_rec709")
    target = resolve("A", ws)
    chart = Chart.of(reading)
    assert chart.reference == cf.DEFAULT_REFERENCE == reading.chart.reference_name
    reference, _ = reference_colours(chart.reference, target, ws, "CIE 1931 2 Degree Standard Observer")
    measured = chart.array()
    ours = fit_chart(measured, reference, target.rgb, ws)
    used = ours.used
    ccm = colour.characterisation.matrix_colour_correction(measured[used], reference[used], method="Cheung 2004")
    theirs = cf.chart_de00(measured[used] @ ccm.T, reference[used], target.rgb, ws)
    assert ours.mean_de00 <= theirs.mean()
    assert ours.exposure == pytest.approx(2.0, rel=0.03)  # the plate's exposure, from its neutral row


def _write_exr(path, pixels):
    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), oiio.ImageSpec(pixels.shape[1], pixels.shape[0], 3, "float"))
    out.write_image(pixels)
    out.close()


def _run(*args):
    return subprocess.run([sys.executable, "-m", "relight.cli", *args], capture_output=True, text=True, timeout=300)


def test_apply_from_chart_with_chart_fit_relights_the_chart_onto_its_reference(plate, reading, tmp_path):
    src, out = tmp_path / "plate.exr", tmp_path / "relit.exr"
    _write_exr(src, plate.pixels)
    res = _run("apply", str(src), "-o", str(out), "--from", "chart", "--to", "A", "--method", "chart-fit", "-v")
    assert res.returncode == 0, res.stderr
    assert "chart-fit: 3x3 fitted" in res.stdout + res.stderr
    relit = oiio.ImageBuf(str(out)).get_pixels(oiio.FLOAT)
    relit_chart = measure(relit, "chart")  # the relit chart, read back
    ws = relight.working_space("lin_rec709")
    target = resolve("A", ws)
    reference, _ = reference_colours(cf.DEFAULT_REFERENCE, target, ws, "CIE 1931 2 Degree Standard Observer")
    de = cf.chart_de00(relit_chart.chart.patches / plate.exposure, reference, target.rgb, ws)
    assert np.nanmean(de) < 1.5


def test_chart_fit_from_a_region_or_without_a_chart_is_one_line_and_writes_nothing(plate, tmp_path):
    src, out = tmp_path / "plate.exr", tmp_path / "relit.exr"
    _write_exr(src, plate.pixels)
    x, y, w, h = plate.grey_card
    res = _run("apply", str(src), "-o", str(out), "--from", f"region:{x},{y},{w},{h}", "--to", "A", "--method",
               "chart-fit")  # fmt: skip
    assert res.returncode == 2 and "chart-fit needs a chart: pass --from chart" in res.stderr and not out.exists()
    res = _run("apply", str(src), "-o", str(out), "--from", "D65", "--to", "A", "--method", "chart-fit:rootpoly")
    assert res.returncode == 2 and "needs a chart" in res.stderr and not out.exists()
    assert len(res.stderr.strip().splitlines()) == 1


def test_ocio_export_of_a_chart_fit_measured_on_a_plate_is_its_matrix(plate, reading, tmp_path):
    import re

    src = tmp_path / "plate.exr"
    _write_exr(src, plate.pixels)
    out = tmp_path / "looks"
    res = _run("ocio", "export", "--from", "chart", "--plate", str(src), "--to", "A", "--method", "chart-fit",
               "--name", "plate_chart", "--clf-only", "-o", str(out))  # fmt: skip
    assert res.returncode == 0, res.stderr
    text = (out / "plate_chart.clf").read_text()
    values = re.search(r"<Array dim=\"3 3\">(.*?)</Array>", text, re.S).group(1).split()
    planned = relight.plan_relight(reading.triple(), "A", method="chart-fit", chart=Chart.of(reading))
    np.testing.assert_allclose(np.array(values, float).reshape(3, 3), planned.matrix, rtol=1e-6, atol=1e-9)
    res = _run("ocio", "export", "--from", "chart", "--to", "A", "--method", "chart-fit", "-o", str(tmp_path / "x"))
    assert res.returncode == 2 and "give it with --plate IMAGE" in res.stderr
