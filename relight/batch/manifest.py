"""The resume manifest of a frame sequence: which frames are done, with which parameters, from which input.

``.relight-manifest.jsonl`` sits in the output folder. :func:`resume` splits a batch into the frames still
to do and those done before with the same parameters (:func:`params_digest`), an unchanged input and their
output still as written (:func:`file_checksum`, :func:`same_file`). :func:`remove_stale_temporaries` deletes
what a killed run left mid-write.

Nothing heavy is imported at module level: ``relight --help`` must stay instant.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import threading
from pathlib import Path

from relight.errors import UsageError
from relight.files.pipeline import Planner, Recipe, recipe_for
from relight.files.task import Task
from relight.request import RelightRequest

__all__ = [
    "MANIFEST_NAME",
    "Manifest",
    "checksum_soon",
    "file_checksum",
    "params_digest",
    "remove_stale_temporaries",
    "resume",
    "same_file",
]

MANIFEST_NAME = ".relight-manifest.jsonl"


#: The content hash a checksum records. XXH3-128 (the ``xxhash`` package) hashes at memory speed, about
#: 9 GB/s here against BLAKE2b's 0.74: a frame's two checksums (input and output) cost 0.26 s with BLAKE2b
#: on a 95 MB float 4K frame, more than the relight itself. It guards against accidents (a touched file,
#: a truncated copy), not against an adversary, so a cryptographic hash buys nothing. Manifests written
#: with BLAKE2b-128 (earlier versions) are still read.
HASH = "xxh3_128"


def _digest(path, algorithm: str = HASH) -> str:
    if algorithm == "blake2b":
        import hashlib

        h = hashlib.blake2b(digest_size=16)
    else:
        import xxhash

        h = xxhash.xxh3_128()
    buf = bytearray(1 << 20)
    view = memoryview(buf)
    with open(path, "rb", buffering=0) as f:
        while n := f.readinto(buf):
            h.update(view[:n])
    return h.hexdigest()


def file_checksum(path) -> dict:
    """Size, mtime (ns) and an XXH3-128 of the file's bytes."""
    st = os.stat(path)
    return {"size": st.st_size, "mtime_ns": st.st_mtime_ns, HASH: _digest(path)}


def checksum_soon(path):
    """Start :func:`file_checksum` of ``path`` on a thread of its own (a frame's input, read while the frame
    is relit); returns a function that waits for it and returns it, or raises what it raised."""
    from concurrent.futures import Future

    future: Future = Future()

    def run() -> None:
        try:
            future.set_result(file_checksum(path))
        except BaseException as exc:  # handed to the caller's thread
            future.set_exception(exc)

    try:
        threading.Thread(target=run, name="relight-checksum", daemon=True).start()
    except RuntimeError:  # no thread to spare (a worker's address-space limit): now, here
        run()
    return future.result


def same_file(path, recorded: dict | None) -> bool:
    """Whether ``path`` still has the recorded checksum: the same size, and the same mtime or else the same hash
    (a file touched but not changed is still the same); a record's hash is XXH3-128, or BLAKE2b-128 from
    earlier versions."""
    if not recorded:
        return False
    try:
        st = os.stat(path)
    except OSError:
        return False
    if st.st_size != recorded.get("size"):
        return False
    if st.st_mtime_ns == recorded.get("mtime_ns"):
        return True
    algorithm = next((a for a in (HASH, "blake2b") if recorded.get(a) is not None), None)
    return algorithm is not None and _digest(path, algorithm) == recorded[algorithm]


def params_digest(settings: RelightRequest, recipe: Recipe | None) -> str:
    """A digest of what the relight of one frame depends on: the settings and the planned relight (its matrix,
    exactly, or the plan's description when it is not one matrix), and the output's colour metadata."""
    what: dict = {"settings": dataclasses.asdict(settings)}
    if recipe is not None:
        if recipe.matrix is not None:
            import numpy as np

            what["matrix"] = [float(v).hex() for v in np.asarray(recipe.matrix, dtype=np.float64).ravel()]
        else:
            what["plan"] = recipe.description
        what["interop"] = recipe.interop
        what["attributes"] = recipe.attributes
    text = json.dumps(what, sort_keys=True, default=str)
    import hashlib  # here: OpenSSL's start is paid by a batch, not by every `relight apply`

    return hashlib.blake2b(text.encode(), digest_size=16).hexdigest()


class Manifest:
    """``.relight-manifest.jsonl`` in the output folder, append-only.

    One line ``{"started": OUTPUT}`` per frame handed to a worker, and one line per frame done, appended
    only once its output is renamed into place: its input (path and checksum), the parameters' digest, its
    output (path relative to the manifest's folder, and checksum), the frame number and the seconds it
    took. The last line for an output wins; a line torn by a kill is ignored. Only the process that runs
    the batch writes it (each line with one ``write`` on an ``O_APPEND`` descriptor).
    """

    def __init__(self, path):
        self.path = Path(path)
        self.folder = self.path.parent
        self.records: dict[str, dict] = {}
        self.started: set[str] = set()
        self._fd: int | None = None
        try:
            text = self.path.read_text(encoding="utf-8", errors="replace")
        except FileNotFoundError:
            text = ""
        for line in text.splitlines():
            try:
                record = json.loads(line)
            except ValueError:
                continue  # torn by a kill mid-write
            if not isinstance(record, dict):
                continue
            if isinstance(record.get("started"), str):
                self.started.add(record["started"])
            elif isinstance(record.get("output"), str):
                self.records[record["output"]] = record

    @classmethod
    def for_tasks(cls, todo: list[Task]) -> Manifest:
        return cls(os.path.join(os.path.dirname(os.path.abspath(todo[0].output)), MANIFEST_NAME))

    def key(self, output) -> str:
        return os.path.relpath(os.path.abspath(output), self.folder)

    def record(self, output) -> dict | None:
        return self.records.get(self.key(output))

    def ours(self, output) -> bool:
        """Whether this manifest's batches wrote, or started to write, ``output``."""
        key = self.key(output)
        return key in self.records or key in self.started

    def is_done(self, task: Task, digest: str) -> bool:
        record = self.record(task.output)
        return (
            record is not None
            and record.get("params") == digest
            and same_file(task.source, record.get("input_checksum"))
            and same_file(task.output, record.get("output_checksum"))
        )

    def append(self, record: dict) -> None:
        if self._fd is None:
            self.folder.mkdir(parents=True, exist_ok=True)
            self._fd = os.open(self.path, os.O_RDWR | os.O_APPEND | os.O_CREAT, 0o644)
            size = os.fstat(self._fd).st_size
            if size and os.pread(self._fd, 1, size - 1) != b"\n":
                os.write(self._fd, b"\n")  # after a torn line
        os.write(self._fd, (json.dumps(record, sort_keys=True) + "\n").encode())
        if "started" in record:
            self.started.add(record["started"])
        else:
            self.records[record["output"]] = record

    def start(self, task: Task) -> None:
        self.append({"started": self.key(task.output)})

    def done(self, result) -> None:
        """Record a frame done: ``result`` is a :class:`relight.batch.executors.Result` with its ``record``."""
        record = dict(result.record, output=self.key(result.task.output))
        self.append(record)

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


def resume(todo: list[Task], planner: Planner, manifest: Manifest) -> tuple[list[Task], list[Task], set[str]]:
    """Split off the frames the manifest has done with these parameters, unchanged input and the output still
    in place. Returns (to do, done, the outputs to do that this manifest's batches wrote or started: they may
    be replaced without ``--overwrite``)."""
    remaining, done = [], []
    for task in todo:
        record = manifest.record(task.output)
        if record is not None and os.path.lexists(task.output):
            try:
                digest = params_digest(planner.settings, recipe_for(task.source, planner))
            except UsageError:
                raise
            except Exception:  # unreadable now: redo it (and report why)
                digest = None
            if digest is not None and manifest.is_done(task, digest):
                done.append(task)
                continue
        remaining.append(task)
    ours = {t.output for t in remaining if manifest.ours(t.output)}
    return remaining, done, ours


_TEMPORARY = re.compile(r"\.(.*)\.[0-9a-f]{8}\.tmp(\.[^.]*)?")  # commit.py's temporary names


def remove_stale_temporaries(todo: list[Task]) -> list[str]:
    """Delete the temporary files that writes of these outputs left behind when their process was killed
    (``kill -9``, the OOM killer): see ``relight.files.commit.commit``. Returns the paths removed."""
    by_folder: dict[str, set[str]] = {}
    for t in todo:
        folder, name = os.path.split(os.path.abspath(t.output))
        by_folder.setdefault(folder, set()).add(name)
    removed = []
    for folder, names in by_folder.items():
        try:
            entries = os.listdir(folder)
        except OSError:
            continue
        for entry in entries:
            m = _TEMPORARY.fullmatch(entry)
            if m and f"{m[1]}{m[2] or ''}" in names:
                path = os.path.join(folder, entry)
                try:
                    os.unlink(path)
                    removed.append(path)
                except OSError:
                    pass
    return removed
