"""RFC 9457 problem documents: every error the service answers is one of these, as application/problem+json.

The type of a problem is the error's type, never its text: a :class:`relight.errors.RelightError`
carries its problem type as ``kind`` (:func:`from_error`), and the errors only the service has (an
empty body, a full queue, a wrong API key) are :class:`Problem`\\ s raised with their kind. :data:`KINDS`
holds every kind of both; ``server/tests/test_problems.py`` checks that no error type of relight is
missing from it.
"""

from __future__ import annotations

import re

from relight.errors import RelightError, safe_text

PROBLEM_TYPE = "application/problem+json"
BASE = "https://relight.invalid/problems/"  # a stable, documented identifier, not a page to fetch

#: type slug -> (status, title). docs/server.md lists them; the OpenAPI schema names them per endpoint.
KINDS = {
    # the request (relight.errors.UsageError and its kinds, and the service's own)
    "bad-parameter": (400, "Bad parameter"),
    "unknown-name": (400, "Unknown illuminant, space, method or coefficients"),
    "bad-request": (400, "Malformed HTTP request"),  # what the HTTP parser refuses (server/connections.py)
    "empty-body": (400, "Empty body"),
    "bad-multipart": (400, "Malformed multipart body"),
    "incomplete-body": (400, "Incomplete body"),
    "unauthorized": (401, "Missing or wrong API key"),
    "cross-origin": (403, "Cross-origin request refused"),  # a page of another origin (server/access.py)
    "not-found": (404, "Not found"),
    "method-not-allowed": (405, "Method not allowed"),
    "request-timeout": (408, "Request too slow"),  # its headers, or its body (between reads, or on average)
    "output-exists": (409, "Output exists"),  # relight.errors.OutputExists: the service never names outputs
    "too-large": (413, "Too large"),
    "unsupported-format": (415, "Unsupported image format"),
    "unknown-host": (421, "Unknown Host"),  # not a name of this service: DNS rebinding (server/access.py)
    "too-many-requests": (429, "Too many requests"),  # past the client's fair share, or after wrong keys
    "headers-too-large": (431, "Request headers too large"),
    # the file (relight.errors.InputError and its kinds)
    "unreadable-image": (422, "Unreadable image"),
    "unsupported-image": (422, "Image relight cannot relight"),
    "not-exportable": (422, "No exact OCIO transform"),
    # relight.errors.LightNotMeasured: no chart found, a region outside the image or of non-finite pixels
    "light-not-measured": (422, "No light measured from the image"),
    # relight.errors.LossRefused: the relit pixels do not fit the output's type (a PNG taken above 1)
    "lossy-output": (422, "The output would lose data"),
    # relight.errors.WriteError: the output is the server's own file, so what fails is writing this image
    # (a structure the output format cannot hold); the server logs it, in case it is the disk
    "write-failed": (422, "The relit image could not be written"),
    # the service
    "client-closed": (499, "Client closed the request"),  # nginx's 499: never sent, counted in the metrics
    "internal": (500, "Internal error"),
    "not-implemented": (501, "Transfer coding not implemented"),  # h11's hint for an unknown Transfer-Encoding
    "overloaded": (503, "Service overloaded"),
    "timeout": (503, "Time limit exceeded"),
    "service-fault": (503, "Service fault"),
    "too-many-connections": (503, "Too many connections"),
}

#: Kinds answered with Connection: close: the body may be partly unread, so do not keep reading it.
CLOSE_CONNECTION = frozenset(
    {"too-large", "request-timeout", "unsupported-format", "empty-body", "bad-multipart", "incomplete-body"}
)


class Problem(Exception):
    """Raised anywhere in a request; the app turns it into the problem document."""

    def __init__(self, kind: str, detail: object, *, headers: dict | None = None, **extra):
        super().__init__(safe_text(detail))
        if kind not in KINDS:
            kind = "internal"
        self.kind = kind
        self.status, self.title = KINDS[kind]
        self.detail = safe_text(detail)
        self.headers = dict(headers or {})
        self.extra = extra

    def document(self, instance: str | None = None) -> dict:
        doc = {"type": BASE + self.kind, "title": self.title, "status": self.status, "detail": self.detail}
        if instance:
            doc["instance"] = instance
        doc.update(self.extra)
        return doc


def from_error(exc: RelightError) -> Problem:
    """The problem of a relight error: its type's ``kind``, its message in HTTP's words as the detail."""
    return Problem(getattr(exc, "kind", "internal"), http_wording(str(exc) or type(exc).__name__))


#: The command line's flags that are query parameters of the service, by flag.
QUERY_FLAGS = {
    f"--{name}": name.replace("-", "_")
    for name in (
        *("from", "to", "space", "method", "input-space", "coefficients", "alpha", "blend", "config", "allow-loss"),
    )
}
_FLAG = re.compile(r"(pass )?(--[a-z]+(?:-[a-z]+)*)( (?=[a-z]))?")


def http_wording(text: str) -> str:
    """``text`` (relight's messages name the command line's flags) with the query parameters' names instead:
    ``pass --allow-loss clip`` -> ``pass allow_loss=clip``, ``(--allow-loss)`` -> ``(allow_loss)``."""

    def word(match):
        name = QUERY_FLAGS.get(match.group(2))
        if name is None:
            return match.group(0)
        if match.group(1) and match.group(3):
            return f"pass {name}="
        return (match.group(1) or "") + name + (match.group(3) or "")

    return _FLAG.sub(word, text)


#: The JSON schema of a problem document (components/schemas/Problem in the OpenAPI document).
SCHEMA = {
    "title": "Problem",
    "type": "object",
    "description": "An RFC 9457 problem document.",
    "properties": {
        "type": {"type": "string", "format": "uri", "description": "identifies the kind of problem"},
        "title": {"type": "string", "description": "short summary of the kind"},
        "status": {"type": "integer", "description": "the HTTP status code"},
        "detail": {"type": "string", "description": "what was wrong with this request"},
        "instance": {"type": "string", "description": "the request path"},
    },
    "required": ["type", "title", "status", "detail"],
}


#: What every endpoint that takes an uploaded image may answer before its own work.
UPLOAD_ERRORS = (
    "bad-parameter",
    "unknown-name",
    "empty-body",
    "bad-multipart",
    "incomplete-body",
    "unauthorized",
    "request-timeout",
    "too-large",
    "unsupported-format",
    "unreadable-image",
    "unsupported-image",
)
#: What every endpoint that runs a job in the workers may answer: past the client's share, the service's, or
#: the time limit.
BUSY_ERRORS = ("too-many-requests", "overloaded", "timeout", "service-fault")


def openapi_responses(*kinds: str) -> dict:
    """The ``responses=`` of a route: one entry per status, listing the problem types it may carry."""
    by_status: dict[int, list[str]] = {}
    for kind in (*kinds, "internal"):  # a bug is still a problem document
        by_status.setdefault(KINDS[kind][0], []).append(kind)
    out = {}
    for status, names in sorted(by_status.items()):
        out[status] = {
            "description": "; ".join(f"{KINDS[n][1]} (`{BASE}{n}`)" for n in names),
            "content": {PROBLEM_TYPE: {"schema": {"$ref": "#/components/schemas/Problem"}}},
        }
        if status in (429, 503):
            out[status]["headers"] = {
                "Retry-After": {"description": "seconds to wait before retrying", "schema": {"type": "integer"}}
            }
        if status == 401:
            out[status]["headers"] = {"WWW-Authenticate": {"schema": {"type": "string"}}}
    return out
