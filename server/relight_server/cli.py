"""The service's command: ``relight-server [--host H] [--port P] [limit flags]``, also ``relight serve ...``
(the core command passes its arguments to :func:`main`) and ``python -m relight_server ...``.

:func:`main` parses, checks the limits (a flag, else a ``RELIGHT_SERVER_*`` variable, else the default)
and the API key rule, then runs uvicorn; it returns the exit code: 0 when the server stopped, 2 for a
usage error (``relight: error: ...`` on stderr, or argparse's usage message). FastAPI and uvicorn load
only when the server starts, so ``--help`` and bad flags answer at once.
"""

from __future__ import annotations

import argparse
import ipaddress
import os
import sys

from relight.errors import UsageError, safe_text

from . import limits as limits_module

LOOPBACK_NAMES = {"localhost", "ip6-localhost"}

DESCRIPTION = (
    "Serve POST /v1/relight, /v1/ocio/export, GET /v1/methods, /v1/spaces, /v1/illuminants, /healthz, "
    "/metrics and the OpenAPI docs at /docs. Each limit is a flag or an environment variable; "
    f"{limits_module.API_KEY_ENV} sets the bearer token, required to bind beyond localhost. See docs/server.md."
)


def is_loopback(host: str) -> bool:
    if host in LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def _default_prog() -> str:
    # "relight serve" when the core command passes its arguments here, else this command's own name
    return "relight serve" if os.path.basename(sys.argv[0] or "") == "relight" else "relight-server"


def build_parser(prog: str | None = None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=prog or _default_prog(), description=DESCRIPTION)
    parser.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    parser.add_argument("--port", type=int, default=8000, help="port (default 8000; 0 picks a free one)")
    parser.add_argument("--log-level", default="info", choices=["critical", "error", "warning", "info", "debug"])
    parser.add_argument("--debug", action="store_true", help="print the traceback of an error")
    limits_module.add_arguments(parser)
    return parser


def configure(args: argparse.Namespace) -> tuple[limits_module.Limits, str | None]:
    """The limits and the API key for these arguments; :class:`UsageError` names what is wrong."""
    try:
        limits = limits_module.from_sources(args)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    key = limits_module.api_key()
    if key is None and not is_loopback(args.host):
        raise UsageError(f"binding to {args.host} (beyond localhost) needs an API key: set {limits_module.API_KEY_ENV}")
    if not 0 <= args.port <= 65535:
        raise UsageError(f"--port must be 0-65535, got {args.port}")
    return limits, key


def serve(args: argparse.Namespace) -> int:
    limits, key = configure(args)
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


def main(argv: list[str] | None = None, *, prog: str | None = None) -> int:
    """Run the service with command-line arguments ``argv`` (default ``sys.argv[1:]``); the exit code."""
    parser = build_parser(prog)
    try:
        args = parser.parse_args(sys.argv[1:] if argv is None else list(argv))
    except SystemExit as exc:  # --help (0) or argparse's usage error (2), already printed
        return exc.code if isinstance(exc.code, int) else 2
    try:
        return serve(args)
    except UsageError as exc:
        if args.debug:
            import traceback

            traceback.print_exc()
        print(f"relight: error: {safe_text(exc)}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        return 130


def entry_point() -> None:
    """The ``relight-server`` console script."""
    sys.exit(main())
