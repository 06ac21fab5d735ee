"""The error model: every error type of relight has its problem type; statuses follow the type."""

from __future__ import annotations

import inspect

import pytest

pytest.importorskip("fastapi")

from relight import errors
from relight_server.problems import KINDS, Problem, from_error


def _error_types():
    return [c for c in vars(errors).values() if inspect.isclass(c) and issubclass(c, errors.RelightError)]


def test_every_error_type_of_relight_has_a_problem_type():
    types = _error_types()
    assert len(types) >= 10
    missing = {c.__name__: c.kind for c in types if c.kind not in KINDS}
    assert not missing, f"add these kinds to relight_server.problems.KINDS: {missing}"


def test_the_status_follows_the_type():
    """Only a bug (an untyped RelightError) is a 500 and only the machine's faults are 503s: every other
    error type is about the request or its file, a 4xx."""
    for cls in _error_types():
        status = KINDS[cls.kind][0]
        if issubclass(cls, errors.ServiceFault):
            assert status == 503, cls
        elif cls is errors.RelightError:
            assert status == 500
        else:
            assert 400 <= status < 500, cls
        if issubclass(cls, errors.LimitExceeded):
            assert status == 413, cls


def test_a_problem_from_an_error_is_safe_text_of_its_type():
    problem = from_error(errors.InputError(b"in.exr: bad \xff\xfe name\n\tsecond line"))
    assert problem.kind == "unreadable-image" and problem.status == 422
    assert problem.detail == "in.exr: bad \ufffd\ufffd name second line"
    doc = from_error(errors.WorkerDied("the worker process was killed by SIGKILL")).document("/v1/relight")
    assert doc["type"].endswith("/service-fault") and doc["status"] == 503 and doc["instance"] == "/v1/relight"
    assert Problem("no-such-kind", "x").kind == "internal"
