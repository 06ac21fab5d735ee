"""Frame numbers and file patterns for batches: ``1001-1100x2``, ``shot.####.exr``, ``shot.%04d.exr``.

:func:`tasks` turns the command line's inputs, ``--frames`` and ``-o`` into (input, output) pairs.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass

from relight.errors import UsageError
from relight.files.task import Task

_RANGE = re.compile(r"(\d+)(?:-(\d+)(?:x(\d+))?)?")


def parse_frames(text: str) -> list[int]:
    """Frame numbers from ``1001-1100``, ``1001-1100x2`` (every second frame) or ``1,5,7-9``.

    >>> parse_frames("1,5,7-9")
    [1, 5, 7, 8, 9]
    >>> parse_frames("1001-1007x3")
    [1001, 1004, 1007]
    """
    frames: list[int] = []
    for item in text.replace(" ", "").split(","):
        m = _RANGE.fullmatch(item)
        if not m:
            raise UsageError(f"bad --frames {text!r}: expected e.g. 1001-1100, 1001-1100x2 or 1,5,7-9")
        first = int(m[1])
        last = int(m[2]) if m[2] is not None else first
        step = int(m[3]) if m[3] is not None else 1
        if last < first or step < 1:
            raise UsageError(f"bad --frames {text!r}: {item!r} is an empty range")
        frames.extend(range(first, last + 1, step))
    return list(dict.fromkeys(frames))  # in order, once each


_TOKEN = re.compile(r"#+|%(0\d+)?d")


@dataclass(frozen=True)
class FramePattern:
    """A file name with a frame number in it: ``shot.####.exr`` or ``shot.%04d.exr``."""

    folder: str
    head: str
    tail: str
    width: int
    text: str

    @classmethod
    def find(cls, path: str) -> FramePattern | None:
        """The pattern in ``path``'s file name (the last token), or None when it has none or names a file."""
        folder, name = os.path.split(path)
        matches = list(_TOKEN.finditer(name))
        if not matches or os.path.isfile(path):
            return None
        m = matches[-1]
        width = len(m[0]) if m[0].startswith("#") else int(m[1] or 1)
        return cls(folder, name[: m.start()], name[m.end() :], width, path)

    def path(self, frame: int) -> str:
        return os.path.join(self.folder, f"{self.head}{frame:0{self.width}d}{self.tail}")

    def on_disk(self) -> list[int]:
        """The frames whose files exist, in order."""
        folder = self.folder or "."
        rx = re.compile(re.escape(self.head) + r"(\d+)" + re.escape(self.tail))
        try:
            names = os.listdir(folder)
        except OSError:
            return []
        frames = []
        for name in names:
            m = rx.fullmatch(name)
            # the number must be written the way the pattern writes it (no other padding)
            if m and f"{int(m[1]):0{self.width}d}" == m[1] and os.path.isfile(os.path.join(folder, name)):
                frames.append(int(m[1]))
        return sorted(frames)


def _is_folder(path: str) -> bool:
    return path.endswith(("/", os.sep)) or os.path.isdir(path)


def tasks(inputs: list[str], output: str, frames: str | None = None) -> tuple[list[Task], bool]:
    """Expand the inputs (files or frame patterns) and ``-o`` into tasks.

    Returns the tasks and whether this is a batch (a pattern, or several inputs): a batch reports
    progress and a summary, and relights the other frames when one fails.
    """
    if frames is not None:
        if len(inputs) != 1 or FramePattern.find(inputs[0]) is None:
            raise UsageError("--frames needs exactly one input with a frame pattern, e.g. shot.####.exr")
    sources: list[tuple[str, int | None]] = []
    patterned = False
    for text in inputs:
        pattern = FramePattern.find(text)
        if pattern is None:
            sources.append((text, None))
            continue
        patterned = True
        numbers = parse_frames(frames) if frames is not None else pattern.on_disk()
        if not numbers:
            raise UsageError(f"{text}: no files match this frame pattern (give --frames to name them)")
        sources.extend((pattern.path(n), n) for n in numbers)
    batch = patterned or len(inputs) > 1

    out_pattern = FramePattern.find(output)
    if out_pattern is not None:
        if any(n is None for _, n in sources):
            raise UsageError(f"-o {output}: an output frame pattern needs frame-pattern inputs")
        outputs = [out_pattern.path(n) for _, n in sources]
    elif _is_folder(output):
        outputs = [os.path.join(output, os.path.basename(src)) for src, _ in sources]
    elif batch:
        raise UsageError(
            f"-o {output}: several inputs need an output folder (ending in /) or an output frame pattern "
            "(e.g. out/shot_relit.####.exr)"
        )
    else:
        outputs = [output]
    seen: dict[str, str] = {}
    for (src, _), out in zip(sources, outputs, strict=True):
        key = os.path.abspath(out)
        if key in seen:
            raise UsageError(f"{seen[key]} and {src} would both be written to {out}")
        seen[key] = src
    found = [Task(i, src, out, n) for i, ((src, n), out) in enumerate(zip(sources, outputs, strict=True))]
    return found, batch
