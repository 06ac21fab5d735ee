"""Who may ask: checked once per request, before routing and parameter validation (pure ASGI middleware).

:class:`Access`, in order:

- the Host header: with no API key the service is for this machine only, and a web page elsewhere must not
  reach it by pointing a name of its own at 127.0.0.1 (DNS rebinding): the Host must be a loopback name
  (``localhost``, ``127.0.0.1``, ``::1``), else 421. ``allowed_hosts`` (a limit) names others, ``*`` any;
  with a key, any host is accepted by default;
- the origin: a request from a browser page of another origin (an ``Origin`` that is not this service's
  own, or ``Sec-Fetch-Site: cross-site``/``same-site``) is refused with 403 before it does any work, so a
  cross-site ``text/plain`` POST (which a browser sends without asking) is never processed. Clients that
  are not browsers send neither header;
- the API key: with one set, every path needs ``Authorization: Bearer <key>`` (compared in constant time)
  except :data:`PUBLIC`: the health check, and the web page's HTML and scripts (page.py), which hold no
  data and ask for the key themselves. An unauthenticated request is 401 whatever else is wrong with it;
  the OpenAPI schema is behind the key, and an unknown path is 401, not 404. Several keys may be given,
  comma-separated: each is a client of its own. An address that sent ``key_failures`` wrong keys waits
  1 s before its next try, then 2, 4... up to :data:`MAX_BACKOFF_S` (429 with Retry-After, its key not
  even compared); a right key clears its count. A request with no key is not a guess: it is not counted
  (a page's first requests, before it asks for the key).

The request's client, for the fair share (:mod:`relight_server.workers`), is its key when there is one,
else its address: :func:`current_client`.
"""

from __future__ import annotations

import contextvars
import hmac
import math
import time
from collections import OrderedDict

from fastapi.responses import JSONResponse

from .problems import PROBLEM_TYPE, Problem

#: Paths open without the key (exact), and prefixes (the page's static files).
PUBLIC = frozenset({"/healthz", "/"})
PUBLIC_PREFIXES = ("/static/",)
#: The Host names accepted without a key (and without ``allowed_hosts``).
LOOPBACK_HOSTS = ("localhost", "127.0.0.1", "::1")
#: The longest wait an address is given after wrong keys, seconds.
MAX_BACKOFF_S = 60.0
#: Addresses whose wrong keys are remembered (the least recently seen are forgotten first).
MAX_ADDRESSES = 10_000

_CLIENT: contextvars.ContextVar = contextvars.ContextVar("relight_client", default="")


def current_client() -> str:
    """This request's client: ``key:N`` for its API key, else ``addr:ADDRESS``; empty outside a request."""
    return _CLIENT.get()


def is_public(path: str) -> bool:
    return path in PUBLIC or path.startswith(PUBLIC_PREFIXES)


def split_keys(api_key: str | None) -> tuple[str, ...]:
    """The API keys of ``api_key`` (comma-separated); empty: no key."""
    return tuple(k.strip() for k in (api_key or "").split(",") if k.strip())


def _header(headers, name: bytes) -> bytes | None:
    for key, value in headers:
        if key.lower() == name:
            return value
    return None


def key_index(headers, keys: tuple[str, ...]) -> int | None:
    """Which of ``keys`` the ASGI ``headers`` carry as ``Authorization: Bearer <key>``, or None. Every key is
    compared, in constant time each."""
    scheme, _, token = (_header(headers, b"authorization") or b"").decode("latin-1").partition(" ")
    token_bytes = token.strip().encode("latin-1")
    found = None
    for i, key in enumerate(keys):
        if hmac.compare_digest(token_bytes, key.encode()) and scheme.lower() == "bearer":
            found = i
    return found


def host_name(host: str) -> str:
    """The name of a Host header's value, without its port: ``[::1]:8000`` -> ``::1``."""
    host = host.strip().lower()
    if host.startswith("["):
        return host[1 : host.find("]")] if "]" in host else host[1:]
    return host.rsplit(":", 1)[0] if host.count(":") == 1 else host


def cross_origin(headers) -> str | None:
    """Why a browser sent this request from another origin, or None (same origin, or not a browser)."""
    site = (_header(headers, b"sec-fetch-site") or b"").decode("latin-1").strip().lower()
    if site in ("cross-site", "same-site"):
        return f"Sec-Fetch-Site: {site}"
    origin = _header(headers, b"origin")
    if origin is None:
        return None
    origin_text = origin.decode("latin-1").strip()
    host = (_header(headers, b"host") or b"").decode("latin-1").strip().lower()
    _, sep, authority = origin_text.lower().partition("://")
    if origin_text == "null" or not sep or authority.rstrip("/") != host:
        return f"Origin {origin_text[:100]!r} is not this service's"
    return None


class Backoff:
    """Wrong keys per address: after ``free`` of them, each one more doubles the wait before the next."""

    def __init__(self, free: int):
        self.free = free
        self._seen: OrderedDict[str, list] = OrderedDict()  # address -> [failures, not before (monotonic)]

    def wait(self, address: str) -> float:
        """Seconds ``address`` must still wait before its key is compared again (0: none)."""
        seen = self._seen.get(address)
        return max(0.0, seen[1] - time.monotonic()) if seen else 0.0

    def failed(self, address: str) -> float:
        """Count a wrong key; the wait it now has."""
        seen = self._seen.setdefault(address, [0, 0.0])
        self._seen.move_to_end(address)
        seen[0] += 1
        over = seen[0] - self.free
        if over > 0:
            seen[1] = time.monotonic() + min(MAX_BACKOFF_S, 2.0 ** (over - 1))
        while len(self._seen) > MAX_ADDRESSES:
            self._seen.popitem(last=False)
        return self.wait(address)

    def succeeded(self, address: str) -> None:
        self._seen.pop(address, None)


class Access:
    """Pure ASGI: the Host, the origin and the key (see the module's docstring); ``on_reject(kind)`` counts
    what is refused."""

    def __init__(self, app, keys=(), allowed_hosts=(), key_failures: int = 5, on_reject=None):
        self.app = app
        self.keys = tuple(keys)
        hosts = tuple(allowed_hosts) or (() if self.keys else LOOPBACK_HOSTS)
        self.hosts = None if "*" in hosts or not hosts else frozenset(hosts)
        self.backoff = Backoff(key_failures)
        self.on_reject = on_reject

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        path = scope.get("path", "")
        headers = scope.get("headers") or ()
        address = (scope.get("client") or ("?", 0))[0]
        client = f"addr:{address}"
        try:
            if self.hosts is not None and path != "/healthz":
                host = (_header(headers, b"host") or b"").decode("latin-1")
                if host_name(host) not in self.hosts:
                    raise Problem("unknown-host", f"Host {host[:100]!r} is not a name of this service")
            if not is_public(path):
                why = cross_origin(headers)
                if why:
                    raise Problem("cross-origin", f"{why}: a page of another origin may not use this service")
            if self.keys and not is_public(path):
                client = self._check_key(headers, address)
        except Problem as problem:
            if self.on_reject is not None:
                self.on_reject(problem.kind)
            return await _answer(problem, scope, receive, send)
        token = _CLIENT.set(client)
        try:
            await self.app(scope, receive, send)
        finally:
            _CLIENT.reset(token)

    def _check_key(self, headers, address: str) -> str:
        if _header(headers, b"authorization") is None:  # no key sent, none guessed: a page before it asks
            raise Problem("unauthorized", "send Authorization: Bearer <key>", headers={"WWW-Authenticate": "Bearer"})
        wait = self.backoff.wait(address)
        if wait > 0:
            raise _too_many(wait)
        index = key_index(headers, self.keys)
        if index is None:
            wait = self.backoff.failed(address)
            extra = {"Retry-After": str(math.ceil(wait))} if wait > 0 else {}
            raise Problem(
                "unauthorized", "send Authorization: Bearer <key>", headers={"WWW-Authenticate": "Bearer", **extra}
            )
        self.backoff.succeeded(address)
        return f"key:{index}"


def _too_many(wait: float) -> Problem:
    return Problem(
        "too-many-requests",
        f"too many wrong API keys from this address: retry after {math.ceil(wait)} s",
        headers={"Retry-After": str(math.ceil(wait))},
    )


async def _answer(problem: Problem, scope, receive, send) -> None:
    """The problem document (an early reply: connections.ReceiveWatch says Connection: close)."""
    response = JSONResponse(
        problem.document(scope.get("path")),
        status_code=problem.status,
        headers=problem.headers,
        media_type=PROBLEM_TYPE,
    )
    await response(scope, receive, send)
