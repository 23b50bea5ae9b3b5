"""The settings of ``maniwav calibrate-latency``: the tap detector (:class:`TapConfig`),
the contact finder in video (:class:`VisualConfig`), a calibration run
(:class:`CalibrationConfig`) and an audio-to-audio alignment (:class:`AlignConfig`).

A field the command line sets is declared with :func:`~maniwav_data.config.setting` and
carries its help there; the docstrings describe the others."""

from __future__ import annotations

from dataclasses import dataclass, field

from maniwav_data.errors import ConfigError

from . import setting

METHODS = ("gcc-phat", "xcorr")
"""The correlations :func:`maniwav_data.calibrate.align.align_files` can search with."""

CHANNELS = {"contact": 0, "environment": 1}


@dataclass(frozen=True)
class TapConfig:
    """How impulsive events (taps, claps, knocks, snaps) are found in audio.

    The detector works on signal statistics, not on the shape of one sound: a 1 ms RMS
    envelope (after a causal high-pass) is compared with a running noise floor (its median
    over ``floor_window_s``); a *hit* is where it rises ``threshold_db`` above it. A hit is
    an event when its energy is concentrated (its peak stands ``min_crest_db`` above the
    median envelope of the ``crest_window_s`` around it): friction and rubbing are
    sustained and are not. The onset is that of the event's dominant hit, refined to the
    sample.

    Attributes:
        min_level_dbfs: the threshold never goes below this level (digital silence).
        min_gap_s: hits starting within this time of an event's onset belong to that event
            (double hits, bounces, the reflections of a clap). Short, so that a sound of the
            background just before an event does not swallow it; a later second hit is an
            event of its own that pairing leaves unpaired.
        highpass_hz: rumble and DC below this are removed before detection. The filter is
            causal on purpose: a zero-phase filter rings *before* a loud onset and would
            pull it early.
        floor_window_s: the noise floor is the running median envelope over this long, so
            a slowly changing background (a motor speeding up) moves the floor with it.
        min_crest_db: an event's peak stands at least this far above the median envelope
            of the ``crest_window_s`` centred on it (a crest factor of the envelope).
            Impulsive sounds decay within tens of milliseconds (claps, knocks: 13 dB or
            more); friction and rubbing stay near their peak (3-6 dB).
        crest_window_s: the window of that median.
        max_duration_s: an event's effective duration (its energy above the floor within
            ``crest_window_s`` either side of its peak, over the peak's) is at most this.
            Claps, knocks, snaps and taps last 2-10 ms; friction and rubbing 15-70 ms.
        sustained_tail_s: a hit starting within this time after a sustained sound that is
            ``dominant_db`` louder is part of it (the stick-slip clicks as rubbing fades).
        dominant_db: an event's onset is that of its first hit within this many dB of its
            strongest one. A weaker precursor (the slide of a finger snap, AAC pre-echo)
            is lost in the noise at low SNR, so starting there would make the onset depend
            on the noise level.
        refine_window_s: the onset is looked for at most this far before the dominant hit.
        onset_fraction: constant-fraction timing: the onset is the first sample reaching
            this fraction of the dominant hit's early peak. AAC smears a transient's noise
            up to one frame (1024 samples) ahead of it (pre-echo) at well below half its
            peak, so this keeps the onset on the transient; 0 keeps the change point.
        clip_level: an event whose peak reaches this fraction of full scale is flagged
            clipped (its onset is unaffected).
    """

    threshold_db: float = setting(12.0, "Event detection threshold above the noise floor, dB.")
    min_level_dbfs: float = -70.0
    min_gap_s: float = 0.1
    highpass_hz: float = 40.0
    floor_window_s: float = 1.0
    min_crest_db: float = 12.0
    crest_window_s: float = 0.1
    max_duration_s: float = 0.012
    sustained_tail_s: float = 0.3
    dominant_db: float = 10.0
    refine_window_s: float = 0.02
    onset_fraction: float = 0.3
    clip_level: float = 0.98


@dataclass(frozen=True)
class VisualConfig:
    """How contact frames are found in video.

    Attributes:
        width: frames are decoded at this width (height keeps the aspect); motion needs
            no detail.
        pixel_threshold: a pixel moves when its grey level changes by more than this
            (0-255) from one frame to the next.
        cell_px: motion is counted in square cells of this size (decoded pixels).
        min_run: a cell's motion must last this many consecutive frames to count; a
            finger sweeping through a cell does, flickering overlays and codec noise do not.
        max_active_fraction: cells moving in more than this fraction of a decoded range
            are ignored (on-screen counters, blinking LEDs).
        still_frames: frames of stillness that must follow a contact frame.
        still_fraction: "still" is motion below this fraction of the motion just before.
        min_motion: the least moving area (fraction of the frame or ROI) that is motion.
        global_fraction: a stop of motion covering more than this fraction of the area is
            the camera moving, not a finger.
    """

    roi: tuple[int, int, int, int] | None = setting(
        None,
        "Region of the frame to watch, X,Y,W,H in source pixels. Default: the whole frame.",
    )
    width: int = 160
    pixel_threshold: float = 10.0
    cell_px: int = 8
    min_run: int = 3
    max_active_fraction: float = 0.5
    still_frames: int = 2
    still_fraction: float = 0.15
    min_motion: float = 0.001
    global_fraction: float = 0.5


@dataclass(frozen=True)
class CalibrationConfig:
    """Everything a calibration run needs besides its inputs.

    Attributes:
        channel: None is auto (the CLI's word), the help's two channels tried in turn.
        max_abs_offset_s: the offset must lie in ``[-max, +max]``.
        outlier_frames: a tap whose offset is farther than ``max(3 robust sigma, this many
            frame durations)`` from the median is dropped as an outlier.
        pair_tolerance_frames: taps agree on an offset within this many frame durations.
    """

    channel: int | None = setting(
        None,
        "Audio channel with the taps: auto (try contact and environment, keep the one that "
        "pairs with the video), contact (0), environment (1) or a number. Default: auto.",
    )
    max_abs_offset_s: float = setting(0.4, "Largest |audio - video| offset searched, seconds.")
    min_taps: int = setting(3, "Fewest paired taps for an estimate.")
    outlier_frames: float = 1.0
    pair_tolerance_frames: float = 1.5
    image_latency_s: float = setting(
        0.0,
        "Image latency of the deployment camera chain in seconds, added to the offset for "
        "audio_latency_s (the paper measured 0.17).",
    )
    taps: TapConfig = field(default_factory=TapConfig)
    visual: VisualConfig = field(default_factory=VisualConfig)

    def check(self) -> None:
        """Refuse options that are not finite numbers in their sane range (NaN would pass
        every comparison and an infinite latency would be written into calibration.json as
        ``Infinity``, which is not JSON). Called before any work.

        Raises:
            ConfigError: naming the field (the CLI names the option).
        """
        for name, value, lo, hi in (
            ("max_abs_offset_s", self.max_abs_offset_s, 1e-3, 10.0),
            ("image_latency_s", self.image_latency_s, -10.0, 10.0),
            ("outlier_frames", self.outlier_frames, 0.0, 1e3),
            ("pair_tolerance_frames", self.pair_tolerance_frames, 0.0, 1e3),
            ("threshold_db", self.taps.threshold_db, 0.1, 120.0),
        ):
            if (
                isinstance(value, bool)
                or not isinstance(value, int | float)
                or not lo <= value <= hi
            ):
                raise ConfigError(f"{name} must be a number from {lo:g} to {hi:g}, got {value!r}")
        if self.min_taps < 1:
            raise ConfigError(f"min_taps must be at least 1, got {self.min_taps}")
        if self.channel is not None and self.channel < 0:
            raise ConfigError(f"channel must be 0 or more, got {self.channel}")


@dataclass(frozen=True)
class AlignConfig:
    """How :func:`align_recordings` and :func:`align_files` search: the reference window
    (``start_s`` .. ``start_s + duration_s`` from its first sample), the lags searched
    (``max_lag_s`` either way), the correlation ``method`` and the clearness required of
    its peak (``min_peak_ratio``). Checked on construction: every number finite and in
    :data:`OPTION_RANGES` (a search narrower than 10 ms either way has no runner-up to
    tell a peak from noise).

    Raises:
        ConfigError: naming the field out of range.
    """

    start_s: float = setting(
        0.0, "Start of the reference window, seconds from its first sample (0-86400)."
    )
    duration_s: float = setting(60.0, "Length of the reference window, seconds (0.01-86400).")
    max_lag_s: float = setting(
        5.0,
        "Largest |lag| searched, seconds (0.01-86400; a file's whole length costs no more memory).",
    )
    method: str = setting("gcc-phat", "gcc-phat (whitened) or xcorr (plain).", choices=METHODS)
    min_peak_ratio: float = 1.2

    def __post_init__(self) -> None:
        for name, (lo, hi) in OPTION_RANGES.items():
            check_range(name, getattr(self, name), lo, hi, "s" if name.endswith("_s") else "")
        if self.method not in METHODS:
            raise ConfigError(
                f"unknown alignment method {self.method!r}; use one of {', '.join(METHODS)}"
            )


DAY_S = 86400.0
OPTION_RANGES = {
    "start_s": (0.0, DAY_S),
    "duration_s": (0.01, DAY_S),
    "max_lag_s": (0.01, DAY_S),
    "min_peak_ratio": (1.0, 1e6),
}


def check_range(name: str, value: float, lo: float, hi: float, unit: str = "") -> None:
    """Refuse a value that is not a finite number in ``[lo, hi]``, naming it.

    Raises:
        ConfigError: ``"max_lag_s must be a number from 0.01 to 86400 s, got inf"``.
    """
    if isinstance(value, bool) or not isinstance(value, int | float) or not lo <= value <= hi:
        raise ConfigError(
            f"{name} must be a number from {lo:g} to {hi:g}{' ' + unit if unit else ''}, "
            f"got {value!r}"
        )
