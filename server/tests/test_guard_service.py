"""The one light check through the service: /v1/plan and /v1/relight give the outcome the API gives (the
same refusal, word for word, or the same warnings), for one case per failure class (tests/test_guard.py
runs the same cases through the API and the command line)."""

from __future__ import annotations

import json
import urllib.parse

import numpy as np
import pytest

from relight_server.problems import http_wording

oiio = pytest.importorskip("OpenImageIO")

#: (from, to, space, method): one case per failure class, in forms the service accepts.
CASES = [
    ("0.2,-0.05,0.1", "D65", "lin_rec709", "cat:cat16"),  # out of the locus: refused
    ("0.2,-0.05,0.1", "D65", "lin_rec709", "bilinear"),  # out of the locus: warned
    ("0,0,1", "D65", "lin_rec709", "cat:cat02"),  # a saturated primary: warned (gain)
    ("1000K", "D65", "lin_p3d65", "classical"),  # a CCT classical cannot divide by: refused
    ("LPS", "D65", "lin_rec709", "spectral-fit"),  # narrow band: regularised, warned
    ("LPS", "D65", "lin_rec709", "spectral:mallett2019"),  # narrow band: refused
    ("1,1,1e-9", "D65", "lin_rec709", "classical"),  # a near-zero channel: refused
    ("1e-7,1e-7,1e-7", "D65", "lin_rec709", "bilinear"),  # luminance out of range: refused
    ("LPS", "LPS", "ACES2065-1", "spectral-fit:rootpoly"),  # a light to itself: the identity
    ("D65", "A", "lin_rec709", "bilinear"),  # ordinary: planned, no warning
]


def api_outcome(source, target, space, method) -> tuple[str, list[str]]:
    from relight.engine import plan_relight

    try:
        return "planned", list(plan_relight(source, target, space=space, method=method).plan.warnings)
    except ValueError as exc:  # UsageError, and the engine's own one-line ValueErrors (a method needs SPDs)
        return "refused", [str(exc)]


def query(source, target, space, method, **more) -> str:
    return urllib.parse.urlencode({"from": source, "to": target, "space": space, "method": method, **more})


@pytest.mark.parametrize("case", CASES, ids=[f"{c[3]}:{c[0]}" for c in CASES])
def test_the_plan_endpoint_gives_the_apis_outcome(server, case):
    kind, texts = api_outcome(*case)
    code, _, body = server.get(f"/v1/plan?{query(*case)}")
    doc = json.loads(body)
    if kind == "refused":
        assert code == 400 and doc["type"].endswith("/bad-parameter") and doc["detail"] == texts[0], doc
    else:
        assert code == 200, doc
        assert doc["warnings"] == texts
        if case[0] == case[1]:
            assert doc["matrix"] == np.eye(3).tolist()


def test_the_relight_endpoint_refuses_and_warns_as_the_api_does(server, tmp_path):
    path = tmp_path / "grey.exr"
    buf = oiio.ImageBuf(oiio.ImageSpec(4, 4, 3, "float"))
    oiio.ImageBufAlgo.fill(buf, [0.18, 0.18, 0.18])
    assert buf.write(str(path))
    refused = CASES[0]
    code, _, body = server.post(f"/v1/relight?{query(*refused)}", path.read_bytes())
    assert code == 400 and json.loads(body)["detail"] == api_outcome(*refused)[1][0]
    warned = CASES[1]
    code, headers, _ = server.post(f"/v1/relight?{query(*warned, input_space='lin_rec709')}", path.read_bytes())
    assert code == 200
    assert "outside the spectral locus" in {k.lower(): v for k, v in headers.items()}["x-relight-warnings"]


def test_every_text_case_of_the_study_has_the_apis_outcome_on_the_service(server):
    from relight.bench.hard_lights import text_cases

    cases = text_cases()
    assert len(cases) > 100
    for case in cases:
        kind, expected = api_outcome(*case)
        code, _, body = server.get(f"/v1/plan?{query(*case)}")
        doc = json.loads(body)
        if kind == "refused":  # in the service's words: query parameters, not flags
            assert code == 400 and doc["detail"] == http_wording(expected[0]), (case, doc)
        else:
            assert code == 200 and doc["warnings"] == expected, (case, doc)
