"""Windowed readers of one audio channel, for alignment: only the samples asked for.

An alignment searches a window of the reference in a range of the target; a whole file
(a field recorder running for two hours is 1.4 GB of float32 samples per channel) is
never needed at once. Each stream reads ``[start, stop)`` of one channel at its native
rate as float32, zeros outside the recording (so a window at an edge keeps its length),
and refuses a NaN or infinite sample in what it reads. Three kinds: a file soundfile reads
(seeking), a file only PyAV decodes (M4A, MP3, an MP4's sound: decoded from the start up
to the end of what is asked, keeping only that), and a channel of a workspace recording.

:func:`envelope` streams a range through a stream in blocks into its RMS envelope at a
low rate, for the coarse pass of a long search.
"""

from __future__ import annotations

import contextlib
import re
from collections.abc import Generator, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from maniwav_data.errors import ConfigError, InputError

if TYPE_CHECKING:
    from maniwav_data.store.workspace import Workspace

BLOCK_SAMPLES = 1 << 20  # what one read of a long range holds at once (4 MiB of float32)


class AudioStream(Protocol):
    """One channel of one recording, read by windows.

    Attributes:
        name: ``PATH:CHANNEL`` or ``REC:CHANNEL``, for messages.
        where: the file (or workspace) errors are about.
        rate_hz: native sample rate.
        warning: a problem the stream was read despite (a truncated file), or ``""``.
    """

    name: str
    where: str | Path
    rate_hz: int
    warning: str

    def length(self) -> int:
        """Samples in the channel."""
        ...

    def read(self, start: int, stop: int) -> np.ndarray:
        """``(stop - start,)`` float32 samples, zero outside ``[0, length)``.

        Raises:
            InputError: a sample read is NaN or infinite, or the file cannot be read.
        """
        ...


def _checked(x: np.ndarray, start: int, stream: AudioStream) -> np.ndarray:
    bad = ~np.isfinite(x)
    if bad.any():
        i = start + int(np.argmax(bad))
        raise InputError(
            f"sample {i} ({i / stream.rate_hz:.3f} s) of channel {stream.name.rsplit(':', 1)[-1]}"
            " is NaN or infinite; there is no lag to find in it",
            stream.where,
        )
    return x


def _bad_channel(where: str | Path, channels: int, channel: int) -> ConfigError:
    return ConfigError(f"{where} has {channels} audio channel(s); channel {channel} does not exist")


_TRUNCATED = re.compile(r"^data\s*:\s*(\d+)\s*\(should be (\d+)\)", re.MULTILINE)


class SoundFileStream:
    """A channel of a file libsndfile reads (WAV, FLAC, OGG, AIFF, ...), read by seeking."""

    def __init__(self, path: str | Path, channel: int) -> None:
        import soundfile as sf

        self.path = Path(path)
        self.where: str | Path = self.path
        with sf.SoundFile(str(path)) as f:  # raises when libsndfile does not know the file
            self.rate_hz = int(f.samplerate)
            self._frames = int(f.frames)
            channels, info = int(f.channels), f.extra_info
        if not 0 <= channel < channels:
            raise _bad_channel(path, channels, channel)
        self.channel = channel
        self.name = f"{path}:{channel}"
        self.warning = ""
        m = _TRUNCATED.search(info)
        if m and int(m.group(2)) < int(m.group(1)):
            announced = self._frames * int(m.group(1)) / max(int(m.group(2)), 1)
            self.warning = (
                f"{path}: truncated: its header announces {announced / self.rate_hz:.3f} s of "
                f"samples, the file holds {self._frames / self.rate_hz:.3f} s; aligned on those"
            )
        if self.rate_hz <= 0:
            raise InputError("the file's sample rate is not positive", path)

    def length(self) -> int:
        return self._frames

    def read(self, start: int, stop: int) -> np.ndarray:
        import soundfile as sf

        out = np.zeros(max(0, stop - start), np.float32)
        lo, hi = max(0, start), min(self._frames, stop)
        if hi > lo:
            try:
                with sf.SoundFile(str(self.path)) as f:
                    f.seek(lo)
                    # by blocks: every channel of a frame is read, and a file may have many
                    for b0 in range(lo, hi, BLOCK_SAMPLES):
                        n = min(BLOCK_SAMPLES, hi - b0)
                        x = f.read(n, dtype="float32", always_2d=True)
                        if len(x) != n:
                            raise InputError(
                                f"the file ends at sample {b0 + len(x)}, its header says "
                                f"{self._frames}",
                                self.path,
                            )
                        out[b0 - start : b0 - start + n] = x[:, self.channel]
            except (sf.LibsndfileError, RuntimeError) as err:
                raise InputError(f"cannot read audio: {err}", self.path) from err
        return _checked(out, start, self)


class DecodedStream:
    """A channel of the first audio stream PyAV decodes, for what libsndfile does not read.

    Compressed audio cannot be entered at an exact sample, so reads decode from the start
    and keep only ``[start, stop)``; a read after the previous one continues its decoding,
    so the blocks of an envelope cost one pass. Samples are counted in decoding order from
    the first one decoded. The length costs one decoding pass (done once, when asked).
    """

    def __init__(self, path: str | Path, channel: int) -> None:
        self.path = Path(path)
        self.where: str | Path = self.path
        with self._open() as (_container, stream):
            self.rate_hz = int(stream.rate or 0)
            channels = int(stream.channels or 0)
        if self.rate_hz <= 0:
            raise InputError("no audio sample rate", path)
        if not 0 <= channel < channels:
            raise _bad_channel(path, channels, channel)
        self.channel = channel
        self.name = f"{path}:{channel}"
        self.warning = ""
        self._length: int | None = None
        self._decoder: Generator[tuple[int, np.ndarray], None, None] | None = None
        self._held: tuple[int, np.ndarray] | None = None  # a decoded frame not yet passed
        self._place = 0  # first sample of the held frame, or of the next one

    @contextlib.contextmanager
    def _open(self) -> Iterator[tuple[Any, Any]]:
        """``(container, its first audio stream)``, opened read-only."""
        from maniwav_data.media.probe import open_media  # read-only; a bad tag is not a bad file

        with open_media(self.path) as container:
            if not container.streams.audio:
                raise InputError("no audio stream", self.path)
            yield container, container.streams.audio[0]

    def _blocks(self) -> Generator[tuple[int, np.ndarray], None, None]:
        """``(first sample, (n,) float32)`` per decoded frame, in order: placed by the
        frame's timestamp from the container (counted from the first frame's), or after
        the previous frame when it has none."""
        import av

        pos, first = 0, None
        try:
            with self._open() as (container, stream):
                resampler = av.AudioResampler(format="fltp")
                for frame in container.decode(stream):
                    if frame.pts is not None and frame.time_base is not None:
                        first = frame.pts if first is None else first
                        pos = round((frame.pts - first) * frame.time_base * self.rate_hz)
                    for f in resampler.resample(frame):
                        x = f.to_ndarray()[self.channel].astype(np.float32, copy=False)
                        yield pos, x
                        pos += len(x)
        except av.FFmpegError as err:
            raise InputError(f"cannot read audio: {err}", self.path) from err

    def length(self) -> int:
        if self._length is None:
            n = max((pos + len(x) for pos, x in self._blocks()), default=0)
            if n == 0:
                raise InputError("no audio samples", self.path)
            self._length = n
        return self._length

    def read(self, start: int, stop: int) -> np.ndarray:
        # Reads that move forward (the blocks of an envelope) continue one decoding; only
        # a read before the decoder's place starts it again from the beginning.
        out = np.zeros(max(0, stop - start), np.float32)
        if self._decoder is None or start < self._place:
            self._restart()
        assert self._decoder is not None
        while True:
            if self._held is None:
                self._held = next(self._decoder, None)
                if self._held is None:
                    break
            pos, x = self._held
            self._place = pos
            if pos >= stop:
                break
            lo, hi = max(start, pos), min(stop, pos + len(x))
            if hi > lo:
                out[lo - start : hi - start] = x[lo - pos : hi - pos]
            if pos + len(x) > stop:
                break  # the rest of this frame may be the next read's
            self._held = None
            self._place = pos + len(x)
        return _checked(out, start, self)

    def _restart(self) -> None:
        if self._decoder is not None:
            self._decoder.close()
        self._decoder, self._held, self._place = self._blocks(), None, 0


def open_file_stream(path: str | Path, channel: int) -> AudioStream:
    """The stream of ``channel`` of an audio file: soundfile where it reads the file,
    PyAV otherwise. Only the header is read here.

    Raises:
        InputError: when neither reads it (empty, not audio, no audio stream).
        ConfigError: when the channel does not exist.
    """
    import soundfile as sf

    p = Path(path)
    if p.is_dir():
        raise InputError("is a folder, not an audio file", p)
    if not p.is_file():
        raise InputError("no such audio file", p)
    if p.stat().st_size == 0:
        raise InputError("file is empty (0 bytes)", p)
    try:
        return SoundFileStream(p, channel)
    except (sf.LibsndfileError, RuntimeError, TypeError):
        pass
    return DecodedStream(p, channel)


class WorkspaceStream:
    """A channel of a workspace recording (its stored float32 audio, read by chunks)."""

    def __init__(self, ws: Workspace, recording_id: str, channel: int) -> None:
        rec = ws.recording(recording_id)
        if not 0 <= channel < rec.channels:
            raise ConfigError(
                f"recording {recording_id} has {rec.channels} audio channel(s); "
                f"channel {channel} does not exist"
            )
        self._ws, self._rid, self.channel = ws, recording_id, channel
        self.rate_hz = int(rec.sample_rate_hz)
        self._n = int(rec.n_samples)
        self.audio_start_s = float(rec.audio_start_s)
        self.name = f"{recording_id}:{channel}"
        self.where = ws.location.path
        self.warning = ""

    def length(self) -> int:
        return self._n

    def read(self, start: int, stop: int) -> np.ndarray:
        x = self._ws.read_audio(self._rid, start, stop)[:, self.channel]
        return _checked(np.ascontiguousarray(x, np.float32), start, self)


def envelope(stream: AudioStream, start: int, stop: int, env_rate_hz: float) -> np.ndarray:
    """The RMS envelope of the first difference of ``stream[start:stop]`` (a high-pass
    that favours the onsets of impulsive sounds over the rumble of a background, which
    two microphones hear differently): ``(n,)`` float32 with
    ``n = floor((stop - start) * env_rate_hz / rate)``, value ``j`` over the native samples
    ``[start + floor(j r), start + floor((j + 1) r))``, ``r = rate / env_rate_hz``; so two
    streams at different rates give envelopes on the same time grid. Read in blocks of
    about :data:`BLOCK_SAMPLES`; memory is the envelope plus one block."""
    ratio = stream.rate_hz / env_rate_hz
    n = int((stop - start) / ratio)
    out = np.zeros(n, np.float32)
    per_block = max(1, int(BLOCK_SAMPLES / ratio))
    for j0 in range(0, n, per_block):
        j1 = min(n, j0 + per_block)
        edges = start + np.floor(np.arange(j0, j1 + 1) * ratio).astype(np.int64)
        x = np.diff(stream.read(int(edges[0]) - 1, int(edges[-1])).astype(np.float64))
        x *= x  # squares of the differences, sample edges[0] onwards
        sums = np.add.reduceat(x, edges[:-1] - edges[0]) if len(x) else np.zeros(j1 - j0)
        out[j0:j1] = np.sqrt(sums / np.maximum(np.diff(edges), 1))
    return out
