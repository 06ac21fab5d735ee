"""The HTTP connections under the app: uvicorn's h11 protocol with the limits a server open to anyone needs.

uvicorn parses HTTP with h11; :func:`protocol_class` gives it a subclass (uvicorn's ``http=`` setting) that
adds, per connection:

- a header timeout: a request's line and headers must be in within ``header_timeout_s`` of the connection's
  opening (or, on a kept-alive connection, of the next request's first byte); else 408 and the connection
  is closed (a silent or half-sent header no longer holds a socket for minutes);
- a connection limit: beyond ``max_connections`` the connection idle longest (waiting for a request or
  kept alive) is closed to make room, so idle sockets cannot lock others out; when every connection is
  busy, the new one is answered 503 and closed, unless its first line is ``GET /healthz`` (a few such
  probes, :data:`HEALTH_PROBES`): the health check does not depend on the connection slots;
- ``Connection: close`` on every early reply (a response that starts before its request's body was read
  to the end), after which the body is not read: the connection is half-closed once the reply is out and
  what the client still sends is discarded for at most :data:`LINGER_S` (a lingering close, as nginx's),
  so that the client sees the reply rather than a reset;
- problem documents (``application/problem+json``) for what the parser refuses (400, 431 when the headers
  are over ``max_header_kb``, 501 for a transfer coding h11 does not know), the header timeout and the
  connection limit.

uvicorn's own ``timeout_keep_alive``, ``backlog`` and ``h11_max_incomplete_event_size`` are set from the
limits too (:mod:`relight_server.cli`). :func:`quiet_logs` rate-limits the server's error logs (accept()
failing with EMFILE, bad requests), so that no client can flood them.

:class:`ReceiveWatch` (ASGI middleware) and :func:`client_gone` tell a request's handler that its client has
gone away, so that its job is cancelled (:meth:`relight_server.workers.Workers.run`).
"""

from __future__ import annotations

import asyncio
import contextvars
import http
import json
import logging
import re
import time
from collections import OrderedDict

import h11
from uvicorn.protocols.http.h11_impl import H11Protocol

from .limits import Limits
from .problems import PROBLEM_TYPE, Problem

#: Seconds a connection whose reply went out early keeps discarding what its client still sends.
LINGER_S = 2.0
#: Bytes discarded at most while lingering.
LINGER_BYTES = 16 * 1024 * 1024
#: Connections past ``max_connections`` that may stay open long enough to show they are a health check
#: (``GET /healthz``, answered even when every connection is busy); beyond, or when they are not, 503.
HEALTH_PROBES = 16
#: Seconds between two log lines of the same kind; the lines in between are counted, not written.
LOG_INTERVAL_S = 10.0

_STATUS_KINDS = {431: "headers-too-large", 501: "not-implemented"}


class _Parser(h11.Connection):
    """h11's connection that keeps the protocol error it raised: its status hint says 400, 431 or 501."""

    error: h11.RemoteProtocolError | None = None

    def next_event(self):
        try:
            return super().next_event()
        except h11.RemoteProtocolError as exc:
            self.error = exc
            raise


class _Transport:
    """The connection's transport as uvicorn sees it: ``close()`` lingers when the client is still sending."""

    def __init__(self, transport: asyncio.Transport, protocol: RelightProtocol):
        self._transport = transport
        self._protocol = protocol

    def __getattr__(self, name):
        return getattr(self._transport, name)

    def close(self) -> None:
        self._protocol.close_gracefully()


def problem_bytes(kind: str, detail: str, headers: dict | None = None) -> bytes:
    """A whole HTTP/1.1 response carrying the problem document of ``kind``, with ``Connection: close``."""
    problem = Problem(kind, detail, headers=headers)
    body = json.dumps(problem.document()).encode()
    try:
        phrase = http.HTTPStatus(problem.status).phrase
    except ValueError:
        phrase = ""
    lines = [
        f"HTTP/1.1 {problem.status} {phrase}",
        f"content-type: {PROBLEM_TYPE}",
        f"content-length: {len(body)}",
        "connection: close",
        *(f"{name}: {value}" for name, value in problem.headers.items()),
    ]
    return ("\r\n".join(lines) + "\r\n\r\n").encode("latin-1") + body


class RelightProtocol(H11Protocol):
    """uvicorn's h11 protocol with the header timeout, the connection limit, early replies that close, and
    problem documents for what the parser refuses; see the module's docstring. Made by :func:`protocol_class`."""

    LIMITS: Limits = Limits(worker_memory_mb=1)
    RETRY_AFTER_S: int = 5

    @staticmethod
    def on_reject(kind: str) -> None:
        """Called once per connection refused or closed by a limit, with the problem's kind (for the metrics)."""

    def __init__(self, config, server_state, app_state, _loop=None):
        super().__init__(config, server_state, app_state, _loop)
        self.conn = _Parser(h11.SERVER, self.LIMITS.max_header_kb * 1024)
        self._header_timer: asyncio.TimerHandle | None = None
        self._linger_timer: asyncio.TimerHandle | None = None
        self._lingering = 0  # bytes discarded while lingering, or 0 when not lingering
        self._real: asyncio.Transport | None = None
        self._held = None  # the request cycle whose keep-alive is off while its body is unread
        self._probe: bytes | None = None  # past the connection limit: what it sent while it may be a health check

    @property
    def _idle(self) -> OrderedDict:
        """The server's connections that wait for a request, the longest idle first."""
        idle = getattr(self.server_state, "relight_idle", None)
        if idle is None:
            idle = self.server_state.relight_idle = OrderedDict()
        return idle

    # --- opening, limits, timeouts --------------------------------------------------------------------

    def connection_made(self, transport) -> None:
        self._real = transport
        super().connection_made(_Transport(transport, self))
        self._arm_header_timer()
        if len(self.connections) > self.LIMITS.max_connections and not self._make_room():
            if self._probes() < HEALTH_PROBES:  # it may be a health check: its first line decides
                self._probe = b""
                self.server_state.relight_probes = self._probes() + 1
                return
            self._refuse_full()
            return
        self._idle[self] = None

    def _probes(self) -> int:
        return getattr(self.server_state, "relight_probes", 0)

    def _refuse_full(self) -> None:
        self.on_reject("too-many-connections")
        self._reply_and_close(
            "too-many-connections",
            f"{self.LIMITS.max_connections} connections are open and busy; retry after {self.RETRY_AFTER_S} s",
            {"Retry-After": str(self.RETRY_AFTER_S)},
            linger=False,  # overloaded: no time for this one
        )

    def _end_probe(self) -> None:
        if self._probe is not None:
            self._probe = None
            self.server_state.relight_probes = max(0, self._probes() - 1)

    def _probe_data(self, data: bytes) -> bytes | None:
        """A connection past the limit: its bytes until its first line shows whether it is a health check
        (then they go to h11 and it is served), else None: it is refused, 503."""
        self._probe += data
        head = self._probe
        if len(head) < len(b"HEAD /healthz ") and b"\n" not in head:
            return b""  # not enough to tell yet
        self._end_probe()
        if re.match(rb"(GET|HEAD) /healthz[ ?]", head):
            return head
        self._refuse_full()
        return None

    def _make_room(self) -> bool:
        """Close the connection idle longest (never this one); False when none is idle."""
        for other in self._idle:
            if other is not self:
                other._evict()
                return True
        return False

    def _evict(self) -> None:
        self._idle.pop(self, None)
        if self.conn.their_state is h11.IDLE and self.conn.trailing_data[0]:  # a request's head half-sent
            self.on_reject("request-timeout")
            self._reply_and_close("request-timeout", "the request's headers were not complete; connection closed")
        else:  # waiting, or kept alive: a client may always find an idle connection closed
            self._real.close()

    def _arm_header_timer(self) -> None:
        if self._header_timer is None:
            self._header_timer = self.loop.call_later(self.LIMITS.header_timeout_s, self._header_timeout)

    def _disarm_header_timer(self) -> None:
        if self._header_timer is not None:
            self._header_timer.cancel()
            self._header_timer = None

    def _header_timeout(self) -> None:
        self._header_timer = None
        if self.conn.their_state is h11.IDLE and not self._real.is_closing():
            self._idle.pop(self, None)
            self.on_reject("request-timeout")
            seconds = self.LIMITS.header_timeout_s
            self._reply_and_close("request-timeout", f"the request's line and headers took over {seconds:g} s")

    # --- what h11 sees ----------------------------------------------------------------------------------

    def data_received(self, data: bytes) -> None:
        if self._probe is not None:
            data = self._probe_data(data)
            if not data:
                return
        if self._lingering:
            self._lingering += len(data)
            if self._lingering > LINGER_BYTES:
                self._real.close()
            return
        if self.conn.their_state is h11.IDLE:
            self._arm_header_timer()
            # h11 bounds only a head still incomplete; one that arrives whole in a read is bounded here
            pending = self.conn.trailing_data[0] + data
            end = pending.find(b"\r\n\r\n")
            if (end if end >= 0 else len(pending)) > self.LIMITS.max_header_kb * 1024:
                self._idle.pop(self, None)
                self.on_reject("headers-too-large")
                self._reply_and_close(
                    "headers-too-large", f"the request's line and headers are over {self.LIMITS.max_header_kb} KiB"
                )
                return
        super().data_received(data)

    def handle_events(self) -> None:
        super().handle_events()
        if self.conn.their_state is not h11.IDLE:  # a request's head is in: it is busy, its time is the app's
            self._disarm_header_timer()
            self._idle.pop(self, None)
        cycle = self.cycle
        if cycle is None or cycle.response_started:
            return
        # Keep-alive only once the body is read to the end: a reply before that says Connection: close.
        body_pending = self.conn.their_state is h11.SEND_BODY
        if body_pending and cycle.keep_alive:
            cycle.keep_alive, self._held = False, cycle
        elif not body_pending and self._held is cycle:
            self._held = None
            cycle.keep_alive = time.monotonic() < self.deadline

    def on_response_complete(self) -> None:
        super().on_response_complete()
        if self.conn.their_state is h11.IDLE and not self._real.is_closing():
            self._idle[self] = None
            self._idle.move_to_end(self)

    def send_400_response(self, msg: str) -> None:
        error = self.conn.error
        hint = getattr(error, "error_status_hint", 400)
        self._idle.pop(self, None)
        self._disarm_header_timer()
        kind = _STATUS_KINDS.get(hint, "bad-request")
        limit = f" (the limit is {self.LIMITS.max_header_kb} KiB)" if kind == "headers-too-large" else ""
        self.on_reject(kind)
        self._reply_and_close(kind, f"malformed HTTP request: {error or msg}{limit}")

    # --- closing ----------------------------------------------------------------------------------------

    def _reply_and_close(self, kind: str, detail: str, headers: dict | None = None, *, linger: bool = True) -> None:
        """Write the problem of ``kind`` straight to the socket (whatever h11's state), then close."""
        real = self._real
        if real is None or real.is_closing():
            return
        real.write(problem_bytes(kind, detail, headers))
        if linger:
            self._linger()
        else:
            real.close()

    def close_gracefully(self) -> None:
        """uvicorn's close: at once, unless the client is still sending a body nobody reads, then a linger."""
        if self._real.is_closing() or self._lingering:
            return
        if self.conn.their_state is h11.SEND_BODY:
            self._linger()
        else:
            self._real.close()

    def _linger(self) -> None:
        real = self._real
        if not real.can_write_eof():
            real.close()
            return
        self._lingering = 1
        self._disarm_header_timer()
        real.write_eof()  # the reply goes out, then FIN; what the client still sends is read and dropped
        self.flow.resume_reading()
        self._linger_timer = self.loop.call_later(LINGER_S, real.close)

    def connection_lost(self, exc) -> None:
        self._end_probe()
        self._idle.pop(self, None)
        self._disarm_header_timer()
        if self._linger_timer is not None:
            self._linger_timer.cancel()
        super().connection_lost(exc)


def protocol_class(limits: Limits, on_reject=None) -> type[RelightProtocol]:
    """The protocol for uvicorn's ``http=``, with these limits; ``on_reject(kind)`` counts refusals."""
    attributes = {"LIMITS": limits, "RETRY_AFTER_S": limits.retry_after_s}
    if on_reject is not None:
        attributes["on_reject"] = staticmethod(on_reject)
    return type("RelightH11Protocol", (RelightProtocol,), attributes)


# --- logs -----------------------------------------------------------------------------------------------


class RateLimit(logging.Filter):
    """At most one record per kind (its message template's first line) every ``interval_s`` seconds; the
    next one written says how many were dropped. A bounded number of kinds is remembered."""

    KINDS = 256

    def __init__(self, interval_s: float = LOG_INTERVAL_S):
        super().__init__()
        self.interval_s = interval_s
        self._seen: OrderedDict = OrderedDict()  # kind -> [last written, dropped since]

    def filter(self, record: logging.LogRecord) -> bool:
        kind = str(record.msg).split("\n", 1)[0][:200]
        now = time.monotonic()
        seen = self._seen.get(kind)
        if seen is not None and now - seen[0] < self.interval_s:
            seen[1] += 1
            return False
        if seen is not None and seen[1]:
            record.msg = f"{record.msg}\n(and {seen[1]} more like it in the last {now - seen[0]:.0f} s, not logged)"
        self._seen[kind] = [now, 0]
        self._seen.move_to_end(kind)
        while len(self._seen) > self.KINDS:
            self._seen.popitem(last=False)
        return True


#: The loggers a client can make write: asyncio's (accept() errors such as EMFILE) and uvicorn's.
NOISY_LOGGERS = ("asyncio", "uvicorn.error")


def quiet_logs(interval_s: float = LOG_INTERVAL_S) -> None:
    """Rate-limit :data:`NOISY_LOGGERS` (once per process)."""
    for name in NOISY_LOGGERS:
        logger = logging.getLogger(name)
        if not any(isinstance(f, RateLimit) for f in logger.filters):
            logger.addFilter(RateLimit(interval_s))


# --- the client going away ------------------------------------------------------------------------------

_RECEIVE: contextvars.ContextVar = contextvars.ContextVar("relight_receive", default=None)


class ReceiveWatch:
    """ASGI middleware: keeps each HTTP request's ``receive`` and whether its body has been read to the end,
    for :func:`client_gone`."""

    def __init__(self, app):
        self.app = app

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        headers = dict(scope.get("headers") or ())
        has_body = headers.get(b"content-length", b"0").strip() not in (b"0", b"") or b"transfer-encoding" in headers
        state = {"body_read": not has_body, "receive": receive}

        async def tracked():
            message = await receive()
            if message["type"] == "http.request" and not message.get("more_body", False):
                state["body_read"] = True
            return message

        async def closing(message):
            if message["type"] == "http.response.start" and not state["body_read"]:
                # an early reply: the rest of the body is not read, so the connection closes; say so (h11
                # would not: the protocol, not h11, decides to close)
                headers = list(message.get("headers") or ())
                if not any(k.lower() == b"connection" for k, _ in headers):
                    message = {**message, "headers": [*headers, (b"connection", b"close")]}
            await send(message)

        token = _RECEIVE.set(state)
        try:
            await self.app(scope, tracked, closing)
        finally:
            _RECEIVE.reset(token)


async def client_gone() -> None:
    """Return once this request's client has closed its connection. Never returns when that cannot be known
    without reading a body nobody asked for (or outside a request)."""
    state = _RECEIVE.get()
    forever = asyncio.Event()
    if state is None or not state["body_read"]:
        await forever.wait()
    while True:
        message = await state["receive"]()
        if message["type"] == "http.disconnect":
            return
        if message.get("body") or message.get("more_body"):  # a body after all: do not drain it
            await forever.wait()
