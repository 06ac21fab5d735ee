"""The FastAPI app of the relight service: see docs/server.md for the endpoints, limits and errors.

``create_app(limits, api_key)`` builds it. Each endpoint is a thin translation: its query parameters (declared
once, from the request's fields: :mod:`relight_server.query`) become one :class:`relight.request.RelightRequest`,
checked by :meth:`~relight.request.RelightRequest.checked` (``files=False``: a request never names a file the
server would open); who may ask is checked once, before routing (:mod:`relight_server.access`); the image
work runs in the worker processes (:mod:`relight_server.workers`, :mod:`relight_server.jobs`). Every error is a problem
document whose type is the error's type (:mod:`relight_server.problems`).
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import os
import shutil
import tempfile
import time
import traceback
from typing import Annotated, Literal

from fastapi import APIRouter, FastAPI, Query, Request
from fastapi.exceptions import RequestValidationError
from fastapi.openapi.utils import get_openapi
from fastapi.responses import FileResponse, JSONResponse, Response
from starlette.background import BackgroundTask
from starlette.exceptions import HTTPException as StarletteHTTPException

from relight.errors import RelightError
from relight.request import RelightRequest

from . import jobs, light_api, light_jobs, page, page_images
from .access import Access, split_keys
from .connections import ReceiveWatch, quiet_logs
from .head import HeadAsGet
from .limits import Limits
from .metrics import CONTENT_TYPE as METRICS_TYPE
from .metrics import Metrics, MetricsMiddleware
from .problems import (
    BUSY_ERRORS,
    CLOSE_CONNECTION,
    PROBLEM_TYPE,
    SCHEMA,
    UPLOAD_ERRORS,
    Problem,
    from_error,
    http_wording,
    openapi_responses,
)
from .query import RequestQuery, defaults, relight_query
from .uploads import FORMATS, IMAGE_TYPES, Upload, receive_image
from .workers import Workers


class Service:
    """What the endpoints share: the limits, the key, the metrics, the workers and the private folder."""

    def __init__(self, limits: Limits, api_key: str | None):
        self.limits = limits
        self.api_key = api_key
        self.metrics = Metrics()
        self.workers: Workers | None = None
        self.root: str | None = None

    async def request(self, query: RequestQuery) -> RelightRequest:
        """The checked request (in a thread: names are looked up in colour-science and OCIO)."""
        return await asyncio.get_running_loop().run_in_executor(None, query.request)

    @contextlib.asynccontextmanager
    async def lifespan(self, app):
        self.root = tempfile.mkdtemp(prefix="relight-server-")
        os.chmod(self.root, 0o700)
        quiet_logs()  # no client may flood the log (accept() and EMFILE, bad requests)
        heartbeats = os.path.join(self.root, "heartbeats")
        os.mkdir(heartbeats, 0o700)
        self.workers = self.metrics.pool = Workers(self.limits, heartbeats=heartbeats)
        try:
            loop = asyncio.get_running_loop()
            await asyncio.gather(self.workers.start(), loop.run_in_executor(None, _warm_parent))
            yield
        finally:
            await self.workers.close()
            shutil.rmtree(self.root, ignore_errors=True)


def _service(request: Request) -> Service:
    return request.app.state.service


# --- endpoints --------------------------------------------------------------------------------------

RELIGHT_ERRORS = (*UPLOAD_ERRORS, "lossy-output", "write-failed", "light-not-measured", *BUSY_ERRORS)
EXPORT_ERRORS = ("bad-parameter", "unknown-name", "unauthorized", "not-exportable", *BUSY_ERRORS)

_IMAGE_BODY = {
    "required": True,
    "description": "The image: the raw file as the body (any of the content types below; the format is "
    "chosen by the file's magic bytes, not the type or a name), or a multipart/form-data part named `file`.",
    "content": {
        **{t: {"schema": {"type": "string", "format": "binary"}} for t in ["application/octet-stream", *IMAGE_TYPES]},
        "multipart/form-data": {
            "schema": {
                "type": "object",
                "properties": {"file": {"type": "string", "format": "binary"}},
                "required": ["file"],
            }
        },
    },
}

router = APIRouter()


@router.post(
    "/v1/relight",
    summary="Relight an image",
    description="The image goes in as the body; the relit file comes back, as `relight apply` writes it: "
    "every part and layer relit, alpha and other channels copied bit for bit, channel names, pixel types "
    "and metadata kept (plus relight:* attributes and the new colorInteropID).",
    responses={
        200: {
            "description": "The relit image.",
            "content": {t: {"schema": {"type": "string", "format": "binary"}} for t in IMAGE_TYPES},
        },
        **openapi_responses(*RELIGHT_ERRORS),
    },
    openapi_extra={"requestBody": _IMAGE_BODY},
    response_class=Response,
)
async def relight_endpoint(
    request: Request,
    query: Annotated[RequestQuery, relight_query()],
    format: Annotated[Literal["exr", "input"], Query(description="exr (default), or the input's own format")] = "exr",
    pixel_type: Annotated[
        Literal["input", "half", "float"],
        Query(description="input (default: each channel as in the input), or half/float for every float channel"),
    ] = "input",
):
    service = _service(request)
    deadline = time.monotonic() + service.limits.timeout_s
    # from=chart|region:...|estimate[:M]: the old light is measured on the upload, in the worker (light_api.py)
    relight, how = await light_api.checked(query)
    with service.workers.admit():
        upload = Upload(service.root)
        try:
            await receive_image(request, upload, service.limits, deadline)
            out_format = "openexr" if format == "exr" else upload.format
            if pixel_type != "input" and out_format not in ("openexr", "tiff"):
                raise Problem("bad-parameter", f"pixel_type {pixel_type} needs EXR or TIFF output, not {out_format}")
            _, ext, content_type = FORMATS[out_format]
            output = os.path.join(upload.folder, "out" + ext)
            convert = None if pixel_type == "input" else pixel_type
            job, plate = (jobs.relight_job, ()) if how is None else (light_jobs.relight_plate_job, (how,))
            result = await service.workers.run(
                job, upload.source, output, upload.format, relight, convert, *plate, deadline=deadline
            )
        except BaseException:
            upload.remove()
            raise
    headers = {"Content-Disposition": f'attachment; filename="relit{ext}"', **light_api.light_headers(result)}
    if result.get("warnings"):
        said = http_wording(" | ".join(result["warnings"]))  # the query's words, not the command line's
        headers["X-Relight-Warnings"] = said[:1000].encode("ascii", "replace").decode()
    return FileResponse(output, media_type=content_type, headers=headers, background=BackgroundTask(upload.remove))


@router.post(
    "/v1/ocio/export",
    summary="Export a relight as CLF or an .ocioz config",
    description="The relight's 3x3 matrix as a CLF file (working space; `lmt=true`: the ACES LMT variant), "
    "or with `archive=true` an .ocioz archive of the built-in studio config with one Look.",
    responses={
        200: {
            "description": "The CLF file, or the .ocioz archive.",
            "content": {
                "application/xml": {"schema": {"type": "string"}},
                "application/zip": {"schema": {"type": "string", "format": "binary"}},
            },
        },
        **openapi_responses(*EXPORT_ERRORS),
    },
    response_class=Response,
)
async def export_endpoint(
    request: Request,
    query: Annotated[RequestQuery, relight_query(exclude=("input_space", "allow_loss"))],
    name: Annotated[str | None, Query(max_length=100, pattern=r"^[A-Za-z0-9_.][A-Za-z0-9_.\-]*$")] = None,
    archive: bool = False,
    lmt: bool = False,
):
    service = _service(request)
    deadline = time.monotonic() + service.limits.timeout_s
    relight = await service.request(query)
    with service.workers.admit():
        folder = Upload(service.root)
        try:
            result = await service.workers.run(
                jobs.export_job, relight, name, archive, lmt, folder.folder, deadline=deadline
            )
        finally:
            folder.remove()
    media = "application/zip" if archive else "application/xml"
    headers = {"Content-Disposition": f'attachment; filename="{result["name"]}"', "X-Relight-Look": result["look"]}
    return Response(result["data"], media_type=media, headers=headers)


@router.get("/v1/methods", summary="The relight methods", responses=openapi_responses("unauthorized"))
async def methods_endpoint(request: Request) -> list[dict]:
    import relight

    return [{"name": m.name, "needs": m.needs, "summary": m.summary} for m in relight.list_methods()]


@router.get(
    "/v1/spaces", summary="The working spaces of the built-in OCIO config", responses=openapi_responses("unauthorized")
)
async def spaces_endpoint(request: Request) -> list[str]:
    return _spaces()


@router.get("/v1/illuminants", summary="The illuminant names", responses=openapi_responses("unauthorized"))
async def illuminants_endpoint(request: Request) -> list[str]:
    return _names()


@router.get("/healthz", summary="Liveness and worker state")
@router.head("/healthz", include_in_schema=False)  # load balancers' checks; the same answer without its body
async def healthz(request: Request) -> dict:
    service = _service(request)
    workers = service.workers
    alive = workers.alive() if workers else 0
    return {
        "status": "ok" if alive else "degraded",
        "workers": alive,
        "jobs": service.limits.jobs,
        "running": workers.running if workers else 0,
        "queued": workers.queued if workers else 0,
        "held": workers.held if workers else 0,  # requests from their first byte to their answer
        "worker_restarts": workers.restarts if workers else 0,
    }


@router.get(
    "/metrics",
    summary="Prometheus metrics (text format, prometheus_client)",
    response_class=Response,
    responses={200: {"content": {"text/plain": {"schema": {"type": "string"}}}}, **openapi_responses("unauthorized")},
)
async def metrics_endpoint(request: Request):
    service = _service(request)
    return Response(service.metrics.render(), media_type=METRICS_TYPE)


# --- errors -----------------------------------------------------------------------------------------

_REJECTIONS = ("too-large", "overloaded", "timeout", "unsupported-format", "request-timeout", "too-many-requests")


async def problem_handler(request: Request, exc: Problem):
    service = _service(request)
    if exc.kind in _REJECTIONS:
        service.metrics.reject(exc.kind)
    headers = dict(exc.headers)
    if exc.kind in CLOSE_CONNECTION:
        headers["Connection"] = "close"  # the body may be partly unread: do not keep reading it
    if exc.status == 503:
        headers.setdefault("Retry-After", str(service.limits.retry_after_s))
    return JSONResponse(
        exc.document(request.url.path), status_code=exc.status, headers=headers, media_type=PROBLEM_TYPE
    )


async def relight_error_handler(request: Request, exc: RelightError):
    problem = from_error(exc)
    if problem.kind in ("internal", "write-failed"):
        print(f"relight-server: {problem.kind}: {problem.detail}", flush=True)
    return await problem_handler(request, problem)


async def validation_handler(request: Request, exc: RequestValidationError):
    parts = []
    for err in exc.errors():
        where = ".".join(str(x) for x in err.get("loc", ()) if x not in ("query", "body"))
        parts.append(f"{where}: {err.get('msg', 'invalid')}")
    return await problem_handler(request, Problem("bad-parameter", "; ".join(parts) or "invalid parameters"))


async def http_handler(request: Request, exc: StarletteHTTPException):
    kind = {404: "not-found", 405: "method-not-allowed"}.get(exc.status_code)
    if kind is None:
        kind = "bad-parameter" if 400 <= exc.status_code < 500 else "internal"
    problem = Problem(kind, str(exc.detail), headers=getattr(exc, "headers", None))
    problem.status = exc.status_code
    return await problem_handler(request, problem)


async def bug_handler(request: Request, exc: Exception):
    traceback.print_exception(exc)
    return await problem_handler(request, Problem("internal", f"{type(exc).__name__} (a bug; see the server log)"))


# --- the app ----------------------------------------------------------------------------------------


def create_app(limits: Limits | None = None, api_key: str | None = None) -> FastAPI:
    """The app. ``api_key``: when given, every /v1 request and /metrics need ``Authorization: Bearer <api_key>``."""
    service = Service(limits or Limits(), api_key)
    app = FastAPI(
        title="relight",
        version=_version(),
        summary="Relight HDR images from one illuminant to another (Granier & Damez 2004).",
        description="Errors are RFC 9457 problem documents (application/problem+json). See docs/server.md.",
        lifespan=service.lifespan,
        # Swagger UI and ReDoc load their scripts from a CDN: off unless asked for (the schema stays)
        docs_url="/docs" if service.limits.docs else None,
        redoc_url="/redoc" if service.limits.docs else None,
    )
    app.state.service = service
    app.state.limits = service.limits
    # outermost last: the metrics count every request (routed, or refused by the key), the key is checked
    # before routing and validation, and ReceiveWatch lets a job see its client go (connections.py) and says
    # Connection: close on every early reply, the key's included
    app.add_middleware(HeadAsGet)
    app.add_middleware(
        Access,
        keys=split_keys(api_key),
        allowed_hosts=service.limits.allowed_hosts,
        key_failures=service.limits.key_failures,
        on_reject=service.metrics.reject,
    )
    app.add_middleware(ReceiveWatch)
    app.add_middleware(MetricsMiddleware, metrics=service.metrics)
    app.add_exception_handler(Problem, problem_handler)
    app.add_exception_handler(RelightError, relight_error_handler)
    app.add_exception_handler(RequestValidationError, validation_handler)
    app.add_exception_handler(StarletteHTTPException, http_handler)
    app.add_exception_handler(Exception, bug_handler)
    app.include_router(router)
    page.install(app)  # the web page at / and its endpoints (page.py)
    app.include_router(page_images.router)  # the page's images, kept for the GPU (page_images.py)
    light_api.install(app)  # POST /v1/light (light_api.py)
    app.openapi = functools.partial(_openapi, app, api_key is not None)
    return app


def _openapi(app: FastAPI, secured: bool) -> dict:
    if app.openapi_schema is None:
        schema = get_openapi(
            title=app.title, version=app.version, summary=app.summary, description=app.description, routes=app.routes
        )
        schema.setdefault("components", {}).setdefault("schemas", {})["Problem"] = SCHEMA
        if secured:
            schema["components"]["securitySchemes"] = {"bearer": {"type": "http", "scheme": "bearer"}}
            for path, ops in schema["paths"].items():
                if path.startswith("/v1/") or path == "/metrics":
                    for op in ops.values():
                        op["security"] = [{"bearer": []}]
        app.openapi_schema = schema
    return app.openapi_schema


@functools.lru_cache(maxsize=1)
def _spaces() -> list[str]:
    import relight

    return relight.list_spaces()


@functools.lru_cache(maxsize=1)
def _names() -> list[str]:
    import relight

    return relight.list_illuminants()


def _warm_parent() -> None:
    """Load what the request checks use (colour-science's names, OCIO's config, the method registry)."""
    _names()
    _spaces()
    defaults(source="D65", target="A").request()


def _version() -> str:
    try:
        from importlib.metadata import version

        return version("relight-server")
    except Exception:
        return "0"
