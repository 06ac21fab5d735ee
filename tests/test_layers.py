"""The layer policy (relight.files.layers): data layers are copied bit for bit, colour layers relit.

The fixtures are real files written by the OpenEXR bindings and by OpenImageIO, never by relight's writer:
a render with a Cryptomatte layer and its header attributes, position, normals and depth; a multi-part
file whose utility part is tagged ``colorInteropID "data"``. What comes back is compared channel by
channel, as raw bytes read back by OpenImageIO in each channel's own type.
"""

from __future__ import annotations

import numpy as np
import OpenEXR
import OpenImageIO as oiio
import pytest

from relight.cli import main
from relight.files.layers import decide
from relight.request import parse_patterns

LIGHTS = ("--from", "D65", "--to", "A")


class Run:
    def __init__(self, code, out, err):
        self.returncode, self.stdout, self.stderr = code, out, err


@pytest.fixture
def run(capsys):
    """``relight ARGS`` in this process (the command's own main): exit code, stdout, stderr."""

    def call(*args):
        code = main([str(a) for a in args])
        captured = capsys.readouterr()
        return Run(code, captured.out, captured.err)

    return call


def raw_channels(path) -> list[dict[str, bytes]]:
    """Each part's channels as raw bytes, read by OpenImageIO in the channel's own pixel type."""
    inp = oiio.ImageInput.open(str(path))
    assert inp is not None, oiio.geterror()
    parts, sub = [], 0
    while inp.seek_subimage(sub, 0):
        spec = inp.spec()
        formats = [str(t) for t in spec.channelformats] or [str(spec.format)] * spec.nchannels
        parts.append(
            {n: inp.read_image(sub, 0, c, c + 1, formats[c]).tobytes() for c, n in enumerate(spec.channelnames)}
        )
        sub += 1
    inp.close()
    return parts


def header(path, sub=0) -> oiio.ImageSpec:
    inp = oiio.ImageInput.open(str(path))
    assert inp.seek_subimage(sub, 0)
    spec = oiio.ImageSpec(inp.spec())
    inp.close()
    return spec


@pytest.fixture(scope="module")
def render(tmp_path_factory):
    """An AOV render as a renderer writes it (OpenEXR bindings): beauty RGBA half, a diffuse AOV, a
    Cryptomatte layer with its header attributes (ids are uint32 hashes stored in float32 bits), P and N
    as R, G, B triples, and Z."""
    path = tmp_path_factory.mktemp("layers") / "render.exr"
    h, w = 12, 16
    rng = np.random.default_rng(12)
    rgba = rng.uniform(0, 4, (h, w, 4)).astype(np.float16)
    hashes = rng.integers(0, 2**32, (h, w), dtype=np.uint64).astype(np.uint32)
    hashes[0, :4] = [0x7F800000, 0x7FC00001, 0xFF800000, 0]  # hashes whose bits read as Inf and NaN
    as_float = hashes.view(np.float32)
    channels = {"RGBA": rgba, "Z": rng.uniform(1, 1e4, (h, w)).astype(np.float32)}
    for name in "RGB":
        channels[f"diffuse.{name}"] = rng.uniform(0, 2, (h, w)).astype(np.float16)
        channels[f"P.{name}"] = rng.normal(0, 50, (h, w)).astype(np.float32)
        channels[f"N.{name}"] = rng.normal(0, 1, (h, w)).astype(np.float16)
    for rank in ("00", "01"):
        channels[f"CryptoObject{rank}.R"] = as_float
        channels[f"CryptoObject{rank}.G"] = rng.random((h, w), dtype=np.float32)
        channels[f"CryptoObject{rank}.B"] = np.roll(as_float, 1)
        channels[f"CryptoObject{rank}.A"] = rng.random((h, w), dtype=np.float32)
    key = "cryptomatte/67dfa43"  # the first 7 hex digits of md5("CryptoObject"), as the spec has it
    attributes = {
        "compression": OpenEXR.ZIP_COMPRESSION,
        "type": OpenEXR.scanlineimage,
        f"{key}/name": "CryptoObject",
        f"{key}/hash": "MurmurHash3_32",
        f"{key}/conversion": "uint32_to_float32",
        f"{key}/manifest": '{"bunny":"3f800000","floor":"7fc00001"}',
    }
    with OpenEXR.File(attributes, channels) as f:
        f.write(str(path))
    return path


def test_render_layers_are_decided_from_the_file(render):
    layers = {layer.name: layer for layer in decide(header(render))}
    assert {n for n, layer in layers.items() if layer.relit} == {"rgba", "diffuse"}
    assert "Cryptomatte 'CryptoObject'" in layers["CryptoObject00"].reason
    assert "Cryptomatte" in layers["CryptoObject01"].reason
    assert "position" in layers["P"].reason and "normals" in layers["N"].reason


def test_data_layers_are_copied_bit_for_bit_and_colour_is_relit(run, render, tmp_path):
    out = tmp_path / "out.exr"
    res = run("apply", render, "-o", out, *LIGHTS)
    assert res.returncode == 0 and res.stderr == "", res.stderr
    (before,), (after,) = raw_channels(render), raw_channels(out)
    assert list(after) == list(before)
    colour = {f"{p}{c}" for p in ("", "diffuse.") for c in "RGB"}
    for name in before:
        assert (after[name] == before[name]) == (name not in colour), name
    spec = header(out)
    assert spec.getattribute("cryptomatte/67dfa43/manifest") == '{"bunny":"3f800000","floor":"7fc00001"}'


def test_skip_layers_and_layers_override_the_policy(run, render, tmp_path):
    out = tmp_path / "skip.exr"
    assert run("apply", render, "-o", out, *LIGHTS, "--skip-layers", "diff*").returncode == 0
    (before,), (after,) = raw_channels(render), raw_channels(out)
    assert [n for n in before if after[n] != before[n]] == ["R", "G", "B"]

    only = tmp_path / "only.exr"
    assert run("apply", render, "-o", only, *LIGHTS, "--layers", "P").returncode == 0  # the user's word wins
    (after,) = raw_channels(only)
    assert [n for n in before if after[n] != before[n]] == ["P.R", "P.G", "P.B"]

    res = run("apply", render, "-o", tmp_path / "none.exr", *LIGHTS, "--layers", "specular")
    assert res.returncode == 1 and len(res.stderr.splitlines()) == 1
    assert (
        "--layers specular matches no R, G, B layer" in res.stderr
        and "rgba, CryptoObject00, CryptoObject01, N, P, diffuse" in res.stderr
    )
    assert not (tmp_path / "none.exr").exists()


def test_info_prints_each_layer_decision_and_why(run, render):
    res = run("info", render)
    assert res.returncode == 0, res.stderr
    lines = [line.strip() for line in res.stdout.splitlines()]
    assert "rgba: relit (colour)" in lines and "diffuse: relit (colour)" in lines
    assert "P: copied (data: the name says position)" in lines
    assert any(line.startswith("CryptoObject00: copied (data: Cryptomatte 'CryptoObject'") for line in lines)
    res = run("info", render, "--layers", "rgba")
    assert "diffuse: copied (data: not in --layers)" in res.stdout


def data_part_file(path, rng, *, colour_part=True):
    """Multi-part (OpenImageIO): a beauty part, and a utility part tagged colorInteropID "data" that holds
    R, G, B channels (a normals pass written as RGB, as some renderers do)."""
    h, w = 8, 10
    parts = []
    if colour_part:
        beauty = oiio.ImageSpec(w, h, 4, "half")
        beauty.channelnames = ("R", "G", "B", "A")
        beauty.attribute("name", "beauty")
        parts.append((beauty, rng.uniform(0, 2, (h, w, 4)).astype(np.float32)))
    utility = oiio.ImageSpec(w, h, 3, "float")
    utility.channelnames = ("R", "G", "B")
    utility.attribute("name", "utility")
    utility.attribute("colorInteropID", "data")
    parts.append((utility, rng.normal(0, 1, (h, w, 3)).astype(np.float32)))
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), tuple(s for s, _ in parts)), out.geterror()
    for k, (spec, pixels) in enumerate(parts):
        assert k == 0 or out.open(str(path), spec, "AppendSubimage")
        assert out.write_image(pixels)
    assert out.close()


def test_a_part_tagged_data_is_copied_and_keeps_its_tag(run, tmp_path):
    src, out = tmp_path / "multi.exr", tmp_path / "out.exr"
    data_part_file(src, np.random.default_rng(1))
    res = run("apply", src, "-o", out, *LIGHTS)
    assert res.returncode == 0, res.stderr
    beauty, utility = raw_channels(out)
    assert utility == raw_channels(src)[1]
    assert beauty["R"] != raw_channels(src)[0]["R"] and beauty["A"] == raw_channels(src)[0]["A"]
    assert header(out, 1).getattribute("colorInteropID") == "data"  # never retagged as a colour space
    assert header(out, 0).getattribute("colorInteropID") == "lin_rec709_scene"


def test_a_file_of_data_only_is_refused_unless_layers_says_otherwise(run, tmp_path):
    src = tmp_path / "utility.exr"
    data_part_file(src, np.random.default_rng(2), colour_part=False)
    res = run("apply", src, "-o", tmp_path / "out.exr", *LIGHTS)
    assert res.returncode == 1 and len(res.stderr.splitlines()) == 1
    assert "nothing to relight" in res.stderr and "colorInteropID is 'data'" in res.stderr
    assert not (tmp_path / "out.exr").exists()
    assert run("apply", src, "-o", tmp_path / "out.exr", *LIGHTS, "--layers", "utility").returncode == 0


@pytest.mark.parametrize(
    ("names", "relit"),
    [
        (("R", "G", "B"), {"rgba"}),
        (("Pworld.R", "Pworld.G", "Pworld.B", "P_ref.R", "P_ref.G", "P_ref.B"), set()),
        (("utility.N.R", "utility.N.G", "utility.N.B", "spec.R", "spec.G", "spec.B"), {"spec"}),
        (("motion.R", "motion.G", "motion.B", "uv.R", "uv.G", "uv.B", "matte.R", "matte.G", "matte.B"), {"matte"}),
        (("crypto_material.R", "crypto_material.G", "crypto_material.B"), set()),
        (("objectId.R", "objectId.G", "objectId.B", "emission.R", "emission.G", "emission.B"), {"emission"}),
    ],
)
def test_name_conventions(names, relit):
    spec = oiio.ImageSpec(2, 2, len(names), "half")
    spec.channelnames = names
    assert {layer.name for layer in decide(spec) if layer.relit} == relit


def test_patterns():
    assert parse_patterns(["crypto*,P", " N ", ""]) == ("crypto*", "P", "N")
    spec = oiio.ImageSpec(2, 2, 6, "half")
    spec.channelnames = ("R", "G", "B", "light1.key.R", "light1.key.G", "light1.key.B")
    spec.attribute("name", "beauty")
    assert [layer.relit for layer in decide(spec, only=("light1.*",))] == [False, True]
    assert [layer.relit for layer in decide(spec, skip=("beauty",))] == [False, False]  # a part's name
    assert [layer.relit for layer in decide(spec, skip=("Light1*",))] == [True, True]  # case counts
