"""Progress reporting without drawing anything.

The library never prints or draws progress bars. Long operations accept a
``progress`` callback; the CLI renders it (rich), a notebook can ignore it or log it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass


@dataclass(frozen=True)
class ProgressEvent:
    """One progress update.

    Attributes:
        stage: pipeline stage name, e.g. ``"ingest"``.
        done: units finished so far.
        total: units in all (``None`` when unknown).
        item: the item just finished or started (a recording id, a file name), if any.
        message: a short human note (``"failed: truncated file"``), if any.
    """

    stage: str
    done: int
    total: int | None
    item: str | None = None
    message: str | None = None


ProgressCallback = Callable[[ProgressEvent], None]


def no_progress(_event: ProgressEvent) -> None:
    """The default callback: ignores every event."""
