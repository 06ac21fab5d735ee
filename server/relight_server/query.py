"""The relight request's query parameters, declared once: FastAPI dependencies built from
:class:`relight.request.RelightRequest`'s fields.

Every endpoint that takes a relight (``/v1/relight``, ``/v1/ocio/export``, ``/v1/plan``, the page's
previews) takes its parameters through :func:`relight_query`: one query parameter per field of the request
a client may set (all but :data:`NOT_ON_HTTP`), its type and default from the field, its HTTP spelling
(an alias, a description) from :data:`SPELLING`. A new field of the request is a new query parameter of
every such endpoint; ``server/tests/test_query.py`` holds the schema's parameters to a snapshot.

The dependency's value is a :class:`RequestQuery`: the raw values by field name; :meth:`RequestQuery.request`
builds the checked request (``files=False``: a request never names a file the server would open).
"""

from __future__ import annotations

import dataclasses
import inspect
import typing
from typing import Annotated

from fastapi import Depends, Query

from relight.request import RelightRequest, parse_rgb

from .problems import Problem

#: Fields of the request the service does not take: the layer and negative policies (relight's defaults
#: always), the plate's chart (measured in the worker: from=chart) and the output compression.
NOT_ON_HTTP = frozenset({"layers", "skip_layers", "negative", "chart", "compression"})

#: Query(...) keywords per field beyond its name, type and default; text is bounded everywhere.
SPELLING = {
    "source": {"alias": "from", "description": "old illuminant: r,g,b, name, 3200K"},
    "target": {"alias": "to", "description": "new illuminant, same forms"},
    "config": {"description": "an ocio:// URI of a built-in config"},
    "allow_loss": {
        "description": "loss kinds the output may have, comma-separated, or all: alpha, channels, clip, overflow, "
        "quantise (as relight apply --allow-loss); else such an output is refused (422 lossy-output). "
        "What was lost is named in X-Relight-Warnings"
    },
}
#: How a field that is not text or a number travels: as text (``alpha``: r,g,b; ``allow_loss``: a list).
TEXT_FIELDS = frozenset({"alpha", "allow_loss"})
MAX_TEXT = 200


@dataclasses.dataclass(frozen=True)
class RequestQuery:
    """The raw query values of one request, by field name of :class:`RelightRequest`."""

    values: dict

    def request(self, **overrides) -> RelightRequest:
        """The checked request; a typed :class:`relight.errors.UsageError` names the bad parameter."""
        values = {**self.values, **overrides}
        config = values.get("config")
        if config is not None and not str(config).startswith("ocio://"):  # a built-in config, never a file
            raise Problem("bad-parameter", "config takes an ocio:// URI of a built-in OCIO config, not a file")
        if values.get("alpha") is not None:
            values["alpha"] = parse_rgb(values["alpha"], "alpha")
        if values.get("allow_loss") is None:
            values.pop("allow_loss", None)
        return RelightRequest(**values).checked(files=False)


def _hints() -> dict:
    return typing.get_type_hints(RelightRequest)


def _parameter(field: dataclasses.Field, name: str, hint, descriptions: dict, given: dict) -> inspect.Parameter:
    spelling = dict(SPELLING.get(field.name, {}))
    if field.name in descriptions:
        spelling["description"] = descriptions[field.name]
    if "alias" in spelling and name != field.name:  # a prefixed copy (b_from) keeps its own name
        spelling.pop("alias")
    required = field.default is dataclasses.MISSING
    default = inspect.Parameter.empty if required else field.default
    if field.name in TEXT_FIELDS:  # absent: the request's own default
        default = None
    default = given.get(field.name, default)
    optional = default is None
    if field.name in TEXT_FIELDS or hint is object or hint is str or hint == (str | None):
        kind, bounds = str, {"max_length": MAX_TEXT}
    elif hint in (float, float | None):
        kind, bounds = float, {"allow_inf_nan": False}
    else:
        raise TypeError(f"RelightRequest.{field.name}: no query spelling for {hint!r}; add one in query.py")
    annotation = Annotated[kind | None if optional else kind, Query(**bounds, **spelling)]
    return inspect.Parameter(name, inspect.Parameter.KEYWORD_ONLY, default=default, annotation=annotation)


def relight_query(
    *, only=None, exclude=(), prefix: str = "", descriptions: dict | None = None, default: dict | None = None
):
    """``Depends`` of a dependency whose value is a :class:`RequestQuery`: one query parameter per field of
    :class:`RelightRequest` (``only`` these, in the request's order, or all but ``exclude`` and
    :data:`NOT_ON_HTTP`), named ``prefix + name`` (``from``/``to`` for source and target, unprefixed);
    ``descriptions`` overrides a field's description (``method`` on the page: ``original`` too), ``default``
    its default (the ΔE preview's second panel: ``classical``)."""
    hints = _hints()
    chosen = [
        f
        for f in dataclasses.fields(RelightRequest)
        if f.name not in NOT_ON_HTTP and f.name not in exclude and (only is None or f.name in only)
    ]
    params = {f.name: _parameter(f, prefix + f.name, hints[f.name], descriptions or {}, default or {}) for f in chosen}

    def dependency(**values) -> RequestQuery:
        return RequestQuery({f.name: values[prefix + f.name] for f in chosen})

    dependency.__signature__ = inspect.Signature(list(params.values()))
    dependency.__name__ = f"relight_query_{prefix or 'main'}"
    return Depends(dependency)


def defaults(**values) -> RequestQuery:
    """A :class:`RequestQuery` as the dependency makes it with these values (the others their defaults)."""
    out = {}
    for f in dataclasses.fields(RelightRequest):
        if f.name in NOT_ON_HTTP:
            continue
        out[f.name] = values.pop(f.name, None if f.default is dataclasses.MISSING else f.default)
    if values:
        raise TypeError(f"not request fields: {', '.join(values)}")
    return RequestQuery(out)
