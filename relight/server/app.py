"""The FastAPI app of ``relight serve``: see docs/server.md for the endpoints, limits and errors.

``create_app(limits, api_key)`` builds it; the image work runs in :mod:`relight.server.worker` processes.
Uploads are streamed to a private folder under random names (the upload never names a path), checked
for size while they stream and for format by their magic bytes, and removed when the answer is sent.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import hmac
import math
import os
import secrets
import shutil
import tempfile
import time
from typing import Annotated, Literal

from fastapi import FastAPI, Query, Request
from fastapi.exceptions import RequestValidationError
from fastapi.openapi.utils import get_openapi
from fastapi.responses import FileResponse, JSONResponse, Response
from starlette.background import BackgroundTask
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.requests import ClientDisconnect

from .limits import Limits
from .metrics import Metrics, MetricsMiddleware
from .problems import PROBLEM_TYPE, SCHEMA, Problem, openapi_responses
from .worker import Pool

# --- formats ----------------------------------------------------------------------------------------

#: OpenImageIO reader -> (magic prefixes, file extension for the private copy, content type)
FORMATS = {
    "openexr": ((b"\x76\x2f\x31\x01",), ".exr", "image/x-exr"),
    "png": ((b"\x89PNG\r\n\x1a\n",), ".png", "image/png"),
    "jpeg": ((b"\xff\xd8\xff",), ".jpg", "image/jpeg"),
    "tiff": ((b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+"), ".tif", "image/tiff"),
    "hdr": ((b"#?RADIANCE", b"#?RGBE"), ".hdr", "image/vnd.radiance"),
}
MAGIC_BYTES = 10  # the longest prefix above


def sniff(head: bytes) -> str | None:
    """The format whose magic bytes start ``head``, or None."""
    for name, (magics, _, _) in FORMATS.items():
        if any(head.startswith(m) for m in magics):
            return name
    return None


IMAGE_TYPES = [t for _, _, t in FORMATS.values()]

# --- parameters -------------------------------------------------------------------------------------

Text = Annotated[str, Query(max_length=200)]
OptionalText = Annotated[str | None, Query(max_length=200)]


def _triple(text: str, what: str) -> tuple[float, float, float]:
    try:
        values = tuple(float(v) for v in text.replace(" ", "").split(","))
    except ValueError:
        values = ()
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise Problem("bad-parameter", f"{what} must be three finite numbers r,g,b, got {text!r}")
    return values


@functools.lru_cache(maxsize=1)
def _names() -> list[str]:
    from relight.illuminants import names

    return names()


def check_light(text: str, what: str) -> str:
    """Accept an r,g,b triple, a CCT (3200K) or a name; never a file (SPD files and maps are refused)."""
    from relight.illuminants import _CCT, _lookup, _parse_triple

    text = text.strip()
    if _parse_triple(text) is not None or _CCT.match(text) or _lookup(text):
        return text
    raise Problem(
        "unknown-name",
        f"unknown illuminant {text!r} for {what!r}: give r,g,b, a CCT such as 3200K, or a name from "
        "GET /v1/illuminants (the server reads no SPD files or light maps)",
    )


def check_space(name: str, what: str) -> str:
    from relight.spaces import working_space

    try:
        working_space(name)
    except ValueError as exc:
        raise Problem("unknown-name", f"{what}: {str(exc).splitlines()[0]}") from None
    return name


def check_input_space(name: str) -> str:
    from relight.spaces import load_config

    if load_config(None).getColorSpace(name) is None:
        raise Problem("unknown-name", f"input_space: unknown colour space {name!r} in the built-in OCIO config")
    return name


def check_method(name: str) -> str:
    from relight.methods import get

    try:
        return get(name).name
    except ValueError as exc:
        raise Problem("unknown-name", str(exc)) from None


def check_coefficients(name: str) -> str:
    from relight.coefficients import PRESETS, canonical_key

    if canonical_key(name) in {canonical_key(p) for p in PRESETS}:
        return name
    return check_space(name, "coefficients")


def relight_settings(source, target, space, method, input_space, coefficients, alpha, blend):
    """Validate the parameters shared by /v1/relight and /v1/ocio/export; the engine's keyword arguments."""
    if alpha is not None and blend is not None:
        raise Problem("bad-parameter", "alpha and blend exclude each other")
    if blend is not None and not math.isfinite(blend):
        raise Problem("bad-parameter", f"blend must be a finite number, got {blend!r}")
    return dict(
        source=check_light(source, "from"),
        target=check_light(target, "to"),
        space=check_space(space, "space"),
        method=check_method(method),
        input_space=check_input_space(input_space) if input_space else None,
        coefficients=check_coefficients(coefficients) if coefficients else None,
        alpha=_triple(alpha, "alpha") if alpha is not None else None,
        blend=blend,
    )


# --- uploads ----------------------------------------------------------------------------------------


class Upload:
    """A private folder for one request: ``in<ext>`` (the upload), ``out<ext>`` (the result)."""

    def __init__(self, root: str):
        self.folder = os.path.join(root, secrets.token_hex(16))
        os.mkdir(self.folder, 0o700)
        self.format: str | None = None
        self.size = 0
        self.source: str | None = None

    def remove(self) -> None:
        shutil.rmtree(self.folder, ignore_errors=True)


async def _chunks(request: Request, limit: int, deadline: float):
    """The body's chunks; 413 as soon as it passes ``limit``, 408 past ``deadline``."""
    declared = request.headers.get("content-length")
    if declared is not None:
        try:
            if int(declared) > limit:
                raise Problem("too-large", f"the body is {int(declared)} bytes; the limit is {limit}")
        except ValueError:
            raise Problem("bad-parameter", "Content-Length is not a number") from None
    total = 0
    stream = request.stream().__aiter__()
    while True:
        remaining = deadline - time.monotonic()
        try:
            chunk = await asyncio.wait_for(stream.__anext__(), max(0.001, remaining))
        except StopAsyncIteration:
            return
        except ClientDisconnect:
            raise Problem("incomplete-body", "the client closed the connection before the body was complete") from None
        except (asyncio.TimeoutError, TimeoutError):
            raise Problem("request-timeout", "the body did not arrive within the time limit") from None
        total += len(chunk)
        if total > limit:
            raise Problem("too-large", f"the body is over the limit of {limit} bytes")
        if chunk:
            yield chunk


class _Sink:
    """Writes the image bytes to the upload's file; picks the format from the first bytes."""

    def __init__(self, upload: Upload, allowed):
        self.upload, self.allowed = upload, allowed
        self.head = b""
        self.file = None

    def write(self, data: bytes) -> None:
        if self.file is None:
            self.head += data
            if len(self.head) < MAGIC_BYTES:
                return
            self._open()
            data, self.head = self.head, b""
        self.upload.size += len(data)
        self.file.write(data)

    def _open(self) -> None:
        name = sniff(self.head)
        if name is None:
            raise Problem(
                "unsupported-format",
                f"not an image of an allowed format (by its first bytes {self.head[:8].hex(' ')}); "
                f"allowed: {', '.join(self.allowed)}",
            )
        if name not in self.allowed:
            raise Problem(
                "unsupported-format", f"{name} files are not allowed here (allowed: {', '.join(self.allowed)})"
            )
        self.upload.format = name
        self.upload.source = os.path.join(self.upload.folder, "in" + FORMATS[name][1])
        self.file = open(self.upload.source, "xb")  # closed in finish() or abort()

    def finish(self) -> None:
        if self.file is None:
            if not self.head:
                raise Problem("empty-body", "the body is empty: send the image as the body or a multipart file")
            self._open()
            self.upload.size += len(self.head)
            self.file.write(self.head)
        self.file.close()

    def abort(self) -> None:
        if self.file is not None:
            self.file.close()


async def receive_image(request: Request, upload: Upload, limits: Limits, deadline: float) -> None:
    """Stream the image (raw body, or the first file part of a multipart body) into ``upload``."""
    sink = _Sink(upload, limits.formats)
    content_type = request.headers.get("content-type", "")
    try:
        if content_type.lower().startswith("multipart/form-data"):
            await _receive_multipart(request, content_type, sink, limits, deadline)
        else:
            async for chunk in _chunks(request, limits.max_body_bytes, deadline):
                sink.write(chunk)
        sink.finish()
    except BaseException:
        sink.abort()
        raise


async def _receive_multipart(request, content_type, sink, limits, deadline) -> None:
    from python_multipart.multipart import MultipartParser, parse_options_header

    _, options = parse_options_header(content_type)
    boundary = options.get(b"boundary")
    if not boundary:
        raise Problem("bad-multipart", "multipart/form-data without a boundary")
    state = {"field": b"", "value": b"", "headers": {}, "target": False, "found": False, "done": False}

    def on_header_field(data, start, end):
        state["field"] += data[start:end]

    def on_header_value(data, start, end):
        state["value"] += data[start:end]

    def on_header_end():
        state["headers"][state["field"].lower()] = state["value"]
        state["field"], state["value"] = b"", b""

    def on_headers_finished():
        _, opts = parse_options_header(state["headers"].get(b"content-disposition", b""))
        is_file = b"filename" in opts or opts.get(b"name") in (b"file", b"image")
        state["target"] = is_file and not state["found"]
        state["found"] = state["found"] or is_file

    def on_part_data(data, start, end):
        if state["target"]:
            sink.write(bytes(data[start:end]))

    def on_part_begin():
        state["headers"] = {}

    def on_part_end():
        state["target"] = False

    def on_end():
        state["done"] = True

    parser = MultipartParser(
        boundary,
        {
            "on_part_begin": on_part_begin,
            "on_header_field": on_header_field,
            "on_header_value": on_header_value,
            "on_header_end": on_header_end,
            "on_headers_finished": on_headers_finished,
            "on_part_data": on_part_data,
            "on_part_end": on_part_end,
            "on_end": on_end,
        },
    )
    try:
        async for chunk in _chunks(request, limits.max_body_bytes, deadline):
            parser.write(chunk)
        parser.finalize()
    except Problem:
        raise
    except Exception as exc:  # python-multipart's parse errors
        raise Problem("bad-multipart", f"malformed multipart body: {exc}") from None
    if not state["found"]:
        raise Problem("bad-multipart", "the multipart body has no file part (name it 'file')")


# --- the app ----------------------------------------------------------------------------------------

RELIGHT_ERRORS = (
    "bad-parameter",
    "unknown-name",
    "empty-body",
    "bad-multipart",
    "incomplete-body",
    "unauthorized",
    "request-timeout",
    "too-large",
    "unsupported-format",
    "unreadable-image",
    "overloaded",
    "timeout",
)
EXPORT_ERRORS = ("bad-parameter", "unknown-name", "unauthorized", "not-exportable", "overloaded", "timeout")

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


def create_app(limits: Limits | None = None, api_key: str | None = None) -> FastAPI:
    """The app. ``api_key``: when given, every /v1 request needs ``Authorization: Bearer <api_key>``."""
    limits = limits or Limits()
    metrics = Metrics()
    state: dict = {}

    @contextlib.asynccontextmanager
    async def lifespan(app):
        root = tempfile.mkdtemp(prefix="relight-server-")
        os.chmod(root, 0o700)
        pool = Pool(limits)
        state.update(root=root, pool=pool)
        metrics.pool = pool
        loop = asyncio.get_running_loop()
        try:
            await asyncio.gather(pool.start(), loop.run_in_executor(None, _warm_parent))
            yield
        finally:
            await pool.close()
            shutil.rmtree(root, ignore_errors=True)

    app = FastAPI(
        title="relight",
        version=_version(),
        summary="Relight HDR images from one illuminant to another (Granier & Damez 2004).",
        description="Errors are RFC 9457 problem documents (application/problem+json). See docs/server.md.",
        lifespan=lifespan,
    )
    app.add_middleware(MetricsMiddleware, metrics=metrics)

    def authorise(request: Request) -> None:
        if api_key is None:
            return
        header = request.headers.get("authorization", "")
        scheme, _, token = header.partition(" ")
        if scheme.lower() != "bearer" or not hmac.compare_digest(token.strip().encode(), api_key.encode()):
            metrics.reject("unauthorized")
            raise Problem("unauthorized", "send Authorization: Bearer <key>", headers={"WWW-Authenticate": "Bearer"})

    # errors

    @app.exception_handler(Problem)
    async def problem_handler(request: Request, exc: Problem):
        if exc.kind in ("too-large", "overloaded", "timeout", "unsupported-format", "request-timeout"):
            metrics.reject(exc.kind)
        headers = dict(exc.headers)
        if exc.kind in (
            "too-large",
            "request-timeout",
            "unsupported-format",
            "empty-body",
            "bad-multipart",
            "incomplete-body",
        ):
            headers["Connection"] = "close"  # the body may be partly unread: do not keep reading it
        return JSONResponse(
            exc.document(request.url.path), status_code=exc.status, headers=headers, media_type=PROBLEM_TYPE
        )

    @app.exception_handler(RequestValidationError)
    async def validation_handler(request: Request, exc: RequestValidationError):
        parts = []
        for err in exc.errors():
            where = ".".join(str(x) for x in err.get("loc", ()) if x not in ("query", "body"))
            parts.append(f"{where}: {err.get('msg', 'invalid')}")
        return await problem_handler(request, Problem("bad-parameter", "; ".join(parts) or "invalid parameters"))

    @app.exception_handler(StarletteHTTPException)
    async def http_handler(request: Request, exc: StarletteHTTPException):
        kind = {404: "not-found", 405: "method-not-allowed"}.get(exc.status_code)
        if kind is None:
            kind = "bad-parameter" if 400 <= exc.status_code < 500 else "internal"
        problem = Problem(kind, str(exc.detail), headers=getattr(exc, "headers", None))
        problem.status = exc.status_code
        return await problem_handler(request, problem)

    @app.exception_handler(Exception)
    async def bug_handler(request: Request, exc: Exception):
        import traceback

        traceback.print_exc()
        return await problem_handler(request, Problem("internal", f"{type(exc).__name__} (a bug; see the server log)"))

    # endpoints

    @app.post(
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
        source: Annotated[str, Query(alias="from", max_length=200, description="old illuminant: r,g,b, name, 3200K")],
        target: Annotated[str, Query(alias="to", max_length=200, description="new illuminant, same forms")],
        space: Text = "lin_rec709",
        method: Text = "bilinear",
        input_space: OptionalText = None,
        coefficients: OptionalText = None,
        alpha: OptionalText = None,
        blend: float | None = None,
        format: Annotated[
            Literal["exr", "input"], Query(description="exr (default), or the input's own format")
        ] = "exr",
        pixel_type: Annotated[
            Literal["input", "half", "float"],
            Query(description="input (default: each channel as in the input), or half/float for every float channel"),
        ] = "input",
    ):
        deadline = time.monotonic() + limits.timeout_s
        authorise(request)
        from relight.batch import Settings

        kwargs = await asyncio.get_running_loop().run_in_executor(
            None, relight_settings, source, target, space, method, input_space, coefficients, alpha, blend
        )
        settings = Settings(**kwargs)
        pool: Pool = state["pool"]
        with pool.admit():
            upload = Upload(state["root"])
            try:
                await receive_image(request, upload, limits, deadline)
                out_format = "openexr" if format == "exr" else upload.format
                if pixel_type != "input" and out_format not in ("openexr", "tiff"):
                    raise Problem(
                        "bad-parameter", f"pixel_type {pixel_type} needs EXR or TIFF output, not {out_format}"
                    )
                _, ext, content_type = FORMATS[out_format]
                output = os.path.join(upload.folder, "out" + ext)
                job = (upload.source, output, upload.format, settings, None if pixel_type == "input" else pixel_type)
                result = await pool.run(("relight", job), deadline)
            except BaseException:
                upload.remove()
                raise
        headers = {"Content-Disposition": f'attachment; filename="relit{ext}"'}
        if result.get("warnings"):
            headers["X-Relight-Warnings"] = " | ".join(result["warnings"])[:1000].encode("ascii", "replace").decode()
        return FileResponse(output, media_type=content_type, headers=headers, background=BackgroundTask(upload.remove))

    @app.post(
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
        source: Annotated[str, Query(alias="from", max_length=200, description="old illuminant: r,g,b, name, 3200K")],
        target: Annotated[str, Query(alias="to", max_length=200, description="new illuminant, same forms")],
        space: Text = "lin_rec709",
        method: Text = "bilinear",
        coefficients: OptionalText = None,
        alpha: OptionalText = None,
        blend: float | None = None,
        name: Annotated[str | None, Query(max_length=100, pattern=r"^[A-Za-z0-9_.][A-Za-z0-9_.\-]*$")] = None,
        archive: bool = False,
        lmt: bool = False,
    ):
        deadline = time.monotonic() + limits.timeout_s
        authorise(request)
        kwargs = await asyncio.get_running_loop().run_in_executor(
            None, relight_settings, source, target, space, method, None, coefficients, alpha, blend
        )
        kwargs.pop("input_space")
        kwargs["name"] = name
        pool: Pool = state["pool"]
        with pool.admit():
            upload = Upload(state["root"])
            try:
                result = await pool.run(("export", (kwargs, archive, lmt, upload.folder)), deadline)
            finally:
                upload.remove()
        media = "application/zip" if archive else "application/xml"
        headers = {"Content-Disposition": f'attachment; filename="{result["name"]}"', "X-Relight-Look": result["look"]}
        return Response(result["data"], media_type=media, headers=headers)

    @app.get("/v1/methods", summary="The relight methods", responses=openapi_responses("unauthorized"))
    async def methods_endpoint(request: Request) -> list[dict]:
        authorise(request)
        from relight.methods import methods

        return [{"name": m.name, "needs": m.needs, "summary": m.summary} for m in methods()]

    @app.get(
        "/v1/spaces",
        summary="The working spaces of the built-in OCIO config",
        responses=openapi_responses("unauthorized"),
    )
    async def spaces_endpoint(request: Request) -> list[str]:
        authorise(request)
        return _spaces()

    @app.get("/v1/illuminants", summary="The illuminant names", responses=openapi_responses("unauthorized"))
    async def illuminants_endpoint(request: Request) -> list[str]:
        authorise(request)
        return _names()

    @app.get("/healthz", summary="Liveness and worker state")
    async def healthz() -> dict:
        pool: Pool | None = state.get("pool")
        alive = pool.alive() if pool else 0
        return {
            "status": "ok" if alive else "degraded",
            "workers": alive,
            "jobs": limits.jobs,
            "running": pool.running if pool else 0,
            "queued": max(0, pool.admitted - pool.running) if pool else 0,
            "worker_restarts": pool.restarts if pool else 0,
        }

    @app.get(
        "/metrics",
        summary="Prometheus metrics (text format 0.0.4)",
        response_class=Response,
        responses={
            200: {"content": {"text/plain": {"schema": {"type": "string"}}}},
            **openapi_responses("unauthorized"),
        },
    )
    async def metrics_endpoint(request: Request):
        authorise(request)
        return Response(metrics.render(), media_type="text/plain; version=0.0.4; charset=utf-8")

    def openapi():
        if app.openapi_schema is None:
            schema = get_openapi(
                title=app.title,
                version=app.version,
                summary=app.summary,
                description=app.description,
                routes=app.routes,
            )
            schema.setdefault("components", {}).setdefault("schemas", {})["Problem"] = SCHEMA
            if api_key is not None:
                schema["components"]["securitySchemes"] = {"bearer": {"type": "http", "scheme": "bearer"}}
                for path, ops in schema["paths"].items():
                    if path.startswith("/v1/") or path == "/metrics":
                        for op in ops.values():
                            op["security"] = [{"bearer": []}]
            app.openapi_schema = schema
        return app.openapi_schema

    app.openapi = openapi
    app.state.limits = limits
    app.state.pool = lambda: state.get("pool")
    return app


@functools.lru_cache(maxsize=1)
def _spaces() -> list[str]:
    from relight.spaces import spaces

    return spaces()


def _warm_parent() -> None:
    """Load what parameter checks use (colour-science's names, OCIO's config, the method registry)."""
    _names()
    _spaces()
    check_method("bilinear")


def _version() -> str:
    try:
        from importlib.metadata import version

        return version("relight")
    except Exception:
        return "0"
