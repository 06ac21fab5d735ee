"""EXR files OpenImageIO's float path cannot relight exactly: exact 32-bit integers and deep data.

- **Exact integers.** OpenImageIO converts every channel through float32 when a part mixes 32-bit
  integer channels (renderer object IDs, Cryptomatte-style hashes) with half or float ones, so an ID
  above 2**24 would change. The OpenEXR bindings (``import OpenEXR``) read and write each channel in its
  own type: uint32 IDs, half and float channels come back bit for bit.
- **Deep data.** Each pixel holds its own number of samples. The colour channels of every sample are
  relit by the plan's matrix; the sample counts and every other channel (A, Z, ZBack, IDs, ...) are
  written back as they were read. A file whose parts are all deep goes through OpenImageIO's
  ``DeepData``, which holds each channel in its own type (12 bytes a sample for RGBA half + Z float);
  the bindings hold every pixel's samples as numpy arrays of their own and are used only for files that
  mix deep and flat parts. On a 1920x1080 file of 3.1 million samples the whole ``relight apply`` peaks
  at 278 MiB through DeepData, and at 2486 MiB when a flat part beside it sends the file through the
  bindings (``benchmarks/bench_files.py --deep``).

Every part of the file is relit (scanline or tiled, flat or deep); the header of each part is kept, with
the colour-space and ``relight:*`` attributes changed by exactly the rule of
:func:`relight.files.io.write_image` (the same function decides). The bindings hold no MIP levels, so a
MIP-mapped file is left to :mod:`relight.files.io` (:func:`handles` says no).

The output is written inside :func:`relight.files.commit.commit` (temporary file, fsync, rename): the bindings
write through a Python file object, so a full disk is the ``OSError`` of that write (``No space left on
device``), at once; OpenImageIO's deep writer fails at once too, and ``commit`` names the reason.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from relight.errors import InputError, UnsupportedInput, WriteError, safe_text
from relight.files.metadata import INT32_TYPES, channel_formats

__all__ = ["handles", "reason", "relight_file"]

ROWS = 64  # rows relit at a time in a flat part: one band of float32 colour, not the whole part

# OpenImageIO's names for standard EXR attributes, where they differ (OIIO's exrinput.cpp table).
_EXR_NAMES = {
    "Copyright": "owner",
    "ImageDescription": "comments",
    "DateTime": "capDate",
    "XResolution": "xDensity",
    "ExposureTime": "expTime",
    "FNumber": "aperture",
    "FocusDistance": "focus",
    "FramesPerSecond": "framesPerSecond",
    "PixelAspectRatio": "pixelAspectRatio",
    "GPS:Longitude": "longitude",
    "GPS:Latitude": "latitude",
    "GPS:Altitude": "altitude",
    "Exif:ISOSpeedRatings": "isoSpeed",
    "smpte:KeyCode": "keyCode",
    "smpte:TimeCode": "timeCode",
    "openexr:lineOrder": "lineOrder",
}


def _mixes_ints(spec) -> bool:
    formats = set(channel_formats(spec))
    return bool(formats & set(INT32_TYPES)) and not formats <= set(INT32_TYPES)


def reason(format_name: str, specs: list) -> str | None:
    """Why this file takes this module's exact path ("deep data", "32-bit integer channels beside half or
    float channels"), or None when OpenImageIO's float path relights it exactly."""
    if format_name != "openexr":
        return None
    if any(s.deep for s in specs):
        return "deep data"
    if any(_mixes_ints(s) for s in specs):
        return "32-bit integer channels beside half or float channels"
    return None


def handles(format_name: str, specs: list) -> bool:
    """Whether :func:`relight_file` is the exact path for this file: an EXR with deep parts or with 32-bit
    integer channels beside half/float ones, and no MIP levels (which the bindings cannot write; a deep
    MIP-mapped file is refused by :mod:`relight.files.io`, a flat one kept exact there up to 2**24)."""
    if reason(format_name, specs) is None:
        return False
    subimages = specs[0].getattribute("oiio:subimages") or 1
    return len(specs) == subimages  # one spec per part: no MIP levels


def _read_bindings(src: Path):
    import OpenEXR
    import OpenImageIO as oiio

    from relight.files.luminance_chroma import quiet_library

    threads = max(1, oiio.get_int_attribute("exr_threads") or os.cpu_count() or 1)  # the pool's share
    try:
        with quiet_library():  # a damaged file's warnings: the one line the user gets is relight's
            return OpenEXR.File(str(src), separate_channels=True, num_threads=threads)
    except (RuntimeError, ValueError, OSError) as exc:  # the bindings' errors for a damaged file
        raise InputError(f"{src}: damaged or truncated EXR: cannot read pixels: {safe_text(exc, limit=300)}") from None


def _values_differ(a, b) -> bool:
    try:
        return bool(np.any(np.asarray(a) != np.asarray(b)))
    except (TypeError, ValueError):
        return a != b


def _edit_header(header: dict, spec, color_interop_id, attributes) -> None:
    """Change the part's header as :func:`relight.files.io.write_image` changes an OpenImageIO spec."""
    from relight.files.io import Part, _output_spec

    before = {a.name: a.value for a in spec.extra_attribs}
    after = {a.name: a.value for a in _output_spec(Part(spec, None), color_interop_id, attributes).extra_attribs}
    for name in before.keys() - after.keys():
        if not name.startswith("oiio:"):  # OpenImageIO's own, never in the file
            header.pop(_EXR_NAMES.get(name, name), None)
    for name, value in after.items():
        if name == "DateTime" and not value:
            continue  # the header policy's "no capDate": the bindings add none
        if name == "compression":
            value = _bindings_compression(value)
        if not name.startswith("oiio:") and (name not in before or _values_differ(before[name], value)):
            header[_EXR_NAMES.get(name, name)] = value
    if not str(after.get("compression", "")).startswith("dwa"):  # a DWA input written otherwise: no DWA level
        header.pop("dwaCompressionLevel", None)


def _bindings_compression(name: str):
    """OpenImageIO's compression name (``zip``, ``dwaa:45``) as the bindings' enum."""
    import OpenEXR

    base = name.partition(":")[0].upper()
    return getattr(OpenEXR, f"{'NO' if base == 'NONE' else base}_COMPRESSION")  # the bindings say NO_COMPRESSION


def _relight_flat(channels: dict, names: list[str], recipe, where: str, watch=None) -> None:
    arrays = [channels[n].pixels for n in names]
    if len({a.shape for a in arrays}) != 1:
        raise UnsupportedInput(f"{where}: colour channels {', '.join(names)} are sampled differently")
    if _relight_by_matrix(arrays, recipe, watch):
        return
    height = arrays[0].shape[0]
    step = ROWS if recipe.any_shape else height  # a light map is an image of the part's size
    with np.errstate(over="ignore", invalid="ignore"):  # float -> half overflows to Inf, as OpenImageIO's
        for y in range(0, height, step):
            band = np.stack([a[y : y + step] for a in arrays], axis=-1).astype(np.float32)
            recipe.apply(band, [0, 1, 2], watch)
            for k, a in enumerate(arrays):
                a[y : y + step] = band[..., k]


def _relight_by_matrix(arrays: list, recipe, watch=None) -> bool:
    """Colour planes all half or all float relit by one matrix in their own type, in place, with no
    interleaved copy (:mod:`relight.maths.half_product`: one rounding; :mod:`relight.maths.float_product`);
    False for anything else."""
    kind = arrays[0].dtype
    if getattr(recipe, "matrix", None) is None or not recipe.any_shape or kind not in (np.float16, np.float32):
        return False
    if any(a.dtype != kind for a in arrays):  # half beside float: relit in a float32 band
        return False
    if kind == np.float32:
        from relight.maths.float_product import relight_float_channels

        relight_float_channels(arrays, recipe.matrix, watch=watch)
        return True
    from relight.maths.half_product import relight_half_channels

    over = relight_half_channels(*arrays, recipe.matrix)
    if watch is not None:
        watch.pixels += over
        watch.total += arrays[0].size
    return True


def _sample_counts(objs: np.ndarray) -> np.ndarray:
    return np.fromiter((0 if s is None else s.size for s in objs), np.int64, count=objs.size)


def _relight_deep(channels: dict, names: list[str], recipe, where: str, watch=None) -> None:
    """Every sample's colour in one (1, N, 3) array, relit, split back into the pixels' own arrays."""
    if not recipe.any_shape:
        raise UnsupportedInput(f"{where}: deep samples cannot be relit by an image-map light")
    pixels = [channels[n].pixels.reshape(-1) for n in names]  # object arrays: a sample array or None
    counts = [_sample_counts(objs) for objs in pixels]
    for name, other in zip(names[1:], counts[1:], strict=True):
        if not np.array_equal(other, counts[0]):
            raise InputError(f"{where}: channel {safe_text(name)} has other sample counts than {names[0]}")
    filled = np.flatnonzero(counts[0])
    if not filled.size:
        return
    rgb = np.empty((1, int(counts[0].sum()), 3), np.float32)
    for k, objs in enumerate(pixels):
        rgb[0, :, k] = np.concatenate(objs[filled].tolist())
    recipe.apply(rgb, [0, 1, 2], watch)
    ends = np.cumsum(counts[0][filled])
    cuts = list(map(slice, (ends - counts[0][filled]).tolist(), ends.tolist()))  # each pixel's samples
    with np.errstate(over="ignore", invalid="ignore"):
        for k, objs in enumerate(pixels):
            relit = rgb[0, :, k].astype(objs[filled[0]].dtype)
            objs[filled] = np.fromiter(map(relit.__getitem__, cuts), dtype=object, count=filled.size)


def _deep_counts(deep) -> list[int]:
    return [deep.samples(p) for p in range(deep.pixels)]


def _relight_deep_data(deep, idx: list[int], recipe, where: str, watch=None) -> None:
    """The samples of channels ``idx`` of an OpenImageIO ``DeepData``, relit in one (1, N, 3) array.

    OpenImageIO's Python ``DeepData`` reads and writes one sample at a time; the values go through
    Python floats (exact for half and float) and back into each channel's own type."""
    if not recipe.any_shape:
        raise UnsupportedInput(f"{where}: deep samples cannot be relit by an image-map light")
    counts = _deep_counts(deep)
    total = sum(counts)
    if not total:
        return
    rgb = np.empty((1, total, 3), np.float32)
    for k, c in enumerate(idx):
        get = deep.deep_value
        samples = (get(p, c, s) for p, n in enumerate(counts) for s in range(n))
        rgb[0, :, k] = np.fromiter(samples, np.float32, count=total)
    recipe.apply(rgb, [0, 1, 2], watch)
    for k, c in enumerate(idx):
        relit = rgb[0, :, k]
        put, values = deep.set_deep_value, (v for at in range(0, total, 65536) for v in relit[at : at + 65536].tolist())
        for p, n in enumerate(counts):
            for s in range(n):
                put(p, c, s, next(values))


def _watch(spec, idx, watch):
    """``watch`` for a colour triple with a half channel (the only type relit values can overflow), else None."""
    formats = channel_formats(spec)
    return watch if any(formats[i] == "half" for i in idx) else None


def _relight_all_deep(src: Path, path: Path, specs: list, work: list, overwrite, tags, attributes, allow, on_written):
    """A file of deep parts only, through OpenImageIO's deep API (compact, each channel in its type)."""
    from relight.files.outputs import Overflow, verdict

    watch = Overflow()
    from relight.files.commit import commit
    from relight.files.io import Part, _oiio_error, _open, _output_spec, _writer

    inp = _open(src)
    try:
        datas = []
        for k, job in enumerate(work):
            deep = inp.read_native_deep_image(k, 0)
            if deep is None:
                raise InputError(
                    f"{src}: damaged or truncated EXR: cannot read the deep samples of part {k}: {_oiio_error(inp)}"
                )
            if job is not None:
                recipe, groups = job
                for idx in groups:
                    _relight_deep_data(deep, list(idx), recipe, f"{src} (part {k})", _watch(specs[k], idx, watch))
            datas.append(deep)
    finally:
        inp.close()
    note = verdict(watch.losses(), allow, path)  # refused before anything is written
    out_specs = [_output_spec(Part(s, None), tag, attributes) for s, tag in zip(specs, tags, strict=True)]

    def write(tmp: Path) -> None:
        out = _writer(path)
        try:
            many = len(out_specs) > 1
            if not (out.open(str(tmp), tuple(out_specs)) if many else out.open(str(tmp), out_specs[0], "Create")):
                raise WriteError(f"{path}: cannot create: {_oiio_error(out)}")
            for k, (spec, deep) in enumerate(zip(out_specs, datas, strict=True)):
                if k and not out.open(str(tmp), spec, "AppendSubimage"):
                    raise WriteError(f"{path}: cannot open part {k} for writing: {_oiio_error(out)}")
                if not out.write_deep_image(deep):
                    raise WriteError(f"{path}: cannot write part {k}: {_oiio_error(out)}")
            if not out.close():
                raise WriteError(f"{path}: cannot finish the file: {_oiio_error(out)}")
        finally:
            out.close()

    commit(path, overwrite, write, expected=src.stat().st_size, on_written=on_written)
    return note


def relight_file(
    src: str | os.PathLike,
    dst: str | os.PathLike,
    specs: list,
    work: list,
    *,
    overwrite: bool = False,
    tags: list | None = None,
    attributes: dict | None = None,
    allow=(),
    on_written=None,
) -> str | None:
    """Relight the EXR ``src`` into ``dst``, atomically: through OpenImageIO's deep API when every part
    is deep, else through the OpenEXR bindings.

    ``specs`` are OpenImageIO's specs of the parts (:func:`relight.files.io.read_header`); ``work`` has one
    entry per part: ``(recipe, groups)`` (a :class:`relight.files.pipeline.Recipe` and the channel-index
    triples it relights, as in the spec) or None for a part copied as it is. ``tags`` are the parts'
    colour tags and ``attributes`` the extra attributes, as :func:`relight.files.io.write_image` takes them.
    Only for files :func:`handles` accepts. Raises what :func:`relight.files.io.write_image` raises for
    ``dst``, :class:`~relight.errors.InputError` for a ``src`` the bindings cannot read. Half colour relit
    past 65504 is a loss (:mod:`relight.files.outputs`): refused unless ``allow`` has ``overflow``; returns the
    note naming it, or None. ``on_written`` goes to :func:`relight.files.commit.commit`.
    """
    from relight.files.commit import commit, exists_error
    from relight.files.outputs import Overflow, verdict

    src, path = Path(src), Path(dst)
    if os.path.lexists(path) and not overwrite:
        raise exists_error(path, src)
    tags = [None] * len(specs) if tags is None else tags
    if all(spec.deep for spec in specs):
        return _relight_all_deep(src, path, specs, work, overwrite, tags, attributes, allow, on_written)
    first = next((job[0] for job in work if job), None)
    checkpoint = getattr(first, "checkpoint", None) or (lambda: None)  # where a cancelled service job stops
    exr, watch = _read_bindings(src), Overflow()
    checkpoint()
    if len(exr.parts) != len(specs):  # the bindings leave out the parts whose pixels they cannot decode
        read = f"reads {len(exr.parts)} of its {len(specs)} parts" if exr.parts else "cannot read its pixels"
        raise InputError(f"{src}: damaged or truncated EXR: the OpenEXR library {read}")
    for k, (part, spec, job, tag) in enumerate(zip(exr.parts, specs, work, tags, strict=True)):
        if job is not None:
            recipe, groups = job
            relight = _relight_deep if spec.deep else _relight_flat
            for idx in groups:
                names = [spec.channelnames[i] for i in idx]
                relight(part.channels, names, recipe, f"{src} (part {k})", _watch(spec, idx, watch))
        _edit_header(part.header, spec, tag, attributes)
    note = verdict(watch.losses(), allow, path)  # refused before anything is written
    checkpoint()

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as stream:
            try:
                exr.write(stream)
            except OSError:
                raise  # the system's reason (No space left on device, ...): commit names the output
            except (RuntimeError, ValueError, TypeError) as exc:
                raise WriteError(f"{path}: the OpenEXR library cannot write it: {safe_text(exc, limit=300)}") from None
        from relight.files.headers import finish

        finish(tmp, src)  # the preview, made from the relit pixels

    commit(path, overwrite, write, expected=src.stat().st_size, on_written=on_written)
    return note
