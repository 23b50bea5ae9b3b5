"""Audio-video latency calibration from clapperboard taps on the contact microphone.

The demonstrator taps the contact mic on camera. Each tap is an *audio event* (the onset
of the impulse, located to the sample) and a *visual event* (the frame where the finger
reaches the mic: the approaching motion stops). Per tap, ``offset = audio time - visual
time`` on the recording's video clock; the calibration is their median, with its spread,
the taps used and the taps dropped and why. Sign convention: :mod:`maniwav_data.store.offset`.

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
:mod:`maniwav_data.calibrate.run`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from maniwav_data.config.calibrate import (
    CalibrationConfig,
    TapConfig,
    VisualConfig,
)
from maniwav_data.errors import CalibrationError, ConfigError


@dataclass(frozen=True)
class Tap:
    """One tap in the audio.

    Attributes:
        sample: onset sample index in the recording's audio.
        peak: peak absolute amplitude (full scale 1.0).
        snr_db: peak envelope over the noise floor.
        hits: hits merged into this tap (2 or more: a double hit).
        clipped: the peak reached the clip level.
        duration_s, crest_db: its effective duration and envelope crest (see
            :class:`TapConfig`), the statistics that made it an event.
    """

    sample: int
    peak: float
    snr_db: float
    hits: int
    clipped: bool
    duration_s: float = 0.0
    crest_db: float = 0.0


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


@dataclass(frozen=True)
class RejectedHit:
    """A hit above the threshold that is not an event, and why (for the summary)."""

    sample: int
    level_db: float
    reason: str


@dataclass(frozen=True)
class Detection:
    """What :func:`detect_events` found in one signal.

    Attributes:
        taps: the events, in time order.
        rejected: hits that were not events (sustained sounds), in time order.
        hop: samples per envelope value.
        envelope_db: ``(n,)`` the 1 ms RMS envelope (dBFS) the detector worked on.
        floor_db, threshold_db: ``(n,)`` its running noise floor and the threshold.
    """

    taps: tuple[Tap, ...]
    rejected: tuple[RejectedHit, ...]
    hop: int
    envelope_db: np.ndarray
    floor_db: np.ndarray
    threshold_db: np.ndarray


def _runs(mask: np.ndarray, max_gap: int) -> list[tuple[int, int]]:
    """``[start, stop)`` of the True runs of ``mask``, joining runs closer than ``max_gap``."""
    idx = np.flatnonzero(mask)
    if len(idx) == 0:
        return []
    breaks = np.flatnonzero(np.diff(idx) > max_gap)
    starts = np.concatenate([[idx[0]], idx[breaks + 1]])
    stops = np.concatenate([idx[breaks], [idx[-1]]]) + 1
    return [(int(a), int(b)) for a, b in zip(starts, stops, strict=True)]


def _running_floor_db(env_db: np.ndarray, window: int) -> np.ndarray:
    """The running median of ``env_db`` over ``window`` values (whole-signal median when
    the signal is shorter), so events, which are short, do not raise it."""
    import scipy.ndimage

    if len(env_db) <= window:
        return np.full(len(env_db), float(np.median(env_db)))
    # the median of a decimated envelope is as good a floor, at a fraction of the cost
    step = max(1, window // 64)
    coarse = scipy.ndimage.median_filter(
        env_db[::step], size=max(3, window // step), mode="nearest"
    )
    return np.interp(np.arange(len(env_db)), np.arange(len(coarse)) * step, coarse)


def detect_events(x: np.ndarray, sample_rate_hz: int, config: TapConfig | None = None) -> Detection:
    """Impulsive events in a ``(n_samples,)`` signal (see :class:`TapConfig`).

    Raises:
        ConfigError: when the signal is empty.
    """
    cfg = config or TapConfig()
    x = np.asarray(x, np.float64).ravel()
    if len(x) == 0:
        raise ConfigError("no audio samples to search for taps")
    y = _highpass(x, sample_rate_hz, cfg.highpass_hz)
    hop = max(1, round(0.001 * sample_rate_hz))
    env = rms_envelope(y, hop)
    env_db = 20 * np.log10(np.maximum(env, 1e-10))
    per_s = sample_rate_hz / hop
    floor_db = _running_floor_db(env_db, max(3, round(cfg.floor_window_s * per_s)))
    thr_db = np.maximum(floor_db + cfg.threshold_db, cfg.min_level_dbfs)
    if len(env) == 0:
        return Detection((), (), hop, env_db, floor_db, thr_db)
    # hits: runs above the threshold, gaps under 30 ms joined (one sound's reflections)
    runs = _runs(env_db >= thr_db, max(1, round(0.03 * per_s)))
    hits, rejected = _judge_hits(runs, env_db, floor_db, hop, per_s, cfg)
    groups = _group_hits(hits, max(1, round(cfg.min_gap_s * per_s)))
    taps = _events(groups, x, y, env_db, floor_db, hop, per_s, cfg)
    return Detection(tuple(taps), tuple(rejected), hop, env_db, floor_db, thr_db)


_Hit = tuple[int, int, float, float]  # (first block, peak block, crest dB, duration s)


def _highpass(x: np.ndarray, sample_rate_hz: int, highpass_hz: float) -> np.ndarray:
    """``x`` without rumble and DC: causal high-passed, or less its median when too short."""
    if highpass_hz > 0 and len(x) > 64:
        import scipy.signal  # on use: CalibrationConfig alone does not need it

        sos = scipy.signal.butter(2, highpass_hz, "highpass", fs=sample_rate_hz, output="sos")
        return np.asarray(scipy.signal.sosfilt(sos, x - x[: min(len(x), 256)].mean()))
    return x - np.median(x)


def _hit_shape(
    env_db: np.ndarray, floor_db: np.ndarray, a: int, b: int, half: int, per_s: float
) -> tuple[int, float, float]:
    """``(peak block, crest dB, effective duration s)`` of the hit over blocks ``[a, b)``.

    The effective duration is the energy above the floor around the peak in units of the
    peak's: a decaying impulse lasts a few ms, friction tens.
    """
    p = a + int(np.argmax(env_db[a:b]))
    crest = float(env_db[p] - np.median(env_db[max(0, p - half) : p + half + 1]))
    wide = slice(max(0, p - 2 * half), p + 2 * half + 1)
    excess = np.maximum(10 ** (env_db[wide] / 10) - 10 ** (floor_db[wide] / 10), 0.0)
    peak_excess = max(10 ** (env_db[p] / 10) - 10 ** (floor_db[p] / 10), 1e-30)
    return p, crest, float(excess.sum() / peak_excess) / per_s


def _judge_hits(
    runs: list[tuple[int, int]],
    env_db: np.ndarray,
    floor_db: np.ndarray,
    hop: int,
    per_s: float,
    cfg: TapConfig,
) -> tuple[list[_Hit], list[RejectedHit]]:
    """Split the hits into impulsive ones and sustained sounds, each judged on its own, so
    that a sustained sound of the background just before an event does not take the event
    down with it."""
    half = max(1, round(cfg.crest_window_s * per_s / 2))
    tail = max(1, round(cfg.sustained_tail_s * per_s))
    hits: list[_Hit] = []
    rejected: list[RejectedHit] = []
    sustained: list[tuple[int, float]] = []  # (last block, peak level) of sustained sounds
    for a, b in runs:
        p, crest, duration_s = _hit_shape(env_db, floor_db, a, b, half, per_s)
        if duration_s > cfg.max_duration_s:
            why = (
                f"effective duration {1e3 * duration_s:.0f} ms "
                f"(impulses: under {1e3 * cfg.max_duration_s:.0f})"
            )
        elif crest < cfg.min_crest_db:
            why = (
                f"peak {crest:.1f} dB over the {1e3 * cfg.crest_window_s:.0f} ms around it "
                f"(need {cfg.min_crest_db:g})"
            )
        elif any(
            a - end <= tail and level >= env_db[p] + cfg.dominant_db for end, level in sustained
        ):
            why = "a click in the tail of a much louder sustained sound"
            rejected.append(RejectedHit(a * hop, float(env_db[p]), f"sustained sound: {why}"))
            continue
        else:
            hits.append((a, p, crest, duration_s))
            continue
        sustained.append((b, float(env_db[p])))
        rejected.append(
            RejectedHit(a * hop, float(env_db[p]), f"sustained sound (friction or rubbing): {why}")
        )
    return hits, rejected


def _group_hits(hits: list[_Hit], gap: int) -> list[list[_Hit]]:
    """Hits grouped while they start within ``gap`` blocks of the group's first hit."""
    groups: list[list[_Hit]] = []
    for hit in hits:
        if groups and hit[0] - groups[-1][0][0] < gap:
            groups[-1].append(hit)
        else:
            groups.append([hit])
    return groups


def _onset(
    y: np.ndarray,
    env_db: np.ndarray,
    floor_db: np.ndarray,
    hop: int,
    a: int,
    p: int,
    refine: int,
    cfg: TapConfig,
) -> int:
    """The sample where the dominant hit (blocks from ``a``, peak ``p``) starts in ``y``."""
    # the dominant hit's leading edge: its first block within dominant_db of its peak,
    # then back down the rise while the envelope keeps falling and is above the floor
    loud = a + int(np.argmax(env_db[a : p + 1] >= env_db[p] - cfg.dominant_db))
    k = loud
    lo_limit = max(0, k - refine)
    while k > lo_limit and env_db[k - 1] < env_db[k] and env_db[k - 1] > floor_db[k - 1] + 3.0:
        k -= 1
    # the change point in the leading edge, then constant-fraction timing against the
    # peak of that edge (not of a later, louder reflection or second transient)
    lo = max(0, (k - 2) * hop)
    hi = min(len(y), (loud + 2) * hop)
    onset = lo + aic_onset(y[lo:hi]) if hi - lo >= 8 else lo
    if cfg.onset_fraction > 0:
        seg = np.abs(y[onset:hi])
        if len(seg):
            onset += int(np.argmax(seg >= cfg.onset_fraction * seg.max()))
    return onset


def _events(
    groups: list[list[_Hit]],
    x: np.ndarray,
    y: np.ndarray,
    env_db: np.ndarray,
    floor_db: np.ndarray,
    hop: int,
    per_s: float,
    cfg: TapConfig,
) -> list[Tap]:
    """One tap per group of hits, at the onset of its dominant hit: the first within
    ``dominant_db`` of the strongest."""
    gap = max(1, round(cfg.min_gap_s * per_s))
    refine = max(1, round(cfg.refine_window_s * per_s))
    taps: list[Tap] = []
    last_top = -np.inf
    for group in groups:
        top = max(float(env_db[h[1]]) for h in group)
        a, p, crest, duration_s = next(h for h in group if env_db[h[1]] >= top - cfg.dominant_db)
        onset = _onset(y, env_db, floor_db, hop, a, p, refine, cfg)
        end = min(len(x), onset + gap * hop)
        peak = float(np.max(np.abs(x[onset:end])))
        if taps and onset - taps[-1].sample < gap * hop:
            # a later hit within min_gap of the event's onset (the group began earlier, at
            # a weaker precursor): a bounce or a second finger of the same event, unless
            # it is much the stronger, when the earlier one was the precursor
            if top - last_top < cfg.dominant_db:
                taps[-1] = replace(taps[-1], hits=taps[-1].hits + len(group))
                continue
            taps.pop()
        last_top = top
        taps.append(
            Tap(
                sample=int(onset),
                peak=peak,
                snr_db=float(top - floor_db[p]),
                hits=len(group),
                clipped=bool(peak >= cfg.clip_level),
                duration_s=duration_s,
                crest_db=crest,
            )
        )
    return taps


def detect_taps(x: np.ndarray, sample_rate_hz: int, config: TapConfig | None = None) -> list[Tap]:
    """The events of :func:`detect_events`, in time order.

    Raises:
        ConfigError: when the signal is empty.
    """
    return list(detect_events(x, sample_rate_hz, config).taps)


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
    scores = np.array([len(_supporters(offsets, float(o), tol)) for o in pool])
    best_score = int(scores.max())
    if best_score < config.min_taps:
        raise CalibrationError(
            f"only {best_score} tap(s) agree on an audio-video offset (need {config.min_taps}); "
            "tap more often, or give --roi / --contact-frames"
        )
    reps = _tied_offsets(offsets, np.sort(pool[scores == best_score]), tol)
    min_gap = _shortest_tap_gap(tap_times_s, offsets, reps, tol)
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


def _supporters(offsets: list[np.ndarray], o: float, tol: float) -> list[float]:
    """For each tap with a proposed offset within ``tol`` of ``o``, the distance to it."""
    out = []
    for c in offsets:
        if len(c):
            d = np.abs(c - o)
            if d.min() <= tol:
                out.append(float(d.min()))
    return out


def _tied_offsets(offsets: list[np.ndarray], tied: np.ndarray, tol: float) -> list[float]:
    """The best-supported offsets ``tied`` (sorted), grouped into clusters a few frames wide;
    each cluster represented by its member whose supporters agree most closely."""
    clusters: list[list[float]] = [[float(tied[0])]]
    for o in tied[1:]:
        if o - clusters[-1][-1] <= 2 * tol:
            clusters[-1].append(float(o))
        else:
            clusters.append([float(o)])
    return [min(c, key=lambda o: float(np.median(_supporters(offsets, o, tol)))) for c in clusters]


def _shortest_tap_gap(
    tap_times_s: np.ndarray, offsets: list[np.ndarray], reps: list[float], tol: float
) -> float:
    """The shortest interval between taps that support one of ``reps`` (audio events with no
    visual event, such as friction noise, say nothing about how far apart taps are)."""
    backed = [
        t
        for t, c in zip(tap_times_s, offsets, strict=True)
        if len(c) and min(float(np.min(np.abs(c - o))) for o in reps) <= tol
    ]
    gaps = np.diff(np.sort(backed))
    return float(gaps.min()) if len(gaps) else np.inf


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
