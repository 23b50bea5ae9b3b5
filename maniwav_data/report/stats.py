"""Measurements the report's checks judge: one pass over a recording's arrays.

:func:`recording_stats` is a pure task per recording (opened workspace and id in, a frozen
:class:`RecordingStats` out). It reads the audio in blocks, so hours of audio never sit in
memory, and keeps a 10 ms RMS envelope per channel that the episode checks and figures
slice. The checks themselves (:mod:`.checks`) only compare these numbers to thresholds.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from maniwav_data.store.location import Location
from maniwav_data.store.workspace import Recording, Workspace

ENVELOPE_HOP_S = 0.01  # 10 ms: one envelope value per feature frame of the model
# |x| at or above this counts as full scale: a lossy codec (AAC) turns a flat clipped top
# into ripple a few percent below and above 1.0, so "at full scale" is within 0.45 dB of it
CLIP_LEVEL = 0.95
SILENCE_DB = -120.0  # the dB value written for a window of exact zeros
_BLOCK_WINDOWS = 1000  # windows per read: 10 s at 10 ms


@dataclass(frozen=True)
class ChannelStats:
    """Level statistics of one audio channel.

    Attributes:
        peak: largest ``|x|`` (full scale = 1.0).
        rms_db: RMS of the whole channel in dBFS.
        ac_rms_db: RMS after removing the mean (the signal without its DC offset), dBFS.
        dc: mean sample value (full scale = 1.0).
        clipped_fraction: share of samples with ``|x| >= CLIP_LEVEL``.
        zero_fraction: share of samples that are exactly 0.0 (digital silence).
        loud_db: 95th percentile of the 10 ms RMS envelope (without DC), dBFS: how loud
            the channel gets apart from rare peaks.
        floor_db: 10th percentile of the envelope, dBFS: the channel's noise floor.
    """

    peak: float
    rms_db: float
    ac_rms_db: float
    dc: float
    clipped_fraction: float
    zero_fraction: float
    loud_db: float
    floor_db: float


@dataclass(frozen=True)
class FrameStats:
    """Frame timing against the nominal rate.

    Attributes:
        nominal_rate: the container's frame rate, e.g. ``"60000/1001"``.
        typical_rate: ``1 / median interval`` as a fraction (denominator <= 1001): the rate
            the camera ran at. It is the reference for gaps, because a container's rate
            can be an average that already counts dropped frames.
        measured_rate_hz: ``(n - 1) / (t_last - t_first)``.
        dropped_frames: frames missing in PTS gaps (an interval of ``k`` typical frame
            durations, ``k >= 2`` after rounding, counts ``k - 1``).
        duplicated_frames: intervals shorter than half a frame (repeated or zero-length).
        irregular_fraction: share of the other intervals more than 10 % off typical.
        max_interval_s: the longest frame interval.
    """

    nominal_rate: str
    typical_rate: str
    measured_rate_hz: float
    dropped_frames: int
    duplicated_frames: int
    irregular_fraction: float
    max_interval_s: float


@dataclass(frozen=True)
class ImuStats:
    """One IMU stream (``ACCL`` or ``GYRO``).

    Attributes:
        rate_hz: measured from the sample times.
        max_gap_s: the longest interval between samples.
        gaps: intervals longer than ``IMU_GAP_FACTOR`` times the median interval.
    """

    fourcc: str
    count: int
    rate_hz: float
    max_gap_s: float
    gaps: int


IMU_GAP_FACTOR = 5.0
IMU_STREAMS = ("ACCL", "GYRO")


@dataclass(frozen=True)
class RecordingStats:
    """Everything the recording checks need, measured once.

    Attributes:
        audio_duration_s: ``n_samples / sample_rate_hz``.
        video_duration_s: the container's video duration.
        channels: per channel, channel 0 first (the contact mic).
        channel_correlation: Pearson correlation of channels 0 and 1 (None for mono).
        envelope_db: ``(channels, n_windows) float32`` 10 ms RMS in dBFS; window ``j``
            covers samples ``[j * envelope_window_samples, (j + 1) * ...)``.
        envelope_window_samples: samples per envelope window.
    """

    recording_id: str
    sample_rate_hz: int
    n_channels: int
    n_samples: int
    audio_duration_s: float
    video_duration_s: float
    audio_start_s: float
    n_frames: int
    frames: FrameStats
    channels: tuple[ChannelStats, ...]
    channel_correlation: float | None
    imu: tuple[ImuStats, ...]
    envelope_db: np.ndarray
    envelope_window_samples: int


def _db(x: np.ndarray | float) -> np.ndarray:
    """Amplitude -> dBFS, with exact zero at :data:`SILENCE_DB`."""
    x = np.asarray(x, np.float64)
    with np.errstate(divide="ignore"):
        out = 20.0 * np.log10(x)
    return np.where(x > 0, np.maximum(out, SILENCE_DB), SILENCE_DB)


def window_rms_db(block: np.ndarray, window: int) -> np.ndarray:
    """``(n, channels)`` samples -> ``(channels, ceil(n / window)) float32`` RMS in dBFS of
    each window *around its own mean*: a DC offset (reported by its own check) must not
    hide contact events or pass for a live mic. At 10 ms this also drops content below
    about 100 Hz, which contact events (taps and friction, 0.5-5 kHz) do not need."""
    n = block.shape[0]
    n_win = -(-n // window)
    if n_win == 0:
        return np.zeros((block.shape[1], 0), np.float32)
    padded = np.zeros((n_win * window, block.shape[1]), np.float64)
    padded[:n] = block
    frames = padded.reshape(n_win, window, block.shape[1])
    counts = np.full(n_win, window, np.float64)
    counts[-1] = n - (n_win - 1) * window  # the last window may be partial
    mean = frames.sum(axis=1) / counts[:, None]
    sq = (frames**2).sum(axis=1) / counts[:, None]
    var = np.maximum(sq - mean**2, 0.0)
    return _db(np.sqrt(var)).T.astype(np.float32)


def audio_stats(
    audio: Any, sample_rate_hz: int
) -> tuple[tuple[ChannelStats, ...], float | None, np.ndarray, int]:
    """Channel statistics of a ``(n, channels)`` array (numpy or zarr), read in blocks.

    Returns:
        ``(channel stats, correlation of channels 0 and 1, envelope (channels, n_win), window)``.
    """
    arr = audio
    n, ch = arr.shape
    window = max(1, round(sample_rate_hz * ENVELOPE_HOP_S))
    block_len = window * _BLOCK_WINDOWS
    total = np.zeros(ch)
    total_sq = np.zeros(ch)
    peak = np.zeros(ch)
    clipped = np.zeros(ch)
    zeros = np.zeros(ch)
    cross = 0.0
    envelopes = []
    for lo in range(0, n, block_len):
        block = np.asarray(arr[lo : min(n, lo + block_len)], np.float64)
        total += block.sum(axis=0)
        total_sq += (block**2).sum(axis=0)
        mag = np.abs(block)
        peak = np.maximum(peak, mag.max(axis=0))
        clipped += (mag >= np.float32(CLIP_LEVEL)).sum(axis=0)  # samples are float32
        zeros += (block == 0.0).sum(axis=0)
        if ch >= 2:
            cross += float((block[:, 0] * block[:, 1]).sum())
        envelopes.append(window_rms_db(block, window))
    envelope = np.concatenate(envelopes, axis=1) if envelopes else np.zeros((ch, 0), np.float32)
    count = max(n, 1)
    mean = total / count
    stats = []
    for c in range(ch):
        env = envelope[c]
        stats.append(
            ChannelStats(
                peak=float(peak[c]),
                rms_db=float(_db(np.sqrt(total_sq[c] / count))),
                ac_rms_db=float(_db(np.sqrt(max(total_sq[c] / count - mean[c] ** 2, 0.0)))),
                dc=float(mean[c]),
                clipped_fraction=float(clipped[c] / count),
                zero_fraction=float(zeros[c] / count),
                loud_db=float(np.percentile(env, 95)) if env.size else SILENCE_DB,
                floor_db=float(np.percentile(env, 10)) if env.size else SILENCE_DB,
            )
        )
    corr = None
    if ch >= 2 and n > 1:
        var0 = total_sq[0] / count - mean[0] ** 2
        var1 = total_sq[1] / count - mean[1] ** 2
        cov = cross / count - mean[0] * mean[1]
        corr = float(cov / np.sqrt(var0 * var1)) if var0 > 0 and var1 > 0 else None
    return tuple(stats), corr, envelope, window


def _fraction_str(f: Fraction) -> str:
    return f"{f.numerator}/{f.denominator}"


def frame_stats(frame_times_s: np.ndarray, nominal_rate: Fraction) -> FrameStats:
    """Judge ``(n_frames,)`` presentation times against the rate the camera ran at."""
    t = np.asarray(frame_times_s, np.float64)
    nominal = _fraction_str(nominal_rate)
    if len(t) < 2:
        return FrameStats(nominal, nominal, float(nominal_rate), 0, 0, 0.0, 0.0)
    d = np.diff(t)
    median_s = float(np.median(d))
    if median_s <= 0:
        return FrameStats(nominal, nominal, 0.0, 0, int(np.sum(d <= 0)), 1.0, float(d.max()))
    typical = Fraction(1.0 / median_s).limit_denominator(1001)
    ratio = d * float(typical)
    long = ratio >= 1.5
    short = ratio < 0.5
    dropped = int(np.sum(np.round(ratio[long]) - 1))
    normal = ratio[~long & ~short]
    irregular = float(np.mean(np.abs(normal - 1.0) > 0.1)) if normal.size else 0.0
    span = t[-1] - t[0]
    return FrameStats(
        nominal_rate=nominal,
        typical_rate=_fraction_str(typical),
        measured_rate_hz=float((len(t) - 1) / span) if span > 0 else 0.0,
        dropped_frames=dropped,
        duplicated_frames=int(short.sum()),
        irregular_fraction=irregular,
        max_interval_s=float(d.max()),
    )


def imu_stats(imu: dict[str, tuple[np.ndarray, np.ndarray]]) -> tuple[ImuStats, ...]:
    """Rate and gaps of the ACCL and GYRO streams present in ``imu``."""
    out = []
    for fourcc in IMU_STREAMS:
        if fourcc not in imu:
            continue
        t = np.asarray(imu[fourcc][0], np.float64)
        if len(t) < 2:
            out.append(ImuStats(fourcc, len(t), 0.0, 0.0, 0))
            continue
        d = np.diff(t)
        median = float(np.median(d))
        span = t[-1] - t[0]
        out.append(
            ImuStats(
                fourcc=fourcc,
                count=len(t),
                rate_hz=float((len(t) - 1) / span) if span > 0 else 0.0,
                max_gap_s=float(d.max()),
                gaps=int(np.sum(d > IMU_GAP_FACTOR * median)) if median > 0 else 0,
            )
        )
    return tuple(out)


def recording_stats(
    workspace: Workspace | Location | str | Path, recording_id: str
) -> RecordingStats:
    """Measure one recording (a pure task: reads the workspace, writes nothing). The
    report hands it the opened workspace, which travels to a worker without its open
    arrays; a folder or URL is opened here.

    Raises:
        WorkspaceError: when the recording or its arrays are missing.
    """
    ws = Workspace.of(workspace)
    rec: Recording = ws.recording(recording_id)
    channels, corr, envelope, window = audio_stats(ws.audio(recording_id), rec.sample_rate_hz)
    video_duration_s = float(rec.raw["video"].get("duration_s", rec.duration_s))
    return RecordingStats(
        recording_id=recording_id,
        sample_rate_hz=rec.sample_rate_hz,
        n_channels=rec.channels,
        n_samples=rec.n_samples,
        audio_duration_s=rec.n_samples / rec.sample_rate_hz,
        video_duration_s=video_duration_s,
        audio_start_s=rec.audio_start_s,
        n_frames=rec.n_frames,
        frames=frame_stats(ws.frame_times_s(recording_id), rec.frame_rate),
        channels=channels,
        channel_correlation=corr,
        imu=imu_stats(ws.imu(recording_id)),
        envelope_db=envelope,
        envelope_window_samples=window,
    )


@dataclass(frozen=True)
class Activity:
    """Contact events found in a 10 ms envelope.

    Attributes:
        share: fraction of windows in contact.
        onsets_s: start of each contact event, seconds from the envelope's first window.
        threshold_db: the level a window had to exceed.
    """

    share: float
    onsets_s: tuple[float, ...]
    threshold_db: float


CONTACT_ABOVE_FLOOR_DB = 15.0  # a contact event is this much louder than the noise floor...
CONTACT_MIN_DB = -60.0  # ...and at least this loud in absolute terms
CONTACT_MERGE_S = 0.05  # events closer than this are one event (a tap rings for a while)


def contact_activity(
    envelope_db: np.ndarray, floor_db: float, hop_s: float = ENVELOPE_HOP_S
) -> Activity:
    """Contact events in a ``(n_windows,)`` contact-channel envelope.

    A window is *in contact* when it is :data:`CONTACT_ABOVE_FLOOR_DB` above the
    recording's noise floor and above :data:`CONTACT_MIN_DB`; an onset is the first window
    of a run, runs separated by less than :data:`CONTACT_MERGE_S` are merged.
    """
    env = np.asarray(envelope_db, np.float64)
    threshold = max(floor_db + CONTACT_ABOVE_FLOOR_DB, CONTACT_MIN_DB)
    active = env > threshold
    if not active.size:
        return Activity(0.0, (), threshold)
    idx = np.flatnonzero(active)
    merge = max(1, round(CONTACT_MERGE_S / hop_s))
    starts = idx[np.diff(idx, prepend=-(10**9)) > merge]
    onsets = tuple(float(i * hop_s) for i in starts)
    return Activity(float(active.mean()), onsets, float(threshold))
