"""The OpenEXR project's 185 damaged files (fuzzer and sanitizer cases) against one real service.

Every answer must be a 4xx problem document of a file's kind (never a 5xx: no decoder crash, no
undecodable message, no bug), naming no private path; the service must be healthy afterwards, with no
worker lost. The files are in ``shared/data/openexr-images/Damaged`` beside the checkout.
"""

from __future__ import annotations

import collections
import json
from concurrent.futures import ThreadPoolExecutor

import pytest

PROBLEM = "application/problem+json"
FILE_KINDS = {"unreadable-image", "unsupported-image", "too-large", "unsupported-format"}


def test_every_damaged_openexr_file_is_a_4xx_problem_and_the_service_stays_healthy(start_server, shared_data):
    folder = shared_data / "openexr-images" / "Damaged"
    if not folder.is_dir():
        pytest.skip(f"{folder} is missing")
    files = sorted(p for p in folder.iterdir() if p.is_file() and p.name != "README.rst")
    assert len(files) == 185
    good = files[0].parent.parent / "Chromaticities_Rec709.exr"
    s = start_server("--jobs", "2", "--queue", "8", "--timeout-s", "60")

    def post(path):
        code, headers, body = s.post("/v1/relight?from=D65&to=A", path.read_bytes())
        ctype = {k.lower(): v for k, v in headers.items()}.get("content-type", "")
        doc = json.loads(body) if ctype.startswith(PROBLEM) else {}
        return path.name, code, ctype, doc

    with ThreadPoolExecutor(3) as pool:  # 2 workers busy, one request uploading
        results = list(pool.map(post, files))

    counts = collections.Counter((code, doc.get("type", "").rsplit("/", 1)[-1]) for _, code, _, doc in results)
    print("damaged corpus:", dict(sorted(counts.items())))
    wrong = [(name, code, doc.get("detail", ctype)) for name, code, ctype, doc in results if not 400 <= code < 500]
    assert not wrong, wrong
    for name, code, ctype, doc in results:
        assert ctype.startswith(PROBLEM), name
        assert doc["status"] == code and doc["type"].rsplit("/", 1)[-1] in FILE_KINDS, (name, doc)
        assert doc["detail"] and "relight-server-" not in doc["detail"] and str(s.tmp) not in doc["detail"], doc
    assert s.private_files() == []
    health = s.health()
    assert health["status"] == "ok" and health["workers"] == 2 and health["worker_restarts"] == 0, health
    code, headers, _ = s.post("/v1/relight?from=D65&to=A", good.read_bytes())  # and it still relights
    assert code == 200 and headers["content-type"] == "image/x-exr"
