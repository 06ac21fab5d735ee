"""The web page of the service: ``GET /`` and its static files, and the endpoints it needs beyond /v1/relight.

The page (``static/``: plain JavaScript, nothing from elsewhere; a Content-Security-Policy of ``'self'``
says so to the browser) loads an image, shows it relit by 2 to 4 methods side by side with one display
transform, a ΔE00 map and a wipe, and exports the relit file, the look and the ``relight apply`` line.

Its endpoints take the same relight parameters as /v1/relight, build one checked
:class:`relight.request.RelightRequest` each, and go through the same admission, limits, deadline and
worker pool (:mod:`relight_server.workers`); the image work is :mod:`relight_server.preview_jobs`:

- ``GET /v1/page``: the page's settings (the config's display and views, presets, limits);
- ``GET /v1/example``: the bundled example photograph;
- ``POST /v1/info``: parts, channels, layers and the detected colour space, from the header;
- ``POST /v1/proxy``: one layer downscaled to ``preview`` (long edge), a float EXR the page sends back;
- ``POST /v1/preview``: a layer downscaled, relit and display-encoded on the server: a PNG;
- ``POST /v1/preview/delta``: the ΔE00 map between two panels: a PNG, its statistics in headers;
- ``GET /v1/plan``: the planned relight (matrix, lights, the bilinear coefficients' native α) as JSON.

The page itself draws on the GPU (WebGL2) from an image kept under its content id: those endpoints
(``/v1/images``, ``/v1/images/{id}/proxy``, ``/v1/view-lut``) are :mod:`relight_server.page_images`.

:func:`install` adds them to the app.
"""

from __future__ import annotations

import asyncio
import functools
import os
import time
from pathlib import Path
from typing import Annotated

from fastapi import APIRouter, FastAPI, Query, Request
from fastapi.responses import FileResponse, Response
from fastapi.staticfiles import StaticFiles
from starlette.background import BackgroundTask

from relight.request import RelightRequest

from . import image_store, preview_jobs
from .problems import BUSY_ERRORS, UPLOAD_ERRORS, Problem, openapi_responses
from .query import RequestQuery, relight_query
from .uploads import Upload, receive_image

STATIC = Path(__file__).resolve().parent / "static"
#: Nothing but this origin: no CDN, no inline script; previews and downloads are blob: URLs.
CSP = (
    "default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' blob: data:; "
    "connect-src 'self'; object-src 'none'; base-uri 'none'; frame-ancestors 'none'; form-action 'none'"
)
PREVIEW_DEFAULT, PREVIEW_MIN, PREVIEW_MAX = 1024, 16, 4096

#: The relight parameters of a panel (relight_server.query): those of /v1/relight but the output's.
PANEL = {
    "exclude": ("config", "allow_loss"),
    "descriptions": {"method": "a method of /v1/methods, or `original`: no relight"},
}
Panel = Annotated[RequestQuery, relight_query(**PANEL)]
Part = Annotated[int, Query(ge=0, le=1000, description="the part (subimage) of /v1/info")]
Layer = Annotated[str, Query(max_length=200, description="the colour layer's prefix (`diffuse.`); empty: R, G, B")]
Preview = Annotated[int, Query(ge=PREVIEW_MIN, le=PREVIEW_MAX, description="long edge of the preview, pixels")]
Exposure = Annotated[float, Query(ge=-20, le=20, allow_inf_nan=False, description="stops, before the display")]
View = Annotated[str, Query(max_length=200, description="`srgb` (clip, sRGB encoding) or a view of /v1/page")]

IMAGE_ERRORS = (*UPLOAD_ERRORS, *BUSY_ERRORS)
_IMAGE_BODY = {
    "required": True,
    "description": "The image as the raw body (its format chosen by its magic bytes), or a multipart part `file`.",
    "content": {"application/octet-stream": {"schema": {"type": "string", "format": "binary"}}},
}

router = APIRouter()


def _service(request: Request):
    return request.app.state.service


def checked_request(query: RequestQuery) -> RelightRequest | None:
    """The checked request of a panel, or None for ``method=original``; a typed UsageError names what is wrong."""
    v = query.values
    if v["method"] == preview_jobs.ORIGINAL:
        if v["coefficients"] is not None or v["alpha"] is not None or v["blend"] is not None:
            raise Problem("bad-parameter", "coefficients, alpha and blend control the bilinear method only")
        query.request(method="bilinear")  # the lights and spaces, checked as a relight's
        return None
    return query.request()


async def _in_thread(fn, *args):
    return await asyncio.get_running_loop().run_in_executor(None, fn, *args)


def _check_view(view: str) -> None:
    display, names = _views()
    if view != preview_jobs.PLAIN_VIEW and view not in names:
        raise Problem("unknown-name", f"view {view!r}: srgb or a view of {display!r}: {', '.join(names)}")


@functools.lru_cache(maxsize=1)
def _views() -> tuple[str, list[str]]:
    return preview_jobs.views()


@functools.lru_cache(maxsize=1)
def _spaces() -> tuple[str, list[str]]:
    return preview_jobs.default_space(), preview_jobs.colour_spaces()


async def _image_job(request: Request, job, *args, output: str | None, media_type: str, headers=None):
    """Receive the image into a private folder, run ``job(upload, format, [output,] *args)`` in a worker
    under the request's admission and deadline; the output file (or the job's JSON) is the answer."""
    service = _service(request)
    deadline = time.monotonic() + service.limits.timeout_s
    with service.workers.admit():
        upload = Upload(service.root)
        try:
            await receive_image(request, upload, service.limits, deadline)
            paths = [os.path.join(upload.folder, output)] if output else []
            result = await service.workers.run(job, upload.source, upload.format, *paths, *args, deadline=deadline)
        except BaseException:
            upload.remove()
            raise
    if output is None:
        upload.remove()
        return result
    extra = headers(result) if headers else {}
    return FileResponse(paths[0], media_type=media_type, headers=extra, background=BackgroundTask(upload.remove))


def _size_headers(result: dict) -> dict:
    return {"X-Relight-Size": f"{result['width']}x{result['height']}", "X-Relight-Space": result["colour_space"]}


# --- the page ---------------------------------------------------------------------------------------


@router.get("/", include_in_schema=False)
async def page() -> FileResponse:
    headers = {"Content-Security-Policy": CSP, "X-Content-Type-Options": "nosniff", "Cache-Control": "no-cache"}
    return FileResponse(STATIC / "index.html", media_type="text/html; charset=utf-8", headers=headers)


@router.get("/v1/page", summary="The web page's settings", responses=openapi_responses("unauthorized"))
async def page_settings(request: Request) -> dict:
    service = _service(request)
    from relight.colorimetry.illuminants import CCT_RANGE_K
    from relight.maths.coefficients import PRESETS

    display, names = await _in_thread(_views)
    default_space, input_spaces = await _in_thread(_spaces)
    limits = service.limits
    return {
        "display": display,
        "views": [preview_jobs.PLAIN_VIEW, *names],
        "default_space": default_space,
        "input_spaces": input_spaces,
        "coefficients": list(PRESETS),
        "cct_range": list(CCT_RANGE_K),
        "preview": {"default": PREVIEW_DEFAULT, "min": PREVIEW_MIN, "max": PREVIEW_MAX},
        "max_body_bytes": limits.max_body_bytes,
        "max_pixels": limits.max_pixels,
        "formats": list(limits.formats),
        "jobs": limits.jobs,
        "image_cache": image_store.cache_settings(),
    }


@router.get(
    "/v1/example",
    summary="The bundled example photograph (MtTamWest.exr, © 2002 ILM, BSD-3-Clause)",
    response_class=Response,
    responses={200: {"content": {"image/x-exr": {"schema": {"type": "string", "format": "binary"}}}}},
)
async def example(request: Request):
    from relight.example import EXAMPLE, example_file

    headers = {"Content-Disposition": f'attachment; filename="{EXAMPLE}"'}
    return Response(example_file().read_bytes(), media_type="image/x-exr", headers=headers)


# --- image endpoints --------------------------------------------------------------------------------


@router.post(
    "/v1/info",
    summary="An image's parts, channels, layers and detected colour space",
    description="From the header alone, as `relight info`: every part (and MIP level), its size, channels, "
    "pixel types, colour layers and data layers (copied by `relight apply`, with why), and the colour space "
    "`relight apply` would assume, with why.",
    responses=openapi_responses(*IMAGE_ERRORS),
    openapi_extra={"requestBody": _IMAGE_BODY},
)
async def info(request: Request) -> dict:
    return await _image_job(request, preview_jobs.info_job, output=None, media_type="application/json")


@router.post(
    "/v1/proxy",
    summary="One layer downscaled, as a float EXR to preview instead of the whole frame",
    description="The layer's R, G, B resized by OpenImageIO to `preview` pixels on the long edge, float32, "
    "with the file's detected colour space as its colorInteropID: a preview of it equals a preview of the file.",
    responses={
        200: {"content": {"image/x-exr": {"schema": {"type": "string", "format": "binary"}}}},
        **openapi_responses(*IMAGE_ERRORS),
    },
    openapi_extra={"requestBody": _IMAGE_BODY},
    response_class=Response,
)
async def proxy(request: Request, part: Part = 0, layer: Layer = "", preview: Preview = PREVIEW_DEFAULT):
    return await _image_job(
        request,
        preview_jobs.proxy_job,
        part,
        layer,
        preview,
        output="proxy.exr",
        media_type="image/x-exr",
        headers=_size_headers,
    )


_PNG = {200: {"content": {"image/png": {"schema": {"type": "string", "format": "binary"}}}}}


@router.post(
    "/v1/preview",
    summary="A layer downscaled, relit and display-encoded: a PNG",
    description="The image (or its /v1/proxy) downscaled to `preview` pixels on the long edge with "
    "OpenImageIO, relit as `relight apply` would (`method=original`: not relit), then ×2^`exposure` in "
    "scene-linear Rec.709 and encoded for display: `view=srgb` clips and encodes sRGB through OCIO; any other "
    "view is the config's, through OCIO's DisplayViewTransform. 8-bit RGB.",
    responses={**_PNG, **openapi_responses(*IMAGE_ERRORS)},
    openapi_extra={"requestBody": _IMAGE_BODY},
    response_class=Response,
)
async def preview(
    request: Request,
    query: Panel,
    part: Part = 0,
    layer: Layer = "",
    preview: Preview = PREVIEW_DEFAULT,
    exposure: Exposure = 0.0,
    view: View = preview_jobs.PLAIN_VIEW,
):
    relight = await _in_thread(checked_request, query)
    input_space = query.values["input_space"]
    await _in_thread(_check_view, view)
    return await _image_job(
        request,
        preview_jobs.preview_job,
        relight,
        input_space,
        part,
        layer,
        preview,
        exposure,
        view,
        output="preview.png",
        media_type="image/png",
        headers=_size_headers,
    )


@router.post(
    "/v1/preview/delta",
    summary="The ΔE00 map between two panels: a PNG",
    description="Panel a (`method`, `coefficients`, `alpha`, `blend`) against panel b (`b_method`, ...; "
    "`original`: not relit), both on the layer downscaled as /v1/preview does, in CIELAB with D65 white at "
    "the display's exposure; black 0 to white at `top`. Mean, 95th percentile and maximum in X-Relight-DeltaE.",
    responses={**_PNG, **openapi_responses(*IMAGE_ERRORS)},
    openapi_extra={"requestBody": _IMAGE_BODY},
    response_class=Response,
)
async def delta(
    request: Request,
    query: Panel,
    b_query: Annotated[
        RequestQuery,
        relight_query(
            only=("method", "coefficients", "alpha", "blend"),
            prefix="b_",
            descriptions=PANEL["descriptions"],
            default={"method": "classical"},
        ),
    ],
    part: Part = 0,
    layer: Layer = "",
    preview: Preview = PREVIEW_DEFAULT,
    exposure: Exposure = 0.0,
    top: Annotated[float, Query(gt=0, le=1000, allow_inf_nan=False, description="ΔE00 shown white")] = 10.0,
):
    a = await _in_thread(checked_request, query)
    b = await _in_thread(checked_request, RequestQuery({**query.values, **b_query.values}))
    input_space = query.values["input_space"]

    def stats(result: dict) -> dict:
        return {"X-Relight-DeltaE": f"mean={result['mean']:.6g} p95={result['p95']:.6g} max={result['max']:.6g}"}

    return await _image_job(
        request,
        preview_jobs.delta_job,
        a,
        b,
        input_space,
        part,
        layer,
        preview,
        exposure,
        top,
        output="delta.png",
        media_type="image/png",
        headers=stats,
    )


@router.get(
    "/v1/plan",
    summary="The planned relight: matrices, lights, description",
    description="What `relight apply -v` prints, as JSON: `matrix` in the working space, `pixel_matrix` on "
    "pixels in `input_space` (default: the working space; null when the relight is not one matrix), the "
    "lights' r,g,b, warnings, and for the bilinear method its coefficients and their native α (section 6).",
    responses=openapi_responses(
        "bad-parameter", "unknown-name", "unauthorized", "overloaded", "timeout", "service-fault"
    ),
)
async def plan(
    request: Request,
    query: Annotated[RequestQuery, relight_query(exclude=PANEL["exclude"])],
) -> dict:
    service = _service(request)
    deadline = time.monotonic() + service.limits.timeout_s
    relight = await _in_thread(checked_request, query)
    input_space = query.values["input_space"]
    if relight is None:
        raise Problem("bad-parameter", "method original has no plan")
    with service.workers.admit():
        return await service.workers.run(preview_jobs.plan_job, relight, input_space, deadline=deadline)


def install(app: FastAPI) -> None:
    """Add the page (``/``, ``/static/*``) and its endpoints to ``app`` (app.py adds page_images.py's)."""
    app.include_router(router)
    app.mount("/static", StaticFiles(directory=STATIC), name="static")
