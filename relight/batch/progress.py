"""Progress lines: a bar updated in place on a terminal, a few log lines otherwise.

:class:`Bar` is one long phase (form factors per patch, a solve by its fraction toward convergence,
renders per method); :class:`Progress` is the batch of ``relight apply``, one log line per frame off a
terminal.
"""

from __future__ import annotations

import sys
import time


def _clock(seconds: float) -> str:
    seconds = max(0, round(seconds))
    h, rest = divmod(seconds, 3600)
    m, s = divmod(rest, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


class Bar:
    """``done/total`` (or a fraction, with ``total=None``), the rate and the ETA of one phase.

    On a terminal: one line redrawn in place (at most every 0.1 s) and cleared by :meth:`finish`.
    Otherwise: a log line each time another tenth is done, but only once ``log_every`` seconds have
    passed since the last, so a short phase prints nothing and a long one at most ten lines.
    """

    log_every = 2.0  # seconds between the log lines of a non-terminal stream

    def __init__(
        self,
        total: float | None = None,
        label: str = "",
        stream=None,
        *,
        bar: bool | None = None,
        quiet: bool = False,
        unit: str = "",
    ):
        self.stream = stream or sys.stderr
        self.fraction_only = total is None
        self.total = 1.0 if total is None else total
        self.label, self.unit = label, unit
        try:
            tty = self.stream.isatty()
        except (AttributeError, ValueError):
            tty = False
        self.bar = tty if bar is None else bar
        self.quiet = quiet
        self.start = time.perf_counter()
        self.count = 0
        self._drawn = 0.0
        self._shown = False
        self._logged = (self.start, 0)  # time and tenth of the last log line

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

    def _prefix(self) -> str:
        return f"relight: {self.label} " if self.label else "relight: "

    def _done(self) -> str:
        if self.fraction_only:
            return f"{100 * self.count / self.total:3.0f}%"
        return f"{self.count:g}/{self.total:g}"

    def status(self) -> str:
        elapsed = time.perf_counter() - self.start
        rate = self.count / elapsed if elapsed > 0 else 0.0
        eta = (self.total - self.count) / rate if rate > 0 else None
        eta = f"ETA {_clock(eta) if eta is not None else '?'}"
        return eta if self.fraction_only else f"{rate:.2f} {self.unit or 'it'}/s, {eta}"

    def _draw(self, force: bool = False) -> None:
        if not self.bar or self.quiet or self.count == 0:
            return
        now = time.perf_counter()
        if not force and now - self._drawn < 0.1 and self.count < self.total:
            return
        self._drawn = now
        width = 24
        full = min(width, int(width * self.count / max(self.total, 1e-300)))
        self._write(f"\r\033[K{self._prefix()}[{'#' * full}{'.' * (width - full)}] {self._done()}  {self.status()}")
        self._shown = True

    def _log(self) -> None:
        tenth = int(10 * self.count / max(self.total, 1e-300))
        last_time, last_tenth = self._logged
        now = time.perf_counter()
        if tenth > last_tenth and tenth < 10 and now - last_time >= self.log_every:
            self._logged = (now, tenth)
            self._write(f"{self._prefix().rstrip()}: {self._done().strip()}, {self.status()}\n")

    def _moved(self) -> None:
        if self.quiet:
            return
        if self.bar:
            self._draw()
        else:
            self._log()

    def advance(self, n: float = 1) -> None:
        """``n`` more done."""
        self.count = min(self.count + n, self.total)
        self._moved()

    def set(self, fraction: float) -> None:
        """The fraction done, in [0, 1]; a bar never goes back."""
        self.count = max(self.count, min(max(fraction, 0.0), 1.0) * self.total)
        self._moved()

    def finish(self, line: str | None = None) -> None:
        """Clear the bar and write ``line`` (if any) on a line of its own."""
        self._draw(force=True)
        self.clear()
        if line is not None:
            self._write(line + "\n")


class Progress(Bar):
    """Frames done / total, frames per second and the ETA: one line updated in place on a terminal,
    one log line per frame otherwise. Messages (failures) always get lines of their own."""

    def __init__(self, total: int, stream=None, *, bar: bool | None = None, quiet: bool = False):
        super().__init__(total, "", stream, bar=bar, quiet=quiet, unit="frames")

    def _done(self) -> str:
        return f"{self.count}/{self.total}"

    def update(self, result) -> None:
        """Count one frame; ``result`` is a :class:`relight.batch.executors.Result` (its message one safe line)."""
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
