"""``relight serve ARGS...``: ``relight_server.cli.main(ARGS)``, the HTTP service's own command line.

The service is its own distribution (``relight-server``, package ``relight_server``, in ``server/``);
every argument after ``serve`` is its own, ``--help`` included. Without it, ``relight serve`` says how to
install it (exit code 2).
"""

from __future__ import annotations

HELP = "run the HTTP relight service (FastAPI under uvicorn)"
MISSING = "relight serve needs the relight-server package: pip install ./server"


def _not_installed(exc: ImportError, package: str) -> bool:
    """Whether ``exc`` says ``package`` itself is missing (not one of its own imports)."""
    name = getattr(exc, "name", None) or ""
    return name == package or name.startswith(package + ".") or package.startswith(name + ".")


def serve(argv: list[str]) -> int:
    from ..errors import UsageError

    try:
        from relight_server.cli import main
    except ImportError as exc:
        if not _not_installed(exc, "relight_server"):
            raise  # installed, but broken: main() reports it as an error
        raise UsageError(MISSING) from None
    return main(list(argv))


def cmd_serve(args) -> int:
    return serve(args.args)
