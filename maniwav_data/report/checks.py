"""Data-quality checks: each a small function of measured numbers and one threshold.

Every check has a name, a severity, a documented threshold (:class:`CheckConfig`, all with
units in their names) and returns zero or more :class:`Finding`. Checks never read files:
they judge :class:`~.stats.RecordingStats` (per recording), episode measurements (per
episode) or manifest records (ingest failures), so they are cheap to test and to rerun.

Severities: ``error`` (the data is unusable for training as it is: a dead contact mic, a
failed file), ``warning`` (usable but wrong or suspicious: clipping, dropped frames, a
44.1 kHz file) and ``info`` (a fact worth knowing that is not a defect, e.g. no IMU).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from fractions import Fraction
from typing import Any, Literal

from maniwav_data.config.report import CheckConfig
from maniwav_data.store.camera import camera_label

from .stats import RecordingStats

Severity = Literal["info", "warning", "error"]
SEVERITIES: tuple[Severity, ...] = ("info", "warning", "error")
GRIPPER_FRAME_RATE = Fraction(60000, 1001)  # the UMI GoPro's 2.7K rate (59.94 fps)


def severity_rank(severity: str) -> int:
    """0 for info, 1 for warning, 2 for error."""
    return SEVERITIES.index(severity)  # type: ignore[arg-type]


@dataclass(frozen=True)
class Finding:
    """One check that fired on one recording or episode.

    Attributes:
        check: the check's name (see :data:`CHECKS`).
        severity: ``info``, ``warning`` or ``error``.
        recording_id: the recording it is about (always set).
        episode_id: the episode, for episode checks; None for recording checks.
        value: the measured value the threshold was compared with (units in the check's
            ``unit``), None when the check is a yes/no fact.
        threshold: the threshold it was compared with.
        message: one line a person can act on.
    """

    check: str
    severity: Severity
    recording_id: str
    episode_id: str | None
    value: float | None
    threshold: float | None
    message: str

    def to_json(self) -> dict[str, Any]:
        return {
            "check": self.check,
            "severity": self.severity,
            "recording_id": self.recording_id,
            "episode_id": self.episode_id,
            "value": self.value,
            "threshold": self.threshold,
            "message": self.message,
        }


@dataclass(frozen=True)
class EpisodeMeasure:
    """What the episode checks judge (measured by the episode task).

    Attributes:
        contact_share: fraction of 10 ms windows of the contact channel in contact.
        contact_unusable: whether channel 0 of the recording is not a working contact mic
            (dead, or swapped with the environment): its activity means nothing then, and
            the recording check already says why.
    """

    episode_id: str
    recording_id: str
    duration_s: float
    contact_share: float
    onsets: int
    contact_unusable: bool


RecordingCheck = Callable[[RecordingStats, CheckConfig], list[Finding]]
EpisodeCheck = Callable[[EpisodeMeasure, CheckConfig], list[Finding]]


@dataclass(frozen=True)
class CheckSpec:
    """A check's entry in the report's table of checks."""

    name: str
    severity: Severity
    scope: Literal["recording", "episode", "ingest"]
    unit: str
    threshold_field: str | None
    description: str


def _f(
    spec: CheckSpec,
    rec_id: str,
    value: float | None,
    threshold: float | None,
    message: str,
    episode_id: str | None = None,
    severity: Severity | None = None,
) -> Finding:
    return Finding(
        spec.name, severity or spec.severity, rec_id, episode_id, value, threshold, message
    )


# ---- the checks --------------------------------------------------------------------------

CLIPPING = CheckSpec(
    "audio_clipping",
    "warning",
    "recording",
    "fraction",
    "clipped_fraction",
    "share of samples at full scale (|x| >= 0.95) on any channel",
)


def check_clipping(s: RecordingStats, t: CheckConfig) -> list[Finding]:
    out = []
    for c, ch in enumerate(s.channels):
        if ch.clipped_fraction > t.clipped_fraction:
            name = "contact" if c == 0 else "environment" if c == 1 else f"channel {c}"
            out.append(
                _f(
                    CLIPPING,
                    s.recording_id,
                    ch.clipped_fraction,
                    t.clipped_fraction,
                    f"{name} channel clips: {1e6 * ch.clipped_fraction:.0f} ppm of samples "
                    f"at full scale (limit {1e6 * t.clipped_fraction:.0f} ppm)",
                )
            )
    return out


DEAD_MIC = CheckSpec(
    "dead_contact_mic",
    "error",
    "recording",
    "dBFS",
    "dead_mic_loud_db",
    "contact mic (channel 0) digitally silent or never above the noise floor",
)


def contact_mic_dead(s: RecordingStats, t: CheckConfig) -> bool:
    """Whether the contact channel is digital silence or only noise floor."""
    if not s.channels:
        return True
    ch = s.channels[0]
    return ch.zero_fraction >= t.dead_mic_zero_fraction or ch.loud_db < t.dead_mic_loud_db


def check_dead_mic(s: RecordingStats, t: CheckConfig) -> list[Finding]:
    if not contact_mic_dead(s, t):
        return []
    ch = s.channels[0] if s.channels else None
    if ch is not None and ch.zero_fraction >= t.dead_mic_zero_fraction:
        why = f"{100 * ch.zero_fraction:.1f}% of samples are exactly zero (digital silence)"
    else:
        level = ch.loud_db if ch else float("nan")
        why = f"its 95th-percentile level is {level:.1f} dBFS (limit {t.dead_mic_loud_db:.0f})"
    return [
        _f(
            DEAD_MIC,
            s.recording_id,
            ch.loud_db if ch else None,
            t.dead_mic_loud_db,
            f"contact mic dead or disconnected: {why}",
        )
    ]


DC = CheckSpec(
    "dc_offset",
    "warning",
    "recording",
    "full scale",
    "dc_offset",
    "absolute mean sample value of a channel",
)


def check_dc_offset(s: RecordingStats, t: CheckConfig) -> list[Finding]:
    return [
        _f(
            DC,
            s.recording_id,
            ch.dc,
            t.dc_offset,
            f"channel {c} has a DC offset of {ch.dc:+.3f} (limit ±{t.dc_offset})",
        )
        for c, ch in enumerate(s.channels)
        if abs(ch.dc) > t.dc_offset
    ]


RATE = CheckSpec(
    "sample_rate",
    "warning",
    "recording",
    "Hz",
    "sample_rate_hz",
    "audio sample rate other than 48 kHz",
)


def check_sample_rate(s: RecordingStats, t: CheckConfig) -> list[Finding]:
    if s.sample_rate_hz == t.sample_rate_hz:
        return []
    return [
        _f(
            RATE,
            s.recording_id,
            s.sample_rate_hz,
            t.sample_rate_hz,
            f"audio is {s.sample_rate_hz} Hz, not {t.sample_rate_hz} Hz (features resample; "
            "tools assuming 800 samples per frame drift)",
        )
    ]


CHANNELS = CheckSpec(
    "channel_count",
    "warning",
    "recording",
    "channels",
    "channels",
    "audio channel count other than 2 (contact, environment)",
)


def check_channels(s: RecordingStats, t: CheckConfig) -> list[Finding]:
    if s.n_channels == t.channels:
        return []
    return [
        _f(
            CHANNELS,
            s.recording_id,
            s.n_channels,
            t.channels,
            f"audio has {s.n_channels} channel(s), expected {t.channels} "
            "(0 = contact mic, 1 = environment)",
        )
    ]


DURATION = CheckSpec(
    "av_duration_mismatch",
    "warning",
    "recording",
    "s",
    "av_duration_mismatch_s",
    "audio and video durations disagree",
)


def check_durations(s: RecordingStats, t: CheckConfig) -> list[Finding]:
    diff = s.audio_duration_s - s.video_duration_s
    if abs(diff) <= t.av_duration_mismatch_s:
        return []
    return [
        _f(
            DURATION,
            s.recording_id,
            diff,
            t.av_duration_mismatch_s,
            f"audio lasts {s.audio_duration_s:.3f} s, video {s.video_duration_s:.3f} s "
            f"({diff:+.3f} s)",
        )
    ]


OFFSET = CheckSpec(
    "audio_start_offset",
    "warning",
    "recording",
    "s",
    "audio_start_offset_s",
    "audio stream starts away from the first video frame",
)


def check_audio_offset(s: RecordingStats, t: CheckConfig) -> list[Finding]:
    if abs(s.audio_start_s) <= t.audio_start_offset_s:
        return []
    side = "after" if s.audio_start_s > 0 else "before"
    return [
        _f(
            OFFSET,
            s.recording_id,
            s.audio_start_s,
            t.audio_start_offset_s,
            f"audio starts {1000 * abs(s.audio_start_s):.1f} ms {side} the first frame "
            "(maniwav aligns it; tools that ignore the stream start do not)",
        )
    ]


DROPPED = CheckSpec(
    "dropped_frames",
    "warning",
    "recording",
    "frames",
    "dropped_frames",
    "frames missing in PTS gaps against the nominal rate",
)


def check_dropped(s: RecordingStats, t: CheckConfig) -> list[Finding]:
    if s.frames.dropped_frames <= t.dropped_frames:
        return []
    return [
        _f(
            DROPPED,
            s.recording_id,
            s.frames.dropped_frames,
            t.dropped_frames,
            f"{s.frames.dropped_frames} frame(s) missing (longest interval "
            f"{1000 * s.frames.max_interval_s:.1f} ms at {float(Fraction(s.frames.typical_rate)):.3f} fps)",
        )
    ]


DUPLICATED = CheckSpec(
    "duplicated_frames",
    "warning",
    "recording",
    "frames",
    "duplicated_frames",
    "frame intervals under half a nominal frame (repeated timestamps)",
)


def check_duplicated(s: RecordingStats, t: CheckConfig) -> list[Finding]:
    if s.frames.duplicated_frames <= t.duplicated_frames:
        return []
    return [
        _f(
            DUPLICATED,
            s.recording_id,
            s.frames.duplicated_frames,
            t.duplicated_frames,
            f"{s.frames.duplicated_frames} duplicated or near-zero frame interval(s)",
        )
    ]


VFR = CheckSpec(
    "variable_frame_rate",
    "warning",
    "recording",
    "fraction",
    "irregular_interval_fraction",
    "frame intervals irregular or the measured rate off the nominal rate",
)


def check_vfr(s: RecordingStats, t: CheckConfig) -> list[Finding]:
    f = s.frames
    nominal_hz = float(Fraction(f.typical_rate))
    rate_error = abs(f.measured_rate_hz - nominal_hz) / nominal_hz if nominal_hz else 0.0
    if f.dropped_frames or f.duplicated_frames:
        rate_error = 0.0  # gaps already change the mean rate; they are reported above
    if f.irregular_fraction <= t.irregular_interval_fraction and (
        rate_error <= t.frame_rate_error_fraction
    ):
        return []
    return [
        _f(
            VFR,
            s.recording_id,
            f.irregular_fraction,
            t.irregular_interval_fraction,
            f"variable frame rate: {100 * f.irregular_fraction:.1f}% of intervals >10% off "
            f"typical, measured {f.measured_rate_hz:.3f} fps vs {nominal_hz:.3f}",
        )
    ]


VIDEO_RATE = CheckSpec(
    "video_rate",
    "info",
    "recording",
    "fps",
    None,
    "nominal frame rate other than the gripper's 59.94 fps",
)


def check_video_rate(s: RecordingStats, t: CheckConfig) -> list[Finding]:
    rate = Fraction(s.frames.typical_rate)
    if rate == GRIPPER_FRAME_RATE:
        return []
    return [
        _f(
            VIDEO_RATE,
            s.recording_id,
            float(rate),
            float(GRIPPER_FRAME_RATE),
            f"video is {float(rate):.3f} fps, not the UMI gripper's 59.94 fps "
            "(policies sample at stride 3 of 59.94 fps)",
        )
    ]


IMU_MISSING = CheckSpec(
    "imu_missing",
    "info",
    "recording",
    "",
    None,
    "no ACCL/GYRO telemetry (not a GoPro file, or GPMF off)",
)


def check_imu_missing(s: RecordingStats, t: CheckConfig) -> list[Finding]:
    have = {i.fourcc for i in s.imu}
    missing = [f for f in ("ACCL", "GYRO") if f not in have]
    if not missing:
        return []
    return [
        _f(
            IMU_MISSING,
            s.recording_id,
            None,
            None,
            f"no {'/'.join(missing)} telemetry; IMU plots and IMU-based splitting unavailable",
        )
    ]


IMU_RATE = CheckSpec(
    "imu_rate",
    "warning",
    "recording",
    "Hz",
    "imu_rate_min_hz",
    "ACCL/GYRO rate outside the expected range",
)


def check_imu_rate(s: RecordingStats, t: CheckConfig) -> list[Finding]:
    return [
        _f(
            IMU_RATE,
            s.recording_id,
            i.rate_hz,
            t.imu_rate_min_hz,
            f"{i.fourcc} runs at {i.rate_hz:.1f} Hz, outside "
            f"{t.imu_rate_min_hz:.0f}-{t.imu_rate_max_hz:.0f} Hz",
        )
        for i in s.imu
        if not t.imu_rate_min_hz <= i.rate_hz <= t.imu_rate_max_hz
    ]


IMU_GAPS = CheckSpec(
    "imu_gaps",
    "warning",
    "recording",
    "gaps",
    "imu_gaps",
    "IMU intervals over 5x the median (lost telemetry payloads)",
)


def check_imu_gaps(s: RecordingStats, t: CheckConfig) -> list[Finding]:
    return [
        _f(
            IMU_GAPS,
            s.recording_id,
            i.gaps,
            t.imu_gaps,
            f"{i.fourcc} has {i.gaps} gap(s), the longest {1000 * i.max_gap_s:.0f} ms",
        )
        for i in s.imu
        if i.gaps > t.imu_gaps
    ]


SWAPPED = CheckSpec(
    "swapped_channels",
    "warning",
    "recording",
    "dB",
    "swapped_channels_db",
    "environment channel louder than the contact channel",
)


def channels_swapped(s: RecordingStats, t: CheckConfig) -> bool:
    """Whether the environment channel is far louder than the contact channel."""
    if len(s.channels) < 2 or contact_mic_dead(s, t):
        return False  # a dead contact mic is reported as such, not as a swap
    return s.channels[1].ac_rms_db - s.channels[0].ac_rms_db > t.swapped_channels_db


def contact_unusable(s: RecordingStats, t: CheckConfig) -> bool:
    """Channel 0 is not a working contact mic (dead or swapped)."""
    return contact_mic_dead(s, t) or channels_swapped(s, t)


def check_swapped(s: RecordingStats, t: CheckConfig) -> list[Finding]:
    if not channels_swapped(s, t):
        return []
    diff = s.channels[1].ac_rms_db - s.channels[0].ac_rms_db
    return [
        _f(
            SWAPPED,
            s.recording_id,
            diff,
            t.swapped_channels_db,
            f"environment channel is {diff:.1f} dB louder than the contact channel: "
            "channels swapped? (contact mic must be channel 0 / left)",
        )
    ]


IDENTICAL = CheckSpec(
    "identical_channels",
    "info",
    "recording",
    "correlation",
    "identical_channels_correlation",
    "both channels carry the same signal (no separate contact mic)",
)


def check_identical(s: RecordingStats, t: CheckConfig) -> list[Finding]:
    r = s.channel_correlation
    if r is None or r <= t.identical_channels_correlation:
        return []
    return [
        _f(
            IDENTICAL,
            s.recording_id,
            r,
            t.identical_channels_correlation,
            f"channels 0 and 1 are the same signal (correlation {r:.4f}): a stereo camera "
            "mic, not a contact mic on channel 0",
        )
    ]


SHORT = CheckSpec(
    "short_episode",
    "warning",
    "episode",
    "s",
    "min_episode_s",
    "episode shorter than the policy's horizon needs",
)


def check_short_episode(e: EpisodeMeasure, t: CheckConfig) -> list[Finding]:
    if e.duration_s >= t.min_episode_s:
        return []
    return [
        _f(
            SHORT,
            e.recording_id,
            e.duration_s,
            t.min_episode_s,
            f"episode lasts {e.duration_s:.2f} s (minimum {t.min_episode_s:.2f} s)",
            episode_id=e.episode_id,
        )
    ]


ACTIVITY = CheckSpec(
    "contact_activity",
    "warning",
    "episode",
    "fraction",
    "min_contact_share",
    "share of the episode with contact sound on the contact mic",
)


def check_contact_activity(e: EpisodeMeasure, t: CheckConfig) -> list[Finding]:
    if e.contact_unusable or e.contact_share >= t.min_contact_share:
        return []
    return [
        _f(
            ACTIVITY,
            e.recording_id,
            e.contact_share,
            t.min_contact_share,
            f"contact sound in {100 * e.contact_share:.2f}% of the episode "
            f"(minimum {100 * t.min_contact_share:.1f}%): no contact events heard",
            episode_id=e.episode_id,
        )
    ]


FAILED = CheckSpec(
    "ingest_failed",
    "error",
    "ingest",
    "",
    None,
    "file that failed to ingest (probe, decode or telemetry error)",
)


def check_failed(record: dict[str, Any]) -> list[Finding]:
    """A manifest record with ``status == "failed"`` -> one error finding."""
    if record.get("status") == "ok":
        return []
    return [
        _f(
            FAILED,
            record["recording_id"],
            None,
            None,
            f"failed to ingest: {record.get('error') or 'unknown error'}",
        )
    ]


UNREADABLE = CheckSpec(
    "arrays_unreadable",
    "error",
    "ingest",
    "",
    None,
    "recording whose ingested arrays cannot be read (re-run ingest)",
)


def unreadable(recording_id: str, reason: str) -> Finding:
    """The finding for a recording the report could not measure."""
    return _f(UNREADABLE, recording_id, None, None, f"arrays could not be read: {reason}")


DAMAGED = CheckSpec(
    "store_damaged",
    "error",
    "ingest",
    "",
    None,
    "recording whose stored arrays are damaged: a chunk missing or undecodable (re-run ingest)",
)


def damaged(recording_id: str, reason: str) -> Finding:
    """The finding for a recording whose store has a missing or corrupt chunk (which zarr
    would read as zeros): the reason names the store and the key."""
    return _f(DAMAGED, recording_id, None, None, f"store is damaged: {reason}")


TAG_DETECTION = CheckSpec(
    "tag_detection",
    "warning",
    "recording",
    "fraction",
    None,
    "gripper finger tags detected in fewer than 80% of frames, or no gripper identified "
    "(UMI drops such demos; from `maniwav detect-tags`, 80% is UMI's threshold)",
)


EXPORT_CALIBRATION = CheckSpec(
    "export_calibration",
    "warning",
    "episode",
    "",
    None,
    "episode exported without a latency calibration (audio at offset 0 s) or with one "
    "measured on another camera (from the workspace's export records)",
)


def check_export_calibration(records: list[dict[str, Any]]) -> list[Finding]:
    """Export records (:mod:`maniwav_data.store.export_records`) -> one finding per
    original episode exported without a calibration (``none``) or with another camera's
    (``other``), naming the exports it concerns."""
    seen: dict[tuple[str, str], tuple[str, list[str], str]] = {}  # (episode, match) ->
    for record in records:
        info, output = record["export"], str(record["output"])
        measured = (info.get("latency") or {}).get("calibration_cameras") or []
        on = ", ".join(camera_label(c) for c in measured) or "another camera"
        for e in info.get("episodes") or []:
            match = e.get("calibration_match")
            if e.get("variant") is not None or match not in ("none", "other"):
                continue
            rec_id, outputs, why = seen.setdefault(
                (e["episode_id"], match),
                (
                    e["recording_id"],
                    [],
                    "without a latency calibration (audio at offset 0 s); run "
                    "`maniwav calibrate-latency` and export again"
                    if match == "none"
                    else f"with a calibration measured on {on}, not on its camera "
                    f"{camera_label(e.get('camera'))}; calibrate that camera and export again",
                ),
            )
            if output not in outputs:
                outputs.append(output)
    out = []
    for (episode_id, _), (rec_id, outputs, why) in seen.items():
        where = ", ".join(outputs[:3]) + (
            f" and {len(outputs) - 3} more" if len(outputs) > 3 else ""
        )
        out.append(
            _f(EXPORT_CALIBRATION, rec_id, None, None, f"exported to {where} {why}", episode_id)
        )
    return out


EXCLUDED = CheckSpec(
    "episode_excluded",
    "info",
    "episode",
    "",
    None,
    "episode excluded from exports (`maniwav exclude`), or marked, with the reason given",
)


def check_excluded(episode_id: str, recording_id: str, excluded: bool, note: str) -> list[Finding]:
    """An excluded or marked episode -> one info finding with its reason."""
    if not excluded and not note:
        return []
    what = "excluded from exports" if excluded else "marked"
    return [_f(EXCLUDED, recording_id, None, None, f"{what}: {note}", episode_id)]


RECORDING_CHECKS: tuple[tuple[CheckSpec, RecordingCheck], ...] = (
    (CLIPPING, check_clipping),
    (DEAD_MIC, check_dead_mic),
    (DC, check_dc_offset),
    (RATE, check_sample_rate),
    (CHANNELS, check_channels),
    (DURATION, check_durations),
    (OFFSET, check_audio_offset),
    (DROPPED, check_dropped),
    (DUPLICATED, check_duplicated),
    (VFR, check_vfr),
    (VIDEO_RATE, check_video_rate),
    (IMU_MISSING, check_imu_missing),
    (IMU_RATE, check_imu_rate),
    (IMU_GAPS, check_imu_gaps),
    (SWAPPED, check_swapped),
    (IDENTICAL, check_identical),
)
EPISODE_CHECKS: tuple[tuple[CheckSpec, EpisodeCheck], ...] = (
    (SHORT, check_short_episode),
    (ACTIVITY, check_contact_activity),
)
CHECKS: tuple[CheckSpec, ...] = (
    FAILED,
    UNREADABLE,
    DAMAGED,
    *(s for s, _ in RECORDING_CHECKS),
    *(s for s, _ in EPISODE_CHECKS),
    TAG_DETECTION,
    EXPORT_CALIBRATION,
    EXCLUDED,
)


def run_recording_checks(s: RecordingStats, t: CheckConfig) -> list[Finding]:
    """All recording checks on one recording's measurements."""
    return [f for _, check in RECORDING_CHECKS for f in check(s, t)]


def run_episode_checks(e: EpisodeMeasure, t: CheckConfig) -> list[Finding]:
    """All episode checks on one episode's measurements."""
    return [f for _, check in EPISODE_CHECKS for f in check(e, t)]


def threshold_of(spec: CheckSpec, t: CheckConfig) -> float | None:
    """The threshold value a check uses (for the table of checks)."""
    return None if spec.threshold_field is None else float(getattr(t, spec.threshold_field))
