"""The task type: one file to relight, the unit a batch hands to a worker."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Task:
    """One file to relight."""

    index: int
    source: str
    output: str
    frame: int | None = None
