"""Rewrite the ``moov`` box of an MP4 that FFmpeg's muxer just wrote.

FFmpeg cannot express "this track starts D later *and* its first 1024 samples are AAC
priming" (its ``elst`` has either an empty edit or a skip, never both), and it rounds edit
durations to the movie timescale. So every track is muxed starting at 0, and afterwards an
empty edit (``media_time = -1``) of the exact delay is put in front of each track's
existing edits; ``tkhd`` and ``mvhd`` durations grow to match. User-data boxes (``FIRM``,
``GPMF``) are appended to ``moov/udta`` here too.

Only ``moov`` is rewritten; it must be the last top-level box (FFmpeg's default without
``faststart``), so no chunk offset changes.
"""

from __future__ import annotations

import struct
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from maniwav_data.errors import MediaError

_CONTAINERS = {b"moov", b"trak", b"edts", b"mdia", b"minf", b"stbl", b"udta", b"dinf"}


@dataclass
class Box:
    """An MP4 box: either ``payload`` bytes (leaf) or ``children``."""

    type: bytes
    payload: bytes = b""
    children: list[Box] | None = None

    def find(self, box_type: bytes) -> Box | None:
        for child in self.children or []:
            if child.type == box_type:
                return child
        return None

    def to_bytes(self) -> bytes:
        body = (
            b"".join(c.to_bytes() for c in self.children)
            if self.children is not None
            else self.payload
        )
        return struct.pack(">I", 8 + len(body)) + self.type + body


@dataclass
class _Span:
    type: bytes
    start: int
    header: int
    size: int = field(default=0)


def parse_boxes(data: bytes, path: Path) -> list[Box]:
    """Parse ``data`` into boxes, descending into the containers this module edits."""
    out: list[Box] = []
    pos = 0
    while pos < len(data):
        if pos + 8 > len(data):
            raise MediaError("truncated MP4 box header", path)
        size, box_type = struct.unpack(">I4s", data[pos : pos + 8])
        header = 8
        if size == 1:
            size = struct.unpack(">Q", data[pos + 8 : pos + 16])[0]
            header = 16
        elif size == 0:
            size = len(data) - pos
        if size < header or pos + size > len(data):
            raise MediaError(f"bad MP4 box size {size} for {box_type!r}", path)
        body = data[pos + header : pos + size]
        if box_type in _CONTAINERS:
            out.append(Box(box_type, children=parse_boxes(body, path)))
        else:
            out.append(Box(box_type, payload=body))
        pos += size
    return out


def _top_level(path: Path) -> list[_Span]:
    spans = []
    with path.open("rb") as f:
        f.seek(0, 2)
        end = f.tell()
        pos = 0
        while pos < end:
            f.seek(pos)
            head = f.read(16)
            if len(head) < 8:
                raise MediaError("truncated MP4 box header", path)
            size, box_type = struct.unpack(">I4s", head[:8])
            header = 8
            if size == 1:
                size = struct.unpack(">Q", head[8:16])[0]
                header = 16
            elif size == 0:
                size = end - pos
            if size < header:
                raise MediaError(f"bad MP4 box size {size}", path)
            spans.append(_Span(box_type, pos, header, size))
            pos += size
    return spans


def _handler(trak: Box) -> bytes:
    mdia = trak.find(b"mdia")
    hdlr = mdia.find(b"hdlr") if mdia else None
    if hdlr is None or len(hdlr.payload) < 12:
        return b""
    return hdlr.payload[8:12]


def _rename_handler(trak: Box, name: str) -> None:
    mdia = trak.find(b"mdia")
    hdlr = mdia.find(b"hdlr") if mdia else None
    if hdlr is not None:
        # version/flags, pre_defined, handler_type, 3 x reserved, then a C string (MP4).
        hdlr.payload = hdlr.payload[:24] + name.encode("utf-8") + b"\0"


def _duration_field(payload: bytes, box: str) -> tuple[int, int, str]:
    """(offset, value, struct format) of the duration field of an mvhd/tkhd payload."""
    version = payload[0]
    if box == "mvhd":
        off, fmt = (16, ">I") if version == 0 else (24, ">Q")
    else:  # tkhd
        off, fmt = (20, ">I") if version == 0 else (28, ">Q")
    (value,) = struct.unpack(fmt, payload[off : off + struct.calcsize(fmt)])
    return off, value, fmt


def _set_duration(box: Box, name: str, value: int) -> None:
    off, _, fmt = _duration_field(box.payload, name)
    if fmt == ">I" and value > 0xFFFFFFFF:
        raise MediaError(f"{name} duration {value} needs a version-1 box")
    data = bytearray(box.payload)
    data[off : off + struct.calcsize(fmt)] = struct.pack(fmt, value)
    box.payload = bytes(data)


def _read_elst(payload: bytes) -> list[tuple[int, int, int]]:
    version = payload[0]
    (count,) = struct.unpack(">I", payload[4:8])
    entries = []
    pos = 8
    for _ in range(count):
        if version == 1:
            dur, media, rate = struct.unpack(">QqI", payload[pos : pos + 20])
            pos += 20
        else:
            dur, media, rate = struct.unpack(">IiI", payload[pos : pos + 12])
            pos += 12
        entries.append((dur, media, rate))
    return entries


def _write_elst(entries: list[tuple[int, int, int]]) -> bytes:
    v1 = any(d > 0x7FFFFFFF or not -(2**31) <= m < 2**31 for d, m, _ in entries)
    out = bytearray(struct.pack(">B3xI", 1 if v1 else 0, len(entries)))
    for dur, media, rate in entries:
        out += struct.pack(">QqI" if v1 else ">IiI", dur, media, rate)
    return bytes(out)


def patch_moov(
    path: Path,
    delays_by_handler: Mapping[bytes, int],
    udta_boxes: list[Box] | None = None,
    handler_names: Mapping[bytes, str] | None = None,
) -> None:
    """Delay tracks, rename handlers and append ``udta`` boxes, in place.

    Args:
        path: an MP4 whose ``moov`` is the last top-level box.
        delays_by_handler: handler type (``b"vide"``, ``b"soun"``, ``b"meta"``, ``b"tmcd"``)
            to the delay in *movie timescale* ticks to put in front of that track.
        udta_boxes: boxes to append to ``moov/udta``.
        handler_names: handler type to the ``hdlr`` name to write (e.g. ``"GoPro TCD"``).
    """
    spans = _top_level(path)
    moov_spans = [s for s in spans if s.type == b"moov"]
    if len(moov_spans) != 1 or spans[-1].type != b"moov":
        raise MediaError("expected exactly one moov box at the end of the file", path)
    span = moov_spans[0]
    with path.open("rb") as f:
        f.seek(span.start + span.header)
        body = f.read(span.size - span.header)
    moov = Box(b"moov", children=parse_boxes(body, path))
    mvhd = moov.find(b"mvhd")
    if mvhd is None:
        raise MediaError("moov has no mvhd", path)
    movie_duration = 0
    for trak in [c for c in moov.children or [] if c.type == b"trak"]:
        tkhd = trak.find(b"tkhd")
        if tkhd is None:
            raise MediaError("trak has no tkhd", path)
        _, track_duration, _ = _duration_field(tkhd.payload, "tkhd")
        handler = _handler(trak)
        if handler_names and handler in handler_names:
            _rename_handler(trak, handler_names[handler])
        delay = int(delays_by_handler.get(handler, 0))
        if delay < 0:
            raise MediaError(f"negative track delay {delay}", path)
        if delay:
            edts = trak.find(b"edts")
            if edts is None:
                edts = Box(
                    b"edts", children=[Box(b"elst", _write_elst([(track_duration, 0, 0x10000)]))]
                )
                assert trak.children is not None
                trak.children.insert(1, edts)  # after tkhd
            elst = edts.find(b"elst")
            if elst is None:
                raise MediaError("edts has no elst", path)
            entries = _read_elst(elst.payload)
            elst.payload = _write_elst([(delay, -1, 0x10000), *entries])
            track_duration += delay
            _set_duration(tkhd, "tkhd", track_duration)
        movie_duration = max(movie_duration, track_duration)
    _set_duration(mvhd, "mvhd", movie_duration)
    if udta_boxes:
        udta = moov.find(b"udta")
        if udta is None:
            udta = Box(b"udta", children=[])
            assert moov.children is not None
            moov.children.append(udta)
        assert udta.children is not None
        udta.children[0:0] = udta_boxes
    new = moov.to_bytes()
    with path.open("r+b") as f:
        f.seek(span.start)
        f.write(new)
        f.truncate()
