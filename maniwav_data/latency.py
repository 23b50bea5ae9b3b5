"""Audio-video latency calibration from clapperboard taps on the contact microphone.

The demonstrator taps the contact mic on camera. Each tap is an *audio event* (the onset
of the impulse, located to the sample) and a *visual event* (the frame where the finger
reaches the mic: the approaching motion stops). Per tap, ``offset = audio time - visual
time`` on the recording's video clock; the calibration is their median, with its spread,
the taps used and the taps dropped and why. Sign convention: :mod:`maniwav_data.offset`.

Stages, each a pure function of arrays:

* :func:`detect_taps`: envelope over a robust noise floor finds hits; hits closer than
  ``min_gap_s`` are one tap (a double hit, whose first hit is the contact); the onset is
  refined to the sample with an AIC change-point picker (the rise above the noise floor);
  clipped taps are flagged, their onset is unaffected by clipping.
* :func:`motion_energy` / :func:`motion_stops`: sustained local motion in a region of
  interest (or the whole frame); a visual event is a frame after which the motion drops
  to stillness. Only frames around audio events are decoded.
* :func:`pair_events`: one offset must explain all taps; the offset supported by the most
  taps wins, a tie with a distinct offset is an ambiguous pairing (an error), far taps are
  outliers (:func:`estimate_offset`).

Running these over recordings of a workspace, and writing ``calibration.json``, is
:mod:`maniwav_data.calibration`.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field, replace

import numpy as np
import scipy.signal

from .errors import CalibrationError, ConfigError

CHANNELS = {"contact": 0, "environment": 1}


@dataclass(frozen=True)
class TapConfig:
    """How taps are found in audio.

    Attributes:
        threshold_db: a hit is where the 2 ms RMS envelope rises this far above the noise
            floor (the median envelope).
        min_level_dbfs: the threshold never goes below this level (digital silence).
        min_gap_s: hits starting within this time of a tap's onset belong to that tap
            (double hits, bounces).
        highpass_hz: rumble and DC below this are removed before detection. The filter is
            causal on purpose: a zero-phase filter rings *before* a loud onset and would
            pull it early.
        refine_window_s: the onset is searched this far before the first loud envelope
            frame.
        clip_level: a tap whose peak reaches this fraction of full scale is flagged clipped.
        onset_fraction: constant-fraction timing: the onset is the first sample reaching
            this fraction of the tap's early peak (within ``peak_window_s`` of the
            change point). An AAC encoder smears a transient's noise up to one frame
            (1024 samples, 21 ms) ahead of it (pre-echo) at well below half its peak, so
            this removes that bias; 0 keeps the change point itself.
        peak_window_s: the early peak is looked for this long after the change point
            (longer than an AAC frame).
        max_rise_s: a tap is impulsive: within this time of its onset the envelope reaches
            80 % of its peak over four times as long, it has fallen 10 dB from that peak
            by three to four times as long, and it is ``threshold_db`` above the level
            25-50 ms before. Friction and rubbing swell and last for tens of milliseconds
            and are not taps.
    """

    threshold_db: float = 20.0
    min_level_dbfs: float = -70.0
    min_gap_s: float = 0.25
    highpass_hz: float = 40.0
    refine_window_s: float = 0.02
    clip_level: float = 0.98
    onset_fraction: float = 0.5
    peak_window_s: float = 0.03
    max_rise_s: float = 0.01


@dataclass(frozen=True)
class VisualConfig:
    """How contact frames are found in video.

    Attributes:
        roi: ``(x, y, w, h)`` in source pixels, or None for the whole frame.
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

    roi: tuple[int, int, int, int] | None = None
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
        channel: audio channel with the taps (0 = contact mic).
        max_abs_offset_s: the visual event of a tap is searched within this distance of its
            audio event; the offset must lie in ``[-max, +max]``.
        min_taps: fewer paired taps than this is an error.
        outlier_frames: a tap whose offset is farther than ``max(3 robust sigma, this many
            frame durations)`` from the median is dropped as an outlier.
        pair_tolerance_frames: taps agree on an offset within this many frame durations.
        image_latency_s: image latency of the deployment camera chain (added to the offset
            to give the total audio latency).
    """

    channel: int = 0
    max_abs_offset_s: float = 0.4
    min_taps: int = 3
    outlier_frames: float = 1.0
    pair_tolerance_frames: float = 1.5
    image_latency_s: float = 0.0
    taps: TapConfig = field(default_factory=TapConfig)
    visual: VisualConfig = field(default_factory=VisualConfig)


@dataclass(frozen=True)
class Tap:
    """One tap in the audio.

    Attributes:
        sample: onset sample index in the recording's audio.
        peak: peak absolute amplitude (full scale 1.0).
        snr_db: peak envelope over the noise floor.
        hits: hits merged into this tap (2 or more: a double hit).
        clipped: the peak reached the clip level.
    """

    sample: int
    peak: float
    snr_db: float
    hits: int
    clipped: bool


@dataclass(frozen=True)
class TapPair:
    """A tap's audio onset and (when found) its contact frame.

    Attributes:
        audio_time_s: onset on the video clock.
        contact_frame, video_time_s: the paired contact frame and its time, or None.
        offset_s: ``audio_time_s - video_time_s``, or None when unpaired.
        used: part of the estimate.
        reason: why not, when not used.
    """

    tap_index: int
    tap: Tap
    audio_time_s: float
    contact_frame: int | None
    video_time_s: float | None
    offset_s: float | None
    used: bool
    reason: str = ""


@dataclass(frozen=True)
class OffsetEstimate:
    """The robust offset of a set of pairs.

    Attributes:
        offset_s: median of the used offsets.
        spread_s: robust standard deviation (1.4826 x median absolute deviation).
        std_s, min_s, max_s: of the used offsets.
        n_used: taps in the estimate.
    """

    offset_s: float
    spread_s: float
    std_s: float
    min_s: float
    max_s: float
    n_used: int


# ----------------------------------------------------------------------------- audio


def rms_envelope(x: np.ndarray, hop: int) -> np.ndarray:
    """``(len(x) // hop,)`` RMS of consecutive blocks of ``hop`` samples."""
    n = len(x) // hop
    frames = x[: n * hop].reshape(n, hop)
    return np.sqrt(np.mean(frames.astype(np.float64) ** 2, axis=1))


def aic_onset(x: np.ndarray) -> int:
    """Index where ``x`` changes from noise to signal (Akaike information criterion).

    ``AIC(k) = k log var(x[:k]) + (n - k - 1) log var(x[k:])`` is smallest where splitting
    the window into two stationary parts explains it best: the first sample of the event.
    """
    x = np.asarray(x, np.float64)
    n = len(x)
    if n < 8:
        return 0
    c1 = np.cumsum(x)
    c2 = np.cumsum(x * x)
    k = np.arange(2, n - 1)
    var_a = c2[k - 1] / k - (c1[k - 1] / k) ** 2
    tail_n = n - k
    var_b = (c2[-1] - c2[k - 1]) / tail_n - ((c1[-1] - c1[k - 1]) / tail_n) ** 2
    eps = 1e-20
    aic = k * np.log(np.maximum(var_a, eps)) + (tail_n - 1) * np.log(np.maximum(var_b, eps))
    return int(k[int(np.argmin(aic))])


def detect_taps(x: np.ndarray, sample_rate_hz: int, config: TapConfig | None = None) -> list[Tap]:
    """Taps in a ``(n_samples,)`` signal, in time order.

    Raises:
        ConfigError: when the signal is empty.
    """
    cfg = config or TapConfig()
    x = np.asarray(x, np.float64).ravel()
    if len(x) == 0:
        raise ConfigError("no audio samples to search for taps")
    raw_peak = np.abs(x)
    if cfg.highpass_hz > 0 and len(x) > 64:
        sos = scipy.signal.butter(2, cfg.highpass_hz, "highpass", fs=sample_rate_hz, output="sos")
        y = scipy.signal.sosfilt(sos, x - x[: min(len(x), 256)].mean())
    else:
        y = x - np.median(x)
    hop = max(1, round(0.002 * sample_rate_hz))
    env = rms_envelope(y, hop)
    if len(env) == 0:
        return []
    floor = float(np.median(env))
    threshold = max(floor * 10 ** (cfg.threshold_db / 20), 10 ** (cfg.min_level_dbfs / 20))
    loud = np.flatnonzero(env >= threshold)
    if len(loud) == 0:
        return []
    quiet_frames = max(1, round(0.03 * sample_rate_hz / hop))
    starts = [int(loud[0])] + [int(b) for a, b in itertools.pairwise(loud) if b - a > quiet_frames]
    gap = round(cfg.min_gap_s * sample_rate_hz)
    refine = round(cfg.refine_window_s * sample_rate_hz)
    pre_echo = max(1, round(0.025 * sample_rate_hz / hop))  # one AAC frame and a bit
    jump = 10 ** (cfg.threshold_db / 20)
    taps: list[Tap] = []
    onsets: list[int] = []
    hits: list[int] = []
    for start in starts:
        lo = max(0, start * hop - refine)
        hi = min(len(y), (start + 1) * hop + hop)
        onset = lo + aic_onset(y[lo:hi])
        if cfg.onset_fraction > 0:
            seg = np.abs(y[onset : onset + max(1, round(cfg.peak_window_s * sample_rate_hz))])
            if len(seg):
                onset += int(np.argmax(seg >= cfg.onset_fraction * seg.max()))
        b0 = onset // hop
        early = env[b0 : b0 + max(1, round(cfg.max_rise_s * sample_rate_hz / hop))]
        later = env[b0 : b0 + max(1, round(4 * cfg.max_rise_s * sample_rate_hz / hop))]
        if len(early) and early.max() < 0.8 * later.max():
            continue  # swells for longer than a hit: friction, not a tap
        tail = later[3 * len(later) // 4 :]
        if len(tail) and len(early) and float(np.median(tail)) > 10 ** (-10 / 20) * early.max():
            continue  # still as loud 30-40 ms on: a sustained rub, not a hit
        # ... and rises out of quiet: the level before it (past any AAC pre-echo) is at
        # least threshold_db lower, as it is for a hit and is not inside a rubbing sound
        quiet = env[max(0, b0 - 2 * pre_echo) : max(0, b0 - pre_echo)]
        if len(quiet) and len(early) and early.max() < jump * float(np.median(quiet)):
            continue
        if onsets and onset - onsets[-1] < gap:
            hits[-1] += 1  # a bounce or second finger: the first hit is the contact
            continue
        onsets.append(onset)
        hits.append(1)
    for i, onset in enumerate(onsets):
        end = min(len(x), onset + gap, onsets[i + 1] if i + 1 < len(onsets) else len(x))
        seg_raw = raw_peak[onset:end]
        peak = float(seg_raw.max()) if len(seg_raw) else 0.0
        e_lo, e_hi = onset // hop, max(onset // hop + 1, end // hop)
        env_peak = float(env[e_lo:e_hi].max()) if e_hi <= len(env) and e_hi > e_lo else peak
        snr = 20 * np.log10(max(env_peak, 1e-12) / max(floor, 1e-12))
        taps.append(
            Tap(
                sample=int(onset),
                peak=peak,
                snr_db=float(snr),
                hits=hits[i],
                clipped=bool(peak >= cfg.clip_level),
            )
        )
    return taps


# ----------------------------------------------------------------------------- video


def _sustained(active: np.ndarray, min_run: int) -> np.ndarray:
    """``active`` ``(n, cells)`` bool with runs shorter than ``min_run`` frames cleared."""
    n = active.shape[0]
    keep = np.zeros_like(active)
    padded = np.vstack(
        [np.zeros((1, active.shape[1]), bool), active, np.zeros((1, active.shape[1]), bool)]
    )
    edges = np.diff(padded.astype(np.int8), axis=0)
    for cell in np.flatnonzero(active.any(axis=0)):
        starts = np.flatnonzero(edges[:, cell] == 1)
        stops = np.flatnonzero(edges[:, cell] == -1)
        for a, b in zip(starts, stops, strict=True):
            if b - a >= min_run:
                keep[a : min(b, n), cell] = True
    return keep


def motion_energy(
    gray: np.ndarray, config: VisualConfig | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Sustained local motion between consecutive frames.

    Each frame difference is thresholded per pixel and counted per cell; a cell's motion
    counts only in runs of at least ``min_run`` frames, and cells that move most of the
    time are ignored, so a moving finger stands out from flicker and codec noise.

    Args:
        gray: ``(n, H, W)`` float grey frames (0-255), already cropped to the ROI.

    Returns:
        ``(motion, active_area)``, both ``(n,) float64``: ``motion[k]`` is the fraction of
        the area in sustained motion from frame ``k - 1`` to ``k`` (``[0]`` is NaN);
        ``active_area[k]`` the fraction of cells moving at all (to tell camera motion).
    """
    cfg = config or VisualConfig()
    g = np.asarray(gray, np.float32)
    n = len(g)
    motion = np.full(n, np.nan)
    active_area = np.full(n, np.nan)
    if n < 2:
        return motion, active_area
    cs = max(1, min(cfg.cell_px, g.shape[1], g.shape[2]))
    h, w = g.shape[1] // cs * cs, g.shape[2] // cs * cs
    moving = np.abs(np.diff(g[:, :h, :w], axis=0)) > cfg.pixel_threshold
    cells = moving.reshape(n - 1, h // cs, cs, w // cs, cs).mean(axis=(2, 4)).reshape(n - 1, -1)
    active = cells > 0.02
    keep = _sustained(active, cfg.min_run)
    keep[:, active.mean(axis=0) > cfg.max_active_fraction] = False
    motion[1:] = (cells * keep).mean(axis=1)
    active_area[1:] = active.mean(axis=1)
    return motion, active_area


def motion_stops(
    motion: np.ndarray, active_area: np.ndarray | None = None, config: VisualConfig | None = None
) -> list[int]:
    """Indices ``k`` where approaching motion stops.

    ``motion[k]`` is the change from frame ``k - 1`` to ``k``. When it has been moving for
    ``min_run`` frames up to ``k`` and the next ``still_frames`` values are still, frame
    ``k`` is the first frame showing the finger at rest on the mic: a contact frame
    candidate. Stops of motion over most of the area (camera motion) are skipped.
    """
    cfg = config or VisualConfig()
    m = np.asarray(motion, np.float64)
    stops = []
    for k in range(cfg.min_run, len(m) - cfg.still_frames):
        run = m[k - cfg.min_run + 1 : k + 1]
        after = m[k + 1 : k + 1 + cfg.still_frames]
        if not (np.all(np.isfinite(run)) and np.all(np.isfinite(after))):
            continue
        if np.any(run < cfg.min_motion):
            continue
        # "still" relative to this motion, not to the window: a camera move elsewhere in
        # the window must not make a finger's motion look still
        still = max(cfg.min_motion / 2, cfg.still_fraction * float(np.median(run)))
        if np.any(after > still):
            continue
        if active_area is not None and active_area[k] > cfg.global_fraction:
            continue
        stops.append(k)
    return stops


# ----------------------------------------------------------------------------- pairing


def robust_estimate(offsets_s: np.ndarray) -> OffsetEstimate:
    """Median and robust spread of ``(n,)`` offsets."""
    o = np.asarray(offsets_s, np.float64)
    med = float(np.median(o))
    return OffsetEstimate(
        offset_s=med,
        spread_s=float(1.4826 * np.median(np.abs(o - med))),
        std_s=float(np.std(o)),
        min_s=float(o.min()),
        max_s=float(o.max()),
        n_used=len(o),
    )


def pair_events(
    tap_times_s: np.ndarray,
    candidates: list[np.ndarray],
    frame_period_s: float,
    config: CalibrationConfig,
) -> tuple[float, list[int | None], float | None]:
    """Choose the one offset that explains the most taps, and each tap's visual event.

    Every (tap, visual event) pair in a tap's window proposes an offset; an offset's
    support is the number of taps with an event within ``pair_tolerance_frames`` of it.
    The best-supported offset wins. A tap also shows the stop of its retracting finger,
    which every tap repeats at the same delay, so it ties with the contact: when tied
    offsets are closer than the shortest interval between taps they are events of the same
    taps, and the earliest event (the approach's stop, the largest offset) is the contact.
    Tied offsets farther apart pair taps with their neighbours' contacts: ambiguous.

    Args:
        tap_times_s: ``(n,)`` audio onset times.
        candidates: per tap, ``(m_i,)`` times of visual events in its search window.
        frame_period_s: one frame duration (sets the agreement tolerance).

    Returns:
        ``(consensus offset, per-tap index into its candidates or None, runner-up offset)``.

    Raises:
        CalibrationError: when no offset is supported by ``min_taps`` taps, or when two
            offsets are ambiguous as above.
    """
    tol = config.pair_tolerance_frames * frame_period_s
    offsets = [t - np.asarray(c, np.float64) for t, c in zip(tap_times_s, candidates, strict=True)]
    nonempty = [o for o in offsets if len(o)]
    if not nonempty:
        raise CalibrationError("no contact frame was found near any tap in the video")
    pool = np.unique(np.concatenate(nonempty))

    def supporters(o: float) -> list[float]:
        out = []
        for c in offsets:
            if len(c):
                d = np.abs(c - o)
                if d.min() <= tol:
                    out.append(float(d.min()))
        return out

    scores = np.array([len(supporters(float(o))) for o in pool])
    best_score = int(scores.max())
    if best_score < config.min_taps:
        raise CalibrationError(
            f"only {best_score} tap(s) agree on an audio-video offset (need {config.min_taps}); "
            "tap more often, or give --roi / --contact-frames"
        )
    # Offsets with the best support, grouped into clusters a few frames wide; each cluster
    # is represented by its member whose supporters agree most closely.
    tied = np.sort(pool[scores == best_score])
    clusters: list[list[float]] = [[float(tied[0])]]
    for o in tied[1:]:
        if o - clusters[-1][-1] <= 2 * tol:
            clusters[-1].append(float(o))
        else:
            clusters.append([float(o)])
    reps = [min(c, key=lambda o: float(np.median(supporters(o)))) for c in clusters]
    # the interval between taps that support these offsets (audio events with no visual
    # event, such as friction noise, say nothing about how far apart taps are)
    backed = [
        t
        for t, c in zip(tap_times_s, offsets, strict=True)
        if len(c) and min(float(np.min(np.abs(c - o))) for o in reps) <= tol
    ]
    gaps = np.diff(np.sort(backed))
    min_gap = float(gaps.min()) if len(gaps) else np.inf
    if len(reps) > 1 and max(reps) - min(reps) >= min_gap - tol:
        raise CalibrationError(
            f"ambiguous pairing: offsets {max(reps):+.3f} s and {min(reps):+.3f} s explain "
            f"{best_score} taps each; tap at irregular intervals, lower --max-offset, or give "
            "--contact-frames"
        )
    best = max(reps)
    far = np.abs(pool - best) > 2 * tol
    runner_up = float(pool[far][np.argmax(scores[far])]) if np.any(far) else None
    choice: list[int | None] = []
    for c in offsets:
        if len(c) == 0:
            choice.append(None)
            continue
        j = int(np.argmin(np.abs(c - best)))
        choice.append(j if abs(c[j] - best) <= tol else None)
    return best, choice, runner_up


def estimate_offset(
    pairs: list[TapPair], frame_period_s: float, config: CalibrationConfig
) -> tuple[OffsetEstimate, list[TapPair]]:
    """Median of the paired offsets after dropping outliers; pairs marked used or not.

    Raises:
        CalibrationError: when fewer than ``min_taps`` remain.
    """
    paired = [p for p in pairs if p.offset_s is not None]
    if len(paired) < config.min_taps:
        raise CalibrationError(
            f"only {len(paired)} tap(s) could be paired with a contact frame "
            f"(need {config.min_taps})"
        )
    o = np.array([p.offset_s for p in paired], np.float64)
    first = robust_estimate(o)
    limit = max(3 * first.spread_s, config.outlier_frames * frame_period_s)
    out = []
    for p in pairs:
        if p.offset_s is None:
            out.append(replace(p, used=False, reason=p.reason or "no contact frame paired"))
        elif abs(p.offset_s - first.offset_s) > limit:
            out.append(
                replace(
                    p,
                    used=False,
                    reason=f"outlier: {1e3 * (p.offset_s - first.offset_s):+.1f} ms from the median",
                )
            )
        else:
            out.append(replace(p, used=True, reason=""))
    used = np.array([p.offset_s for p in out if p.used], np.float64)
    if len(used) < config.min_taps:
        raise CalibrationError(
            f"only {len(used)} tap(s) left after dropping outliers (need {config.min_taps})"
        )
    return robust_estimate(used), out
