"""``--by hilight``: GoPro HiLight tags (the button pressed while recording) as boundaries.

GoPro keeps HiLights in the MP4's ``moov/udta``, read here without touching ``mdat``:

* ``HMMT`` box (HERO5 and earlier, still written by later models): a big-endian uint32
  count, then that many uint32 times in milliseconds from the start of the file;
* the ``udta/GPMF`` box of HERO6 and later: a device with ``DVID`` ``HLMT`` ("Highlights")
  whose entries carry a uint32 time in milliseconds followed by an item whose FourCC value
  is ``MANL`` (a manual HiLight). This layout is taken from public HiLight extractors,
  not from a GoPro specification; the ``HMMT`` form is the documented one.

Times are per chapter file and are moved onto the recording's video clock with the
chapter's start. Two modes: ``cuts`` (every tag splits the recording: episodes run between
consecutive tags, and from the start and to the end) and ``pairs`` (tags 1-2, 3-4, ... are
start and end of each episode; an odd last tag is reported).
"""

from __future__ import annotations

import contextlib
import itertools
import struct
from pathlib import Path

import numpy as np

from maniwav_data.config.split import HILIGHT_MODES
from maniwav_data.errors import ConfigError, MediaError, TelemetryError
from maniwav_data.media.gpmf import KlvItem, parse_klv
from maniwav_data.media.mp4box import _find_moov, _iter_boxes
from maniwav_data.store.workspace import Recording, Workspace

from .common import Candidate, Dropped, Proposal, frames_for_times

MODES = HILIGHT_MODES


def _hmmt_ms(payload: memoryview, path: Path) -> list[int]:
    if len(payload) < 4:
        return []
    (count,) = struct.unpack_from(">I", payload, 0)
    if 4 + 4 * count > len(payload):
        raise MediaError(
            f"HMMT box lists {count} HiLights but holds {(len(payload) - 4) // 4}", path
        )
    return [int(v) for v in struct.unpack_from(f">{count}I", payload, 4)]


def _text(value: object) -> str:
    if isinstance(value, tuple):
        return "".join(str(v) for v in value)
    return str(value) if isinstance(value, str) else ""


def _gpmf_ms(items: list[KlvItem]) -> list[int]:
    out: list[int] = []

    def scan(level: list[KlvItem], inside: bool) -> None:
        is_hl = inside or any(
            (i.key == "DVID" and _text(i.value) == "HLMT")
            or (i.key == "DVNM" and _text(i.value).startswith("Highlight"))
            for i in level
        )
        for a, b in itertools.pairwise(level):
            if is_hl and _text(b.value) == "MANL" and isinstance(a.value, np.ndarray):
                out.append(int(a.value.reshape(-1)[0]))
        for i in level:
            if isinstance(i.value, list):
                scan(i.value, is_hl or i.key == "HLMT")

    scan(items, False)
    return out


def read_hilights_s(path: str | Path) -> list[float]:
    """HiLight times of one MP4 file, seconds from its start, sorted.

    Raises:
        MediaError: when the file has no readable ``moov`` or a malformed ``HMMT``.
    """
    path = Path(path)
    try:
        with path.open("rb") as fh:
            moov = memoryview(_find_moov(fh, path))
    except OSError as err:
        raise MediaError(f"cannot read MP4 boxes ({err.strerror})", path) from err
    ms: list[int] = []
    try:
        for kind, body in _iter_boxes(moov, path):
            if kind != b"udta":
                continue
            for sub, sub_body in _iter_boxes(body, path):
                if sub == b"HMMT":
                    ms += _hmmt_ms(sub_body, path)
                elif sub == b"GPMF":
                    # a damaged settings box must not hide HMMT tags
                    with contextlib.suppress(TelemetryError):
                        ms += _gpmf_ms(parse_klv(bytes(sub_body)))
    except struct.error as err:
        raise MediaError(f"corrupt MP4 udta ({err})", path) from err
    return sorted({m / 1000.0 for m in ms})


def recording_hilights_s(rec: Recording) -> list[float]:
    """HiLights of every chapter on the recording's video clock, sorted."""
    out: list[float] = []
    starts = list(rec.chapter_start_s) or [0.0]
    for i, src in enumerate(rec.sources):
        offset = starts[i] if i < len(starts) else 0.0
        try:
            tags = read_hilights_s(rec.chapter_file(i))
        except MediaError as err:  # name the source, not its cached copy
            raise MediaError(err.message, src) from err
        out += [offset + t for t in tags]
    return sorted(out)


def spans(
    tags_s: list[float], start_s: float, end_s: float, mode: str
) -> tuple[list[tuple[float, float]], list[float]]:
    """Episode spans from tags, and tags left unpaired (``pairs`` mode)."""
    if mode == "cuts":
        edges = [start_s] + [t for t in tags_s if start_s < t < end_s] + [end_s]
        return list(itertools.pairwise(edges)), []
    inside = [t for t in tags_s if start_s <= t <= end_s]
    pairs = list(zip(inside[0::2], inside[1::2], strict=False))
    return pairs, inside[2 * len(pairs) :]


def propose(ws: Workspace, recordings: list[Recording], mode: str = "cuts") -> Proposal:
    """Candidates from each recording's HiLights; recordings without tags are reported.

    Raises:
        ConfigError: on an unknown mode.
    """
    if mode not in MODES:
        raise ConfigError(f"--hilight-mode must be one of {', '.join(MODES)}, got {mode!r}")
    out = Proposal()
    for rec in recordings:
        tags = recording_hilights_s(rec)
        if not tags:
            out.dropped.append(Dropped(rec.recording_id, None, None, "no HiLight tags"))
            continue
        times = ws.frame_times_s(rec.recording_id)
        end = float(times[-1]) + float(1 / rec.frame_rate)
        got, unpaired = spans(tags, float(times[0]), end, mode)
        for a, b in got:
            f0, f1 = frames_for_times(times, a, b)
            out.candidates.append(
                Candidate(rec.recording_id, f0, f1, label=f"HiLights {a:.3f}-{b:.3f} s")
            )
        for t in unpaired:
            out.dropped.append(
                Dropped(rec.recording_id, t, None, "HiLight without a closing tag (pairs mode)")
            )
    return out
