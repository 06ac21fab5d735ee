"""The API key, checked before anything else looks at a request: before routing and parameter validation.

With a key set, every path needs ``Authorization: Bearer <key>`` (compared in constant time) except
:data:`PUBLIC`: the health check, and the web page's HTML and scripts (page.py), which hold no data and
ask for the key themselves. So an unauthenticated request is 401 whatever else is wrong with it, the
OpenAPI schema and ``/docs`` are behind the key, and an unknown path is 401, not 404.
"""

from __future__ import annotations

import hmac

from fastapi.responses import JSONResponse

from .problems import PROBLEM_TYPE, Problem

#: Paths open without the key (exact), and prefixes (the page's static files).
PUBLIC = frozenset({"/healthz", "/"})
PUBLIC_PREFIXES = ("/static/",)


def is_public(path: str) -> bool:
    return path in PUBLIC or path.startswith(PUBLIC_PREFIXES)


def authorised(headers, key: str) -> bool:
    """Whether the ASGI ``headers`` carry ``Authorization: Bearer <key>``."""
    value = b""
    for name, raw in headers:
        if name.lower() == b"authorization":
            value = raw
            break
    scheme, _, token = value.decode("latin-1").partition(" ")
    return scheme.lower() == "bearer" and hmac.compare_digest(token.strip().encode(), key.encode())


class KeyCheck:
    """Pure ASGI: 401 problem documents for requests without the key; ``on_reject(kind)`` counts them."""

    def __init__(self, app, key: str | None, on_reject=None):
        self.app = app
        self.key = key
        self.on_reject = on_reject

    async def __call__(self, scope, receive, send):
        if self.key is None or scope["type"] != "http" or is_public(scope.get("path", "")):
            return await self.app(scope, receive, send)
        if authorised(scope.get("headers") or (), self.key):
            return await self.app(scope, receive, send)
        if self.on_reject is not None:
            self.on_reject("unauthorized")
        problem = Problem("unauthorized", "send Authorization: Bearer <key>", headers={"WWW-Authenticate": "Bearer"})
        response = JSONResponse(
            problem.document(scope.get("path")),
            status_code=problem.status,
            headers=problem.headers,
            media_type=PROBLEM_TYPE,
        )
        await response(scope, receive, send)
