"""One recording's zarr store: its chapters on one clock, frame times, audio and telemetry.

:func:`write_arrays` is the whole of it; the steps below are what it does in order. GoPro
splits a long capture into chapters, each with its own clock starting near zero: chapter
``k`` is placed where chapter ``k-1``'s last frame ends, and every array is written on
that joined clock.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, replace
from fractions import Fraction
from pathlib import Path
from typing import Any

import av
import numpy as np
import zarr
from zarr.codecs import BloscCodec

from maniwav_data.media.audio import AudioDecoder
from maniwav_data.media.probe import ProbeResult
from maniwav_data.media.timebase import fraction_str, parse_fraction
from maniwav_data.store.checked import WRITE_ALL_CHUNKS, checksummed

CHANNEL_NAMES = ("contact", "environment")
# every chunk stored (a missing one is damage, not silence), each with a crc32c
_WHOLE: dict[str, Any] = {"compressors": checksummed(), "config": WRITE_ALL_CHUNKS}
_AUDIO_SPAN_MARGIN_S = 1.0


@dataclass(frozen=True, eq=False)  # holds arrays: compared by identity
class ChapterClock:
    """Where each chapter sits on the recording's clock.

    Attributes:
        time_base: the video time base shared by all chapters (s per tick).
        start_ticks: ``(n_chapters + 1,)`` chapter starts in ticks, then the end of the last.
        frame_pts: ``(n_frames,)`` int64 pts of every frame on the joined clock.
    """

    time_base: Fraction
    start_ticks: tuple[int, ...]
    frame_pts: np.ndarray

    @property
    def start_s(self) -> list[float]:
        """Each chapter's start in seconds."""
        return [float(t * self.time_base) for t in self.start_ticks[:-1]]


@dataclass(frozen=True)
class WrittenArrays:
    """What :func:`write_arrays` wrote, for the manifest record.

    Attributes:
        audio: the record's ``audio`` entry.
        imu: the record's ``imu`` entry, per GPMF stream (empty without telemetry).
        warnings: a line per part of the data left out as damaged (a GPMF payload).
    """

    audio: dict[str, Any]
    imu: dict[str, Any]
    warnings: list[str]


@dataclass(frozen=True, eq=False)  # holds arrays: compared by identity
class _Stream:
    """One GPMF stream of all chapters: ``time_s (n,)`` float64, ``values (n, columns)``."""

    time_s: np.ndarray
    values: np.ndarray
    units: Any
    name: Any
    rate_hz: float


@dataclass(frozen=True)
class _AudioTally:
    """Audio written so far: sample count, start on the video clock, samples filled/cut."""

    written: int = 0
    start_s: float = 0.0
    gaps: int = 0
    overlaps: int = 0


def chapter_clock(probes: list[ProbeResult]) -> ChapterClock:
    """Join the chapters' clocks: chapter ``k`` starts where chapter ``k-1``'s last frame
    ends (its duration in ticks, from the container)."""
    time_base = parse_fraction(probes[0].video.time_base)
    pts_parts = []
    start_ticks = [0]
    for p in probes:
        offset = start_ticks[-1]
        pts_parts.append(p.frame_pts - p.video.first_pts + offset)
        duration_ticks = round(Fraction(p.video.duration_s).limit_denominator(10**9) / time_base)
        start_ticks.append(offset + duration_ticks)
    frame_pts = np.concatenate(pts_parts).astype(np.int64)
    return ChapterClock(time_base, tuple(start_ticks), frame_pts)


def pts_offsets(probes: list[ProbeResult], clock: ChapterClock) -> list[int]:
    """Per chapter, what turns its own pts into the joined clock's (for decoding by index)."""
    return [clock.start_ticks[k] - p.video.first_pts for k, p in enumerate(probes)]


def write_arrays(
    store_path: Path,
    recording_id: str,
    probes: list[ProbeResult],
    containers: list[av.container.InputContainer],
    clock: ChapterClock,
    audio_chunk_samples: int,
    read_imu: bool,
) -> WrittenArrays:
    """Write frame times, audio and (when ``read_imu``) the telemetry of all chapters into
    a new zarr store at ``store_path``; ``containers`` are the chapters' open files."""
    # attributes are given when a node is created, or set in one update: zarr rewrites a
    # node's zarr.json for every key set through ``.attrs`` (``attrs.update`` is a loop of
    # them), three writes per telemetry stream
    group = zarr.open_group(
        str(store_path),
        mode="w",
        zarr_format=3,
        attributes={"format_version": 1, "recording_id": recording_id},
    )
    _write_frame_times(group, clock)
    audio = _write_audio(group, probes, containers, clock, audio_chunk_samples)
    imu: dict[str, Any] = {}
    warnings: list[str] = []
    if read_imu and any(p.gpmd_stream_index is not None for p in probes):
        streams, warnings = _read_telemetry(probes, clock)
        imu = _write_telemetry(group, streams)
    return WrittenArrays(audio, imu, warnings)


def _write_frame_times(group: zarr.Group, clock: ChapterClock) -> None:
    """``frame_pts`` (int64 ticks, with its time base) and ``frame_time_s`` (float64)."""
    frame_pts = clock.frame_pts
    frame_time_s = frame_pts.astype(np.float64) * float(clock.time_base)
    group.create_array(
        "frame_pts",
        data=frame_pts,
        chunks=(max(1, len(frame_pts)),),
        attributes={"time_base": fraction_str(clock.time_base)},
        **_WHOLE,
    )
    group.create_array(
        "frame_time_s", data=frame_time_s, chunks=(max(1, len(frame_pts)),), **_WHOLE
    )


def _write_audio(
    group: zarr.Group,
    probes: list[ProbeResult],
    containers: list[av.container.InputContainer],
    clock: ChapterClock,
    chunk_samples: int,
) -> dict[str, Any]:
    """Decode every chapter's audio into ``audio`` ``(n, channels)`` float32, each chapter
    placed by its timestamps; return the record's ``audio`` entry."""
    first = probes[0].audio
    rate, channels = first.sample_rate_hz, first.channels
    audio = group.create_array(
        "audio",
        shape=(0, channels),
        chunks=(chunk_samples, channels),
        dtype="float32",
        # lz4 with byte shuffle: lossless and cheap to write; audio compresses little anyway
        compressors=checksummed(BloscCodec(cname="lz4", clevel=5, shuffle="shuffle")),
        config=WRITE_ALL_CHUNKS,
    )
    tally = _AudioTally()
    for k, p in enumerate(probes):
        with AudioDecoder(
            p.path,
            float(p.video.first_pts * clock.time_base),
            chunk_samples,
            container=containers[k],
            # silence is never inserted past the chapter's video (plus a second of slack)
            max_span_s=p.video.duration_s + _AUDIO_SPAN_MARGIN_S,
        ) as decoder:
            tally = _append_chapter(audio, decoder, k, clock.start_s[k], rate, tally)
            timing = decoder.timing
        # and what the decoder itself filled or cut within the chapter
        tally = replace(
            tally,
            gaps=tally.gaps + timing.gaps_filled_samples,
            overlaps=tally.overlaps + timing.overlap_trimmed_samples,
        )
    channel_names = list(CHANNEL_NAMES[:channels]) + [f"ch{i}" for i in range(2, channels)]
    audio.update_attributes(
        {"sample_rate_hz": rate, "start_s": tally.start_s, "channel_names": channel_names}
    )
    return {
        "codec": first.codec,
        "sample_rate_hz": rate,
        "channels": channels,
        "layout": first.layout,
        "channel_names": channel_names,
        "n_samples": tally.written,
        "duration_s": tally.written / rate,
        "start_offset_s": tally.start_s,
        "gaps_filled_samples": tally.gaps,
        "overlap_trimmed_samples": tally.overlaps,
    }


def _append_chapter(
    audio: zarr.Array,
    decoder: AudioDecoder,
    k: int,
    chapter_start_s: float,
    rate: int,
    tally: _AudioTally,
) -> _AudioTally:
    """Append chapter ``k``'s decoded blocks to ``audio``. Chapter 0's first sample starts
    the clock; a later chapter's sample 0 goes where its time says, not after the last
    sample written: GoPro chapters are contiguous, but a gap or overlap must not shift all
    later audio (a gap is filled with zeros, an overlap cut from the chapter's start)."""
    blocks: Iterator[np.ndarray] = decoder.blocks()
    block = next(blocks, None)
    if block is None:
        return tally
    assert decoder.start_s is not None  # known once a block has been yielded
    written, start_s, gaps, overlaps = tally.written, tally.start_s, tally.gaps, tally.overlaps
    if k == 0:
        start_s = decoder.start_s
    else:
        expected = round((chapter_start_s + decoder.start_s - start_s) * rate)
        if expected > written:
            audio.append(np.zeros((expected - written, audio.shape[1]), np.float32))
            gaps += expected - written
            written = expected
        elif expected < written:
            cut = min(written - expected, len(block))
            block = block[cut:]
            overlaps += cut
    while block is not None:
        audio.append(block)
        written += len(block)
        block = next(blocks, None)
    return _AudioTally(written, start_s, gaps, overlaps)


def _read_telemetry(
    probes: list[ProbeResult], clock: ChapterClock
) -> tuple[dict[str, _Stream], list[str]]:
    """Every chapter's GPMF streams, joined per FourCC on the recording's clock, and a
    line per payload left out as damaged."""
    from maniwav_data.media.gpmf import read_telemetry_from_file

    parts: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    meta: dict[str, Any] = {}
    warnings: list[str] = []
    chapter_start_s = clock.start_s
    for k, p in enumerate(probes):
        if p.gpmd_stream_index is None:
            continue
        # a fresh open: rewinding the audio's container could skip early payloads
        dropped: list[str] = []
        telemetry = read_telemetry_from_file(
            p.path, video_start_s=float(p.video.first_pts * clock.time_base), dropped=dropped
        )
        warnings.extend(f"{p.path.name}: {note}" for note in dropped)
        for fourcc, s in telemetry.items():
            parts.setdefault(fourcc, []).append((s.time_s + chapter_start_s[k], s.values))
            meta[fourcc] = (s.units, s.name, s.rate_hz)
    streams = {}
    for fourcc, chunks in parts.items():
        times = np.concatenate([t for t, _ in chunks]).astype(np.float64)
        values = np.concatenate([v for _, v in chunks]).astype(np.float32)
        if values.ndim == 1:
            values = values[:, None]
        streams[fourcc] = _Stream(times, values, *meta[fourcc])
    return streams, warnings


def _write_telemetry(group: zarr.Group, streams: dict[str, _Stream]) -> dict[str, Any]:
    """``imu/<fourcc>/{time_s,values}`` per stream; return the record's ``imu`` entry."""
    imu = group.create_group("imu")
    record: dict[str, Any] = {}
    for fourcc, s in streams.items():
        sub = imu.create_group(
            fourcc, attributes={"units": s.units, "name": s.name, "rate_hz": s.rate_hz}
        )
        sub.create_array("time_s", data=s.time_s, chunks=(max(1, len(s.time_s)),), **_WHOLE)
        sub.create_array(
            "values", data=s.values, chunks=(max(1, len(s.values)), s.values.shape[1]), **_WHOLE
        )
        record[fourcc] = {
            "count": len(s.time_s),
            "rate_hz": float(s.rate_hz),
            "units": s.units,
            "name": s.name,
            "first_time_s": float(s.time_s[0]) if len(s.time_s) else None,
            "columns": int(s.values.shape[1]),
        }
    return record
