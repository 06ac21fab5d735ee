"""The service's limits: one table, read from command-line flags, else environment variables, else defaults.

Every limit has a flag (``--max-body-mb``) and an environment variable (``RELIGHT_SERVER_MAX_BODY_MB``);
a flag wins over the variable, which wins over the default. The defaults are safe for a workstation:
bound memory, time and concurrency, and accept only the five image formats relight is for.
"""

from __future__ import annotations

import argparse
import os
from dataclasses import dataclass, fields

from relight.pool import cores

ENV_PREFIX = "RELIGHT_SERVER_"
API_KEY_ENV = "RELIGHT_SERVER_API_KEY"  # the bearer token; never a flag (it would show in `ps`)

#: Formats the service accepts, by magic bytes; OpenImageIO's reader names.
KNOWN_FORMATS = ("openexr", "png", "jpeg", "tiff", "hdr")


def _formats(text: str) -> tuple[str, ...]:
    names = tuple(sorted({n.strip().lower() for n in str(text).split(",") if n.strip()}))
    unknown = [n for n in names if n not in KNOWN_FORMATS]
    if unknown or not names:
        raise ValueError(f"formats must be a comma-separated subset of {','.join(KNOWN_FORMATS)}, got {text!r}")
    return names


def _positive_int(text) -> int:
    value = int(text)
    if value < 1:
        raise ValueError(f"must be 1 or more, got {text!r}")
    return value


def _non_negative_int(text) -> int:
    value = int(text)
    if value < 0:
        raise ValueError(f"must be 0 or more, got {text!r}")
    return value


def _positive_float(text) -> float:
    value = float(text)
    if not value > 0:
        raise ValueError(f"must be more than 0, got {text!r}")
    return value


def _default_jobs() -> int:
    return max(1, min(4, cores()))


@dataclass(frozen=True)
class Limits:
    """What the service accepts and how much work it takes on. Sizes in MiB, times in seconds."""

    max_body_mb: float = 512.0  # request body, refused (413) while it streams in
    max_pixels: int = 64 * 1024 * 1024  # width x height of any part (an 8K x 8K frame), from the header
    max_resolution: int = 16384  # width or height of any part's data window
    max_channels: int = 64  # channels of any part
    max_parts: int = 16  # subimages (EXR parts) and MIP levels together
    formats: tuple[str, ...] = KNOWN_FORMATS  # allowed formats, chosen by magic bytes
    timeout_s: float = 120.0  # per request: upload, queue wait and the job together
    jobs: int = _default_jobs()  # worker processes = CPU jobs at once
    queue: int = 8  # requests that may wait for a worker; beyond: 503 + Retry-After
    retry_after_s: int = 5  # the Retry-After of a 503
    worker_memory_mb: int = 8192  # RLIMIT_AS of each worker process (address space, not RSS)

    def __post_init__(self):
        object.__setattr__(self, "formats", _formats(",".join(self.formats)))

    @property
    def max_body_bytes(self) -> int:
        return int(self.max_body_mb * 1024 * 1024)


_PARSERS = {
    "max_body_mb": _positive_float,
    "max_pixels": _positive_int,
    "max_resolution": _positive_int,
    "max_channels": _positive_int,
    "max_parts": _positive_int,
    "formats": _formats,
    "timeout_s": _positive_float,
    "jobs": _positive_int,
    "queue": _non_negative_int,
    "retry_after_s": _positive_int,
    "worker_memory_mb": _positive_int,
}

_HELP = {
    "max_body_mb": "largest request body in MiB, refused with 413 while it streams in",
    "max_pixels": "largest width x height of any image part, checked from the header before decoding",
    "max_resolution": "largest width or height of any image part",
    "max_channels": "most channels in any image part",
    "max_parts": "most subimages (EXR parts) and MIP levels in a file",
    "formats": f"allowed input formats, by magic bytes (subset of {','.join(KNOWN_FORMATS)})",
    "timeout_s": "per-request time limit in seconds (upload, queue wait and relight)",
    "jobs": "worker processes: image jobs run at once",
    "queue": "requests that may wait for a worker; beyond that, 503 with Retry-After",
    "retry_after_s": "the Retry-After seconds of a 503",
    "worker_memory_mb": "address-space limit of each worker process in MiB (RLIMIT_AS)",
}


def env_name(name: str) -> str:
    return ENV_PREFIX + name.upper()


def flag_name(name: str) -> str:
    return "--" + name.replace("_", "-")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """One flag per limit; the default shown is the environment's value, else the built-in one."""
    defaults = Limits()
    for f in fields(Limits):
        default = getattr(defaults, f.name)
        shown = ",".join(default) if isinstance(default, tuple) else default
        parser.add_argument(
            flag_name(f.name),
            dest=f"limit_{f.name}",
            default=None,
            metavar=f.name.split("_")[-1].upper(),
            help=f"{_HELP[f.name]} (env {env_name(f.name)}; default {shown})",
        )


def from_sources(args: argparse.Namespace | None = None, environ=None) -> Limits:
    """Limits from flags (``args``), else environment variables, else defaults; ValueError names the bad one."""
    environ = os.environ if environ is None else environ
    values = {}
    for f in fields(Limits):
        flag = getattr(args, f"limit_{f.name}", None) if args is not None else None
        text, where = (flag, flag_name(f.name)) if flag is not None else (environ.get(env_name(f.name)), None)
        where = where or env_name(f.name)
        if text is None or text == "":
            continue
        try:
            values[f.name] = _PARSERS[f.name](text)
        except ValueError as exc:
            raise ValueError(f"{where}: {exc}") from None
    return Limits(**values)


def api_key(environ=None) -> str | None:
    """The bearer token from :data:`API_KEY_ENV`, or None when unset or empty."""
    environ = os.environ if environ is None else environ
    key = environ.get(API_KEY_ENV, "").strip()
    return key or None
