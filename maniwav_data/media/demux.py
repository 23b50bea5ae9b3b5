"""Read one track of a media file without reading the bytes of the others.

PyAV's ``container.demux(stream)`` reads every packet of every track and drops those of the
other tracks itself, so a pass over the audio or the telemetry of a GoPro file reads the
whole file, video included (nearly all of its bytes). Marked discarded, the other tracks'
samples are skipped by FFmpeg's demuxer instead, with the same packets: the audio pass
reads a fifth of the file (docs/performance.md, Ingest).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager, suppress
from typing import Any

import av.stream

# Stream.discard is in PyAV 18 (not in 14); an older PyAV reads every track
_DISCARD_ALL = getattr(getattr(av.stream, "Discard", None), "all", None)


@contextmanager
def reading_only(container: Any, *streams: Any) -> Iterator[None]:
    """While the block runs, the demuxer of ``container`` (an open PyAV input) skips every
    track but ``streams``; the tracks' earlier settings are restored after, as the
    container may be the caller's."""
    if _DISCARD_ALL is None:
        yield
        return
    keep = {s.index for s in streams}
    others = [s for s in container.streams if s.index not in keep]
    before = [s.discard for s in others]
    for s in others:
        s.discard = _DISCARD_ALL
    try:
        yield
    finally:
        # a reader abandoned mid-way may finish after its container was closed: nothing
        # is left to restore then (PyAV refuses any setting on a closed container)
        with suppress(AssertionError):
            for s, setting in zip(others, before, strict=True):
                s.discard = setting
