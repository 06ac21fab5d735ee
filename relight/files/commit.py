"""Write a file atomically and durably, or not at all.

:func:`commit` calls a writer for a hidden temporary file beside the output (same folder, so the rename is
atomic; same extension, for tools that look at it), syncs it, then renames it over the output and syncs
the folder (unless :func:`durable` says no: ``relight apply --no-fsync``). Any error, the writer's
included, removes the temporary file and leaves the output as it was. A symbolic link is written through
(:func:`through_links`): its target is replaced, the link kept.

A write that cannot complete fails within seconds with the system's reason: the free space is checked
first, the writer runs on a thread of its own and is given up when the temporary file stops growing, and
a writer that only says its write failed on a full file system is reported as "No space left on device".

Temporary names are ``.STEM.XXXXXXXX.tmpSUFFIX``: :func:`hide_temporaries` turns them back into the
output's name in a library's message, and :func:`relight.batch.manifest.remove_stale_temporaries` finds those a
killed run left. This module uses no image library: any writer (OpenImageIO, the OpenEXR bindings) fits.
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import stat
import threading
import time
from pathlib import Path

from relight.errors import OutputExists, RelightError, WriteError, safe_text

__all__ = [
    "WRITE_STALL_S",
    "check_not_the_input",
    "commit",
    "durable",
    "exists_error",
    "file_size",
    "hide_temporaries",
    "same_file",
    "through_links",
]

_TEMPORARY = re.compile(r"(?P<folder>[^\s\"']*/)?\.(?P<stem>[^/\s\"']+)\.[0-9a-f]{8}\.tmp(?P<suffix>\.[^./\s\"']*)?")


def hide_temporaries(message: str) -> str:
    """``message`` with each temporary file's name (:func:`commit`'s) made the output's: the user knows that one."""
    return _TEMPORARY.sub(lambda m: f"{m['folder'] or ''}{m['stem']}{m['suffix'] or ''}", message)


def exists_error(path: Path, source=None) -> OutputExists:
    if source is not None and same_file(source, path):
        return _is_the_input(path)
    return OutputExists(f"{path}: already exists; pass overwrite=True (--overwrite) to replace it")


def check_not_the_input(source, output, overwrite: bool) -> None:
    """The one check that an output is not its input (through links too), unless overwriting in place."""
    if not overwrite and same_file(source, output):
        raise _is_the_input(output)


def _is_the_input(path) -> OutputExists:
    return OutputExists(f"{path}: the output is the input; pass --overwrite to relight it in place")


def same_file(a, b) -> bool:
    """Whether two paths name one file (through links too); False when either is missing."""
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def through_links(path) -> Path:
    """The file a write to ``path`` replaces: ``path``, or the target of the symbolic link(s) it is, so that
    the link stays a link and its target gets the new file (renamed into place beside the target)."""
    path = Path(path)
    return Path(os.path.realpath(path)) if path.is_symlink() else path


def _fsync(path: Path, *, directory: bool = False) -> None:
    fd = os.open(path, os.O_RDONLY | (getattr(os, "O_DIRECTORY", 0) if directory else 0))
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _link_new(tmp: Path, path: Path) -> None:
    """Rename ``tmp`` to ``path`` unless ``path`` exists, even if it appeared meanwhile."""
    try:
        os.link(tmp, path)  # atomic, and refuses an existing path
    except FileExistsError:
        raise exists_error(path) from None
    except OSError:  # no hard links on this file system: check, then rename
        if path.exists():
            raise exists_error(path) from None
        os.replace(tmp, path)
    else:
        tmp.unlink()


def commit(
    path: Path,
    overwrite: bool,
    write,
    *,
    expected: int | None = None,
    stall: float | None = None,
    on_written=None,
) -> None:
    """Call ``write(tmp)`` for a temporary file beside ``path``, sync it, then rename it to ``path``.

    Same folder, so the rename is atomic; same extension, for tools that look at it. Any error, the
    caller's included, removes the temporary file and leaves ``path`` as it was. ``on_written(tmp)``, when
    given, is called with the finished file while a thread of its own syncs it (the manifest's checksum
    reads the file from memory while the disk is written): what it raises fails the commit.

    A write that cannot complete fails within seconds with the system's reason: ``expected`` (bytes,
    e.g. the input's size) is checked against the free space first; ``write`` runs on a thread of its own
    and is given up (:class:`WriteError`) when the temporary file has not grown for ``stall`` seconds
    (:data:`WRITE_STALL_S`); a writer's failure on a full file system is reported as "No space left on
    device" (OpenImageIO says only "File output failed").
    """
    # os.urandom, as secrets.token_hex is, without importing secrets (hmac, OpenSSL: 6 ms of every run)
    tmp = path.with_name(f".{path.stem}.{os.urandom(4).hex()}.tmp{path.suffix}")
    try:
        _check_room(path, expected)
        _commit_steps(path, tmp, overwrite, write, WRITE_STALL_S if stall is None else stall, on_written)
    except BaseException:
        with contextlib.suppress(OSError):  # a name too long to create cannot be removed either: keep the error
            tmp.unlink(missing_ok=True)
        raise


WRITE_STALL_S = 60.0  # seconds without the temporary file growing before a write is given up
_ROOM = 1 << 20  # bytes a file system must still have for a failed write not to be "no space left"


def durable() -> bool:
    """Whether outputs are fsynced before their rename (and their folder after): yes unless the
    environment has ``RELIGHT_NO_FSYNC=1`` (``relight apply --no-fsync``, for scratch outputs)."""
    return os.environ.get("RELIGHT_NO_FSYNC", "") != "1"


def _check_room(path: Path, expected: int | None) -> None:
    """A :class:`WriteError` now, rather than a failed write later, when ``path``'s file system has less
    free space than ``expected``."""
    if not expected:
        return
    try:
        st = os.statvfs(path.parent)
    except OSError:
        return  # the write itself will say what is wrong with the folder
    free = st.f_bavail * st.f_frsize
    if free < expected:
        raise WriteError(
            f"{path}: {os.strerror(errno.ENOSPC)}: {free / 2**20:.1f} MiB free, about {expected / 2**20:.1f} MiB needed"
        )


def _full(tmp: Path) -> OSError | None:
    """The system's error when ``tmp``'s file system (or the user's quota) has no room left, else None:
    a writer that only says its write failed is asked no more than this."""
    try:
        fd = os.open(tmp, os.O_WRONLY)
    except OSError:
        return None
    try:
        os.posix_fallocate(fd, os.fstat(fd).st_size, _ROOM)
    except OSError as exc:
        return exc if exc.errno in (errno.ENOSPC, errno.EDQUOT) else None
    finally:
        os.close(fd)
    return None


def file_size(path: Path) -> int:
    try:
        return path.stat().st_size
    except OSError:
        return -1


def _bounded(path: Path, tmp: Path, write, stall: float) -> None:
    """``write(tmp)`` on a thread of its own, given up when ``tmp`` has not grown for ``stall`` seconds.

    A writer that hangs (OpenImageIO 3.2's tiled ``write_image`` on a full disk waits forever) is left
    behind on its daemon thread; the frame fails and the process can exit. On an interrupt (Ctrl-C,
    SIGTERM), the writer is given a few seconds to finish before its input is closed under it.
    """
    done, failure = threading.Event(), []

    def run() -> None:
        try:
            write(tmp)
        except BaseException as exc:  # handed to the caller's thread
            failure.append(exc)
        finally:
            done.set()

    try:
        threading.Thread(target=run, name="relight-write", daemon=True).start()
    except RuntimeError:  # no thread to spare (a worker's address-space limit): write here, unbounded
        write(tmp)
        return
    last, since = file_size(tmp), time.monotonic()
    try:
        while not done.wait(0.5):
            size = file_size(tmp)
            if size != last:
                last, since = size, time.monotonic()
            elif time.monotonic() - since > stall:
                full = _full(tmp)
                why = full.strerror if full else "the writer stopped"
                given_up = WriteError(f"{path}: {why} (nothing written for {stall:g} s)")
                given_up.writer_alive = True  # what it reads must stay open: see stream_image
                raise given_up
    except WriteError:
        raise
    except BaseException:
        done.wait(min(stall, 5.0))
        raise
    if failure:
        raise failure[0]


def _synced(tmp: Path, sync: bool, on_written) -> None:
    """Sync ``tmp`` (when ``sync``) and call ``on_written(tmp)`` (when given), the two at once: one waits on
    the disk, the other reads the file from memory."""
    failure: list[OSError] = []

    def run() -> None:
        try:
            _fsync(tmp)
        except OSError as exc:  # handed to the caller's thread
            failure.append(exc)

    syncer = threading.Thread(target=run, name="relight-fsync", daemon=True) if sync and on_written else None
    try:
        if syncer is not None:
            syncer.start()
    except RuntimeError:  # no thread to spare (a worker's address-space limit): one after the other
        syncer = None
    if sync and syncer is None:
        _fsync(tmp)
    try:
        if on_written is not None:
            on_written(tmp)
    finally:
        if syncer is not None:
            syncer.join()
    if failure:
        raise failure[0]


def _commit_steps(path: Path, tmp: Path, overwrite: bool, write, stall: float, on_written=None) -> None:
    try:
        try:
            _bounded(path, tmp, write, stall)
        except WriteError as exc:
            full = _full(tmp)  # a writer's "write failed" on a full disk: say so, as the system does
            if full is None or full.strerror in str(exc):
                raise
            raise WriteError(f"{path}: {full.strerror}") from exc
        if path.exists():  # keep the replaced file's permissions
            os.chmod(tmp, stat.S_IMODE(path.stat().st_mode))
        sync = durable()
        _synced(tmp, sync, on_written)
        if overwrite:
            os.replace(tmp, path)
        else:
            _link_new(tmp, path)
    except RelightError:
        raise
    except OSError as exc:  # no space left, no permission, a vanished folder: the system's reason
        raise WriteError(f"{path}: {exc.strerror or safe_text(exc)}") from exc
    if sync:
        try:
            _fsync(path.parent, directory=True)
        except OSError:  # some file systems cannot sync a folder; the data itself is synced
            pass
