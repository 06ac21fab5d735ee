"""The worker's jobs, run in this process: typed errors, scrubbed messages, bounded caches."""

from __future__ import annotations

import gc
import os

import numpy as np
import pytest

oiio = pytest.importorskip("OpenImageIO")
pytest.importorskip("fastapi")

from relight import errors  # noqa: E402
from relight.files.io import Image, Part, write_image  # noqa: E402
from relight.request import RelightRequest  # noqa: E402
from relight_server import jobs  # noqa: E402
from relight_server.limits import Limits  # noqa: E402


@pytest.fixture
def worker(monkeypatch):
    """This process as a worker would be for these limits (without changing OpenImageIO's globals)."""
    monkeypatch.setattr(jobs, "_LIMITS", Limits(max_resolution=64, max_pixels=1024, max_channels=8))
    return jobs


def _exr(path, h=4, w=4, n=3) -> str:
    path = str(path)
    write_image(
        path, Image(path, "openexr", [Part(oiio.ImageSpec(w, h, n, "half"), np.full((h, w, n), 0.5, np.float32))])
    )
    return path


def test_header_checks_raise_typed_errors(worker, tmp_path):
    folder = tmp_path / "private" / "0123"
    folder.mkdir(parents=True)
    with pytest.raises(errors.LimitExceeded, match="limit is 64"):
        worker.relight_job(
            _exr(folder / "wide.exr", 4, 100), str(folder / "out.exr"), "openexr", RelightRequest("D65", "A"), None
        )
    with pytest.raises(errors.LimitExceeded, match="channels"):
        worker.relight_job(
            _exr(folder / "deep.exr", 4, 4, 9), str(folder / "out.exr"), "openexr", RelightRequest("D65", "A"), None
        )
    with pytest.raises(errors.UnsupportedInput, match="expected 'png'"):
        worker.relight_job(_exr(folder / "in.exr"), str(folder / "out.exr"), "png", RelightRequest("D65", "A"), None)
    (folder / "bad.exr").write_bytes(b"\x76\x2f\x31\x01" + b"\xff" * 64)
    with pytest.raises(errors.InputError) as info:
        worker.relight_job(
            str(folder / "bad.exr"), str(folder / "out.exr"), "openexr", RelightRequest("D65", "A"), None
        )
    assert str(tmp_path) not in str(info.value) and str(info.value).startswith("upload")


def test_a_plan_the_file_refuses_is_a_usage_error(worker, tmp_path):
    src = _exr(tmp_path / "in.exr")
    with pytest.raises(errors.UsageError):  # a black light gets past no check but the plan's
        worker.relight_job(src, str(tmp_path / "out.exr"), "openexr", RelightRequest("D65", "0,0,0"), None)


def test_export_job_errors_are_typed(worker, tmp_path):
    with pytest.raises(errors.NotExportable):
        worker.export_job(RelightRequest("D65", "A", method="spectral:smits1999"), None, False, False, str(tmp_path))
    with pytest.raises(errors.UsageError):
        worker.export_job(RelightRequest("D65", "A"), "-bad name", False, False, str(tmp_path))
    out = worker.export_job(RelightRequest("D65", "A"), "look", False, True, str(tmp_path))
    assert out["name"] == "look_lmt.clf" and b"ProcessList" in out["data"]


def test_worker_caches_stay_bounded_after_500_light_pairs(worker, tmp_path):
    """A long-lived worker sees many distinct requests: its planner cache and the methods' caches are LRUs."""
    from relight.methods import LRU

    jobs._planner.cache_clear()
    src, dst = _exr(tmp_path / "in.exr"), tmp_path / "out.exr"
    for i in range(500):
        request = RelightRequest(f"1,{0.5 + i / 1000:.4f},1", "D65").checked(files=False)
        worker.relight_job(src, str(dst), "openexr", request, None)
        os.unlink(dst)
    info = jobs._planner.cache_info()
    assert info.misses == 500 and info.currsize == jobs.PLANNER_CACHE
    caches = [o for o in gc.get_objects() if isinstance(o, LRU)]
    assert all(len(c) <= c.maxsize for c in caches), [(len(c), c.maxsize) for c in caches]


def test_a_cancelled_job_stops_a_frame_held_whole(monkeypatch, tmp_path):
    """An uncompressed frame goes whole through the OpenEXR bindings, not band by band through the recipe:
    the service's recipe still stops it (after the read), and nothing is written."""
    from relight.files.pipeline import relight_file
    from relight.files.task import Task

    spec = oiio.ImageSpec(64, 48, 3, "float")
    spec.attribute("compression", "none")
    src = tmp_path / "in.exr"
    out = oiio.ImageOutput.create(str(src))
    assert out.open(str(src), spec) and out.write_image(np.full((48, 64, 3), 0.5, np.float32)) and out.close()
    planner = jobs._planner(RelightRequest("D65", "A").checked(files=False))
    monkeypatch.setattr(jobs, "_SLOT", 0)
    monkeypatch.setattr(jobs, "_CANCEL", [0])
    relight_file(Task(0, src, tmp_path / "kept.exr"), planner)  # not cancelled: relit
    monkeypatch.setattr(jobs, "_CANCEL", [1])
    with pytest.raises(jobs.JobCancelled):
        relight_file(Task(0, src, tmp_path / "stopped.exr"), planner)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.exr", "kept.exr"]
