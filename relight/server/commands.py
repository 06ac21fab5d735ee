"""``relight serve``: ``add_parsers(subparsers)`` registers it; FastAPI and uvicorn load only when it runs."""

from __future__ import annotations

import ipaddress

from . import limits as limits_module

LOOPBACK_NAMES = {"localhost", "ip6-localhost"}


def is_loopback(host: str) -> bool:
    if host in LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def add_parsers(sub) -> None:
    """Register ``relight serve`` on the main parser's subparsers."""
    p = sub.add_parser(
        "serve",
        help="run the HTTP relight service (FastAPI under uvicorn)",
        description="Serve POST /v1/relight, /v1/ocio/export, GET /v1/methods, /v1/spaces, /v1/illuminants, "
        f"/healthz, /metrics and the OpenAPI docs at /docs. Each limit is a flag or an environment variable; "
        f"{limits_module.API_KEY_ENV} sets the bearer token, required to bind beyond localhost. See docs/server.md.",
    )
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8000, help="port (default 8000; 0 picks a free one)")
    p.add_argument("--log-level", default="info", choices=["critical", "error", "warning", "info", "debug"])
    limits_module.add_arguments(p)
    p.set_defaults(run=run)


def run(args) -> int:
    from ..cli import UsageError

    try:
        limits = limits_module.from_sources(args)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    key = limits_module.api_key()
    if key is None and not is_loopback(args.host):
        raise UsageError(f"binding to {args.host} (beyond localhost) needs an API key: set {limits_module.API_KEY_ENV}")
    if not 0 <= args.port <= 65535:
        raise UsageError(f"--port must be 0-65535, got {args.port}")
    import uvicorn

    from .app import create_app

    uvicorn.run(
        create_app(limits, key),
        host=args.host,
        port=args.port,
        log_level=args.log_level,
        timeout_graceful_shutdown=10,
        server_header=False,
    )
    return 0
