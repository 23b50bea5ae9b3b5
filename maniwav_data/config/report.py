"""The settings of ``maniwav report``: a run (:class:`ReportConfig`) and the thresholds
of its checks (:class:`CheckConfig`, defaults documented in docs/report.md).

A field the command line sets is declared with :func:`~maniwav_data.config.setting` and
carries its help there; the docstrings describe the others."""

from __future__ import annotations

from dataclasses import dataclass, field

from maniwav_data.errors import ConfigError

from . import setting

REPORT_FORMATS = ("html", "json")
FAIL_ON_SEVERITIES = ("warning", "error")
"""The severities ``fail_on`` takes (``info`` findings never fail a run)."""
EPISODES_PER_PAGE = 20


@dataclass(frozen=True)
class CheckConfig:
    """The thresholds of all checks (defaults documented in docs/report.md).

    Attributes:
        clipped_fraction: share of samples at full scale (``|x| >= 0.95``, see
            :data:`~.stats.CLIP_LEVEL`) above which a channel is clipping: 20 per million,
            about one sample per second at 48 kHz. Clean audio never gets there; a signal
            that hits the ADC's rails does every time it peaks.
        dead_mic_loud_db: the contact channel is dead when even its 95th-percentile 10 ms
            level is below this (dBFS); a connected piezo's self-noise and handling noise
            is well above -70 dBFS.
        dead_mic_zero_fraction: ...or when this share of its samples are exactly zero.
        dc_offset: absolute mean sample value (full scale 1.0) that counts as DC offset.
        sample_rate_hz: the rate the model pipeline expects.
        channels: the channel count expected (contact + environment).
        av_duration_mismatch_s: audio and video durations may differ by this much (an AAC
            frame is 21 ms, a video frame 17 ms).
        audio_start_offset_s: ``|audio start - first frame|`` above which the offset is
            reported (ingest corrects it; other tools ignore it).
        dropped_frames: missing frames tolerated per recording.
        duplicated_frames: zero/half-length frame intervals tolerated per recording.
        irregular_interval_fraction: share of frame intervals more than 10 % off nominal
            above which the frame rate is variable.
        frame_rate_error_fraction: relative difference of the measured and nominal rates
            above which the frame rate is variable.
        imu_rate_min_hz, imu_rate_max_hz: expected ACCL/GYRO rate range (GoPro: ~200 Hz,
            some models 400 Hz gyro).
        imu_gaps: IMU gaps (intervals over 5x the median) tolerated.
        min_episode_s: episodes shorter than this cannot fill the policy's horizon (16
            actions at stride 3 plus 2 observations at 59.94 fps is 0.9 s).
        min_contact_share: share of an episode's 10 ms windows with contact sound below
            which the contact mic heard nothing (0.5 %).
        swapped_channels_db: the environment channel louder than the contact channel by
            more than this (dB, RMS without DC) means the channels are swapped: a contact
            mic carries the contact events and is far louder than the room (20-30 dB).
        identical_channels_correlation: correlation of the two channels above which they
            carry the same signal (a camera's stereo mic, not a contact mic).
    """

    clipped_fraction: float = 2e-5
    dead_mic_loud_db: float = -70.0
    dead_mic_zero_fraction: float = 0.99
    dc_offset: float = 0.02
    sample_rate_hz: int = 48_000
    channels: int = 2
    av_duration_mismatch_s: float = 0.05
    audio_start_offset_s: float = 0.01
    dropped_frames: int = 0
    duplicated_frames: int = 0
    irregular_interval_fraction: float = 0.01
    frame_rate_error_fraction: float = 0.005
    imu_rate_min_hz: float = 150.0
    imu_rate_max_hz: float = 450.0
    imu_gaps: int = 0
    min_episode_s: float = 1.0
    min_contact_share: float = 0.005
    swapped_channels_db: float = 6.0
    identical_channels_correlation: float = 0.98


@dataclass(frozen=True)
class ReportConfig:
    """Options of :func:`maniwav_data.report.build_report`.

    Attributes:
        episodes_per_page: episodes per HTML page (each page loads its images lazily).
        checks: the checks' thresholds.
    """

    format: str = setting(
        "html",
        "html: pages, figures, audio and report.json; json: report.json only (no "
        "figures), also printed to stdout unless --json. Default: html.",
        choices=REPORT_FORMATS,
    )
    fail_on: str | None = setting(
        None,
        "Exit with code 7 when a check of this severity or worse fires (warning or error). "
        "Default: never.",
        choices=FAIL_ON_SEVERITIES,
    )
    thumbnails: int = setting(8, "Frames in each episode's thumbnail strip.")
    episodes_per_page: int = EPISODES_PER_PAGE
    checks: CheckConfig = field(default_factory=CheckConfig)

    def __post_init__(self) -> None:
        if self.format not in REPORT_FORMATS:
            raise ConfigError(f"unknown report format {self.format!r}; use 'html' or 'json'")
        if self.fail_on is not None and self.fail_on not in FAIL_ON_SEVERITIES:
            raise ConfigError(f"fail_on must be 'warning' or 'error', got {self.fail_on!r}")
        if self.thumbnails < 1 or self.episodes_per_page < 1:
            raise ConfigError("thumbnails and episodes_per_page must be at least 1")
