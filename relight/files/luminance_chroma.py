"""Luminance/chroma EXRs (``Y``, ``RY``, ``BY``; OpenEXR's ``RgbaYca``): read with the OpenEXR bindings and
made RGB, as OpenEXR's ``RgbaInputFile`` makes them, before the relight.

OpenImageIO refuses such files (its EXR reader has no sub-sampled channels), and the OpenEXR bindings
read the planes as they are stored (RY and BY at half resolution) without decoding them. This module
decodes them as ``ImfRgbaYca.cpp`` does: the chroma planes interpolated to full size (linearly between
the samples at even pixels, where OpenEXR's 27-tap filter is smoother), then ``R = (RY + 1) Y``,
``B = (BY + 1) Y``, ``G = (Y - R yw.r - B yw.b) / yw.g`` with ``yw`` the luminance row of the file's
chromaticities (Rec.709 when it has none); a file of ``Y`` alone is grey (R = G = B = Y). The result is an
RGB(A) half EXR with the file's header, which relight relights and writes as RGB: neither OpenImageIO nor
the OpenEXR bindings write sub-sampled channels, so a relit file cannot be written back as YC.
"""

from __future__ import annotations

import contextlib
import os
import sys
import threading
from pathlib import Path

import numpy as np

__all__ = ["decode", "is_luminance_chroma", "quiet_library", "rgb_copy"]

_REC709 = (0.64, 0.33, 0.30, 0.60, 0.15, 0.06, 0.3127, 0.3290)


def _parts(path):
    import OpenEXR

    try:
        with open(path, "rb") as f:
            if f.read(4) != b"\x76\x2f\x31\x01":  # not an EXR: the library is not asked
                return None
        with quiet_library():
            return OpenEXR.File(str(path), separate_channels=True, header_only=True).parts
    except Exception:  # OSError, the bindings' errors: not an EXR they read
        return None


def is_luminance_chroma(path) -> bool:
    """Whether ``path`` is a one-part luminance/chroma EXR: ``Y`` (with or without ``RY``, ``BY``) and no R, G, B."""
    parts = _parts(path)
    if not parts or len(parts) != 1:
        return False
    names = {c.name for c in parts[0].header["channels"]}
    return "Y" in names and not names & {"R", "G", "B"} and ({"RY", "BY"} <= names or not names & {"RY", "BY"})


def luminance_weights(chromaticities) -> np.ndarray:
    """``yw``: the Y row of the chromaticities' RGB -> XYZ matrix (OpenEXR's ``computeYw``, no adaptation)."""
    c = np.asarray(chromaticities, dtype=np.float64).reshape(4, 2)
    xyz = np.stack([c[:, 0] / c[:, 1], np.ones(4), (1 - c[:, 0] - c[:, 1]) / c[:, 1]], axis=1)
    primaries, white = xyz[:3].T, xyz[3]
    npm = primaries * np.linalg.solve(primaries, white)
    return npm[1]


def _upsample(plane: np.ndarray, h: int, w: int, xs: int, ys: int) -> np.ndarray:
    """A sub-sampled plane at full size: each sample at pixel (ys k, xs j), linear in between, edges held."""
    plane = np.asarray(plane, dtype=np.float64)
    x = np.arange(w) / xs
    y = np.arange(h) / ys
    cols = np.stack([np.interp(x, np.arange(plane.shape[1]), row) for row in plane])
    return np.stack([np.interp(y, np.arange(plane.shape[0]), cols[:, i]) for i in range(w)], axis=1)


def decode(channels: dict, chromaticities=None) -> dict:
    """{"R", "G", "B"} float32 planes from the bindings' ``Y``, ``RY``, ``BY`` channels (module docstring)."""
    y = np.asarray(channels["Y"].pixels, dtype=np.float64)
    h, w = y.shape
    if "RY" not in channels:
        return {c: y.astype(np.float32) for c in "RGB"}
    ry, by = (_upsample(channels[n].pixels, h, w, channels[n].xSampling, channels[n].ySampling) for n in ("RY", "BY"))
    yw = luminance_weights(chromaticities if chromaticities is not None else _REC709)
    with np.errstate(all="ignore"):
        r = (ry + 1.0) * y
        b = (by + 1.0) * y
        g = (y - r * yw[0] - b * yw[2]) / yw[1]
    grey = (ry == 0) & (by == 0)
    r, g, b = (np.where(grey, y, v) for v in (r, g, b))
    return {"R": r.astype(np.float32), "G": g.astype(np.float32), "B": b.astype(np.float32)}


_QUIET = {"lock": threading.Lock(), "depth": 0, "saved": None}


@contextlib.contextmanager
def quiet_library():
    """The OpenEXR library prints a damaged file's warnings and decoder errors on standard output and error:
    keep them off both (the error relight raises is the one line the user gets): the C library's and
    Python's (the bindings print through ``sys.stdout``). Threads share one quiet spell: the first in
    silences, the last out restores; C stdio's buffers are flushed on the way in (into the real outputs)
    and on the way out (into the null device)."""
    with _QUIET["lock"]:
        if not _QUIET["depth"]:
            _silence()
        _QUIET["depth"] += 1
    try:
        yield
    finally:
        with _QUIET["lock"]:
            _QUIET["depth"] -= 1
            if not _QUIET["depth"]:
                _restore()


def _flush_all() -> None:
    import ctypes

    sys.stdout.flush()
    sys.stderr.flush()
    ctypes.CDLL(None).fflush(None)  # C stdio's buffers (a redirected stdout is not line-buffered)


def _silence() -> None:
    import io

    _flush_all()
    _QUIET["saved"] = ([os.dup(1), os.dup(2)], sys.stdout, sys.stderr)
    with open(os.devnull, "wb") as null:
        os.dup2(null.fileno(), 1)
        os.dup2(null.fileno(), 2)
    sys.stdout, sys.stderr = io.StringIO(), io.StringIO()


def _restore() -> None:
    fds, sys.stdout, sys.stderr = _QUIET["saved"]
    _flush_all()  # what the library left in C stdio's buffers: into the null device
    for fd, copy in zip((1, 2), fds, strict=True):
        os.dup2(copy, fd)
        os.close(copy)


def _read(path):
    """The bindings' File with every channel decoded, or an :class:`~relight.errors.InputError`."""
    import OpenEXR

    from relight.errors import InputError, safe_text

    try:
        with quiet_library():
            f = OpenEXR.File(str(path), separate_channels=True)
    except Exception as exc:  # the bindings' RuntimeError for a damaged file
        raise InputError(f"{path}: damaged or truncated EXR: cannot read pixels: {safe_text(exc, limit=300)}") from None
    channels = f.parts[0].channels if f.parts else {}
    y = channels.get("Y")
    if (
        y is None
        or getattr(y, "pixels", None) is None
        or np.ndim(y.pixels) != 2
        or any(getattr(channels.get(n), "pixels", None) is None for n in ("RY", "BY") if n in channels)
    ):
        raise InputError(f"{path}: damaged or truncated EXR: the OpenEXR library decodes no Y, RY, BY pixels")
    return f


def rgb_copy(path, folder) -> Path:
    """The luminance/chroma EXR ``path`` decoded to RGB(A) half, header kept, written into ``folder``."""
    import OpenEXR

    f = _read(path)
    part = f.parts[0]
    header = dict(part.header)
    rgb = decode(part.channels, header.get("chromaticities"))
    channels = {c: OpenEXR.Channel(v.astype(np.float16)) for c, v in rgb.items()}
    for name, channel in part.channels.items():  # A and any other full-size channel, as they are
        if name not in ("Y", "RY", "BY") and channel.xSampling == channel.ySampling == 1:
            channels[name] = OpenEXR.Channel(channel.pixels)
    header.pop("channels", None)
    out = Path(folder) / f".{Path(path).stem}.rgb.exr"
    OpenEXR.File(header, channels).write(str(out))
    return out
