"""The relight request's query parameters, declared once (relight_server.query): the schema's parameters are
those of the snapshot taken before they were (openapi_parameters.json), and every field of the request a
client may set is a parameter of every endpoint that takes a relight."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Annotated

import pytest

pytest.importorskip("fastapi")

import urllib.parse

from fastapi import FastAPI

from relight.request import RelightRequest
from relight_server.app import create_app
from relight_server.limits import Limits
from relight_server.query import NOT_ON_HTTP, RequestQuery, relight_query

SNAPSHOT = Path(__file__).with_name("openapi_parameters.json")
ALIASES = {"source": "from", "target": "to"}


def _parameters(schema: dict) -> dict:
    out = {}
    for path, ops in schema["paths"].items():
        for method, op in ops.items():
            out[f"{method.upper()} {path}"] = {
                p["name"]: {k: p.get(k) for k in ("name", "in", "required", "schema", "description")}
                for p in op.get("parameters", [])
            }
    return out


@pytest.fixture(scope="module")
def schema() -> dict:
    return create_app(Limits(jobs=1, worker_memory_mb=2048)).openapi()


def test_the_schemas_parameters_are_those_of_the_snapshot(schema):
    """Names, places, types, defaults, bounds and descriptions, endpoint by endpoint (not their order:
    the request's parameters now come after an endpoint's own)."""
    before = {k: {p["name"]: p for p in v} for k, v in json.loads(SNAPSHOT.read_text()).items()}
    now = _parameters(schema)
    assert {k: v for k, v in now.items() if k not in ADDED} == before
    assert ADDED <= set(now)


#: Endpoints added since the snapshot.
ADDED = {  # each with its own tests
    "POST /v1/light",  # test_light_api.py
    "POST /v1/images",  # test_page_gpu.py: the page's image, kept once
    "GET /v1/images/{image_id}/proxy",
    "GET /v1/images/{image_id}/light",  # test_light_api.py: the page's eyedropper
    "GET /v1/view-lut",
}


def test_every_field_a_client_may_set_is_a_parameter_of_relight(schema):
    params = _parameters(schema)["POST /v1/relight"]
    fields = [f.name for f in dataclasses.fields(RelightRequest) if f.name not in NOT_ON_HTTP]
    assert fields and all(ALIASES.get(name, name) in params for name in fields)
    for endpoint in ("POST /v1/preview", "GET /v1/plan", "POST /v1/ocio/export"):
        assert {"from", "to", "space", "method", "coefficients", "alpha", "blend"} <= set(params) & set(
            _parameters(schema)[endpoint]
        )


def _echo_app() -> FastAPI:
    app = FastAPI()

    @app.get("/q")
    def echo(
        q: Annotated[RequestQuery, relight_query()],
        b: Annotated[RequestQuery, relight_query(only=("method",), prefix="b_")],
    ):
        return {"a": q.values, "b": b.values}

    return app


def get(app, path: str, params: dict) -> tuple[int, dict]:
    """GET ``path?params`` from the ASGI ``app`` in this process: (status, JSON body)."""
    from .conftest import asgi_request

    status, _, body = asgi_request(app, "GET", path, urllib.parse.urlencode(params), [("Host", "test")])
    return status, json.loads(body)


def test_the_dependency_gives_the_fields_values_and_builds_the_checked_request():
    app = _echo_app()
    code, got = get(app, "/q", {"from": "D65", "to": "3200K", "alpha": "0.1,0.2,0.3", "b_method": "classical"})
    assert code == 200, got
    a, b = got["a"], got["b"]
    assert a["source"] == "D65" and a["target"] == "3200K" and a["method"] == "bilinear"
    assert b == {"method": "classical"}
    request = RequestQuery(a).request()
    assert request == RelightRequest("D65", "3200K", alpha=(0.1, 0.2, 0.3)).checked(files=False)
    assert get(app, "/q", {"from": "D65"})[0] == 422  # `to` is required
    assert get(app, "/q", {"from": "D65", "to": "A", "blend": "inf"})[0] == 422
    assert get(app, "/q", {"from": "D65", "to": "A", "space": "x" * 201})[0] == 422
