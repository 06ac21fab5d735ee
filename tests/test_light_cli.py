"""``relight light`` and ``relight apply --from chart|region:...|estimate`` on a rendered plate file."""

import json
import shutil
import subprocess
import sys

import numpy as np
import OpenImageIO as oiio
import pytest

from relight.light import angle_deg
from relight.light.plates import render_plate


def run(*args):
    return subprocess.run([sys.executable, "-m", "relight.cli", *args], capture_output=True, text=True, timeout=300)


def write_exr(path, pixels):
    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), oiio.ImageSpec(pixels.shape[1], pixels.shape[0], 3, "half"))
    out.write_image(pixels)
    out.close()


def read(path):
    return oiio.ImageBuf(str(path)).get_pixels(oiio.FLOAT)


@pytest.fixture(scope="module")
def plate(tmp_path_factory):
    folder = tmp_path_factory.mktemp("plates")
    plate = render_plate("A", size=(960, 540), seed=31, scale=0.45, exposure=3.0)
    write_exr(folder / "plate.exr", plate.pixels)
    write_exr(folder / "empty.exr", render_plate("A", size=(320, 180), seed=32, chart=False).pixels)
    return folder, plate


def test_light_chart_json(plate, tmp_path):
    folder, truth = plate
    sheet = tmp_path / "sheet.png"
    res = run("light", str(folder / "plate.exr"), "--chart", "--json", "--sheet", str(sheet))
    assert res.returncode == 0, res.stderr
    (line,) = res.stdout.strip().splitlines()
    doc = json.loads(line)
    assert doc["source"] == "chart" and angle_deg(doc["rgb"], truth.light_rgb) < 0.5
    assert np.abs(np.array(doc["details"]["corners"]) - truth.corners).max() < 5
    assert read(sheet).shape == (540, 960, 3)
    again = run("light", str(folder / "plate.exr"), "--chart", "--sheet", str(sheet))
    assert again.returncode == 2 and "--overwrite" in again.stderr


def test_light_summary_region_and_estimate(plate):
    folder, truth = plate
    x, y, w, h = truth.grey_card
    res = run("light", str(folder / "plate.exr"), "--region", f"{x},{y},{w},{h}")
    assert res.returncode == 0 and "light from the region" in res.stdout and "CCT 28" in res.stdout
    res = run("light", str(folder / "plate.exr"), "--estimate", "white-patch")
    assert res.returncode == 0 and "estimate:white-patch" in res.stdout and "confidence" in res.stdout


def test_light_of_a_layer(plate, tmp_path):
    """--part and --layer read another colour layer: a chart in ``diffuse.`` beside plain grey R, G, B."""
    _, truth = plate
    spec = oiio.ImageSpec(truth.pixels.shape[1], truth.pixels.shape[0], 6, "half")
    spec.channelnames = ("R", "G", "B", "diffuse.R", "diffuse.G", "diffuse.B")
    path = tmp_path / "layers.exr"
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), spec)
    assert out.write_image(np.concatenate([np.full_like(truth.pixels, 0.18), truth.pixels], axis=-1))
    out.close()
    assert run("light", str(path), "--chart").returncode == 1  # the plain R, G, B: no chart
    res = run("light", str(path), "--chart", "--json", "--part", "0", "--layer", "diffuse.")
    assert res.returncode == 0, res.stderr
    assert angle_deg(json.loads(res.stdout)["rgb"], truth.light_rgb) < 0.5
    res = run("light", str(path), "--chart", "--layer", "specular.")
    assert res.returncode == 2 and "no colour layer 'specular.'" in res.stderr and "'diffuse.'" in res.stderr


@pytest.mark.parametrize(
    ("args", "code", "message"),
    [
        (["empty.exr", "--chart"], 1, "no ColorChecker found in"),
        (["plate.exr", "--region", "900,500,100,100"], 1, "outside the data window"),
        (["plate.exr", "--region", "1,2"], 2, "X,Y,W,H"),
        (["plate.exr", "--estimate", "magic"], 2, "unknown estimator"),
        (["missing.exr", "--chart"], 1, "missing.exr"),
        (["plate.exr"], 2, "one of the arguments"),
    ],
)
def test_light_errors_are_one_line(plate, args, code, message):
    folder, _ = plate
    res = run("light", str(folder / args[0]), *args[1:])
    assert res.returncode == code, res.stderr
    assert message in res.stderr and len(res.stderr.strip().splitlines()) == 1


def test_apply_from_chart_neutralises_the_grey_card(plate, tmp_path):
    folder, truth = plate
    out = tmp_path / "relit.exr"
    res = run("apply", str(folder / "plate.exr"), "-o", str(out), "--from", "chart", "--to", "D65")
    assert res.returncode == 0, res.stderr
    assert "old light from chart of" in res.stderr
    x, y, w, h = truth.grey_card
    card = read(out)[y + 2 : y + h - 2, x + 2 : x + w - 2].reshape(-1, 3).mean(axis=0)
    assert angle_deg(card, np.ones(3)) < 0.5  # the old light divided out: the grey card is grey under D65


def test_apply_sequence_measures_on_the_first_frame(plate, tmp_path):
    folder, truth = plate
    for frame in (1001, 1002):
        shutil.copy(folder / "plate.exr", tmp_path / f"shot.{frame}.exr")
    x, y, w, h = truth.grey_card
    res = run(
        "apply", str(tmp_path / "shot.####.exr"), "-o", str(tmp_path / "out" / "relit.####.exr"),
        "--from", f"region:{x},{y},{w},{h}", "--to", "D65",
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert "shot.1001.exr, used for all 2 inputs" in res.stderr
    assert (tmp_path / "out" / "relit.1002.exr").exists()


def test_apply_without_a_chart_writes_nothing(plate, tmp_path):
    folder, _ = plate
    out = tmp_path / "relit.exr"
    res = run("apply", str(folder / "empty.exr"), "-o", str(out), "--from", "chart", "--to", "D65")
    assert res.returncode == 1 and "no ColorChecker found" in res.stderr and not out.exists()
    res = run("apply", str(folder / "plate.exr"), "-o", str(out), "--from", "chart", "--to", "nowhere")
    assert res.returncode == 2 and "unknown illuminant" in res.stderr and not out.exists()
