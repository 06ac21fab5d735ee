"""``relight light IMAGE``: the light of a plate (a chart, a region, an estimate); and ``apply --from chart``.

The image is read with relight's reader (:func:`relight.files.io.read_image`; its first part, its first R, G, B
layer), its colour space found as ``relight apply`` finds it (``--input-space``, else the metadata, else
the format's default) and converted into the working space; :func:`relight.light.measure` does the rest.
For ``relight apply --from chart|region:...|estimate[:METHOD]`` the light is measured once, on the first
input (the first frame of a sequence), and that light relights every input: a sequence shot under one
light gets one light, and a frame where the chart is hidden does not fail.
"""

from __future__ import annotations

import json
import os
import sys

from relight.errors import OutputExists, UsageError, WriteError, safe_text
from relight.files.plate import plate_light


def how_of(args) -> str:
    """The ``how`` of :func:`relight.light.measure` from ``--chart``, ``--region`` or ``--estimate``."""
    if args.region is not None:
        return f"region:{args.region}"
    if args.estimate is not None:
        return "estimate" + (f":{args.estimate}" if args.estimate else "")
    return "chart"


def summary(path, reading, space: str) -> list[str]:
    """The human summary of a reading: the light, its CCT, what the method found."""
    where = {"chart": "the chart", "region": "the region"}.get(reading.source, reading.source)
    lines = [
        f"{safe_text(path)}: light from {where}: {reading.triple()} ({space}, Y = 1)",
        f"  xy {reading.xy[0]:.4f},{reading.xy[1]:.4f}  CCT {reading.cct:.0f} K  Duv {reading.duv:+.4f}",
    ]
    d = reading.details
    if reading.chart is not None:
        corners = " ".join(f"{x:.0f},{y:.0f}" for x, y in reading.chart.corners)
        lines.append(f"  chart at {corners} (top-left, top-right, bottom-right, bottom-left)")
        lines.append(
            f"  patches: ΔE00 mean {d['delta_e00_mean']:.2f}, max {d['delta_e00_max']:.2f} against "
            f"{reading.chart.reference_name} under D65 (white-balanced with Bradford); neutral patches "
            f"agree within {100 * d['neutral_spread_luminance']:.1f}% and {d['neutral_spread_deg']:.2f}°"
        )
    elif reading.source == "region":
        lines.append(
            f"  region {','.join(map(str, d['region']))}: {d['pixels']} pixels, colours within "
            f"{d['spread_deg_p95']:.2f}° (95th percentile), level spread {100 * d['spread_luminance']:.1f}%"
        )
    else:
        lines.append(f"  confidence {d['confidence']:.2f} (the estimators agree within {d['agreement_deg']:.1f}°)")
    return lines


def sheet_image(pixels, reading):
    """8-bit BGR: the plate (sRGB, exposed as the detector sees it) with the chart (each patch's read part,
    red where rejected) or the region outlined, and the light's CCT."""
    import cv2
    import numpy as np

    from ..light.chart import encoded_copy, patch_quads
    from ..light.reference import outline_mm

    bright = pixels.max(axis=-1)
    bright = bright[np.isfinite(bright) & (bright > 0)]
    img = encoded_copy(pixels, 1.0 / float(np.percentile(bright, 99)) if bright.size else 1.0)
    width = max(1, round(max(img.shape[:2]) / 600))
    green, red = (60, 220, 60), (40, 40, 230)
    if reading.chart is not None:
        corners = reading.chart.corners.astype(np.float32)
        cv2.polylines(img, [np.round(corners).astype(np.int32)], True, green, 2 * width, cv2.LINE_AA)
        h = cv2.getPerspectiveTransform(outline_mm().astype(np.float32), corners)
        for quad, flag in zip(patch_quads(h), reading.chart.flags, strict=True):
            cv2.polylines(img, [np.round(quad).astype(np.int32)], True, red if flag else green, width, cv2.LINE_AA)
    elif reading.source == "region":
        x, y, w, h = reading.details["region"]
        cv2.rectangle(img, (x, y), (x + w - 1, y + h - 1), green, 2 * width, cv2.LINE_AA)
    text = f"{reading.source}: CCT {reading.cct:.0f} K, Duv {reading.duv:+.4f}"
    cv2.putText(img, text, (10, 30 * width), cv2.FONT_HERSHEY_SIMPLEX, 0.6 * width, (255, 255, 255), width, cv2.LINE_AA)
    return img


def write_sheet(path: str, pixels, reading, *, overwrite: bool) -> None:
    """:func:`sheet_image` as a PNG, written whole or not at all."""
    import cv2

    if not path.lower().endswith(".png"):
        raise UsageError(f"--sheet {path!r}: the sheet is a PNG file")
    if os.path.exists(path) and not overwrite:
        raise OutputExists(f"{path}: exists; pass --overwrite to replace it")
    img = sheet_image(pixels, reading)
    tmp = f"{path}.tmp-{os.getpid()}.png"
    try:
        if not cv2.imwrite(tmp, img):
            raise WriteError(f"{path}: the sheet could not be written")
        os.replace(tmp, path)
    except OSError as exc:
        raise WriteError(f"{path}: {exc.strerror or exc}") from None
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def cmd_light(args) -> int:
    """Print the light of a plate (a summary, or one JSON object with --json); --sheet draws what was read."""
    how = how_of(args)
    if args.sheet and os.path.exists(args.sheet) and not args.overwrite:
        raise OutputExists(f"{args.sheet}: exists; pass --overwrite to replace it")
    reading, pixels = plate_light(args.input, how, space=args.space, input_space=args.input_space, config=args.config,
                                  part=args.part, layer=args.layer)  # fmt: skip
    if args.json:
        print(json.dumps({"image": safe_text(args.input), "space": args.space, **reading.to_json()}))
    else:
        print("\n".join(summary(args.input, reading, args.space)))
    for note in reading.warnings:
        print(f"relight: warning: {safe_text(note)}", file=sys.stderr)
    if args.sheet:
        write_sheet(args.sheet, pixels, reading, overwrite=args.overwrite)
    return 0


def light_for_apply(args, check_request):
    """``--from chart|region:...|estimate[:METHOD]`` of ``relight apply``: the light measured on the first
    input, as an r,g,b triple in the working space; what was measured goes to stderr. ``check_request``
    (:func:`relight.cli.files.request_of`) checks the rest of the request first, before a file is read."""
    import argparse

    from relight.batch.frames import tasks

    from ..light import check_how
    from ..methods import get as get_method
    from ..methods.chart import NEEDS_CHART, Chart

    kind, _ = check_how(args.source)
    try:
        needs_chart = get_method(args.method).needs == "chart"  # chart-fit: fitted on this chart (issue 23)
    except ValueError:  # an unknown method: check_request names it
        needs_chart = False
    if needs_chart and kind != "chart":
        raise UsageError(f"{get_method(args.method).name} {NEEDS_CHART}")
    rest = {"source": "D65", "method": "bilinear" if needs_chart else args.method}
    check_request(argparse.Namespace(**{**vars(args), **rest}))  # the rest of the request first
    todo, is_batch = tasks(args.inputs, args.output, args.frames)
    first = todo[0].source
    reading, _ = plate_light(first, args.source, space=args.space, input_space=args.input_space, config=args.config)
    also = f", used for all {len(todo)} inputs" if is_batch and len(todo) > 1 else ""
    if not getattr(args, "quiet", False):
        print(
            f"relight: old light from {reading.source} of {safe_text(first)}{also}: {reading.triple()} "
            f"(CCT {reading.cct:.0f} K, Duv {reading.duv:+.4f})",
            file=sys.stderr,
        )
    for note in reading.warnings:
        print(f"relight: warning: {safe_text(note)}", file=sys.stderr)
    if needs_chart:
        args.chart = Chart.of(reading)
    return tuple(float(v) for v in reading.rgb)
