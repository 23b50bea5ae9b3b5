"""What a synthetic recording is asked to contain (:class:`RecordingSpec`), what was written
(:class:`RecordingTruth`), and the exact rational timing plan both derive from.

All timing is decided here with :class:`fractions.Fraction` so that every offset the file
carries is representable *exactly* in the timescales of its tracks:

- video: time base ``1 / frame_rate.numerator`` (doubled until at least 1/10000, as the MP4
  muxer would); frame ``i`` lasts ``frame_rate.denominator`` ticks (59.94 fps: time base
  1/60000, 1001 ticks per frame; 30 fps: 1/15360, 512 ticks);
- audio: time base ``1 / audio_rate_hz``; ``audio_offset_s`` is snapped to a whole sample;
- movie (``mvhd``) timescale: the least common multiple of both (240000 for the defaults),
  so the edit-list delays of the tracks are whole ticks of every clock;
- IMU: samples every 1001/200000 s (5.005 ms, 199.8 Hz) from ``imu_offset_s`` (snapped to
  1 us) on the video clock; the gpmd track shares the video's clock and start, and carries
  one payload per 1.001 s window of it (see :mod:`maniwav_data.synth.recording`).
"""

from __future__ import annotations

import itertools
import math
import re
from dataclasses import dataclass, field
from datetime import UTC, datetime
from fractions import Fraction
from pathlib import Path

import numpy as np

from maniwav_data.errors import ConfigError

KNOWN_DEFECTS = frozenset(
    {"clipping", "silent_contact", "swapped_channels", "dropped_frames", "dc_offset"}
)
"""Defect names :attr:`RecordingSpec.defects` accepts."""

DEFAULT_CREATION_TIME = datetime(2024, 3, 14, 11, 12, 47, tzinfo=UTC)
"""Default ``creation_time`` (its time of day matches the default timecode)."""

IMU_SAMPLE_PERIOD_S = Fraction(1001, 200000)
"""IMU sample period (5.005 ms, 199.8 Hz): 200 samples per payload when aligned."""
IMU_PAYLOAD_S = Fraction(1001, 1000)
"""Duration of one gpmd payload window (GoPro writes one per 1.001 s)."""
STMP_TICKS_US = 5005
"""``STMP`` increment per IMU sample, in microseconds."""

# Finger choreography of a tap, in seconds (turned into frames with the frame rate).
TAP_APPROACH_S = 0.3
TAP_HOLD_S = 0.2
TAP_RETRACT_S = 0.3
# The camera is held still from this long before the approach to this long after retracting.
TAP_STILL_MARGIN_S = 0.15

_TIMECODE_RE = re.compile(r"^(\d{2}):(\d{2}):(\d{2})([:;])(\d{2,3})$")


@dataclass(frozen=True)
class Tap:
    """A scripted tap of a finger on the contact mic, seen on camera.

    Args:
        contact_time_s: video-clock time when the finger visually touches the mic; snapped
            to a frame: ``contact_frame = round(contact_time_s * fps)``.
        amplitude: peak of the audio transient on the contact channel (full scale 1.0).
    """

    contact_time_s: float
    amplitude: float = 0.5


VIDEO_PRESETS = ("ultrafast", "superfast", "veryfast", "faster", "fast", "medium")
"""x264/x265 presets the generator accepts (both encoders name them alike)."""


@dataclass(frozen=True)
class RecordingSpec:
    """What a synthetic GoPro recording contains.

    Times are on the video clock (0 at the first frame). Fields beyond the basics:
    ``b_frames`` > 0 gives real composition offsets (pts != dts); ``gop`` is the fixed
    keyframe interval; ``audio_offset_s`` is when decoded audio sample 0 plays (snapped to a
    sample; negative = audio starts first); ``audio_latency_s`` is how late each tap's
    sound is relative to its visual contact; ``timecode`` is written as the ``timecode``
    tag / tmcd track (``HH:MM:SS;FF`` = drop frame); ``imu`` writes the gpmd track;
    ``still_intervals_s`` are intervals the camera is held still (it is also still around
    every tap), moving elsewhere; ``defects`` from :data:`KNOWN_DEFECTS`. Extras:
    ``imu_offset_s`` is the time of the first IMU sample (snapped to 1 us, within
    +-0.5 s; GoPro fixtures show +85 ms and -5 ms), ``video_crf`` the x264/x265 quality
    (20 keeps decoded frames > 35 dB PSNR from :func:`~maniwav_data.synth.expected_frame`),
    ``video_preset`` the x264/x265 preset: ``ultrafast`` (the default: fast to write, but
    x264 then turns off CABAC and the in-loop deblocking, so it decodes faster than a
    camera's stream; docs/performance.md) or ``veryfast`` and slower, which keep both as cameras encode
    (what the decode-bound benchmarks use).
    """

    duration_s: float = 4.0
    width: int = 320
    height: int = 240
    frame_rate: Fraction = Fraction(60000, 1001)
    video_codec: str = "h264"
    b_frames: int = 0
    gop: int = 30
    audio_rate_hz: int = 48000
    audio_channels: int = 2
    audio_codec: str = "aac"
    audio_offset_s: float = 0.0
    audio_latency_s: float = 0.0
    taps: tuple[Tap, ...] = ()
    timecode: str | None = "11:12:47:22"
    creation_time: datetime | None = DEFAULT_CREATION_TIME
    camera_model: str = "HERO9 Black"
    camera_serial: str = "C3441325134679"
    firmware: str = "HD9.01.01.72.00"
    imu: bool = True
    still_intervals_s: tuple[tuple[float, float], ...] = ()
    defects: frozenset[str] = frozenset()
    seed: int = 0
    imu_offset_s: float = 0.0
    video_crf: int = 20
    video_preset: str = "ultrafast"

    def __post_init__(self) -> None:
        # Normalise container types so specs stay hashable and comparable.
        object.__setattr__(self, "frame_rate", Fraction(self.frame_rate))
        object.__setattr__(self, "taps", tuple(self.taps))
        object.__setattr__(self, "defects", frozenset(self.defects))
        object.__setattr__(
            self,
            "still_intervals_s",
            tuple((float(a), float(b)) for a, b in self.still_intervals_s),
        )
        _validate(self)

    @property
    def fps(self) -> Fraction:
        """The frame rate as an exact fraction."""
        return self.frame_rate

    @property
    def n_frames(self) -> int:
        """Nominal number of frames, ``round(duration_s * fps)`` (before dropped frames)."""
        return round(Fraction(self.duration_s) * self.frame_rate)

    @property
    def n_audio_samples(self) -> int:
        """Audio samples fed to the encoder, ``round(duration_s * audio_rate_hz)``."""
        return round(Fraction(self.duration_s) * self.audio_rate_hz)


def _validate(spec: RecordingSpec) -> None:
    def bad(msg: str) -> ConfigError:
        return ConfigError(f"RecordingSpec: {msg}")

    if not spec.duration_s > 0:
        raise bad(f"duration_s must be > 0, got {spec.duration_s}")
    if spec.width < 64 or spec.height < 48 or spec.width % 2 or spec.height % 2:
        raise bad(f"width/height must be even and at least 64x48, got {spec.width}x{spec.height}")
    if spec.frame_rate <= 0 or spec.frame_rate > 1000:
        raise bad(f"frame_rate must be in (0, 1000], got {spec.frame_rate}")
    if spec.n_frames < 2:
        raise bad("the recording must have at least 2 frames")
    if spec.video_codec not in ("h264", "hevc"):
        raise bad(f"video_codec must be 'h264' or 'hevc', got {spec.video_codec!r}")
    if not 0 <= spec.b_frames <= 8:
        raise bad(f"b_frames must be in [0, 8], got {spec.b_frames}")
    if spec.gop < 1:
        raise bad(f"gop must be >= 1, got {spec.gop}")
    if not 0 <= spec.video_crf <= 51:
        raise bad(f"video_crf must be in [0, 51], got {spec.video_crf}")
    if spec.video_preset not in VIDEO_PRESETS:
        raise bad(
            f"video_preset must be one of {', '.join(VIDEO_PRESETS)}, got {spec.video_preset!r}"
        )
    if spec.audio_rate_hz < 8000 or spec.audio_rate_hz > 192000:
        raise bad(f"audio_rate_hz must be in [8000, 192000], got {spec.audio_rate_hz}")
    if spec.audio_channels not in (1, 2):
        raise bad(f"audio_channels must be 1 or 2, got {spec.audio_channels}")
    if spec.audio_codec not in ("aac", "pcm_s16le"):
        raise bad(f"audio_codec must be 'aac' or 'pcm_s16le', got {spec.audio_codec!r}")
    if abs(spec.audio_offset_s) > 2.0:
        raise bad(f"audio_offset_s must be within +-2 s, got {spec.audio_offset_s}")
    if abs(spec.audio_latency_s) > 1.0:
        raise bad(f"audio_latency_s must be within +-1 s, got {spec.audio_latency_s}")
    if not -0.5 < spec.imu_offset_s < 0.5:
        raise bad(f"imu_offset_s must be within +-0.5 s, got {spec.imu_offset_s}")
    unknown = spec.defects - KNOWN_DEFECTS
    if unknown:
        raise bad(f"unknown defects {sorted(unknown)}; known: {sorted(KNOWN_DEFECTS)}")
    if "swapped_channels" in spec.defects and spec.audio_channels != 2:
        raise bad("defect 'swapped_channels' needs audio_channels=2")
    for a, b in spec.still_intervals_s:
        if not a < b:
            raise bad(f"still interval ({a}, {b}) must have start < end")
    if spec.timecode is not None:
        parse_timecode(spec.timecode, spec.frame_rate)
    if spec.creation_time is not None and spec.creation_time.tzinfo is None:
        raise bad("creation_time must be timezone-aware (UTC)")
    for name in ("camera_model", "camera_serial", "firmware"):
        value = getattr(spec, name)
        if not value or not value.isascii() or len(value) > 200:
            raise bad(f"{name} must be a non-empty ASCII string, got {value!r}")
    for tap in spec.taps:
        if not 0 < tap.amplitude <= 1.0:
            raise bad(f"tap amplitude must be in (0, 1], got {tap.amplitude}")
    _validate_taps(spec)


def tap_frames(spec: RecordingSpec) -> tuple[int, int, int]:
    """Frames of a tap's ``(approach, hold, retract)`` phases at the spec's frame rate."""
    fps = float(spec.frame_rate)
    return (
        max(2, round(TAP_APPROACH_S * fps)),
        max(1, round(TAP_HOLD_S * fps)),
        max(2, round(TAP_RETRACT_S * fps)),
    )


def contact_frame(spec: RecordingSpec, tap: Tap) -> int:
    """Nominal frame number at which ``tap``'s finger touches the mic."""
    return round(Fraction(tap.contact_time_s) * spec.frame_rate)


def _validate_taps(spec: RecordingSpec) -> None:
    approach, hold, retract = tap_frames(spec)
    frames = sorted(contact_frame(spec, t) for t in spec.taps)
    for f in frames:
        if f - approach < 0 or f + hold + retract > spec.n_frames - 1:
            raise ConfigError(
                f"RecordingSpec: tap at frame {f} does not fit: needs {approach} frames before "
                f"and {hold + retract} after inside {spec.n_frames} frames"
            )
    for a, b in itertools.pairwise(frames):
        if b - a < approach + hold + retract + 4:
            raise ConfigError(
                f"RecordingSpec: taps at frames {a} and {b} are too close "
                f"(need {approach + hold + retract + 4} frames apart)"
            )
    timing = plan_timing(spec)
    ring = round(0.03 * spec.audio_rate_hz)
    for f in frames:
        onset = tap_onset_sample(spec, timing, f)
        if onset < 1 or onset + ring > spec.n_audio_samples:
            raise ConfigError(
                f"RecordingSpec: the audio of the tap at frame {f} (sample {onset}) falls "
                f"outside the audio track (0..{spec.n_audio_samples})"
            )


# ---------------------------------------------------------------------------------------
# Timecodes


def timecode_rate(frame_rate: Fraction) -> int:
    """Nominal integer rate timecodes count at (60 for 59.94 fps)."""
    return max(1, round(frame_rate))


def _drop_per_minute(frame_rate: Fraction) -> int:
    nominal = timecode_rate(frame_rate)
    if frame_rate.denominator != 1001 or nominal % 30:
        return 0
    return nominal // 15  # 2 at 29.97, 4 at 59.94


def parse_timecode(timecode: str, frame_rate: Fraction) -> tuple[int, bool]:
    """Frame count since midnight of an ``HH:MM:SS:FF`` (or drop-frame ``HH:MM:SS;FF``) label.

    Returns:
        ``(frames, drop_frame)``.

    Raises:
        ConfigError: malformed label, or drop-frame at a rate that has none.
    """
    m = _TIMECODE_RE.match(timecode)
    if not m:
        raise ConfigError(f"timecode {timecode!r} is not HH:MM:SS:FF or HH:MM:SS;FF")
    h, mi, s, sep, f = int(m[1]), int(m[2]), int(m[3]), m[4], int(m[5])
    nominal = timecode_rate(frame_rate)
    if h > 23 or mi > 59 or s > 59 or f >= nominal:
        raise ConfigError(f"timecode {timecode!r} is out of range at {nominal} frames/s")
    frames = (3600 * h + 60 * mi + s) * nominal + f
    if sep == ";":
        drop = _drop_per_minute(frame_rate)
        if not drop:
            raise ConfigError(
                f"drop-frame timecode {timecode!r} needs 29.97 or 59.94 fps, not {frame_rate}"
            )
        if s == 0 and f < drop and mi % 10:
            raise ConfigError(f"drop-frame timecode {timecode!r} names a dropped label")
        minutes = 60 * h + mi
        frames -= drop * (minutes - minutes // 10)
        return frames, True
    return frames, False


def format_timecode(frames: int, frame_rate: Fraction, drop_frame: bool) -> str:
    """Inverse of :func:`parse_timecode` (wraps at 24 h)."""
    nominal = timecode_rate(frame_rate)
    if drop_frame:
        drop = _drop_per_minute(frame_rate)
        per_10min = nominal * 600 - 9 * drop
        per_min = nominal * 60 - drop
        frames %= per_10min * 6 * 24
        tens, rem = divmod(frames, per_10min)
        frames += 9 * drop * tens
        if rem >= drop:
            frames += drop * ((rem - drop) // per_min)
    else:
        frames %= nominal * 86400
    f = frames % nominal
    s = frames // nominal % 60
    mi = frames // (nominal * 60) % 60
    h = frames // (nominal * 3600) % 24
    digits = 3 if nominal > 100 else 2  # as FFmpeg prints it
    return f"{h:02d}:{mi:02d}:{s:02d}{';' if drop_frame else ':'}{f:0{digits}d}"


def advance_timecode(timecode: str, frames: int, frame_rate: Fraction) -> str:
    """``timecode`` moved on by ``frames`` frames (keeps its drop-frame form)."""
    start, drop = parse_timecode(timecode, frame_rate)
    return format_timecode(start + frames, frame_rate, drop)


# ---------------------------------------------------------------------------------------
# Exact timing plan


@dataclass(frozen=True)
class Timing:
    """Exact timing of one recording (shared by all its chapters).

    The ``*_delay_*`` fields are the edit-list delays of the tracks from movie time 0; the
    video clock is movie time minus the video delay. The gpmd and tmcd tracks start with the
    video.
    """

    video_time_base: Fraction
    frame_ticks: int
    audio_offset_samples: int
    imu_offset_us: int
    video_delay_ticks: int
    audio_delay_samples: int
    movie_timescale: int

    @property
    def frame_duration_s(self) -> Fraction:
        return self.video_time_base * self.frame_ticks

    @property
    def video_delay_s(self) -> Fraction:
        return self.video_time_base * self.video_delay_ticks

    def audio_start_s(self, rate_hz: int) -> Fraction:
        """Video-clock time of decoded audio sample 0."""
        return Fraction(self.audio_offset_samples, rate_hz)

    @property
    def imu_offset_s(self) -> Fraction:
        """Video-clock time of the first IMU sample."""
        return Fraction(self.imu_offset_us, 1_000_000)


def video_time_base(frame_rate: Fraction) -> tuple[Fraction, int]:
    """``(time base, ticks per frame)``: ``1 / numerator`` doubled until the timescale is at
    least 10000 (what FFmpeg's MP4 muxer would pick itself)."""
    den, ticks = frame_rate.numerator, frame_rate.denominator
    while den < 10000:
        den, ticks = 2 * den, 2 * ticks
    return Fraction(1, den), ticks


def plan_timing(spec: RecordingSpec) -> Timing:
    """Choose track delays so video and audio start at exact ticks of both clocks."""
    tb_v, frame_ticks = video_time_base(spec.frame_rate)
    tb_a = Fraction(1, spec.audio_rate_hz)
    a_off = round(Fraction(spec.audio_offset_s) * spec.audio_rate_hz)
    audio_off_s = a_off * tb_a
    # The earliest video delay >= -audio offset that is a whole tick of the video clock and
    # puts the audio start on a whole sample.
    k = math.ceil(max(Fraction(0), -audio_off_s) / tb_v)
    while ((k * tb_v + audio_off_s) / tb_a).denominator != 1:
        k += 1
    timescale = math.lcm(tb_v.denominator, spec.audio_rate_hz)
    if timescale > 2**31 - 1:
        raise ConfigError(f"movie timescale {timescale} too large for frame rate {spec.frame_rate}")
    return Timing(
        video_time_base=tb_v,
        frame_ticks=frame_ticks,
        audio_offset_samples=a_off,
        imu_offset_us=round(Fraction(spec.imu_offset_s) * 1_000_000) if spec.imu else 0,
        video_delay_ticks=k,
        audio_delay_samples=int((k * tb_v + audio_off_s) / tb_a),
        movie_timescale=timescale,
    )


def tap_onset_sample(spec: RecordingSpec, timing: Timing, frame: int) -> int:
    """Decoded-audio sample of the onset of the tap touching at nominal frame ``frame``."""
    t = frame * timing.frame_duration_s + Fraction(spec.audio_latency_s)
    return round((t - timing.audio_start_s(spec.audio_rate_hz)) * spec.audio_rate_hz)


def tap_still_windows(spec: RecordingSpec) -> tuple[tuple[float, float], ...]:
    """Video-clock intervals the camera is held still around each tap."""
    approach, hold, retract = tap_frames(spec)
    fd = 1.0 / float(spec.frame_rate)
    out = []
    for tap in spec.taps:
        f = contact_frame(spec, tap)
        out.append(
            (
                (f - approach) * fd - TAP_STILL_MARGIN_S,
                (f + hold + retract) * fd + TAP_STILL_MARGIN_S,
            )
        )
    return tuple(out)


def still_intervals(spec: RecordingSpec) -> tuple[tuple[float, float], ...]:
    """Merged, sorted intervals (video clock, s) the camera is still: the spec's own plus the
    windows around taps."""
    items = sorted([*spec.still_intervals_s, *tap_still_windows(spec)])
    merged: list[tuple[float, float]] = []
    for a, b in items:
        if merged and a <= merged[-1][1]:
            merged[-1] = (merged[-1][0], max(merged[-1][1], b))
        else:
            merged.append((a, b))
    return tuple(merged)


@dataclass(frozen=True, eq=False)
class RecordingTruth:
    """What a written file is known to contain.

    Arrays: ``frame_pts`` (n_frames,) int64 in ``video_time_base``, presentation order;
    ``frame_time_s`` (n_frames,) float64 video clock, ``(pts - pts[0]) * float(time_base)``; ``frame_numbers`` (n_frames,) int64, the
    value of each frame's barcode (nominal frame number, which skips where frames were
    dropped); ``audio_clean`` (n_audio_samples, channels) float32, exactly the PCM fed to the
    encoder; ``imu_time_s`` (n_imu,) float64 video clock; ``accl`` (n_imu, 3) float64 m/s^2 and
    ``gyro`` (n_imu, 3) float64 rad/s, exactly the values written (raw int16 / SCAL).
    ``chapters`` holds one truth per file for a chaptered recording (empty otherwise).
    """

    path: Path
    frame_pts: np.ndarray
    video_time_base: Fraction
    frame_time_s: np.ndarray
    audio_start_s: float
    audio_rate_hz: int
    n_audio_samples: int
    tap_sample_indices: tuple[int, ...]
    tap_contact_frames: tuple[int, ...]
    audio_clean: np.ndarray
    spec: RecordingSpec
    imu_time_s: np.ndarray
    accl: np.ndarray
    gyro: np.ndarray
    frame_numbers: np.ndarray
    still_intervals_s: tuple[tuple[float, float], ...]
    timecode: str | None
    chapters: tuple[RecordingTruth, ...] = field(default=())

    @property
    def n_frames(self) -> int:
        return int(self.frame_pts.shape[0])
