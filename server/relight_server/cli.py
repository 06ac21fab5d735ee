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


#: File descriptors kept beside the connections: the listening socket, logs, the workers' pipes, uploads.
RESERVED_FDS = 128
#: The least backlog and connections a lowered default may keep.
MIN_BACKLOG, MIN_CONNECTIONS = 128, 64
#: Backlogs of sockets that may be open beside the connections in a flood (see fit_descriptors).
BACKLOGS = 3


def fit_descriptors(limits: limits_module.Limits, explicit: bool) -> limits_module.Limits:
    """Raise this process's open-file limit (to its hard limit at most) so that the connections fit: each
    open one, and three backlogs (in a flood, asyncio accepts up to a backlog of sockets per turn of its
    loop before the protocol sees them, and the connections closed to make room are closed a turn later:
    19,000 idle sockets held the server at 6,919 descriptors with the defaults, ``python
    benchmarks/bench_server.py --attacks``). When they cannot fit, a ``max_connections`` or ``backlog``
    given is a :class:`UsageError`; the defaults are lowered, with a note."""
    import dataclasses
    import resource

    fixed = RESERVED_FDS + limits.uploads + 8 * limits.jobs
    need = limits.max_connections + BACKLOGS * limits.backlog + fixed
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if soft != resource.RLIM_INFINITY and soft < need:
        soft = need if hard == resource.RLIM_INFINITY else min(need, hard)
        resource.setrlimit(resource.RLIMIT_NOFILE, (soft, hard))
    if soft == resource.RLIM_INFINITY or soft >= need:
        return limits
    backlog = max(MIN_BACKLOG, min(limits.backlog, (soft - fixed - limits.max_connections) // BACKLOGS))
    connections = min(limits.max_connections, soft - fixed - BACKLOGS * backlog)
    if explicit or connections < MIN_CONNECTIONS:
        raise UsageError(
            f"--max-connections {limits.max_connections} and --backlog {limits.backlog} need {need} open files; "
            f"this process may open {soft} (ulimit -n): lower them or raise the limit"
        )
    print(
        f"relight-server: {soft} open files allowed (ulimit -n): at most {connections} connections, backlog {backlog}",
        file=sys.stderr,
    )
    return dataclasses.replace(limits, max_connections=connections, backlog=backlog)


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
    explicit = any(
        getattr(args, f"limit_{name}", None) is not None or bool(os.environ.get(limits_module.env_name(name)))
        for name in ("max_connections", "backlog")
    )
    return fit_descriptors(limits, explicit), key


def serve(args: argparse.Namespace) -> int:
    limits, key = configure(args)
    # The workers decode untrusted files: they are spawned with this environment, so it must not hold the key.
    os.environ.pop(limits_module.API_KEY_ENV, None)
    import uvicorn

    from .app import create_app
    from .connections import protocol_class

    app = create_app(limits, key)
    uvicorn.run(
        app,
        host=args.host,
        port=args.port,
        log_level=args.log_level,
        timeout_graceful_shutdown=10,
        server_header=False,
        http=protocol_class(limits, on_reject=app.state.service.metrics.reject),
        ws="none",  # no WebSocket endpoints: an Upgrade request is plain HTTP
        backlog=limits.backlog,
        timeout_keep_alive=limits.keepalive_timeout_s,
        h11_max_incomplete_event_size=limits.max_header_kb * 1024,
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
