"""The page's GPU endpoints: an image uploaded once and named by its content id, and the half-float data the
page's WebGL2 renderer draws from (format: :mod:`relight_server.gpu_data`).

- ``POST /v1/images``: the image as the body, kept by the service (:mod:`relight_server.image_store`);
  answers its ``id`` (SHA-256 of the bytes) and what ``POST /v1/info`` says of it;
- ``GET /v1/images/{id}/proxy``: a layer fitted into ``width`` × ``height`` (the panel, in device pixels),
  scene-linear Rec.709 half floats; with a relight (``method`` and the lights), relit by the service first:
  what the page shows for the per-pixel methods, whose relight is not one matrix;
- ``GET /v1/images/{id}/light``: the kept image's old light, as ``POST /v1/light`` answers for an upload:
  the page's eyedropper and "Find the chart" (static/light.js) send no pixels;
- ``GET /v1/view-lut``: one of the config's views baked to a 3D LUT, its measured error in
  ``X-Relight-LUT-Error``.

Each goes through the service's admission, deadline and workers like the page's other endpoints.
"""

from __future__ import annotations

import os
import time
from typing import Annotated

from fastapi import APIRouter, Path, Query, Request
from fastapi.responses import FileResponse
from starlette.background import BackgroundTask

from . import gpu_data, image_store, light_api, light_jobs, page, preview_jobs
from .problems import Problem, openapi_responses
from .query import RequestQuery, relight_query
from .uploads import Upload, receive_image

router = APIRouter()

SIDE_MAX = 8192  # a panel's width or height in device pixels

ImageId = Annotated[str, Path(max_length=64, description="the image's id: the SHA-256 of its bytes (hex)")]
Side = Annotated[int, Query(ge=1, le=SIDE_MAX, description="the panel's size in device pixels")]
_BINARY = {200: {"content": {"application/octet-stream": {"schema": {"type": "string", "format": "binary"}}}}}


def store(request: Request) -> image_store.ImageStore:
    """The app's image store, made on first use in the service's private folder."""
    state = request.app.state
    if getattr(state, "image_store", None) is None:
        settings = image_store.cache_settings()
        state.image_store = image_store.ImageStore(
            os.path.join(request.app.state.service.root, "images"),
            cap_bytes=int(settings["cap_mb"] * 1024 * 1024),
            ttl_s=settings["ttl_s"],
            per_client=int(settings["per_client"]),
        )
    return state.image_store


def _file_answer(path: str, folder: Upload, headers: dict) -> FileResponse:
    return FileResponse(
        path,
        media_type="application/octet-stream",
        headers={"Cache-Control": "private, max-age=300", **headers},
        background=BackgroundTask(folder.remove),
    )


@router.post(
    "/v1/images",
    summary="Keep an image for the page: its content id, and what /v1/info says of it",
    description="The image is kept under the SHA-256 of its bytes for later /v1/images/{id} requests, in a "
    "cache bounded by total size, idle time and images per client; an id no longer kept answers not-found.",
    responses=openapi_responses(*page.IMAGE_ERRORS),
    openapi_extra={"requestBody": page._IMAGE_BODY},
)
async def put_image(request: Request) -> dict:
    service = page._service(request)
    deadline = time.monotonic() + service.limits.timeout_s
    images = store(request)
    with service.workers.admit():
        upload = Upload(service.root)
        try:
            await receive_image(request, upload, service.limits, deadline)
            info = await service.workers.run(preview_jobs.info_job, upload.source, upload.format, deadline=deadline)
            image_id = await page._in_thread(image_store.content_id, upload.source)
            entry = images.put(upload.source, image_id, upload.format, image_store.client_of(request), info)
        finally:
            upload.remove()
    return {"id": entry.id, "bytes": entry.size, **images.settings(), "info": entry.info}


#: A proxy is the layer as it is unless a method is named; then from and to are needed too.
PROXY_DEFAULTS = {"source": None, "target": None, "method": preview_jobs.ORIGINAL}


@router.get(
    "/v1/images/{image_id}/proxy",
    summary="A kept image's layer for the page's GPU: scene-linear Rec.709 half floats",
    description="The layer fitted into width × height (never enlarged), converted from the file's colour space "
    "to scene-linear Rec.709 and sent as half floats (format: docs/server.md). With `method` (not `original`) "
    "the service relights it first, as /v1/preview does.",
    responses={**_BINARY, **openapi_responses("not-found", *page.IMAGE_ERRORS)},
    response_class=FileResponse,
)
async def get_proxy(
    request: Request,
    image_id: ImageId,
    width: Side,
    height: Side,
    query: Annotated[RequestQuery, relight_query(**page.PANEL, default=PROXY_DEFAULTS)],
    part: page.Part = 0,
    layer: page.Layer = "",
):
    service = page._service(request)
    deadline = time.monotonic() + service.limits.timeout_s
    relight, v = None, query.values
    input_space = v["input_space"]
    if v["method"] != preview_jobs.ORIGINAL:
        if v["source"] is None or v["target"] is None:
            raise Problem("bad-parameter", "a relit proxy needs from and to")
        relight = await page._in_thread(page.checked_request, query)
    folder = Upload(service.root)
    try:
        with service.workers.admit(), store(request).use(image_id) as entry:
            out = os.path.join(folder.folder, "proxy.bin")
            args = (entry.path, entry.format, out, part, layer, width, height, relight, input_space)
            result = await service.workers.run(gpu_data.proxy_job, *args, deadline=deadline)
    except BaseException:
        folder.remove()
        raise
    return _file_answer(out, folder, page._size_headers(result))


@router.get(
    "/v1/images/{image_id}/light",
    summary="A kept image's light: from a ColorChecker, a neutral region or the image's statistics",
    description="What `POST /v1/light` answers for the same image, measured on the kept copy at full "
    "resolution: on `part` and its colour `layer` when given (the page's chosen layer), else on the first part "
    "with colour; a region and the chart's corners are in that part's data window's pixels.",
    responses=openapi_responses("not-found", *light_api.LIGHT_ERRORS),
)
async def image_light(
    request: Request,
    image_id: ImageId,
    how: light_api.How = "chart",
    space: light_api.Space = "lin_rec709",
    input_space: light_api.InputSpace = None,
    part: Annotated[int | None, Query(ge=0, le=1000, description="the part (default: the first with colour)")] = None,
    layer: Annotated[str | None, Query(max_length=200, description="its colour layer's prefix (`diffuse.`)")] = None,
) -> dict:
    service = page._service(request)
    deadline = time.monotonic() + service.limits.timeout_s
    await page._in_thread(light_api.check_light_params, how, space, input_space)
    with service.workers.admit(), store(request).use(image_id) as entry:
        args = (entry.path, entry.format, how, space, input_space, part, layer)
        return await service.workers.run(light_jobs.light_job, *args, deadline=deadline)


@router.get(
    "/v1/view-lut",
    summary="A view of the config baked to a 3D LUT for the page's GPU",
    description="The default display's `view` on a size³ grid of a log2 shaper of scene-linear Rec.709 "
    "(format: docs/server.md); X-Relight-LUT-Error: its largest and 99th-percentile error against OCIO on "
    "samples off the grid, in display code values of 255.",
    responses={**_BINARY, **openapi_responses("bad-parameter", "unknown-name", "unauthorized", "overloaded")},
    response_class=FileResponse,
)
async def view_lut(request: Request, view: page.View, size: Annotated[int, Query()] = 65):
    service = page._service(request)
    if size not in gpu_data.LUT_SIZES:
        raise Problem("bad-parameter", f"size {size}: one of {', '.join(map(str, gpu_data.LUT_SIZES))}")
    if view == preview_jobs.PLAIN_VIEW:
        raise Problem("bad-parameter", "view srgb is drawn by the page itself (clip, sRGB encoding): no LUT")
    await page._in_thread(page._check_view, view)
    deadline = time.monotonic() + service.limits.timeout_s
    folder = Upload(service.root)
    try:
        out = os.path.join(folder.folder, "lut.bin")
        with service.workers.admit():
            result = await service.workers.run(gpu_data.view_lut_job, out, view, size, deadline=deadline)
    except BaseException:
        folder.remove()
        raise
    error = f"max={result['max']:.3g} p99={result['p99']:.3g}"
    return _file_answer(out, folder, {"X-Relight-LUT-Error": error})
