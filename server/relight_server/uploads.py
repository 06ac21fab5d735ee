"""Uploads: streamed into a private folder, checked for size and pace while they stream, for format by magic bytes.

A body must keep coming: at most ``body_timeout_s`` between two reads, and on average at least
``min_upload_rate_kib`` once past the first ``body_timeout_s`` (it must have arrived by
``body_timeout_s + received / rate`` seconds, the rule of Apache's mod_reqtimeout), else 408; and all of
it within the request's deadline. A multipart body must end with its closing boundary.

The upload never names a path: each request gets a folder of random name under the server's private
(0700) folder, holding ``in<ext>`` (the upload, its extension chosen by its magic bytes) and
``out<ext>`` (the result); :meth:`Upload.remove` deletes it when the answer is sent.
"""

from __future__ import annotations

import asyncio
import os
import secrets
import shutil
import time

from fastapi import Request
from starlette.requests import ClientDisconnect

from .limits import Limits
from .problems import Problem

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


async def _chunks(request: Request, limits: Limits, deadline: float):
    """The body's chunks; 413 as soon as it passes the size limit, 408 when it comes too slowly (between
    reads or on average) or past ``deadline``."""
    limit = limits.max_body_bytes
    declared = request.headers.get("content-length")
    if declared is not None:
        try:
            if int(declared) > limit:
                raise Problem("too-large", f"the body is {int(declared)} bytes; the limit is {limit}")
        except ValueError:
            raise Problem("bad-parameter", "Content-Length is not a number") from None
    total = 0
    start = time.monotonic()
    stream = request.stream().__aiter__()
    while True:
        now = time.monotonic()
        by_rate = start + limits.body_timeout_s + total / limits.min_upload_rate  # mod_reqtimeout's rule
        wait = min(deadline, by_rate, now + limits.body_timeout_s) - now
        try:
            chunk = await asyncio.wait_for(stream.__anext__(), max(0.001, wait))
        except StopAsyncIteration:
            return
        except ClientDisconnect:
            raise Problem("incomplete-body", "the client closed the connection before the body was complete") from None
        except (asyncio.TimeoutError, TimeoutError):
            raise _too_slow(time.monotonic(), start, total, deadline, by_rate, limits) from None
        total += len(chunk)
        if total > limit:
            raise Problem("too-large", f"the body is over the limit of {limit} bytes")
        if chunk:
            yield chunk


def _too_slow(now: float, start: float, total: int, deadline: float, by_rate: float, limits: Limits) -> Problem:
    if now >= deadline:
        why = f"the body did not arrive within the time limit ({limits.timeout_s:g} s)"
    elif now >= by_rate:
        why = (
            f"the body came too slowly: {total} bytes in {now - start:.1f} s; the slowest allowed is "
            f"{limits.min_upload_rate_kib:g} KiB/s after the first {limits.body_timeout_s:g} s"
        )
    else:
        why = f"nothing of the body arrived for {limits.body_timeout_s:g} s"
    return Problem("request-timeout", why)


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
            async for chunk in _chunks(request, limits, deadline):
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
        async for chunk in _chunks(request, limits, deadline):
            parser.write(chunk)
        parser.finalize()
    except Problem:
        raise
    except Exception as exc:  # python-multipart's parse errors
        raise Problem("bad-multipart", f"malformed multipart body: {exc}") from None
    if not state["found"]:
        raise Problem("bad-multipart", "the multipart body has no file part (name it 'file')")
    if not state["done"]:  # python-multipart's finalize() accepts a body cut short: refuse it here
        raise Problem("bad-multipart", "the multipart body ends before its closing boundary (--boundary--)")
