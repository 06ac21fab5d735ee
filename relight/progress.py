"""Progress of a batch: a line updated in place on a terminal, one log line per frame otherwise."""

from __future__ import annotations

import sys
import time


def _clock(seconds: float) -> str:
    seconds = max(0, round(seconds))
    h, rest = divmod(seconds, 3600)
    m, s = divmod(rest, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


class Progress:
    """Frames done / total, frames per second and the ETA: one line updated in place on a terminal,
    one log line per frame otherwise. Messages (failures) always get lines of their own."""

    def __init__(self, total: int, stream=None, *, bar: bool | None = None, quiet: bool = False):
        self.stream = stream or sys.stderr
        self.total = total
        self.bar = self.stream.isatty() if bar is None else bar
        self.quiet = quiet
        self.start = time.perf_counter()
        self.count = 0
        self._drawn = 0.0
        self._shown = False

    def _write(self, text: str) -> None:
        try:
            self.stream.write(text)
            self.stream.flush()
        except (OSError, ValueError):
            pass

    def clear(self) -> None:
        if self._shown:
            self._write("\r\033[K")
            self._shown = False

    def message(self, line: str) -> None:
        self.clear()
        self._write(line.rstrip("\n") + "\n")
        self._draw(force=True)

    def status(self) -> str:
        elapsed = time.perf_counter() - self.start
        rate = self.count / elapsed if elapsed > 0 else 0.0
        eta = (self.total - self.count) / rate if rate > 0 else None
        return f"{rate:.2f} frames/s, ETA {_clock(eta) if eta is not None else '?'}"

    def _draw(self, force: bool = False) -> None:
        if not self.bar or self.quiet or self.count == 0:
            return
        now = time.perf_counter()
        if not force and now - self._drawn < 0.1 and self.count < self.total:
            return
        self._drawn = now
        width = 24
        full = width * self.count // max(self.total, 1)
        self._write(f"\r\033[Krelight: [{'#' * full}{'.' * (width - full)}] {self.count}/{self.total}  {self.status()}")
        self._shown = True

    def update(self, result) -> None:
        """Count one frame; ``result`` is a :class:`relight.batch.Result`."""
        self.count += 1
        if not result.ok:
            self.message(f"relight: error: {result.message}")
            return
        if self.bar:
            self._draw()
        elif not self.quiet:
            what = f"skipped {result.task.output} (exists)" if result.skipped else f"wrote {result.task.output}"
            tail = "" if result.skipped else f" ({result.seconds:.2f} s)"
            self._write(f"relight: [{self.count}/{self.total}] {what}{tail}\n")

    def finish(self, line: str) -> None:
        self._draw(force=True)
        self.clear()
        self._write(line + "\n")
