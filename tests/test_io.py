"""Files through OpenImageIO without loss, and safely (relight.files.io)."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import OpenImageIO as oiio
import pytest

from relight.files import commit as rcommit
from relight.files import io as rio
from relight.files import stream as rstream

#: The OpenEXR sample images of shared/data, which lies beside the checkout (as CI lays it out); the tests
#: that read them are skipped when it is missing.
SAMPLES = Path(__file__).resolve().parents[2] / "shared" / "data" / "openexr-images"
SAMPLE_FILES = sorted(SAMPLES.glob("*.exr"))
# Attributes OpenImageIO's writer adds or cannot write (EXR preview images).
WRITER_NOISE = {"DateTime", "thumbnail_width", "thumbnail_height", "thumbnail_nchannels"}
needs_samples = pytest.mark.skipif(not SAMPLE_FILES, reason=f"the OpenEXR sample images are missing: {SAMPLES}")


@needs_samples
def test_the_sample_images_are_the_five_expected():
    assert len(SAMPLE_FILES) == 5, SAMPLE_FILES


def native_channels(path: Path) -> list[dict[str, np.ndarray]]:
    """Every channel of every part, read by OpenImageIO alone in its own pixel type."""
    inp = oiio.ImageInput.open(str(path))
    assert inp is not None, oiio.geterror()
    parts, sub = [], 0
    while inp.seek_subimage(sub, 0):
        spec = inp.spec()
        formats = rio._channel_formats(spec)
        parts.append({name: inp.read_image(sub, 0, c, c + 1, formats[c]) for c, name in enumerate(spec.channelnames)})
        sub += 1
    inp.close()
    return parts


def specs(path: Path) -> list[oiio.ImageSpec]:
    inp = oiio.ImageInput.open(str(path))
    out, sub = [], 0
    while inp.seek_subimage(sub, 0):
        out.append(oiio.ImageSpec(inp.spec()))
        sub += 1
    inp.close()
    return out


def attributes(spec: oiio.ImageSpec) -> dict:
    return {a.name: a.value for a in spec.extra_attribs if a.name not in WRITER_NOISE}


def same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def write_with_oiio(path: Path, parts: list[tuple[oiio.ImageSpec, np.ndarray]]) -> None:
    """A fixture file written by OpenImageIO alone, one (spec, pixels) per part."""
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), tuple(spec for spec, _ in parts)), out.geterror()
    for k, (spec, pixels) in enumerate(parts):
        assert k == 0 or out.open(str(path), spec, "AppendSubimage"), out.geterror()
        assert out.write_image(pixels), out.geterror()
    assert out.close()


def rgb_spec(w=32, h=24, fmt="half", names=("R", "G", "B", "A"), **attrs) -> oiio.ImageSpec:
    spec = oiio.ImageSpec(w, h, len(names), fmt)
    spec.channelnames = names
    for k, v in attrs.items():
        spec.attribute(k, v)
    return spec


def relit(image: rio.Image, gain=(2.0, 0.5, 1.25)) -> rio.Image:
    """Change the colour channels only, as the engine would."""
    for part in image.parts:
        for _, idx in rio.colour_channel_groups(part.spec):
            part.pixels[..., idx] *= np.asarray(gain, part.pixels.dtype)
    return image


@pytest.fixture
def rng():
    return np.random.default_rng(5227)


# ---------------------------------------------------------------- real samples


@needs_samples
@pytest.mark.parametrize("src", SAMPLE_FILES, ids=lambda p: p.name)
def test_sample_exr_round_trip_is_exact(src, tmp_path):
    dst = tmp_path / src.name
    rio.write_image(dst, rio.read_image(src))
    for a, b in zip(native_channels(src), native_channels(dst), strict=True):
        assert list(a) == list(b)
        assert all(same_bits(a[n], b[n]) for n in a)
    (sa,), (sb,) = specs(src), specs(dst)
    assert attributes(sb) == attributes(sa)  # compression, camera metadata, chromaticities...
    assert (sb.full_width, sb.full_height, sb.x, sb.y) == (sa.full_width, sa.full_height, sa.x, sa.y)


@needs_samples
def test_sample_metadata_is_read():
    image = rio.read_image(SAMPLES / "ScanLines_Carrots.exr")
    (part,) = image.parts
    assert image.format_name == "openexr"
    assert part.pixels.dtype == np.float32 and part.pixels.shape == (400, 600, 4)
    assert part.formats == ("half",) * 4
    assert part.spec.getattribute("cameraModel") == "SLT-A99"
    assert rio.detected_space(part.spec)[0] == "ACES2065-1"


@needs_samples
def test_rec709_sample_uses_openexr_default():
    image = rio.read_image(SAMPLES / "Chromaticities_Rec709.exr")
    spec = image.parts[0].spec
    assert spec.getattribute("chromaticities") is None  # the file relies on OpenEXR's default
    assert rio.detected_space(spec, image.format_name)[0] == "lin_rec709"
    assert rio.detected_space(spec)[0] is None


# ---------------------------------------------------------------- multi-part, types, channels


def multipart_file(path: Path, rng) -> None:
    """Part 0: RGBA half + Z float + diffuse.RGB half + id uint, offset data window, PIZ, custom attribute.
    Part 1: a float data part. Part 2: ids only, uint, full 32-bit range."""
    h, w = 24, 40
    names = ("R", "G", "B", "A", "Z", "diffuse.R", "diffuse.G", "diffuse.B", "id")
    beauty = rgb_spec(w, h, "half", names, compression="piz", name="beauty")
    beauty.attribute("studio:shot", "sq010_sh0420")
    beauty.attribute("studio:take", 7)
    beauty.channelformats = tuple(oiio.TypeDesc(t) for t in ["half"] * 4 + ["float"] + ["half"] * 3 + ["uint"])
    beauty.x, beauty.y, beauty.full_x, beauty.full_y, beauty.full_width, beauty.full_height = 5, 3, 0, 0, 64, 32
    px = rng.normal(0.5, 2.0, (h, w, 9)).astype(np.float16).astype(np.float32)
    px[..., 4] = rng.uniform(0.1, 1e4, (h, w))  # Z: full float precision
    px[0, 0, :4] = [np.nan, np.inf, -0.0, 65504.0]
    ids = rng.integers(0, 2**24 + 1, (h, w)).astype(np.uint32)  # exact beside float channels up to 2**24
    px[..., 8] = ids / np.float32(4294967295)
    depth = rgb_spec(w, h, "float", ("Z",), compression="zip", name="depth")
    idpart = rgb_spec(w, h, "uint", ("objectId",), compression="none", name="ids")
    for spec in (depth, idpart):  # OpenEXR: every part shares the display window
        spec.full_width, spec.full_height = beauty.full_width, beauty.full_height
    big = rng.integers(0, 2**32, (h, w, 1), dtype=np.uint64).astype(np.uint32)
    write_with_oiio(
        path,
        [(beauty, px), (depth, rng.uniform(0, 100, (h, w, 1)).astype(np.float32)), (idpart, big)],
    )
    stored = native_channels(path)
    assert same_bits(stored[0]["id"][..., 0], ids)  # the fixture holds what we meant
    assert same_bits(stored[2]["objectId"], big)


def test_multipart_keeps_data_channels_bit_for_bit(tmp_path, rng):
    src, dst = tmp_path / "in.exr", tmp_path / "out.exr"
    multipart_file(src, rng)
    image = rio.read_image(src)
    assert [p.pixels.dtype for p in image.parts] == [np.float32, np.float32, np.uint32]
    names = image.parts[0].channel_names  # OIIO's order: unlayered channels first, then layers
    assert rio.colour_channel_groups(image.parts[0].spec) == [
        ("", [names.index(c) for c in "RGB"]),
        ("diffuse.", [names.index("diffuse." + c) for c in "RGB"]),
    ]
    rio.write_image(dst, relit(image))

    before, after = native_channels(src), native_channels(dst)
    for a, b in zip(before, after, strict=True):
        assert list(a) == list(b)  # names and order
        for name in a:
            is_colour = name.rpartition(".")[2] in "RGB" and name not in ("objectId",)
            assert same_bits(a[name], b[name]) != is_colour, name  # data equal, colour changed
    r = before[0]["R"].astype(np.float32)
    expected = (r * 2).astype(np.float16)
    assert same_bits(after[0]["R"], expected)  # colour: relit, then rounded once to half

    for sa, sb in zip(specs(src), specs(dst), strict=True):
        assert rio._channel_formats(sb) == rio._channel_formats(sa)
        assert (sb.x, sb.y, sb.width, sb.height) == (sa.x, sa.y, sa.width, sa.height)
        assert (sb.full_x, sb.full_y, sb.full_width, sb.full_height) == (
            sa.full_x,
            sa.full_y,
            sa.full_width,
            sa.full_height,
        )
        assert (sb.tile_width, sb.tile_height) == (sa.tile_width, sa.tile_height)
        assert attributes(sb) == attributes(sa)
    assert specs(dst)[0].getattribute("studio:shot") == "sq010_sh0420"
    assert [s.getattribute("name") for s in specs(dst)] == ["beauty", "depth", "ids"]


def test_tiled_multipart(tmp_path, rng):
    src, dst = tmp_path / "in.exr", tmp_path / "out.exr"
    tiles = []
    for name, size in (("beauty", 16), ("depth", 8)):
        spec = rgb_spec(24, 16, "half", ("R", "G", "B") if name == "beauty" else ("Z",), name=name)
        spec.tile_width, spec.tile_height, spec.tile_depth = size, size, 1
        tiles.append((spec, rng.uniform(0, 1, (16, 24, spec.nchannels)).astype(np.float32)))
    write_with_oiio(src, tiles)
    rio.write_image(dst, rio.read_image(src))
    assert [s.tile_width for s in specs(dst)] == [16, 8]
    pairs = zip(native_channels(src), native_channels(dst), strict=True)
    assert all(same_bits(a[n], b[n]) for a, b in pairs for n in a)


def test_mixed_tiled_and_scanline_parts_are_refused(tmp_path, rng):
    src = tmp_path / "in.exr"
    multipart_file(src, rng)
    image = rio.read_image(src)
    image.parts[1].spec.tile_width = image.parts[1].spec.tile_height = 16
    image.parts[1].spec.tile_depth = 1
    with pytest.raises(rio.WriteError, match="mixing tiled and scanline"):
        rio.write_image(tmp_path / "out.exr", image)
    assert leftovers(tmp_path, src) == []


def test_large_int_beside_float_channels_is_refused(tmp_path):
    src = tmp_path / "ids.exr"
    spec = rgb_spec(8, 4, "half", ("R", "G", "B", "id"))
    spec.channelformats = (oiio.TypeDesc("half"),) * 3 + (oiio.TypeDesc("uint"),)
    px = np.zeros((4, 8, 4), np.float32)
    px[..., 3] = 0.75  # about 3.2e9 once written as uint
    write_with_oiio(src, [(spec, px)])
    with pytest.raises(rio.UnsupportedInput, match=r"ids\.exr.*'id'.*2\*\*24"):
        rio.read_image(src)


@pytest.mark.parametrize("tiled", [False, True], ids=["scanline", "tiled"])
@pytest.mark.parametrize("fmt", ["half", "float"])
@pytest.mark.parametrize("compression", ["none", "zip", "piz", "rle", "dwaa:45"])
def test_exr_layouts_and_compressions(tmp_path, rng, tiled, fmt, compression):
    src, dst = tmp_path / "in.exr", tmp_path / "out.exr"
    spec = rgb_spec(48, 40, fmt, ("R", "G", "B", "A", "Z"), compression=compression)
    if tiled:
        spec.tile_width, spec.tile_height, spec.tile_depth = 32, 16, 1
    write_with_oiio(src, [(spec, rng.uniform(0, 4, (40, 48, 5)).astype(np.float32))])
    rio.write_image(dst, rio.read_image(src))
    (sa,), (sb,) = specs(src), specs(dst)
    # a lossy input compression is written lossless (zip: relight/files/headers.py), the decoded values exact
    lossless = "zip" if compression.startswith("dwa") else sa.getattribute("compression")
    assert sb.getattribute("compression") == lossless
    assert (sb.tile_width, sb.tile_height, sb.format) == (sa.tile_width, sa.tile_height, sa.format)
    (a,), (b,) = native_channels(src), native_channels(dst)
    for c in "RGBAZ":
        assert same_bits(a[c], b[c])


def test_mip_levels_are_kept(tmp_path, rng):
    src, dst = tmp_path / "tex.exr", tmp_path / "out.exr"
    spec = rgb_spec(16, 16, "half", ("R", "G", "B"), textureformat="Plain Texture")
    spec.tile_width, spec.tile_height, spec.tile_depth = 16, 16, 1
    out = oiio.ImageOutput.create(str(src))
    assert out.open(str(src), spec, "Create")
    for level, size in enumerate((16, 8, 4, 2, 1)):
        if level:
            spec.width = spec.height = spec.full_width = spec.full_height = size
            assert out.open(str(src), spec, "AppendMIPLevel"), out.geterror()
        assert out.write_image(rng.uniform(0, 1, (size, size, 3)).astype(np.float32))
    assert out.close()
    del out  # OIIO finishes a MIP-mapped EXR only when its writer is destroyed
    image = rio.read_image(src)
    assert [p.miplevel for p in image.parts] == [0, 1, 2, 3, 4]
    rio.write_image(dst, image)
    again = rio.read_image(dst)
    assert all(same_bits(p.pixels, q.pixels) for p, q in zip(image.parts, again.parts, strict=True))


# ---------------------------------------------------------------- channel groups and colour spaces


@pytest.mark.parametrize(
    ("names", "expected"),
    [
        (("R", "G", "B", "A"), [("", [0, 1, 2])]),
        (("B", "G", "R"), [("", [2, 1, 0])]),
        (("A", "N.x", "N.y", "N.z", "P.x", "Z"), []),
        (("spec.R", "spec.G", "spec.B", "spec.A", "R", "G"), [("spec.", [0, 1, 2])]),
        (("light1.key.R", "light1.key.G", "light1.key.B"), [("light1.key.", [0, 1, 2])]),
        (("r", "g", "b"), [("", [0, 1, 2])]),
        (("R", "g", "B"), []),
        (("crypto00.R", "crypto00.G", "crypto00.B", "crypto00.A"), [("crypto00.", [0, 1, 2])]),
    ],
)
def test_colour_channel_groups(names, expected):
    assert rio.colour_channel_groups(rgb_spec(2, 2, "half", names)) == expected


def test_integer_rgb_is_not_colour():
    spec = rgb_spec(2, 2, "uint", ("R", "G", "B"))
    assert rio.colour_channel_groups(spec) == []


AP1 = (0.713, 0.293, 0.165, 0.830, 0.128, 0.044, 0.32168, 0.33767)


@pytest.mark.parametrize(
    ("attrs", "name", "why"),
    [
        ({"colorInteropID": "lin_ap1_scene", "oiio:ColorSpace": "sRGB"}, "lin_ap1_scene", "colorInteropID"),
        ({"oiio:ColorSpace": "srgb_rec709_scene"}, "srgb_rec709_scene", "oiio:ColorSpace"),
        ({"chromaticities": AP1}, "ACEScg", "chromaticities"),
        ({"chromaticities": (0.64, 0.33, 0.3, 0.6, 0.15, 0.06, 0.3127, 0.329)}, "lin_rec709", "chromaticities"),
        ({"chromaticities": (0.708, 0.292, 0.17, 0.797, 0.131, 0.046, 0.3127, 0.329)}, "lin_rec2020", "chrom"),
        ({"chromaticities": (0.68, 0.32, 0.265, 0.69, 0.15, 0.06, 0.3127, 0.329)}, "lin_p3d65", "chrom"),
        ({"chromaticities": (0.68, 0.32, 0.265, 0.69, 0.15, 0.06, 0.314, 0.351)}, None, "match no known"),
        ({}, None, "no colorInteropID"),
    ],
)
def test_detected_space(attrs, name, why):
    spec = rgb_spec(1, 1, "half", ("R", "G", "B"))
    for k, v in attrs.items():
        if k == "chromaticities":
            spec.attribute(k, oiio.TypeDesc("float[8]"), v)
        else:
            spec.attribute(k, v)
    got, reason = rio.detected_space(spec)
    assert got == name and why in reason and "\n" not in reason


def test_chromaticity_tolerance():
    spec = rgb_spec(1, 1, "half", ("R", "G", "B"))
    off = np.array(AP1) + np.array([0.002, 0, 0, 0, 0, 0, 0, 0])
    spec.attribute("chromaticities", oiio.TypeDesc("float[8]"), tuple(off))
    assert rio.detected_space(spec)[0] is None


# ---------------------------------------------------------------- metadata rewrite


def carrots_like(path: Path, rng) -> None:
    spec = rgb_spec(16, 8, "half", ("R", "G", "B", "A"), compression="zip", cameraModel="SLT-A99")
    spec.attribute(
        "chromaticities", oiio.TypeDesc("float[8]"), (0.7347, 0.2653, 0, 1, 0.0001, -0.077, 0.32168, 0.33767)
    )
    spec.attribute("colorInteropID", "lin_ap0_scene")
    write_with_oiio(path, [(spec, rng.uniform(0, 1, (8, 16, 4)).astype(np.float32))])


def test_metadata_rewritten_for_new_space(tmp_path, rng):
    src, dst = tmp_path / "in.exr", tmp_path / "out.exr"
    carrots_like(src, rng)
    rio.write_image(
        dst,
        relit(rio.read_image(src)),
        color_interop_id="lin_ap1_scene",
        attributes={"relight:method": "bilinear", "relight:source": "0.4,0.9,1.0"},
    )
    (spec,) = specs(dst)
    assert spec.getattribute("chromaticities") is None  # stale: removed
    assert spec.getattribute("colorInteropID") == "lin_ap1_scene"
    assert spec.getattribute("relight:method") == "bilinear"
    assert spec.getattribute("relight:source") == "0.4,0.9,1.0"
    assert spec.getattribute("cameraModel") == "SLT-A99"  # other metadata kept
    assert rio.detected_space(spec) == ("lin_ap1_scene", "colorInteropID attribute 'lin_ap1_scene'")
    raw = oiio.ImageInput.open(str(dst))  # what the EXR header itself says, not OIIO's derived attribute
    assert "chromaticities" not in [a.name for a in raw.spec().extra_attribs]
    raw.close()


def test_metadata_kept_without_new_space(tmp_path, rng):
    src, dst = tmp_path / "in.exr", tmp_path / "out.exr"
    carrots_like(src, rng)
    rio.write_image(dst, rio.read_image(src))
    (spec,) = specs(dst)
    assert spec.getattribute("colorInteropID") == "lin_ap0_scene"
    assert spec.getattribute("chromaticities") is not None


# ---------------------------------------------------------------- safety of files


def leftovers(folder: Path, *keep: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p not in keep)


def test_failure_mid_write_leaves_nothing(tmp_path, rng, monkeypatch):
    src, dst = tmp_path / "in.exr", tmp_path / "out.exr"
    multipart_file(src, rng)
    image = rio.read_image(src)
    calls = []
    real = oiio.ImageOutput.write_image

    def fail_on_second_part(self, pixels):
        calls.append(1)
        if len(calls) == 2:
            raise RuntimeError("disk on fire")
        return real(self, pixels)

    monkeypatch.setattr(oiio.ImageOutput, "write_image", fail_on_second_part)
    with pytest.raises(RuntimeError, match="disk on fire"):
        rio.write_image(dst, image)
    assert len(calls) == 2  # it did fail mid-way, after a part was written
    assert leftovers(tmp_path, src) == []


def test_oiio_write_error_is_a_write_error(tmp_path, rng, monkeypatch):
    src, dst = tmp_path / "in.exr", tmp_path / "out.exr"
    carrots_like(src, rng)
    image = rio.read_image(src)
    monkeypatch.setattr(oiio.ImageOutput, "write_image", lambda self, pixels: False)
    with pytest.raises(rio.WriteError, match=r"out\.exr"):
        rio.write_image(dst, image)
    assert leftovers(tmp_path, src) == []


def test_bad_pixels_shape_leaves_nothing(tmp_path, rng):
    src, dst = tmp_path / "in.exr", tmp_path / "out.exr"
    carrots_like(src, rng)
    image = rio.read_image(src)
    image.parts[0].pixels = image.parts[0].pixels[:, :, :3]
    with pytest.raises(rio.WriteError, match="do not match"):
        rio.write_image(dst, image)
    assert leftovers(tmp_path, src) == []


def test_existing_output_is_refused(tmp_path, rng):
    src, dst = tmp_path / "in.exr", tmp_path / "out.exr"
    carrots_like(src, rng)
    dst.write_bytes(b"precious")
    with pytest.raises(rio.OutputExists, match=r"out\.exr.*overwrite"):
        rio.write_image(dst, rio.read_image(src))
    assert dst.read_bytes() == b"precious"
    assert leftovers(tmp_path, src, dst) == []


def test_same_path_without_overwrite_is_refused(tmp_path, rng):
    src = tmp_path / "in.exr"
    carrots_like(src, rng)
    before = digest(src)
    with pytest.raises(rio.OutputExists):
        rio.write_image(src, relit(rio.read_image(src)))
    assert digest(src) == before and leftovers(tmp_path, src) == []


def test_same_path_with_overwrite_keeps_input_until_replaced(tmp_path, rng, monkeypatch):
    src = tmp_path / "in.exr"
    carrots_like(src, rng)
    src.chmod(0o640)
    before = digest(src)
    seen = []
    real = oiio.ImageOutput.write_image

    def check_input_then_write(self, pixels):
        seen.append(digest(src))  # mid-write: the input must still be the old file
        return real(self, pixels)

    monkeypatch.setattr(oiio.ImageOutput, "write_image", check_input_then_write)
    image = relit(rio.read_image(src))
    rio.write_image(src, image, overwrite=True)
    assert seen == [before]
    assert digest(src) != before and leftovers(tmp_path, src) == []
    assert same_bits(rio.read_image(src).parts[0].pixels, image.parts[0].pixels.astype(np.float16).astype(np.float32))
    assert src.stat().st_mode & 0o777 == 0o640


def test_same_path_failure_keeps_input(tmp_path, rng, monkeypatch):
    src = tmp_path / "in.exr"
    carrots_like(src, rng)
    before = digest(src)
    image = relit(rio.read_image(src))
    monkeypatch.setattr(oiio.ImageOutput, "close", lambda self: False)
    with pytest.raises(rio.WriteError, match="cannot finish"):
        rio.write_image(src, image, overwrite=True)
    assert digest(src) == before and leftovers(tmp_path, src) == []


def test_unknown_output_type(tmp_path, rng):
    src = tmp_path / "in.exr"
    carrots_like(src, rng)
    with pytest.raises(rio.WriteError, match=r"out\.nosuchformat"):
        rio.write_image(tmp_path / "out.nosuchformat", rio.read_image(src))
    assert leftovers(tmp_path, src) == []


def test_multipart_into_single_image_format_is_refused(tmp_path, rng):
    src = tmp_path / "in.exr"
    multipart_file(src, rng)
    with pytest.raises(rio.WriteError, match=r"out\.png.*several parts"):
        rio.write_image(tmp_path / "out.png", rio.read_image(src))
    assert leftovers(tmp_path, src) == []


# ---------------------------------------------------------------- bad inputs


def one_line_error_naming(path: Path, match: str) -> None:
    with pytest.raises(rio.InputError, match=match) as info:
        rio.read_image(path)
    message = str(info.value)
    assert str(path) in message and "\n" not in message


def test_missing_file(tmp_path):
    one_line_error_naming(tmp_path / "nope.exr", "no such file")


def test_not_an_image(tmp_path):
    path = tmp_path / "notes.exr"
    path.write_text("these are not pixels\n")
    one_line_error_naming(path, "not an image")


def test_folder_is_not_an_image(tmp_path):
    one_line_error_naming(tmp_path, "no such file")


@needs_samples
def test_truncated_exr(tmp_path):
    path = tmp_path / "cut.exr"
    data = (SAMPLES / "ScanLines_Desk.exr").read_bytes()
    path.write_bytes(data[: len(data) // 3])
    one_line_error_naming(path, "cannot read pixels")


def test_one_channel_image(tmp_path):
    path = tmp_path / "depth.exr"
    write_with_oiio(path, [(rgb_spec(4, 4, "float", ("Z",)), np.ones((4, 4, 1), np.float32))])
    one_line_error_naming(path, "no colour channels")
    assert rio.read_image(path, require_colour=False).parts[0].channel_names == ("Z",)


def test_deep_image(tmp_path):
    path = tmp_path / "deep.exr"
    spec = rgb_spec(2, 2, "float", ("R", "G", "B", "A"))
    spec.deep = True
    deep = oiio.DeepData()
    deep.init(spec)
    for pixel in range(4):
        deep.set_samples(pixel, 1)
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), spec) and out.write_deep_image(deep) and out.close()
    one_line_error_naming(path, "deep images are not supported")

    with pytest.raises(rio.UnsupportedInput):  # readable, but not something relight relights
        rio.read_image(path)


def test_error_types_are_the_shared_ones():
    from relight import errors

    assert rio.InputError is errors.InputError  # one class, two names
    assert issubclass(rio.UnsupportedInput, rio.InputError) and not issubclass(rio.WriteError, rio.InputError)
    assert rio.OutputExists is errors.OutputExists and rio.OutputExists.exit_code == 2
    assert rio.InputError.exit_code == rio.WriteError.exit_code == 1


def test_a_message_that_is_not_utf8_is_an_image_error_naming_the_file(tmp_path):
    """A damaged header makes OpenImageIO quote bytes that are not UTF-8, which its Python binding cannot
    decode; relight.files.io reports the file as a damaged EXR with the OpenEXR library's reason, in one line,
    never the decode error."""
    good = tmp_path / "good.exr"
    write_with_oiio(good, [(rgb_spec(4, 4, "half", ("R", "G", "B")), np.ones((4, 4, 3), np.float32))])
    data = good.read_bytes()
    assert data.count(b"chlist") == 1
    bad = tmp_path / "bad type.exr"
    bad.write_bytes(data.replace(b"chlist", b"\xff\xfelist"))
    for read in (rio.read_header, rio.read_image):
        with pytest.raises(rio.InputError, match="damaged or truncated EXR: the OpenEXR library cannot read") as info:
            read(bad)
        message = str(info.value)
        assert message.startswith(f"{bad}: ") and "\n" not in message and "decode" not in message
    assert rio._oiio_error() == "unknown OpenImageIO error"  # the message was taken, none is pending


def test_text_that_is_not_utf8_in_a_header_is_an_image_error():
    class Damaged:  # what the binding does with a channel name holding bytes that are not UTF-8
        @property
        def channelnames(self):
            return b"R\xff".decode()

    with pytest.raises(rio.InputError, match=r"^x\.exr: damaged header: text that is not UTF-8"):
        rio._checked_spec(Damaged(), Path("x.exr"))


def test_a_failed_write_names_the_output_and_the_system_reason(tmp_path, rng, monkeypatch):
    src, dst = tmp_path / "in.exr", tmp_path / "out.exr"
    carrots_like(src, rng)
    image = rio.read_image(src)

    def full(path, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(rcommit, "_fsync", full)
    with pytest.raises(rio.WriteError, match=r"^.*out\.exr: No space left on device$"):
        rio.write_image(dst, image)
    with pytest.raises(rio.WriteError, match=r"streamed\.exr: No space left on device$"):
        rstream.stream_image(src, tmp_path / "streamed.exr", lambda band: None)
    assert leftovers(tmp_path, src) == []


def test_an_output_without_a_writer_is_a_write_error(tmp_path):
    src = tmp_path / "in.exr"
    _scanline_exr(src)
    with pytest.raises(rio.WriteError, match=r"out\.nosuchformat: no image format has the extension"):
        rstream.stream_image(src, tmp_path / "out.nosuchformat", lambda band: None)
    assert leftovers(tmp_path, src) == []


# ---------------------------------------------------------------- other formats


@pytest.mark.parametrize(
    ("ext", "fmt", "names", "exact"),
    [
        ("hdr", "float", ("R", "G", "B"), True),
        ("tif", "float", ("R", "G", "B", "A"), True),
        ("tif", "uint16", ("R", "G", "B"), True),
        ("png", "uint8", ("R", "G", "B", "A"), True),
        ("png", "uint16", ("R", "G", "B"), True),
        ("jpg", "uint8", ("R", "G", "B"), False),
    ],
)
def test_other_formats_round_trip(tmp_path, rng, ext, fmt, names, exact):
    src, dst = tmp_path / f"in.{ext}", tmp_path / f"out.{ext}"
    top = 8.0 if fmt == "float" else 1.0
    smooth = np.linspace(0, top, 24 * 32 * len(names), dtype=np.float32).reshape(24, 32, len(names))
    write_with_oiio(src, [(rgb_spec(32, 24, fmt, names), smooth)])
    image = rio.read_image(src)
    part = image.parts[0]
    assert part.pixels.dtype == np.float32 and part.formats[0] == fmt
    rio.write_image(dst, image)
    again = rio.read_image(dst).parts[0]
    assert again.formats == part.formats and again.channel_names == part.channel_names
    if exact:
        assert same_bits(again.pixels, part.pixels)
    else:  # JPEG re-encodes: close, not equal
        np.testing.assert_allclose(again.pixels, part.pixels, atol=4 / 255)
    (sa,), (sb,) = specs(src), specs(dst)
    assert sb.format == sa.format


def test_png_gets_new_colour_space(tmp_path, rng):
    src, dst = tmp_path / "in.png", tmp_path / "out.png"
    write_with_oiio(src, [(rgb_spec(8, 8, "uint8", ("R", "G", "B")), rng.uniform(0, 1, (8, 8, 3)).astype(np.float32))])
    rio.write_image(dst, rio.read_image(src), color_interop_id="srgb_rec709_scene")
    assert rio.detected_space(specs(dst)[0])[0] == "srgb_rec709_scene"


# --- streaming ----------------------------------------------------------------------------------


def _scanline_exr(path, *, tiled=False):
    """RGBA half + Z float, an offset data window, 70 rows (not a multiple of the band)."""
    rng = np.random.default_rng(7)
    w, h = 24, 70
    spec = oiio.ImageSpec(w, h, 5, "half")
    spec.channelnames = ("R", "G", "B", "A", "Z")
    spec.channelformats = (oiio.HALF,) * 4 + (oiio.FLOAT,)
    spec.x, spec.y = 3, -5
    spec.attribute("compression", "zip")
    spec.attribute("chromaticities", oiio.TypeDesc("float[8]"), (0.64, 0.33, 0.3, 0.6, 0.15, 0.06, 0.3127, 0.329))
    if tiled:
        spec.tile_width = spec.tile_height = 16
    pixels = (rng.random((h, w, 5)) * 8).astype(np.float32)
    pixels[..., :4] = pixels[..., :4].astype(np.float16)
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), spec) and out.write_image(pixels) and out.close()
    return pixels


def _double_rgb(band):
    band[..., :3] *= 2


def test_stream_equals_read_relight_write(tmp_path):
    src = tmp_path / "in.exr"
    _scanline_exr(src)
    fmt, specs = rio.read_header(src)
    assert rstream.streamable(fmt, specs)
    rstream.stream_image(src, tmp_path / "s.exr", _double_rgb, color_interop_id="lin_rec709_scene", rows=16)
    image = rio.read_image(src)
    _double_rgb(image.parts[0].pixels)
    rio.write_image(tmp_path / "w.exr", image, color_interop_id="lin_rec709_scene")
    streamed, whole = rio.read_image(tmp_path / "s.exr").parts[0], rio.read_image(tmp_path / "w.exr").parts[0]
    np.testing.assert_array_equal(streamed.pixels, whole.pixels)
    assert streamed.formats == whole.formats == ("half",) * 4 + ("float",)
    assert (streamed.spec.x, streamed.spec.y) == (3, -5)
    # Rec.709 chromaticities describe lin_rec709_scene: kept beside it (relight/files/headers.py)
    assert streamed.spec.getattribute("chromaticities") == whole.spec.getattribute("chromaticities") is not None
    assert streamed.spec.getattribute("colorInteropID") == "lin_rec709_scene"
    assert streamed.spec.getattribute("compression") == "zip"


def test_a_float_frame_held_whole_or_streamed_is_relit_to_the_same_bits(tmp_path, monkeypatch):
    """An uncompressed float frame goes whole through the OpenEXR bindings, a ZIP one (threads to spare)
    band by band through OpenImageIO: one product (relight.maths.float_product) on planes and on
    interleaved views, the same bits, NaN and Inf kept."""
    from relight.files import exr
    from relight.files.pipeline import Planner, relight_file
    from relight.files.task import Task
    from relight.request import RelightRequest

    if oiio.get_int_attribute("exr_threads") == 1:
        pytest.skip("with one thread every frame goes whole through the bindings")
    px = (np.random.default_rng(3).random((37, 70, 3)) * 4).astype(np.float32)
    px[3, 4, 1], px[5, 6, 0] = np.nan, np.inf
    whole = []
    real = exr.relight_file
    monkeypatch.setattr(exr, "relight_file", lambda src, *a, **k: whole.append(Path(src).name) or real(src, *a, **k))
    planner = Planner(RelightRequest("D65", "A", method="bilinear").checked(files=False))
    out = {}
    for comp in ("none", "zip"):
        spec = oiio.ImageSpec(70, 37, 3, "float")
        spec.attribute("compression", comp)
        src = tmp_path / f"{comp}.exr"
        o = oiio.ImageOutput.create(str(src))
        assert o.open(str(src), spec) and o.write_image(px) and o.close()
        relight_file(Task(0, src, tmp_path / f"{comp}.out.exr"), planner)
        out[comp] = rio.read_image(tmp_path / f"{comp}.out.exr").parts[0].pixels
    assert whole == ["none.exr"]
    assert np.array_equal(out["none"].view(np.uint32), out["zip"].view(np.uint32))
    assert np.array_equal(out["none"][3, 4].view(np.uint32), px[3, 4].view(np.uint32))  # the pixel as it was
    assert not np.allclose(out["none"][0, 0], px[0, 0])  # and the others relit


def test_a_dwaa_frame_held_whole_is_written_lossless_without_its_dwa_level(tmp_path):
    """With one thread a compressed frame goes whole through the OpenEXR bindings; a lossy DWAA input is
    written ZIP (the header policy) and, as OpenImageIO's writer does, without ``dwaCompressionLevel``."""
    import OpenEXR

    from relight.files.pipeline import Planner, relight_file
    from relight.files.task import Task
    from relight.request import RelightRequest

    src = tmp_path / "dwaa.exr"
    spec = oiio.ImageSpec(64, 48, 3, "float")
    spec.attribute("compression", "dwaa:45")
    o = oiio.ImageOutput.create(str(src))
    assert o.open(str(src), spec) and o.write_image(np.full((48, 64, 3), 0.5, np.float32)) and o.close()
    assert "dwaCompressionLevel" in OpenEXR.File(str(src), header_only=True).header()
    threads = oiio.get_int_attribute("exr_threads")
    oiio.attribute("exr_threads", 1)
    try:
        relight_file(Task(0, src, tmp_path / "out.exr"), Planner(RelightRequest("D65", "A").checked(files=False)))
    finally:
        oiio.attribute("exr_threads", threads)
    header = OpenEXR.File(str(tmp_path / "out.exr"), header_only=True).header()
    assert header["compression"] == OpenEXR.ZIP_COMPRESSION and "dwaCompressionLevel" not in header


def test_a_frame_too_large_to_hold_whole_under_an_address_space_limit_streams():
    """A service worker's address-space limit: a frame goes whole only while it fits in half of it."""
    import subprocess
    import sys

    code = (
        "import resource, OpenImageIO as oiio\n"
        "from relight.files.backends import fits_whole\n"
        "small, big = oiio.ImageSpec(3840, 2160, 3, 'float'), oiio.ImageSpec(12288, 6480, 4, 'float')\n"
        "print(fits_whole(small), fits_whole(big))\n"
        "resource.setrlimit(resource.RLIMIT_AS, (2 << 30, resource.getrlimit(resource.RLIMIT_AS)[1]))\n"
        "print(fits_whole(small), fits_whole(big))\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    assert res.stdout.split() == ["True", "True", "True", "False"]  # 1.66 GB held whole: over 1 GiB


def test_the_library_is_quiet_while_any_thread_reads_and_heard_again_after():
    """Two threads' quiet spells overlapping (A in, B in, A out, B out): the outputs come back only when the
    last leaves, and they are the real ones."""
    import os
    import sys
    import threading

    from relight.files.luminance_chroma import quiet_library

    before, out = os.fstat(1), sys.stdout
    a_in, b_in, a_out = threading.Event(), threading.Event(), threading.Event()
    seen = {}

    def a():
        with quiet_library():
            a_in.set()
            b_in.wait(10)
        a_out.set()

    def b():
        a_in.wait(10)
        with quiet_library():
            b_in.set()
            a_out.wait(10)
            seen["quiet after A left"] = sys.stdout is not out and os.fstat(1).st_ino != before.st_ino

    threads = [threading.Thread(target=a), threading.Thread(target=b)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(20)
    assert seen == {"quiet after A left": True}
    assert sys.stdout is out and (os.fstat(1).st_dev, os.fstat(1).st_ino) == (before.st_dev, before.st_ino)


@pytest.mark.parametrize("pixel_type", ["half", "float"])
def test_a_truncated_frame_held_whole_is_one_clear_error(tmp_path, capfd, pixel_type):
    """An uncompressed frame goes whole through the OpenEXR bindings, which print a damaged file's warnings
    and leave its pixels out: relight says it in one line, the library says nothing, nothing is left."""
    from relight.errors import InputError
    from relight.files.pipeline import Planner, relight_file
    from relight.files.task import Task
    from relight.request import RelightRequest

    spec = oiio.ImageSpec(64, 48, 3, pixel_type)
    spec.attribute("compression", "none")
    good, bad = tmp_path / "good.exr", tmp_path / "bad.exr"
    o = oiio.ImageOutput.create(str(good))
    assert o.open(str(good), spec) and o.write_image(np.full((48, 64, 3), 0.5, np.float32)) and o.close()
    bad.write_bytes(good.read_bytes()[: good.stat().st_size * 2 // 3])
    planner = Planner(RelightRequest("D65", "A").checked(files=False))
    capfd.readouterr()
    with pytest.raises(InputError) as info:
        relight_file(Task(0, bad, tmp_path / "out.exr"), planner)
    assert str(info.value) == f"{bad}: damaged or truncated EXR: the OpenEXR library cannot read its pixels"
    assert capfd.readouterr() == ("", "")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.exr", "good.exr"]


def test_stream_failure_leaves_nothing(tmp_path):
    src = tmp_path / "in.exr"
    _scanline_exr(src)

    def fail_late(band, calls=[]):  # noqa: B006 - counts the calls
        calls.append(1)
        if len(calls) == 3:
            raise RuntimeError("injected")

    with pytest.raises(RuntimeError):
        rstream.stream_image(src, tmp_path / "out.exr", fail_late, rows=16)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.exr"]
    with pytest.raises(rio.OutputExists):
        rstream.stream_image(src, src, _double_rgb)


@needs_samples
def test_only_single_scanline_parts_stream(tmp_path):
    _scanline_exr(tmp_path / "t.exr", tiled=True)
    assert not rstream.streamable(*rio.read_header(tmp_path / "t.exr"))
    for sample in ("ScanLines_Carrots.exr", "Chromaticities_Rec709.exr"):
        assert rstream.streamable(*rio.read_header(SAMPLES / sample))


# --- colour tags per part, links, names in messages, headers ---------------------------------------


def test_colour_tags_per_part(tmp_path, rng):
    src, dst = tmp_path / "in.exr", tmp_path / "out.exr"
    multipart_file(src, rng)
    image = rio.read_image(src)
    for part in image.parts:
        part.spec.attribute("colorInteropID", "data")
    rio.write_image(dst, image, color_interop_id=["lin_ap1_scene", None, None])
    assert [s.getattribute("colorInteropID") for s in specs(dst)] == ["lin_ap1_scene", "data", "data"]
    with pytest.raises(rio.WriteError, match="2 colour tags for 3 parts"):
        rio.write_image(tmp_path / "bad.exr", image, color_interop_id=["a", "b"])


def test_a_link_is_written_through(tmp_path, rng):
    src = tmp_path / "in.exr"
    carrots_like(src, rng)
    (tmp_path / "real").mkdir()
    target = tmp_path / "real" / "out.exr"
    target.write_bytes(b"old")
    link = tmp_path / "out.exr"
    link.symlink_to(target)
    assert rio.through_links(link) == target and rio.through_links(src) == src
    with pytest.raises(rio.OutputExists, match="already exists"):
        rio.write_image(link, rio.read_image(src))
    rio.write_image(link, rio.read_image(src), overwrite=True)
    assert link.is_symlink() and rio.read_image(target).parts[0].channel_names == ("R", "G", "B", "A")


def test_the_input_as_output_is_named_so(tmp_path, rng):
    src = tmp_path / "in.exr"
    carrots_like(src, rng)
    with pytest.raises(rio.OutputExists, match="the output is the input"):
        rio.write_image(src, rio.read_image(src))


def test_openimageio_messages_name_the_output_not_the_temporary():
    message = 'Could not open "shots/.plate.1001.0badcafe.tmp.exr" (No space left on device)'
    assert rcommit.hide_temporaries(message) == ('Could not open "shots/plate.1001.exr" (No space left on device)')


def test_output_format():
    assert rio.output_format("a/b.exr") == "openexr" and rio.output_format("x.JPG") == "jpeg"
    with pytest.raises(rio.WriteError, match=r"o\.exr\.partial: no image format has the extension '\.partial'"):
        rio.output_format("o.exr.partial")


def test_straight_alpha_is_read_and_written_as_stored(tmp_path):
    """PNG alpha is straight: read as stored (OpenImageIO would premultiply), written back so, exactly."""
    src, dst = tmp_path / "in.png", tmp_path / "out.png"
    pixels = np.array([[[1.0, 0.5, 0.2, 0.5], [0.8, 0.4, 0.0, 0.0]]], np.float32)
    spec = rgb_spec(2, 1, "uint8", ("R", "G", "B", "A"))
    spec.attribute("oiio:UnassociatedAlpha", 1)  # these values are straight already: stored as given
    write_with_oiio(src, [(spec, pixels)])
    image = rio.read_image(src)
    np.testing.assert_allclose(image.parts[0].pixels, np.round(pixels * 255) / 255)  # not multiplied by alpha
    rio.write_image(dst, image)
    (a,), (b,) = native_channels(src), native_channels(dst)
    assert all(same_bits(a[n], b[n]) for n in a)


def test_read_layout_tells_parts_from_mip_levels(tmp_path, rng):
    src = tmp_path / "in.exr"
    multipart_file(src, rng)
    fmt, subimages = rio.read_layout(src)
    assert fmt == "openexr" and [s.index for s in subimages] == [0, 1, 2]
    assert [s.levels for s in subimages] == [[(40, 24)]] * 3
    assert subimages[0].spec.getattribute("name") == "beauty"
