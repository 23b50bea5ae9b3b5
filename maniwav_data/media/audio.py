"""Decode a recording's audio at its native rate and channel count, with exact timing.

Nothing is resampled. AAC decodes to float32 and is kept as the decoder's output; PCM is
converted to float32 exactly (every int16/int24 value is representable). The time of the
first decoded sample comes from the first decoded frame's timestamp, so encoder priming and
an audio stream that starts after (or before) the first video frame are accounted for.
Gaps in the audio timestamps are filled with silence so that sample ``i`` is always at
``start_s + i / sample_rate_hz``; overlaps are trimmed. Both are counted and reported.
A jump longer than ``max_gap_s`` (a lost stretch or a corrupt timestamp, which would shift
all later audio against the video) and audio that would run past ``max_span_s`` are
errors: silence is only inserted for short dropouts, so its size is bounded by the file.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import av
import numpy as np

from maniwav_data.errors import MediaError

from .demux import reading_only
from .probe import ffmpeg_reason

# Timestamp jitter below this is rounding in the container, not a real gap.
_GAP_TOLERANCE_SAMPLES = 1
# A dropped AAC packet is 21 ms; a jump of more than this is lost audio or a corrupt stamp.
MAX_GAP_S = 0.5


@dataclass(frozen=True)
class AudioTiming:
    """Timing of decoded audio relative to the video clock.

    Attributes:
        start_s: video-clock time of decoded sample 0 (first video frame = 0.0).
        sample_rate_hz: native rate.
        channels: channel count.
        n_samples: decoded samples per channel, after gap filling.
        gaps_filled_samples: silent samples inserted where timestamps jumped forward.
        overlap_trimmed_samples: samples dropped where timestamps went backwards.
    """

    start_s: float
    sample_rate_hz: int
    channels: int
    n_samples: int
    gaps_filled_samples: int
    overlap_trimmed_samples: int


class AudioDecoder:
    """Iterate a file's audio as ``(n, channels) float32`` blocks; timing after iteration.

    Use as a context manager; iterate :meth:`blocks`, then read :attr:`timing`.
    """

    def __init__(
        self,
        path: str | Path,
        video_first_pts_s: float,
        block_samples: int = 480_000,
        container: av.container.InputContainer | None = None,
        max_gap_s: float = MAX_GAP_S,
        max_span_s: float | None = None,
    ):
        """Args:
        path: the media file.
        video_first_pts_s: container time of the first video frame (the clock's zero).
        block_samples: samples per yielded block (the last one may be shorter).
        container: the file already opened and not yet read (left open on exit). It is
            not rewound: seeking to 0 lands on the first video keyframe, which skips audio
            that starts before the first frame.
        max_gap_s: the longest timestamp jump filled with silence; a longer one fails.
        max_span_s: when given, audio (gaps included) may not end later than this on the
            video clock (ingest passes the video's duration plus a margin).
        """
        self.path = Path(path)
        self.video_first_pts_s = video_first_pts_s
        self.block_samples = block_samples
        self.max_gap_s = max_gap_s
        self.max_span_s = max_span_s
        self._timing: AudioTiming | None = None
        self.start_s: float | None = None  # known once the first block has been yielded
        self._first_pts_samples = 0
        self._owned = container is None
        if container is not None:
            self._container = container
            return
        try:
            self._container = av.open(str(self.path), mode="r", metadata_errors="replace")
        except (av.error.FFmpegError, OSError) as err:
            raise MediaError(f"cannot open for audio ({ffmpeg_reason(err)})", self.path) from err

    def __enter__(self) -> AudioDecoder:
        return self

    def __exit__(self, *exc: object) -> None:
        if self._owned:
            self._container.close()

    @property
    def timing(self) -> AudioTiming:
        if self._timing is None:
            raise RuntimeError("iterate blocks() before reading timing")
        return self._timing

    def blocks(self) -> Iterator[np.ndarray]:
        """Yield decoded audio in blocks of ``block_samples`` samples (the last shorter).

        Yields:
            ``(n, channels) float32`` arrays, contiguous in time.

        Raises:
            MediaError: on a decode error (corrupt or truncated audio) or no audio at all.
        """
        if not self._container.streams.audio:
            raise MediaError("no audio track", self.path)
        stream = self._container.streams.audio[0]
        rate = int(stream.codec_context.sample_rate)
        channels = int(stream.codec_context.channels)
        tb = stream.time_base
        if tb is None:
            raise MediaError("audio stream without a time base", self.path)
        # Integer pts -> sample arithmetic: Fraction per frame costs more than decoding.
        clock = _Clock(rate, tb.numerator * rate, tb.denominator)
        blocks = _Blocks(channels, self.block_samples)
        n_out = 0
        decoded_packets = 0
        # the other tracks' bytes (the video's: nearly all of the file) are not read
        with reading_only(self._container, stream):
            try:
                for frame in self._container.decode(stream):
                    decoded_packets += 1  # one frame per packet, overlapping ones included
                    if not self._place(frame, clock, blocks):
                        continue
                    block = blocks.full_block()
                    if block is not None:
                        n_out += len(block)
                        yield block
            except av.error.FFmpegError as err:
                raise MediaError(f"audio decode failed ({err})", self.path) from err
        block = blocks.last_block()
        if block is not None:
            n_out += len(block)
            yield block
        if n_out == 0 or clock.start_s is None:
            raise MediaError("audio track decodes to no samples", self.path)
        entries = stream.index_entries  # the packets the container's index lists
        listed = len(entries) if entries is not None else 0
        if decoded_packets < listed - 1:  # the decoder may hold back the last one
            raise MediaError(
                f"audio: only {decoded_packets} of {listed} packets decode (lost audio)",
                self.path,
            )
        self._timing = AudioTiming(
            start_s=clock.start_s,
            sample_rate_hz=rate,
            channels=channels,
            n_samples=n_out,
            gaps_filled_samples=clock.gaps,
            overlap_trimmed_samples=clock.overlaps,
        )

    def _place(self, frame: av.AudioFrame, clock: _Clock, blocks: _Blocks) -> bool:
        """Put ``frame`` on the timeline after the audio already placed: silence fills a
        gap before it, the part of it that overlaps is cut. Returns False when the frame
        overlapped (its kept tail is queued already), True when it went to the FIFO."""
        if frame.pts is not None:
            pts_samples = (2 * frame.pts * clock.tb_num + clock.tb_den) // (2 * clock.tb_den)
            if clock.start_s is None:
                clock.start_s = pts_samples / clock.rate - self.video_first_pts_s
                self.start_s = clock.start_s
                clock.next_pts = self._first_pts_samples = pts_samples
            delta = pts_samples - clock.next_pts
            if delta > _GAP_TOLERANCE_SAMPLES:
                self._check_gap(delta, clock.next_pts, clock.start_s, clock.rate)
                blocks.queue(np.zeros((delta, blocks.channels), np.float32))
                clock.gaps += delta
                clock.next_pts += delta
            elif delta < -_GAP_TOLERANCE_SAMPLES:
                data = _frame_to_array(frame, blocks.channels)
                cut = min(-delta, len(data))
                clock.overlaps += cut  # the kept tail starts at next_pts
                blocks.queue(data[cut:])
                clock.next_pts += len(data) - cut
                return False
        if clock.start_s is None:
            clock.start_s = self.start_s = -self.video_first_pts_s
            clock.next_pts = 0
        clock.next_pts += frame.samples
        frame.pts = None  # the FIFO checks continuity itself; ours is done above
        blocks.fifo.write(frame)
        return True

    def _check_gap(self, delta: int, at_samples: int, start_s: float, rate: int) -> None:
        """Refuse a jump of ``delta`` samples at ``at_samples`` (pts in samples) that is too
        long to be a dropout, or that would run past ``max_span_s``."""
        at_s = start_s + (at_samples - self._first_pts_samples) / rate
        if delta > self.max_gap_s * rate:
            raise MediaError(
                f"audio timestamps jump {delta / rate:.3f} s at {at_s:.3f} s (more than "
                f"{self.max_gap_s} s: lost audio or a corrupt timestamp)",
                self.path,
            )
        if self.max_span_s is not None and at_s + delta / rate > self.max_span_s:
            raise MediaError(
                f"audio timestamps run to {at_s + delta / rate:.3f} s, past the video's end "
                f"({self.max_span_s:.3f} s with margin): corrupt timestamps",
                self.path,
            )


@dataclass
class _Clock:
    """Where decoding stands on the audio timeline, in samples (mutable, one per pass).

    ``tb_num / tb_den`` converts a pts to samples; ``next_pts`` is the expected pts (in
    samples) of the next frame; ``start_s`` is None until the first frame is placed.
    """

    rate: int
    tb_num: int
    tb_den: int
    start_s: float | None = None
    next_pts: int = 0
    gaps: int = 0
    overlaps: int = 0


class _Blocks:
    """Decoded audio cut into blocks of exactly ``block_samples``, so a chunked writer only
    writes whole chunks.

    Contiguous frames go through an FFmpeg FIFO and come out as one array per block:
    converting each 1024-sample frame to numpy costs more than decoding it. Silence and
    trimmed frames are queued as arrays, after what the FIFO holds.
    """

    def __init__(self, channels: int, block_samples: int) -> None:
        self.channels = channels
        self.block_samples = block_samples
        self.fifo = av.AudioFifo()
        self.pending: list[np.ndarray] = []  # decoded audio not yet yielded, in time order
        self.pending_n = 0

    def queue(self, data: np.ndarray) -> None:
        """Append ``(n, channels)`` samples after those the FIFO holds."""
        self._drain()
        self.pending.append(data)
        self.pending_n += len(data)

    def full_block(self) -> np.ndarray | None:
        """The next block, once ``block_samples`` are held; else None."""
        if self.fifo.samples + self.pending_n < self.block_samples:
            return None
        self._drain()
        pending = self.pending
        whole = np.concatenate(pending) if len(pending) > 1 else pending[0]
        block, rest = whole[: self.block_samples], whole[self.block_samples :]
        self.pending, self.pending_n = ([rest], len(rest)) if len(rest) else ([], 0)
        return block

    def last_block(self) -> np.ndarray | None:
        """Everything still held, or None."""
        self._drain()
        return np.concatenate(self.pending) if self.pending else None

    def _drain(self) -> None:
        frame = self.fifo.read() if self.fifo.samples else None
        if frame is not None:
            data = _frame_to_array(frame, self.channels)
            self.pending.append(data)
            self.pending_n += len(data)


def _frame_to_array(frame: av.AudioFrame, channels: int) -> np.ndarray:
    """``(n, channels) float32`` of a decoded (or FIFO) frame, planar or packed."""
    data = frame.to_ndarray()
    data = data.T if frame.format.is_planar else data.reshape(-1, channels)
    return _to_float32(data)


def _to_float32(data: np.ndarray) -> np.ndarray:
    if data.dtype == np.float32:
        return data  # np.concatenate makes the block contiguous
    if data.dtype == np.float64:
        return data.astype(np.float32)
    if np.issubdtype(data.dtype, np.integer):
        scale = float(2 ** (8 * data.dtype.itemsize - 1))
        if data.dtype.kind == "u":  # unsigned 8-bit PCM is offset binary
            return ((data.astype(np.float32) - scale) / scale).astype(np.float32)
        return (data.astype(np.float32) / scale).astype(np.float32)
    raise TypeError(f"unsupported sample type {data.dtype}")
