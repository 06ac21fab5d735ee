"""The light from the plate in the service: ``POST /v1/light``, and ``from=chart|region:...|estimate`` on
``/v1/relight`` (issue 23).

- ``POST /v1/light?how=chart|region:X,Y,W,H|estimate[:METHOD]``: the uploaded image's light, the JSON of
  ``relight light --json`` (rgb with Y = 1 in ``space``, xy, cct, duv, source, warnings, details: the
  chart's corners, patches and ΔE00, the region's spread, the estimators' answers) plus the image's
  ``width`` and ``height``.
- ``/v1/relight?from=chart`` (or ``region:...``, ``estimate[:METHOD]``): the old light measured on the
  uploaded plate in the worker (:func:`relight_server.light_jobs.relight_plate_job`); ``method=chart-fit``
  is fitted on the chart found. :func:`checked` checks such a request before the upload is read.

A plate without the light asked for (no chart found, a region outside the data window or of non-finite
pixels) is a 422 ``light-not-measured`` problem with one line, never a guess.
"""

from __future__ import annotations

import asyncio
import dataclasses
import time
from typing import Annotated

from fastapi import APIRouter, FastAPI, Query, Request

from relight.errors import UsageError

from . import light_jobs
from .problems import BUSY_ERRORS, UPLOAD_ERRORS, openapi_responses
from .uploads import Upload, receive_image

How = Annotated[
    str, Query(max_length=200, description="chart, region:X,Y,W,H (pixels of the data window) or estimate[:METHOD]")
]
Space = Annotated[str, Query(max_length=200, description="the working space of the light")]
InputSpace = Annotated[str | None, Query(max_length=200, description="the file's colour space")]
#: The old light a plate request is checked with until the worker has measured the real one.
PLACEHOLDER = "1,1,1"

LIGHT_ERRORS = (*UPLOAD_ERRORS, "light-not-measured", *BUSY_ERRORS)

router = APIRouter()


def plate_how(source: str) -> str | None:
    """``source`` when it asks for the light of the plate (chart, region:..., estimate...), else None."""
    from relight.light import is_plate_light

    return source if is_plate_light(source) else None


def _checked_plate(query, how: str):
    from relight.light import check_how
    from relight.methods import get as get_method

    kind, _ = check_how(how)
    method = query.values.get("method") or "bilinear"
    try:
        needs_chart = get_method(method).needs == "chart"
    except ValueError:  # an unknown method: the request's check names it
        needs_chart = False
    if needs_chart and kind != "chart":
        raise UsageError(f"{get_method(method).name} needs a chart: pass from=chart")
    request = query.request(source=PLACEHOLDER, method="bilinear" if needs_chart else method)
    return dataclasses.replace(request, method=get_method(method).name) if needs_chart else request


async def checked(query):
    """``(request, how)``: the checked request of /v1/relight (a :class:`relight_server.query.RequestQuery`,
    checked in a thread), and ``how`` when the old light is to be measured on the upload (the request then
    holds a placeholder light and, for chart-fit, no chart yet: the worker adds both)."""
    how = plate_how(query.values.get("source"))
    loop = asyncio.get_running_loop()
    if how is None:
        return await loop.run_in_executor(None, query.request), None
    return await loop.run_in_executor(None, _checked_plate, query, how), how


def light_headers(result: dict) -> dict:
    """``X-Relight-Light`` of a relight from the plate: the light measured, where from, its CCT."""
    light = result.get("light")
    if not light:
        return {}
    rgb = ",".join(f"{v:.6g}" for v in light["rgb"])
    cct = f" CCT {light['cct']:.0f} K" if light.get("cct") is not None else ""
    return {"X-Relight-Light": f"{light['source']} {rgb}{cct}"}


def check_light_params(how: str, space: str, input_space: str | None) -> None:
    from relight.colorimetry.spaces import load_config, working_space
    from relight.errors import UnknownName
    from relight.light import check_how

    check_how(how)
    try:
        config = load_config(None)
        working_space(space, config=config)
    except ValueError as exc:
        raise UnknownName(str(exc).splitlines()[0]) from None
    if input_space is not None and config.getColorSpace(input_space) is None:
        raise UnknownName(f"unknown input colour space {input_space!r}")


@router.post(
    "/v1/light",
    summary="The light of an image: from a ColorChecker, a neutral region or the image's statistics",
    description="The uploaded image's old light, as `relight light --json` prints it: `rgb` in the working space "
    "(Y = 1, a light every `from=` accepts), `xy`, `cct`, `duv`, `source`, `warnings` and `details` (the chart's "
    "corners and per-patch values and ΔE00, the region's spread, the estimators' answers and confidence), plus "
    "the image's `width` and `height`. No chart found, or a region outside the data window or of non-finite "
    "pixels: 422 `light-not-measured`.",
    responses=openapi_responses(*LIGHT_ERRORS),
    openapi_extra={
        "requestBody": {
            "required": True,
            "description": "The image as the raw body (its format chosen by its magic bytes), or a multipart "
            "part `file`.",
            "content": {"application/octet-stream": {"schema": {"type": "string", "format": "binary"}}},
        }
    },
)
async def light_endpoint(
    request: Request,
    how: How = "chart",
    space: Space = "lin_rec709",
    input_space: InputSpace = None,
) -> dict:
    service = request.app.state.service
    deadline = time.monotonic() + service.limits.timeout_s
    await asyncio.get_running_loop().run_in_executor(None, check_light_params, how, space, input_space)
    with service.workers.admit():
        upload = Upload(service.root)
        try:
            await receive_image(request, upload, service.limits, deadline)
            return await service.workers.run(
                light_jobs.light_job, upload.source, upload.format, how, space, input_space, deadline=deadline
            )
        finally:
            upload.remove()


def install(app: FastAPI) -> None:
    """Add ``POST /v1/light`` to ``app``."""
    app.include_router(router)
