"""Broken recordings for ingest's bad-input tests: MP4s that lack a track, damaged copies.

The other bad inputs (zero bytes, truncated, not media) are made from any file by the tests
themselves; a file without audio or video needs an encoder, so it is generated here.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from fractions import Fraction
from pathlib import Path

import av
import numpy as np

from .mp4edit import Box, parse_boxes

BROKEN_KINDS = ("no_audio", "no_video")


def write_broken(path: Path, kind: str, duration_s: float = 0.5) -> Path:
    """Write a small MP4 of ``kind``: ``no_audio`` (video only) or ``no_video`` (audio only).

    Raises:
        ValueError: for an unknown ``kind``.
    """
    if kind not in BROKEN_KINDS:
        raise ValueError(f"kind must be one of {BROKEN_KINDS}, got {kind!r}")
    path.parent.mkdir(parents=True, exist_ok=True)
    rate = Fraction(60000, 1001)
    with av.open(str(path), mode="w") as out:
        if kind == "no_audio":
            video = out.add_stream("libx264", rate=rate)
            video.width, video.height, video.pix_fmt = 160, 120, "yuv420p"
            for i in range(max(2, round(duration_s * rate))):
                frame = av.VideoFrame.from_ndarray(
                    np.full((120, 160, 3), (i * 7) % 255, np.uint8), format="rgb24"
                )
                frame.pts = i
                out.mux(video.encode(frame))
            out.mux(video.encode(None))
        else:
            audio = out.add_stream("aac", rate=48000, layout="stereo")
            n = 1024
            for k in range(max(1, round(duration_s * 48000 / n))):
                silence = av.AudioFrame.from_ndarray(
                    np.zeros((2, n), np.float32), format="fltp", layout="stereo"
                )
                silence.sample_rate = 48000
                silence.pts = k * n
                out.mux(audio.encode(silence))
            out.mux(audio.encode(None))
    return path


# --- damaged copies of real MP4s ------------------------------------------------------
# Ingest's hostile-input tests and the fuzz test damage the real fixtures in the ways
# files really break (a copy cut short, a corrupt index entry); the edits work on the
# parsed ``moov`` and write a copy, so the source is never touched.


def _moov_and_mdat(data: bytes, path: Path) -> tuple[list[Box], bytes, bytes, int]:
    """(moov children, ftyp + other leading boxes, mdat box bytes, old mdat offset)."""
    tops = parse_boxes(data, path)  # moov is parsed into children, mdat kept as bytes
    moov = next(b for b in tops if b.type == b"moov")
    head = b"".join(b.to_bytes() for b in tops if b.type not in (b"moov", b"mdat"))
    pos = 0
    mdat_at = 0
    for b in tops:
        if b.type == b"mdat":
            mdat_at = pos
        pos += len(b.to_bytes())
    mdat = next(b for b in tops if b.type == b"mdat").to_bytes()
    assert moov.children is not None
    return moov.children, head, mdat, mdat_at


def _shift_chunk_offsets(boxes: list[Box], delta: int) -> None:
    for box in boxes:
        if box.children is not None:
            _shift_chunk_offsets(box.children, delta)
        elif box.type in (b"stco", b"co64"):
            fmt = ">I" if box.type == b"stco" else ">Q"
            (count,) = struct.unpack_from(">I", box.payload, 4)
            values = struct.unpack_from(f">{count}{fmt[1]}", box.payload, 8)
            box.payload = box.payload[:8] + struct.pack(
                f">{count}{fmt[1]}", *(v + delta for v in values)
            )


def track_box(moov: list[Box], handler: bytes, path: tuple[bytes, ...]) -> Box:
    """The box at ``path`` (e.g. ``(b"mdia", b"mdhd")``) of the first track of ``handler``."""
    for trak in moov:
        if trak.type != b"trak":
            continue
        mdia = trak.find(b"mdia")
        hdlr = mdia.find(b"hdlr") if mdia else None
        if hdlr is None or hdlr.payload[8:12] != handler:
            continue
        box: Box | None = trak
        for kind in path:
            box = box.find(kind) if box else None
        if box is None:
            raise ValueError(f"track {handler!r} has no {b'/'.join(path)!r}")
        return box
    raise ValueError(f"no {handler!r} track")


def rewrite_moov(
    src: Path, dst: Path, edit: Callable[[list[Box]], None] | None = None, faststart: bool = False
) -> Path:
    """Copy ``src`` to ``dst`` with ``edit`` applied to the parsed ``moov`` children.

    ``faststart`` puts ``moov`` before ``mdat`` (as ``-movflags faststart`` does); chunk
    offsets are moved with the media data, so the copy plays exactly as the source.
    """
    data = src.read_bytes()
    moov, head, mdat, mdat_at = _moov_and_mdat(data, src)
    if edit is not None:
        edit(moov)
    for _ in range(2):  # the moov's own size moves the mdat in a faststart file
        body = Box(b"moov", children=moov).to_bytes()
        new_at = len(head) + (len(body) if faststart else 0)
        _shift_chunk_offsets(moov, new_at - mdat_at)
        mdat_at = new_at
    body = Box(b"moov", children=moov).to_bytes()
    dst.parent.mkdir(parents=True, exist_ok=True)
    dst.write_bytes(head + (body + mdat if faststart else mdat + body))
    return dst


def truncated_mdat(src: Path, dst: Path, keep_fraction: float) -> Path:
    """A faststart copy of ``src`` cut to ``keep_fraction`` of its media data: the index
    is whole and lists every sample, but most of them are not in the file."""
    rewrite_moov(src, dst, faststart=True)
    data = dst.read_bytes()
    moov_end = data.index(b"mdat") - 4
    keep = moov_end + int((len(data) - moov_end) * keep_fraction)
    dst.write_bytes(data[:keep])
    return dst


def audio_timestamp_jump(src: Path, dst: Path, jump_s: float, at_packet: int = 10) -> Path:
    """A copy whose audio packet ``at_packet`` is stamped ``jump_s`` late (``stts``)."""

    def edit(moov: list[Box]) -> None:
        mdhd = track_box(moov, b"soun", (b"mdia", b"mdhd")).payload
        timescale = struct.unpack_from(">I", mdhd, 12 if mdhd[0] == 0 else 20)[0]
        stts = track_box(moov, b"soun", (b"mdia", b"minf", b"stbl", b"stts"))
        (count,) = struct.unpack_from(">I", stts.payload, 4)
        pairs = struct.unpack_from(f">{2 * count}I", stts.payload, 8)
        deltas = [d for n, d in zip(pairs[::2], pairs[1::2], strict=True) for _ in range(n)]
        deltas[at_packet - 1] += round(jump_s * timescale)
        out = [(1, deltas[0])]
        for d in deltas[1:]:
            out[-1:] = [(out[-1][0] + 1, d)] if out[-1][1] == d else [out[-1], (1, d)]
        stts.payload = stts.payload[:4] + struct.pack(
            f">I{2 * len(out)}I", len(out), *(v for p in out for v in p)
        )

    return rewrite_moov(src, dst, edit)


def patch_track_box(
    src: Path, dst: Path, handler: bytes, path: tuple[bytes, ...], offset: int, value: bytes
) -> Path:
    """A copy with ``value`` written at byte ``offset`` of a track box's payload."""

    def edit(moov: list[Box]) -> None:
        box = track_box(moov, handler, path)
        box.payload = box.payload[:offset] + value + box.payload[offset + len(value) :]

    return rewrite_moov(src, dst, edit)


def add_track_box(src: Path, dst: Path, handler: bytes, box: Box) -> Path:
    """A copy with ``box`` added to the ``stbl`` of the track of ``handler``."""

    def edit(moov: list[Box]) -> None:
        stbl = track_box(moov, handler, (b"mdia", b"minf", b"stbl"))
        assert stbl.children is not None
        stbl.children.append(box)

    return rewrite_moov(src, dst, edit)


def flip_packet_bit(src: Path, dst: Path, handler: str, packet: int, byte: int, bit: int) -> Path:
    """A copy with one bit flipped in byte ``byte`` of packet ``packet`` of the first
    stream whose handler name contains ``handler`` (``"GoPro MET"``: the telemetry)."""
    with av.open(str(src)) as container:
        stream = next(
            s for s in container.streams if handler in (s.metadata.get("handler_name") or "")
        )
        packets = (p for p in container.demux(stream) if p.size)
        pos = next(p.pos for i, p in enumerate(packets) if i == packet)
    if pos is None:
        raise ValueError(f"packet {packet} of {src} has no file position")
    data = bytearray(src.read_bytes())
    data[pos + byte] ^= 1 << bit
    dst.parent.mkdir(parents=True, exist_ok=True)
    dst.write_bytes(bytes(data))
    return dst


# --- fuzzing ----------------------------------------------------------------------------

FUZZ_KINDS = ("truncate", "flip_moov", "flip_mdat", "faststart_truncate", "zero_run")


def mutate(data: bytes, rng: np.random.Generator) -> tuple[bytes, str]:
    """One damaged copy of an MP4 (``data``, moov last) and the kind of damage: a cut, bit
    flips in the index or in the media data, a faststart copy cut short, or a run of zeros
    (a bad sector). Only ``rng`` decides, so a seed replays a case."""
    kind = FUZZ_KINDS[int(rng.integers(len(FUZZ_KINDS)))]
    moov_at = data.rindex(b"moov") - 4
    buf = bytearray(data)
    if kind == "truncate":
        return bytes(buf[: int(rng.integers(8, len(buf)))]), kind
    if kind in ("flip_moov", "flip_mdat"):
        lo, hi = (moov_at + 8, len(buf)) if kind == "flip_moov" else (0, moov_at)
        for _ in range(int(rng.integers(1, 9))):
            buf[int(rng.integers(lo, hi))] ^= 1 << int(rng.integers(8))
        return bytes(buf), kind
    if kind == "zero_run":
        at = int(rng.integers(0, len(buf)))
        n = int(rng.integers(1, 4096))
        buf[at : at + n] = bytes(len(buf[at : at + n]))
        return bytes(buf), kind
    tops = parse_boxes(data, Path("fuzz"))
    moov = next(b for b in tops if b.type == b"moov")
    assert moov.children is not None
    head = b"".join(b.to_bytes() for b in tops if b.type not in (b"moov", b"mdat"))
    mdat = next(b for b in tops if b.type == b"mdat").to_bytes()
    _shift_chunk_offsets(moov.children, len(moov.to_bytes()))
    whole = head + moov.to_bytes() + mdat
    keep = len(head) + len(moov.to_bytes()) + int(rng.integers(0, len(mdat)))
    return whole[:keep], kind


def media_present(path: Path) -> tuple[int, int] | None:
    """``(whole video packets, decoded audio samples)`` of a file as FFmpeg reads it
    packet by packet, or None when it cannot be opened or its audio does not decode: the
    fuzz test's independent view of what a damaged file still holds."""
    size = path.stat().st_size
    try:
        with av.open(str(path), metadata_errors="replace") as container:
            video, audio = container.streams.video[0], container.streams.audio[0]
            frames = samples = 0
            for packet in container.demux(video, audio):
                if not packet.size:
                    continue
                if packet.stream is video:
                    whole = packet.pos is not None and 0 <= packet.pos <= size - packet.size
                    frames += int(whole)
                else:
                    samples += sum(getattr(f, "samples", 0) for f in packet.decode())
            samples += sum(f.samples for f in audio.codec_context.decode(None))
            return frames, samples
    except (av.error.FFmpegError, IndexError, OSError, ValueError):
        return None


def fuzz_case(data: bytes, frames: int, samples: int, folder: Path, name: str) -> tuple[str, str]:
    """Ingest one damaged copy with the per-recording task; ``(outcome, problem)``.

    ``outcome`` is ``failed``, ``flagged`` (ok, with filled gaps, trimmed overlaps or
    warnings) or ``ok``; ``problem`` is empty, or says how the result breaks the contract:
    an internal error, an error not naming the file, or an ``ok`` record short of the
    original's ``frames``/``samples`` or differing from what the file holds
    (:func:`media_present`).
    """
    from maniwav_data.config.ingest import IngestConfig
    from maniwav_data.ingestion.discover import DiscoveredRecording
    from maniwav_data.ingestion.run import fingerprint, ingest_recording
    from maniwav_data.store.location import Location

    path = folder / f"{name}.mp4"
    path.write_bytes(data)
    rec = DiscoveredRecording(name, "fuzz", "unknown", (path,))
    record = ingest_recording(rec, Location(folder / "ws"), IngestConfig(), [fingerprint(path)])
    if record["status"] != "ok":
        error = str(record["error"])
        if "unexpected" in error or "\n" in error or not error.startswith(f"{path}: "):
            return "failed", f"{name}: not a one-line error naming the file: {error}"
        return "failed", ""
    present = media_present(path)
    audio, video = record["audio"], record["video"]
    kept = audio["n_samples"] - audio["gaps_filled_samples"] + audio["overlap_trimmed_samples"]
    if present is None:
        return "ok", f"{name}: ok, but its audio does not decode"
    if not video["frame_count"] == frames == present[0]:
        return "ok", f"{name}: ok with {video['frame_count']} frames, {present[0]} in the file"
    # more samples than the original is no loss (a flipped edit list can keep the priming)
    if not kept == present[1] >= samples:
        return "ok", f"{name}: ok with {kept} of {samples} samples, {present[1]} decodable"
    flagged = (
        audio["gaps_filled_samples"] or audio["overlap_trimmed_samples"] or record.get("warnings")
    )
    return ("flagged" if flagged else "ok"), ""
