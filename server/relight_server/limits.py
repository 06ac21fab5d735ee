"""The service's limits: one table, read from command-line flags, else environment variables, else defaults.

Every limit has a flag (``--max-body-mb``) and an environment variable (``RELIGHT_SERVER_MAX_BODY_MB``);
a flag wins over the variable, which wins over the default. The defaults are safe for a workstation:
bound memory, time, connections and concurrency, and accept only the five image formats relight is for.
The workers' memory limit defaults to a share of the machine's memory (its cgroup's limit, in a
container) among the jobs: :func:`default_worker_memory_mb`.
"""

from __future__ import annotations

import argparse
import os
from dataclasses import dataclass, fields

from relight.batch.pool import cores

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


def _hosts(text) -> tuple[str, ...]:
    """Host names (no port) the Host header may carry, comma-separated; ``*``: any; empty: the default."""
    names = text if isinstance(text, tuple) else str(text).split(",")
    return tuple(sorted({str(n).strip().lower() for n in names if str(n).strip()}))


def _bool(text) -> bool:
    value = str(text).strip().lower()
    if value not in ("1", "0", "true", "false", "yes", "no", "on", "off"):
        raise ValueError(f"must be 1 or 0 (true or false), got {text!r}")
    return value in ("1", "true", "yes", "on")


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


#: The share of the machine's memory the workers' address-space limits add up to, by default.
WORKER_MEMORY_SHARE = 0.75
#: No worker gets less by default: a warm worker's address space alone is about 0.7 GiB.
MIN_WORKER_MEMORY_MB = 2048


def machine_memory_mb() -> int:
    """The memory this process may use, in MiB: the machine's, or its cgroup's limit when lower."""
    total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    for path in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):  # v2, v1
        try:
            with open(path) as f:
                text = f.read().strip()
        except OSError:
            continue
        if text.isdigit():
            total = min(total, int(text))
    return total >> 20


def default_worker_memory_mb(jobs: int) -> int:
    """Each worker's address-space limit by default: :data:`WORKER_MEMORY_SHARE` of the machine's memory
    shared among ``jobs`` workers, at least :data:`MIN_WORKER_MEMORY_MB`."""
    return max(MIN_WORKER_MEMORY_MB, int(machine_memory_mb() * WORKER_MEMORY_SHARE) // max(1, jobs))


@dataclass(frozen=True)
class Limits:
    """What the service accepts and how much work it takes on. Sizes in MiB, times in seconds."""

    max_body_mb: float = 512.0  # request body, refused (413) while it streams in
    max_pixels: int = 4096 * 4096  # width x height summed over all parts and MIP levels: 16.8 MP, imgproxy's default
    max_decode_ratio: float = 256.0  # float32 bytes decoded per byte of file, beyond decode_free_mb; beyond: 413
    decode_free_mb: float = 128.0  # float32 pixels any file may decode to, however small it is
    max_resolution: int = 16384  # width or height of any part's data window
    max_channels: int = 64  # channels of any part
    max_parts: int = 16  # subimages (EXR parts) and MIP levels together
    formats: tuple[str, ...] = KNOWN_FORMATS  # allowed formats, chosen by magic bytes
    timeout_s: float = 30.0  # per request: upload, queue wait and the job together (imgproxy's: 10)
    jobs: int = _default_jobs()  # worker processes = CPU jobs at once
    queue: int = 8  # requests with their body in that may wait for a worker; beyond: 503 + Retry-After
    uploads: int = 32  # requests at once from their first byte to their answer; beyond: 503 at once
    retry_after_s: int = 5  # the Retry-After of a 503
    client_uploads: int = 0  # places of `uploads` one client (API key, else address) may hold; 0: a quarter
    client_jobs: int = 0  # places of `jobs + queue` one client may hold; 0: half
    client_cpu_s: float = 120.0  # worker CPU seconds a client may spend at once (a bucket), then 429
    client_cpu_share: float = 0.5  # the bucket refills at this share of the workers' CPU seconds per second
    key_failures: int = 5  # wrong API keys an address may send before each next one doubles its wait (429)
    allowed_hosts: tuple[str, ...] = ()  # Host names accepted; empty: loopback names without a key, any with one
    docs: bool = False  # serve /docs and /redoc (Swagger UI and ReDoc load their scripts from a CDN)
    worker_memory_mb: int = 0  # RLIMIT_AS of each worker (address space, not RSS); 0: default_worker_memory_mb
    body_timeout_s: float = 30.0  # longest wait between two reads of a body (nginx's client_body_timeout: 60)
    min_upload_rate_kib: float = 32.0  # KiB/s: a body must arrive by body_timeout_s + received / this rate
    header_timeout_s: float = 20.0  # a request's line and headers, from the connection's opening (Apache's header=20)
    keepalive_timeout_s: float = 5.0  # an idle keep-alive connection is closed after this
    max_connections: int = 1000  # open connections; beyond, the oldest idle one is closed, else a 503
    backlog: int = 2048  # connections the kernel queues before they are accepted (listen(2))
    max_header_kb: int = 16  # request line and headers, in KiB (h11's max_incomplete_event_size); beyond: 431
    health_interval_s: float = 5.0  # idle workers are checked this often; a stopped or silent one is replaced

    def __post_init__(self):
        object.__setattr__(self, "formats", _formats(",".join(self.formats)))
        object.__setattr__(self, "allowed_hosts", _hosts(self.allowed_hosts))
        if not self.worker_memory_mb:
            object.__setattr__(self, "worker_memory_mb", default_worker_memory_mb(self.jobs))
        if not self.client_uploads:
            object.__setattr__(self, "client_uploads", max(1, self.uploads // 4))
        if not self.client_jobs:
            object.__setattr__(self, "client_jobs", max(1, (self.jobs + self.queue) // 2))

    @property
    def max_body_bytes(self) -> int:
        return int(self.max_body_mb * 1024 * 1024)

    def decode_budget(self, file_bytes: int) -> int:
        """Bytes of float32 pixels a file of ``file_bytes`` may decode to."""
        return int(max(self.decode_free_mb * 1024 * 1024, self.max_decode_ratio * file_bytes))

    @property
    def min_upload_rate(self) -> float:
        """Bytes per second."""
        return self.min_upload_rate_kib * 1024


_PARSERS = {
    "max_body_mb": _positive_float,
    "max_pixels": _positive_int,
    "max_decode_ratio": _positive_float,
    "decode_free_mb": _positive_float,
    "max_resolution": _positive_int,
    "max_channels": _positive_int,
    "max_parts": _positive_int,
    "formats": _formats,
    "timeout_s": _positive_float,
    "jobs": _positive_int,
    "queue": _non_negative_int,
    "uploads": _positive_int,
    "retry_after_s": _positive_int,
    "client_uploads": _positive_int,
    "client_jobs": _positive_int,
    "client_cpu_s": _positive_float,
    "client_cpu_share": _positive_float,
    "key_failures": _non_negative_int,
    "allowed_hosts": _hosts,
    "docs": _bool,
    "worker_memory_mb": _positive_int,
    "body_timeout_s": _positive_float,
    "min_upload_rate_kib": _positive_float,
    "header_timeout_s": _positive_float,
    "keepalive_timeout_s": _positive_float,
    "max_connections": _positive_int,
    "backlog": _positive_int,
    "max_header_kb": _positive_int,
    "health_interval_s": _positive_float,
}

_HELP = {
    "max_body_mb": "largest request body in MiB, refused with 413 while it streams in",
    "max_pixels": "most pixels (width x height) in a file, all parts and MIP levels together, from the header",
    "max_decode_ratio": "most bytes of float32 pixels (pixels x channels x 4, all parts and MIP levels) per byte of "
    "the file, from the header, beyond decode-free-mb (413)",
    "decode_free_mb": "MiB of float32 pixels any file may decode to, whatever its size",
    "max_resolution": "largest width or height of any image part",
    "max_channels": "most channels in any image part",
    "max_parts": "most subimages (EXR parts) and MIP levels in a file",
    "formats": f"allowed input formats, by magic bytes (subset of {','.join(KNOWN_FORMATS)})",
    "timeout_s": "per-request time limit in seconds (upload, queue wait and relight)",
    "jobs": "worker processes: image jobs run at once",
    "queue": "requests whose body has arrived that may wait for a worker; beyond that, 503 with Retry-After",
    "uploads": "requests at once, from their first byte to their answer (uploading, queued or running); "
    "beyond that, 503 at once",
    "retry_after_s": "the Retry-After seconds of a 503",
    "client_uploads": "places of --uploads one client (its API key, else its address) may hold; beyond, 429 "
    "(default: a quarter of --uploads)",
    "client_jobs": "running and queued jobs one client may have; beyond, 429 (default: half of --jobs + --queue)",
    "client_cpu_s": "worker CPU seconds a client may spend in a burst; beyond, 429 until its share refills",
    "client_cpu_share": "share of the workers' CPU seconds per second that refills a client's burst",
    "key_failures": "wrong API keys an address may send; each one more doubles the wait before the next (429)",
    "allowed_hosts": "host names the Host header may name, comma-separated, * for any (default: the loopback "
    "names localhost, 127.0.0.1, ::1 without an API key; any with one)",
    "docs": "1: serve /docs and /redoc (their scripts load from a CDN); the schema is at /openapi.json either way",
    "worker_memory_mb": "address-space limit of each worker process in MiB (RLIMIT_AS); a file whose estimated "
    "working memory is over half of it is refused from its header",
    "body_timeout_s": "longest wait in seconds between two reads of a request body (408)",
    "min_upload_rate_kib": "slowest upload in KiB/s: a body must have arrived by body-timeout + received / "
    "rate seconds (408)",
    "header_timeout_s": "seconds a request's line and headers may take from the connection's opening (on a kept-alive "
    "connection: from the next request's first byte); 408, closed",
    "keepalive_timeout_s": "seconds an idle keep-alive connection stays open",
    "max_connections": "open connections; beyond that the oldest idle one is closed, else the new one gets 503",
    "backlog": "connections the kernel queues before the server accepts them (listen backlog)",
    "max_header_kb": "largest request line and headers in KiB (431)",
    "health_interval_s": "seconds between checks of the workers: one stopped, or idle without a heartbeat, is replaced",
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
        if f.name == "worker_memory_mb":
            shown = f"{WORKER_MEMORY_SHARE:g} of the memory / jobs, at least {MIN_WORKER_MEMORY_MB}; here {shown}"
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
