"""Read the few ISO-BMFF (MP4) boxes that FFmpeg's API does not expose.

PyAV gives each video sample's decode timestamp through ``stream.index_entries`` without
reading the video bytes, but not the composition offsets (``ctts``) that turn decode time
into presentation time when a stream has B-frames. Reading ``moov`` (a few hundred KB even
for long GoPro files) and skipping ``mdat`` keeps ingest far from decoding cost.

Only what ingest needs is parsed: per-track ``tkhd`` track id, ``mdhd`` timescale,
``ctts``, ``stsz`` sample count, and the GoPro ``udta/GPMF`` box that holds the camera
serial and model. Every count read from a box is bounded by the bytes the box really has
(and ``ctts`` by the track's sample count) before anything is allocated from it, so a
corrupt count is an error, never a 2 TiB allocation.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

import numpy as np

from maniwav_data.errors import MediaError

_CONTAINERS = {b"moov", b"trak", b"mdia", b"minf", b"stbl", b"udta", b"edts"}


@dataclass(frozen=True)
class TrackBoxes:
    """What ingest reads from one ``trak``.

    Attributes:
        track_id: ``tkhd`` track id (PyAV's ``stream.id`` for MP4/MOV).
        sample_count: samples in ``stsz`` (None when absent).
        timescale: ``mdhd`` ticks per second (None when absent).
        sized_samples: ``stsz`` lists a size per sample (False for constant-size samples,
            such as PCM, which FFmpeg groups into one packet per chunk).
        ctts: composition offsets per sample in decode order, ``(n_samples,) int64``,
            or None when the track has no ``ctts`` (presentation = decode time).
    """

    track_id: int
    sample_count: int | None
    ctts: np.ndarray | None
    timescale: int | None = None
    sized_samples: bool = True


@dataclass(frozen=True)
class MovieBoxes:
    """Tracks and the GoPro ``udta/GPMF`` payload of one file."""

    tracks: dict[int, TrackBoxes] = field(default_factory=dict)
    udta_gpmf: bytes | None = None


def _iter_boxes(buf: memoryview, path: Path) -> list[tuple[bytes, memoryview]]:
    boxes = []
    pos = 0
    while pos + 8 <= len(buf):
        size, kind = struct.unpack_from(">I4s", buf, pos)
        header = 8
        if size == 1:
            if pos + 16 > len(buf):
                raise MediaError("truncated MP4 box header", path)
            (size,) = struct.unpack_from(">Q", buf, pos + 8)
            header = 16
        elif size == 0:
            size = len(buf) - pos
        if size < header or pos + size > len(buf):
            raise MediaError(f"MP4 box {kind!r} runs past its parent", path)
        boxes.append((bytes(kind), buf[pos + header : pos + size]))
        pos += size
    return boxes


def _find_moov(fh: BinaryIO, path: Path) -> bytes:
    """Walk the top-level boxes with seeks (``mdat`` is never read) and return ``moov``."""
    fh.seek(0, 2)
    file_size = fh.tell()
    pos = 0
    while pos + 8 <= file_size:
        fh.seek(pos)
        head = fh.read(16)
        size, kind = struct.unpack_from(">I4s", head, 0)
        header = 8
        if size == 1:
            (size,) = struct.unpack_from(">Q", head, 8)
            header = 16
        elif size == 0:
            size = file_size - pos
        if size < header:
            raise MediaError(f"corrupt top-level MP4 box {kind!r}", path)
        if kind == b"moov":
            if pos + size > file_size:
                raise MediaError("file is truncated inside its moov box", path)
            fh.seek(pos + header)
            return fh.read(size - header)
        pos += size
    raise MediaError("no moov box: not an MP4, or truncated before its index was written", path)


def _counted(
    payload: memoryview, header: int, entry_bytes: int, box: str, path: Path, exact: bool = False
) -> int:
    """The entry count at byte ``header - 4``, checked against the bytes that follow it
    (``exact``: they hold that many entries and no more)."""
    if len(payload) < header:
        raise MediaError(f"MP4 {box} box is truncated ({len(payload)} bytes)", path)
    (count,) = struct.unpack_from(">I", payload, header - 4)
    room = (len(payload) - header) // entry_bytes if entry_bytes else count
    if count > room or (exact and count != room):
        raise MediaError(
            f"MP4 {box} box claims {count} entries but holds {room} (corrupt index)", path
        )
    return int(count)


def _parse_ctts(payload: memoryview, sample_count: int | None, path: Path) -> np.ndarray:
    # FFmpeg reads version-0 offsets as signed too, since some muxers write negative ones.
    count = _counted(payload, 8, 8, "ctts", path)
    pairs = np.frombuffer(payload, dtype=">i4", count=2 * count, offset=8).reshape(count, 2)
    runs = pairs[:, 0].astype(np.uint32).astype(np.int64)  # sample counts are unsigned
    total = int(runs.sum())
    # the expansion below allocates 8 bytes per sample: never more samples than the track has
    if sample_count is None or total > sample_count:
        raise MediaError(
            f"MP4 ctts box lists {total} samples but the track has {sample_count} (corrupt index)",
            path,
        )
    return np.repeat(pairs[:, 1].astype(np.int64), runs)


def _parse_trak(payload: memoryview, path: Path) -> TrackBoxes | None:
    track_id = None
    sample_count = None
    timescale = None
    sized_samples = True
    ctts_box = None
    stack = list(_iter_boxes(payload, path))
    while stack:
        kind, body = stack.pop()
        if kind == b"tkhd":
            offset = 20 if body[0] == 1 else 12
            (track_id,) = struct.unpack_from(">I", body, offset)
        elif kind in _CONTAINERS:
            stack.extend(_iter_boxes(body, path))
        elif kind == b"mdhd":
            (timescale,) = struct.unpack_from(">I", body, 20 if body[0] == 1 else 12)
        elif kind == b"ctts":
            ctts_box = body
        elif kind == b"stsz":
            (constant_size,) = struct.unpack_from(">I", body, 4)
            sized_samples = constant_size == 0
            # one 4-byte size per sample unless all samples share one size
            # exact: a count lowered by a bit error would hide the samples it no longer lists
            sample_count = _counted(body, 12, 0 if constant_size else 4, "stsz", path, exact=True)
    if track_id is None:
        return None
    ctts = None if ctts_box is None else _parse_ctts(ctts_box, sample_count, path)
    return TrackBoxes(
        track_id=track_id,
        sample_count=sample_count,
        ctts=ctts,
        timescale=timescale,
        sized_samples=sized_samples,
    )


def read_movie_boxes(path: str | Path) -> MovieBoxes:
    """Read track tables and the GoPro GPMF udta payload of an MP4, opened read-only.

    Raises:
        MediaError: when the file has no readable ``moov`` box.
    """
    path = Path(path)
    try:
        with path.open("rb") as fh:
            moov = memoryview(_find_moov(fh, path))
    except (OSError, struct.error) as err:
        raise MediaError(f"cannot read MP4 boxes ({err})", path) from err
    tracks: dict[int, TrackBoxes] = {}
    udta_gpmf = None
    try:
        for kind, body in _iter_boxes(moov, path):
            if kind == b"trak":
                trak = _parse_trak(body, path)
                if trak is not None:
                    tracks[trak.track_id] = trak
            elif kind == b"udta":
                for sub_kind, sub_body in _iter_boxes(body, path):
                    if sub_kind == b"GPMF":
                        udta_gpmf = bytes(sub_body)
    except (struct.error, ValueError) as err:
        raise MediaError(f"corrupt MP4 index ({err})", path) from err
    return MovieBoxes(tracks=tracks, udta_gpmf=udta_gpmf)
