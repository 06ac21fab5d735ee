"""The light from the plate, in the service's workers: ``POST /v1/light`` and ``/v1/relight?from=chart|...``.

:func:`light_job` reads an upload (held to the limits from its header first, as every job is:
:func:`relight_server.jobs.check_header`) and measures its light with :func:`relight.light.measure`, as
``relight light`` does (the image's first colour part, its colour space found as ``relight apply`` finds
it). :func:`relight_plate_job` measures the light of the uploaded plate, then relights that plate from
it, as ``relight apply --from chart`` does; with ``chart-fit`` the chart found goes into the request.
Errors are typed and scrubbed of the private paths (:func:`relight_server.jobs._typed`); a plate without
the light asked for is a :class:`relight.errors.LightNotMeasured` (422).
"""

from __future__ import annotations

import dataclasses

from relight.errors import LimitExceeded
from relight.request import RelightRequest

from . import jobs

#: Peak memory of a measurement per byte of the file's pixels decoded as float32: the image read whole, its
#: colour part converted into the working space, an 8-bit copy for the chart detector and the statistics'
#: temporaries. A conservative bound, as :data:`relight_server.jobs.WORKING_MEMORY` bounds a relight.
MEASURE_MEMORY = 4.0


def _check(src: str, expected_format: str) -> None:
    """The upload held to the limits from its header, and to the memory a measurement takes."""
    _, specs = jobs.check_header(src, expected_format, jobs._LIMITS)
    need, budget = int(jobs.decoded_bytes(specs) * MEASURE_MEMORY), jobs.imagesize_mb(jobs._LIMITS) << 20
    if need > budget:
        raise LimitExceeded(
            f"measuring the light of this file would take about {need >> 20} MiB; a worker allows {budget >> 20} MiB"
        )


def _measure(src: str, how: str, space: str, input_space: str | None, config: str | None, part=None, layer=None):
    from relight.files.plate import plate_light  # the reader `relight light` uses

    reading, pixels = plate_light(src, how, space=space, input_space=input_space, config=config, part=part,
                                  layer=layer)  # fmt: skip
    return reading, pixels.shape


def reading_json(reading, src: str) -> dict:
    """A reading as ``relight light --json`` prints it, its warnings scrubbed of the private path."""
    answer = reading.to_json()
    answer["warnings"] = [jobs._scrub(w, src) for w in answer["warnings"]]
    return answer


@jobs._typed
def light_job(
    src: str, expected_format: str, how: str, space: str, input_space: str | None, part=None, layer=None
) -> dict:
    """The light of the upload (of its part ``part`` and colour layer ``layer``; None: the first with
    colour): the reading's JSON plus the image's ``width`` and ``height`` (the pixels the coordinates of a
    region or of the chart's corners are in)."""
    _check(src, expected_format)
    reading, shape = _measure(src, how, space, input_space, None, part, layer)
    return {"width": int(shape[1]), "height": int(shape[0]), "space": space, **reading_json(reading, src)}


@jobs._typed
def relight_plate_job(
    src: str, dst: str, expected_format: str, request: RelightRequest, pixel_type: str | None, how: str
) -> dict:
    """Measure the upload's light by ``how``, then relight it from that light (``request`` was checked with
    a placeholder old light). The relight job's answer, with ``light``: the reading's JSON."""
    from relight.methods import get as get_method
    from relight.methods.chart import Chart

    _check(src, expected_format)
    reading, _ = _measure(src, how, request.space, request.input_space, request.config)
    chart = Chart.of(reading) if get_method(request.method).needs == "chart" else None
    measured = dataclasses.replace(request, source=reading.triple(), chart=chart).checked(files=False)
    result = jobs.relight_job.__wrapped__(src, dst, expected_format, measured, pixel_type)
    light = reading_json(reading, src)
    result["warnings"] = [*light["warnings"], *result["warnings"]]
    result["light"] = {k: light[k] for k in ("rgb", "xy", "cct", "duv", "source")}
    return result
