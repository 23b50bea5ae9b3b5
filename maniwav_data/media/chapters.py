"""A recording's video as chapter files, without PyAV: what the frame decoder
(:mod:`.frames`) reads by, and what the store's ``Recording`` gives (so opening a
workspace does not load FFmpeg)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol


@dataclass(frozen=True)
class VideoChapter:
    """One chapter file of a recording's video.

    Attributes:
        source: the chapter as recorded (a path, or a URL string), named in errors.
        first_frame: its first frame in the recording's global frame numbering.
        n_frames: its frame count.
        pts_offset: what its own pts start at in the recording's global pts.
    """

    source: Path | str
    first_frame: int
    n_frames: int
    pts_offset: int


class ChapteredVideo(Protocol):
    """A recording's video as chapters (``maniwav_data.store.workspace.Recording`` is one)."""

    def video_chapters(self) -> Sequence[VideoChapter]:
        """The chapters in order."""
        ...

    def chapter_file(self, chapter: int) -> Path:
        """A local file of chapter ``chapter`` to decode (fetched on first use)."""
        ...
