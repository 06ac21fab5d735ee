"""RFC 9457 problem documents: every error the service answers is one of these, as application/problem+json."""

from __future__ import annotations

PROBLEM_TYPE = "application/problem+json"
BASE = "https://relight.invalid/problems/"  # a stable, documented identifier, not a page to fetch

#: type slug -> (status, title). docs/server.md lists them; the OpenAPI schema names them per endpoint.
KINDS = {
    "bad-parameter": (400, "Bad parameter"),
    "unknown-name": (400, "Unknown illuminant, space, method or coefficients"),
    "empty-body": (400, "Empty body"),
    "bad-multipart": (400, "Malformed multipart body"),
    "incomplete-body": (400, "Incomplete body"),
    "unauthorized": (401, "Missing or wrong API key"),
    "not-found": (404, "Not found"),
    "method-not-allowed": (405, "Method not allowed"),
    "request-timeout": (408, "Request body too slow"),
    "too-large": (413, "Too large"),
    "unsupported-format": (415, "Unsupported image format"),
    "unreadable-image": (422, "Unreadable image"),
    "not-exportable": (422, "No exact OCIO transform"),
    "internal": (500, "Internal error"),
    "overloaded": (503, "Service overloaded"),
    "timeout": (503, "Time limit exceeded"),
}


class Problem(Exception):
    """Raised anywhere in a request; the app turns it into the problem document."""

    def __init__(self, kind: str, detail: str, *, headers: dict | None = None, **extra):
        super().__init__(detail)
        self.kind = kind
        self.status, self.title = KINDS[kind]
        self.detail = " ".join(str(detail).split())[:2000]
        self.headers = dict(headers or {})
        self.extra = extra

    def document(self, instance: str | None = None) -> dict:
        doc = {"type": BASE + self.kind, "title": self.title, "status": self.status, "detail": self.detail}
        if instance:
            doc["instance"] = instance
        doc.update(self.extra)
        return doc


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
        if status == 503:
            out[status]["headers"] = {
                "Retry-After": {"description": "seconds to wait before retrying", "schema": {"type": "integer"}}
            }
        if status == 401:
            out[status]["headers"] = {"WWW-Authenticate": {"schema": {"type": "string"}}}
    return out
