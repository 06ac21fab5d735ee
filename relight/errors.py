"""The errors relight reports, by type: every front maps these types, never the text of a message.

A :class:`RelightError` carries what each front needs to report it: ``exit_code`` for the command line
(1 a failure, 2 a usage error) and ``kind``, the service's RFC 9457 problem type (see
``server/relight_server/problems.py``). Messages are one line and name the file they are about.

Text that comes from a library (OpenImageIO's error strings, names read from a damaged file) may hold
bytes that are not UTF-8; :func:`safe_text` turns anything into printable text, never raising.

This module imports nothing of relight: every other module may use it.
"""

from __future__ import annotations

__all__ = [
    "InputError",
    "LightNotMeasured",
    "LimitExceeded",
    "LossRefused",
    "NotExportable",
    "OutputExists",
    "RelightError",
    "RelightWarning",
    "ServiceFault",
    "UnknownName",
    "UnstableRelight",
    "UnsupportedInput",
    "UsageError",
    "WorkerDied",
    "WriteError",
    "describe",
    "safe_text",
]


class RelightError(Exception):
    """An error relight reports as one line (command line) or one problem document (service)."""

    exit_code = 1
    kind = "internal"

    def __init__(self, message: object = ""):
        super().__init__(safe_text(message))


class UsageError(RelightError, ValueError):
    """The request is wrong whatever the file: a bad option, value or combination. Exit code 2."""

    exit_code = 2
    kind = "bad-parameter"


class UnknownName(UsageError):
    """An illuminant, working space, method, coefficient preset or config that does not exist."""

    kind = "unknown-name"


class OutputExists(UsageError):
    """The output is there already and nothing said to replace or skip it."""

    kind = "output-exists"


class NotExportable(UsageError):
    """The relight has no exact OCIO transform (a per-pixel method or an image-map light)."""

    kind = "not-exportable"


class UnstableRelight(UsageError):
    """A light, or a light pair for a method, that gives no stable relight: out of range, invisible to the
    observer, or ill-conditioned for the method (a grey amplified past the gain limit, a singular fit).
    The message names the light, the method and what to do instead (see docs/stability.md)."""


class RelightWarning(UserWarning):
    """A relight that was planned but deserves a word: a light outside the spectral locus, a regularised
    fit, a plan amplifying a grey past the warning limit. :func:`relight.relight` warns with it; a plan
    carries the same text in ``plan.warnings``."""


class InputError(RelightError, ValueError):
    """An input file that cannot be read: missing, truncated, damaged, not an image. Exit code 1."""

    kind = "unreadable-image"


class UnsupportedInput(InputError):
    """A readable file relight does not relight (no colour channels, deep data, an unknown colour space)."""

    kind = "unsupported-image"


class LightNotMeasured(InputError):
    """The plate gives no light by the way asked: no ColorChecker found, a region outside the data window
    or of non-finite pixels, nothing usable to estimate from. Never a guess in its place. Exit code 1."""

    kind = "light-not-measured"


class LossRefused(RelightError):
    """The output would lose data (alpha dropped, values clipped, precision or range lost) and nothing
    allowed it (``--allow-loss``): a failure of this file's pixels, not of the request, so in a batch only
    its frame fails. Exit code 1."""

    kind = "lossy-output"


class LimitExceeded(RelightError):
    """The input is beyond a configured limit (pixels, channels, parts, memory)."""

    kind = "too-large"


class WriteError(RelightError):
    """The output could not be written (no space left, no permission, no writer for the type)."""

    kind = "write-failed"


class ServiceFault(RelightError):
    """The work failed for a reason of the machine, not of the request: retrying may succeed."""

    kind = "service-fault"


class WorkerDied(ServiceFault):
    """The worker process running the job died (killed, out of memory, a crash in a decoder)."""


def safe_text(value: object, limit: int = 2000) -> str:
    """``value`` as one printable line: bytes decoded with replacement, control characters and runs of
    white space made single spaces, at most ``limit`` characters. Never raises.

    >>> safe_text(b"bad \\xff name\\n\\tsecond line")
    'bad \\ufffd name second line'
    """
    try:
        if isinstance(value, (bytes, bytearray, memoryview)):
            text = bytes(value).decode("utf-8", errors="replace")
        else:
            text = str(value)
        # surrogates (from os.fsdecode of non-UTF-8 names) cannot be printed or encoded
        text = text.encode("utf-8", errors="replace").decode("utf-8", errors="replace")
    except Exception:  # a __str__ that fails: say what it was
        text = f"<{type(value).__name__} that cannot be shown>"
    text = "".join(ch if ch.isprintable() else " " for ch in text)
    text = " ".join(text.split())
    return text if len(text) <= limit else text[: limit - 1] + "…"


def describe(exc: BaseException) -> str:
    """One line for an exception: a :class:`RelightError`'s message, else ``Type: message``."""
    text = safe_text(exc)
    if isinstance(exc, RelightError):
        return text
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__
