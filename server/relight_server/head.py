"""``HEAD`` for every ``GET`` route (RFC 9110: a server that answers GET answers HEAD), as pure ASGI middleware.

FastAPI's routes answer only the methods they declare, so ``HEAD /`` was 405. :class:`HeadAsGet` serves a
HEAD as the GET of the same route with its body left out (its headers, Content-Length included, kept);
a route that declares HEAD itself (``/healthz``), or a mount (the static files), answers it on its own.
"""

from __future__ import annotations

from starlette.routing import Match

from .metrics import app_routes


def _get_route(scope) -> bool:
    """Whether a route answers GET but not HEAD at this path."""
    partial = False
    for route in app_routes(scope):
        try:
            match, _ = route.matches(scope)
        except Exception:  # a route that cannot judge this scope does not answer it
            continue
        if match is Match.FULL:
            return False
        if match is Match.PARTIAL and "GET" in (getattr(route, "methods", None) or ()):
            partial = True
    return partial


class HeadAsGet:
    def __init__(self, app):
        self.app = app

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http" or scope.get("method") != "HEAD" or not _get_route(scope):
            return await self.app(scope, receive, send)

        async def without_body(message):
            if message["type"] == "http.response.body":
                message = {**message, "body": b""}
            await send(message)

        await self.app({**scope, "method": "GET"}, receive, without_body)
