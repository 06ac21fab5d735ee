"""The page's images, uploaded once and kept under a content id: a bounded cache of files on the server's disk.

The page sends an image once (``POST /v1/images``) and from then on names it by its id, the SHA-256 of its
bytes; every proxy, relit proxy or preview it asks for afterwards is made from the kept copy, so no request
of the page carries pixels after the upload. The cache is bounded three ways:

- ``cap_bytes``: all images together; the least recently used go first;
- ``ttl_s``: an image not used for that long is dropped;
- ``per_client``: one client (its API key, else its address) keeps at most that many images: a new one
  drops that client's least recently used one, so one client cannot push out everyone else's with a
  handful of uploads.

An image being read by a job is pinned (:meth:`ImageStore.use`) and never removed under it. An id that is
not (or no longer) here is a ``not-found`` problem that says to upload the image again; the page does so.
The store lives in the event loop's thread only, so it needs no lock.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import re
import shutil
import time
from collections import OrderedDict
from dataclasses import dataclass, field

from .problems import Problem

#: The cache's bounds, from the environment (the service's Limits do not hold them yet).
CACHE_ENV = {
    "cap_mb": "RELIGHT_SERVER_PAGE_CACHE_MB",
    "ttl_s": "RELIGHT_SERVER_PAGE_CACHE_TTL_S",
    "per_client": "RELIGHT_SERVER_PAGE_CACHE_PER_CLIENT",
}
CACHE_DEFAULTS = {"cap_mb": 1024.0, "ttl_s": 1800.0, "per_client": 4}


def cache_settings(environ=None) -> dict:
    """The cache's bounds: the environment's, else the defaults; a ValueError names a bad one."""
    environ = os.environ if environ is None else environ
    out = dict(CACHE_DEFAULTS)
    for name, env in CACHE_ENV.items():
        text = environ.get(env, "").strip()
        if text:
            try:
                value = float(text) if name != "per_client" else int(text)
            except ValueError:
                raise ValueError(f"{env}: {text!r} is not a number") from None
            if value <= 0:
                raise ValueError(f"{env}: {text!r} must be positive")
            out[name] = value
    return out


ID_PATTERN = re.compile(r"^[0-9a-f]{64}$")


@dataclass
class Entry:
    id: str
    path: str
    format: str
    size: int
    client: str
    info: dict
    used: float = field(default_factory=time.monotonic)
    pins: int = 0


def content_id(path: str) -> str:
    """The SHA-256 of the file's bytes, hex: the image's content id."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def client_of(request) -> str:
    """Who holds an image for the quota: a digest of the request's Authorization header, else its address."""
    auth = request.headers.get("authorization", "")
    if auth:
        return "key:" + hashlib.sha256(auth.encode("latin-1", "replace")).hexdigest()[:16]
    return "addr:" + (request.client.host if request.client else "?")


class ImageStore:
    """Images under their content id in ``folder``, bounded by total bytes, idle time and images per client."""

    def __init__(self, folder: str, *, cap_bytes: int, ttl_s: float, per_client: int, clock=time.monotonic):
        self.folder = folder
        os.makedirs(folder, mode=0o700, exist_ok=True)
        self.cap_bytes, self.ttl_s, self.per_client = int(cap_bytes), float(ttl_s), int(per_client)
        self.clock = clock
        self.entries: OrderedDict[str, Entry] = OrderedDict()  # least recently used first

    @property
    def bytes(self) -> int:
        return sum(e.size for e in self.entries.values())

    def settings(self) -> dict:
        return {"cap_bytes": self.cap_bytes, "ttl_s": self.ttl_s, "per_client": self.per_client}

    def get(self, image_id: str) -> Entry:
        """The entry of ``image_id``, marked used; a ``not-found`` problem when it is not here."""
        self.expire()
        if not ID_PATTERN.match(image_id or ""):
            raise Problem("bad-parameter", f"image id {image_id[:80]!r}: 64 hex digits (the SHA-256 of the image)")
        entry = self.entries.get(image_id)
        if entry is None:
            raise Problem("not-found", f"image {image_id[:12]}… is not (or no longer) kept here: upload it again")
        entry.used = self.clock()
        self.entries.move_to_end(image_id)
        return entry

    @contextlib.contextmanager
    def use(self, image_id: str):
        """The entry, pinned while the caller reads its file."""
        entry = self.get(image_id)
        entry.pins += 1
        try:
            yield entry
        finally:
            entry.pins -= 1

    def put(self, path: str, image_id: str, format_name: str, client: str, info: dict) -> Entry:
        """Keep the file at ``path`` (moved into the store) under ``image_id``; an image already here is
        kept once (the new copy is deleted) and counts for the client that sent it last."""
        self.expire()
        size = os.path.getsize(path)
        if size > self.cap_bytes:
            os.unlink(path)
            raise Problem("too-large", f"the image is {size} bytes; the page's image cache holds {self.cap_bytes}")
        entry = self.entries.get(image_id)
        if entry is not None:
            os.unlink(path)
            entry.client, entry.used = client, self.clock()
            self.entries.move_to_end(image_id)
            return entry
        ext = os.path.splitext(path)[1]
        kept = os.path.join(self.folder, image_id + ext)
        shutil.move(path, kept)
        entry = Entry(image_id, kept, format_name, size, client, info, used=self.clock())
        self.entries[image_id] = entry
        self._bound(client, keep=image_id)
        return entry

    def expire(self) -> None:
        """Drop the images not used for ``ttl_s``."""
        now = self.clock()
        for entry in [e for e in self.entries.values() if now - e.used > self.ttl_s and not e.pins]:
            self._drop(entry)

    def _bound(self, client: str, keep: str) -> None:
        mine = [e for e in self.entries.values() if e.client == client and e.id != keep and not e.pins]
        while len(mine) + 1 > self.per_client and mine:
            self._drop(mine.pop(0))
        others = [e for e in self.entries.values() if e.id != keep and not e.pins]
        while self.bytes > self.cap_bytes and others:
            self._drop(others.pop(0))

    def _drop(self, entry: Entry) -> None:
        self.entries.pop(entry.id, None)
        with contextlib.suppress(FileNotFoundError):
            os.unlink(entry.path)

    def clear(self) -> None:
        for entry in list(self.entries.values()):
            self._drop(entry)
