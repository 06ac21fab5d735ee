"""Frame numbers and file patterns for batches, through fileseq: ``1001-1100x2``, ``-2-9``, ``shot.####.exr``.

Patterns are fileseq's, with the studio reading of ``#`` (one digit each, as Nuke and Houdini write them):
``shot.####.exr``, ``shot.@@@@.exr``, ``shot.%04d.exr``, ``shot.$F4.exr`` and ``tex.<UDIM>.exr`` all name
frames padded to 4 digits; negative frames are written ``shot.-002.exr`` (the sign counts in the width,
as ``%04d`` writes it). A pattern may carry its own frames (``shot.1001-1010#.exr``). ``--frames`` takes
fileseq's frame ranges: ``1001-1100``, ``1001-1100x2`` (every second frame), ``1,5,7-9``, ``-2-9``.

:func:`expand` turns the command line's inputs, ``--frames`` and ``-o`` into (input, output) pairs and
counts what the patterns found on disk: a file that the pattern names but that is not relit (another
padding, not in ``--frames``) is said, never dropped in silence.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field

from relight.errors import UsageError
from relight.files.task import Task

_MAX_FRAMES = 10_000_000  # a range beyond this is a typing mistake, not a shot
# fileseq is imported where a pattern or a range is read: its parser costs a one-file apply 30 ms to import


def parse_frames(text: str) -> list[int]:
    """Frame numbers from fileseq's ranges: ``1001-1100``, ``1001-1100x2``, ``1,5,7-9``, ``-2-9``.

    >>> parse_frames("1,5,7-9")
    [1, 5, 7, 8, 9]
    >>> parse_frames("1001-1007x3")
    [1001, 1004, 1007]
    >>> parse_frames("-2-1")
    [-2, -1, 0, 1]
    """
    import fileseq

    example = "expected e.g. 1001-1100, 1001-1100x2, 1,5,7-9 or -2-9"
    if not text or not text.strip():
        raise UsageError(f"bad --frames {text!r}: {example}")
    try:
        frame_set = fileseq.FrameSet(text.replace(" ", ""))
    except (fileseq.ParseException, ValueError) as exc:
        why = str(exc).splitlines()[0].strip()
        raise UsageError(f"bad --frames {text!r}: {why}; {example}") from None
    if len(frame_set) > _MAX_FRAMES:
        raise UsageError(f"bad --frames {text!r}: {len(frame_set)} frames, more than {_MAX_FRAMES}")
    frames = [int(f) for f in frame_set]
    if not frames:
        raise UsageError(f"bad --frames {text!r}: no frame in it; {example}")
    return list(dict.fromkeys(frames))  # in order, once each


@dataclass(frozen=True)
class FramePattern:
    """A file name with a frame number in it: ``shot.####.exr``, ``shot.%04d.exr``, ``tex.<UDIM>.exr``..."""

    folder: str
    head: str
    tail: str
    width: int
    text: str
    frames: str | None = None  # the frames the pattern itself names (shot.1001-1010#.exr)

    @classmethod
    def find(cls, path: str) -> FramePattern | None:
        """The pattern in ``path``'s file name, or None when it has none or names an existing file."""
        if os.path.isfile(path):
            return None
        folder, name = os.path.split(path)
        if not any(c in name for c in "#@%$<"):  # every padding fileseq reads has one: #, @, %04d, $F4, <UDIM>
            return None
        import fileseq

        try:  # PAD_STYLE_HASH1: '#' is one digit, '####' pads to 4, as studio tools write it
            seq = fileseq.FileSequence(name, pad_style=fileseq.PAD_STYLE_HASH1, allow_subframes=False)
        except (fileseq.ParseException, ValueError):
            return None
        token = seq.padding()
        if not token or token not in name:  # shot.1001.exr: a frame number, not a pattern
            return None
        frame_set = seq.frameSet()
        return cls(folder, seq.basename(), seq.extension(), max(seq.zfill(), 1), path,
                   frame_set.frange if frame_set is not None else None)  # fmt: skip

    def path(self, frame: int) -> str:
        return os.path.join(self.folder, f"{self.head}{frame:0{self.width}d}{self.tail}")

    def _matches(self) -> list[tuple[int, str]]:
        """(frame, name) of every file in the folder whose name is the pattern with a number in it."""
        rx = re.compile(re.escape(self.head) + r"(-?\d+)" + re.escape(self.tail))
        try:
            names = os.listdir(self.folder or ".")
        except OSError:
            return []
        found = []
        for name in names:
            m = rx.fullmatch(name)
            if m and os.path.isfile(os.path.join(self.folder or ".", name)):
                found.append((int(m[1]), name))
        return sorted(found)

    def on_disk(self) -> list[int]:
        """The frames whose files exist, written as the pattern writes them, in order."""
        return [n for n, name in self._matches() if os.path.basename(self.path(n)) == name]

    def other_padding(self) -> list[str]:
        """Files the pattern would name but for their padding (``shot.003.exr`` beside ``shot.####.exr``)."""
        return [name for n, name in self._matches() if os.path.basename(self.path(n)) != name]


@dataclass
class Expansion:
    """What :func:`expand` made: the tasks, whether it is a batch, and what the patterns found on disk."""

    tasks: list[Task]
    batch: bool
    found: int | None = None  # files the patterns name that exist (None: no pattern)
    notes: list[str] = field(default_factory=list)  # files on disk the patterns name that are not relit

    def found_text(self) -> str | None:
        """``"found on disk: 10"`` (with what is left out of the relight), for the batch summary."""
        if self.found is None:
            return None
        return f"found on disk: {self.found}" + (f" ({'; '.join(self.notes)})" if self.notes else "")


def _is_folder(path: str) -> bool:
    return path.endswith(("/", os.sep)) or os.path.isdir(path)


def _listing(names: list[str], limit: int = 5) -> str:
    more = f" and {len(names) - limit} more" if len(names) > limit else ""
    return ", ".join(names[:limit]) + more


def expand(inputs: list[str], output: str, frames: str | None = None) -> Expansion:
    """Expand the inputs (files or frame patterns) and ``-o`` into tasks, counting what is on disk.

    A batch (a pattern, or several inputs) reports progress and a summary, and relights the other frames
    when one fails.
    """
    if frames is not None:
        if len(inputs) != 1 or FramePattern.find(inputs[0]) is None:
            raise UsageError("--frames needs exactly one input with a frame pattern, e.g. shot.####.exr")
    sources: list[tuple[str, int | None]] = []
    patterned, found, notes = False, 0, []
    for text in inputs:
        pattern = FramePattern.find(text)
        if pattern is None:
            sources.append((text, None))
            continue
        patterned = True
        chosen = frames if frames is not None else pattern.frames
        on_disk = pattern.on_disk()
        found += len(on_disk)
        numbers = parse_frames(chosen) if chosen is not None else on_disk
        if not numbers:
            raise UsageError(f"{text}: no files match this frame pattern (give --frames to name them)")
        left = sorted(set(on_disk) - set(numbers))
        if left:
            import fileseq

            frame_set = fileseq.FrameSet(left).frange
            notes.append(f"{len(left)} not in --frames: {frame_set}")
        odd = pattern.other_padding()
        if odd:
            notes.append(f"{len(odd)} with another padding than {text!r}, not relit: {_listing(odd)}")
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
    todo = [Task(i, src, out, n) for i, ((src, n), out) in enumerate(zip(sources, outputs, strict=True))]
    return Expansion(todo, batch, found if patterned else None, notes)


def tasks(inputs: list[str], output: str, frames: str | None = None) -> tuple[list[Task], bool]:
    """:func:`expand`'s tasks and whether this is a batch."""
    done = expand(inputs, output, frames)
    return done.tasks, done.batch
