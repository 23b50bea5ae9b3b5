"""Latency calibration runs: one pure task per recording, combined into ``calibration.json``.

:func:`calibrate_recording` applies the stages of :mod:`maniwav_data.calibrate.latency` to one
recording of a workspace: taps in its audio, motion decoded only around them, pairing and
a robust offset. :func:`calibrate_latency` runs it over the chosen recordings (a workspace,
or one MP4 that is ingested into a temporary workspace first), pools the used taps of the
recordings that succeeded, and writes ``calibration.json`` (schemas/calibration) and a
PNG of the audio envelope, the motion curve and the matched events. Nothing is written
when no recording gives a calibration.
"""

from __future__ import annotations

import contextlib
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from maniwav_data.config.calibrate import CHANNELS
from maniwav_data.errors import (
    CalibrationError,
    ConfigError,
    InputError,
    ManiwavError,
    Where,
    WorkspaceError,
)
from maniwav_data.execution.executor import Executor, ExecutorConfig, run_tasks
from maniwav_data.media.frames import FrameRequest, iter_frames
from maniwav_data.progress import ProgressCallback, ProgressEvent, no_progress
from maniwav_data.store.camera import camera_of
from maniwav_data.store.location import Location, parent_and_name
from maniwav_data.store.offset import CALIBRATION_FILE
from maniwav_data.store.schema import validate
from maniwav_data.store.workspace import MANIFEST, Recording, Workspace
from maniwav_data.version import tool_record

from .latency import (
    CalibrationConfig,
    Detection,
    OffsetEstimate,
    TapPair,
    VisualConfig,
    detect_events,
    estimate_offset,
    motion_energy,
    motion_stops,
    pair_events,
    robust_estimate,
)
from .result import MotionTrace, RecordingCalibration

FORMAT_VERSION = 2  # 2: the cameras it was measured on
PLOT_SUFFIX = ".png"
FAILED_PLOT_SUFFIX = ".failed.png"


def _frame_windows(
    tap_times_s: np.ndarray, frame_times_s: np.ndarray, config: CalibrationConfig
) -> list[tuple[int, int]]:
    """Per tap ``[first, stop)`` frames to decode: the search window plus motion context."""
    context = 0.15
    out = []
    for t in tap_times_s:
        lo = int(np.searchsorted(frame_times_s, t - config.max_abs_offset_s - context))
        hi = int(np.searchsorted(frame_times_s, t + config.max_abs_offset_s + context))
        out.append((max(0, lo - 1), min(len(frame_times_s), hi + config.visual.still_frames + 1)))
    return out


def _merge(windows: list[tuple[int, int]]) -> list[tuple[int, int]]:
    merged: list[list[int]] = []
    for lo, hi in sorted(windows):
        if merged and lo <= merged[-1][1]:
            merged[-1][1] = max(merged[-1][1], hi)
        else:
            merged.append([lo, hi])
    return [(a, b) for a, b in merged]


def decode_motion(
    ws: Workspace, recording_id: str, ranges: list[tuple[int, int]], config: VisualConfig
) -> tuple[dict[int, float], dict[int, float]]:
    """Motion over frame ``ranges`` (see :func:`motion_energy`), decoding nothing else.

    Returns:
        ``({frame: motion from the previous frame}, {frame: active area})``.

    Raises:
        ConfigError: when the ROI is not inside the frame.
    """
    rec = ws.recording(recording_id)
    pts, _tb = ws.frame_pts(recording_id)
    width = min(config.width, rec.width)
    height = max(2, round(width * rec.height / rec.width / 2) * 2)
    crop = (slice(None), slice(None))
    if config.roi is not None:
        x, y, w, h = config.roi
        if w <= 0 or h <= 0 or x < 0 or y < 0 or x + w > rec.width or y + h > rec.height:
            raise ConfigError(
                f"--roi {x},{y},{w},{h} is not inside the {rec.width}x{rec.height} frame"
            )
        sx, sy = width / rec.width, height / rec.height
        x0, y0 = int(x * sx), int(y * sy)
        x1 = max(x0 + 1, round((x + w) * sx))
        y1 = max(y0 + 1, round((y + h) * sy))
        crop = (slice(y0, y1), slice(x0, x1))
    request = FrameRequest(size=(width, height))
    weights = np.array([0.299, 0.587, 0.114], np.float32)
    motion: dict[int, float] = {}
    area: dict[int, float] = {}
    for lo, hi in ranges:
        index: list[int] = []
        frames: list[np.ndarray] = []
        for i, rgb in iter_frames(rec, pts, lo, hi, request):
            index.append(i)
            frames.append(rgb[crop].astype(np.float32) @ weights)
        if len(frames) < 2:
            continue
        m, a = motion_energy(np.stack(frames), config)
        for k in range(1, len(index)):
            if index[k] == index[k - 1] + 1:  # a dropped frame breaks the difference
                motion[index[k]] = float(m[k])
                area[index[k]] = float(a[k])
    return motion, area


def calibrate_recording(
    workspace: Workspace | Location | str | Path,
    recording_id: str,
    config: CalibrationConfig,
    contact_frames: tuple[int, ...] | None = None,
) -> RecordingCalibration:
    """Calibrate one recording: events, contact frames, pairing, robust offset.

    A pure task: reads the opened workspace (it pickles to a worker without its open
    arrays), returns the result (errors are returned in ``error``, not raised, so a batch
    goes on). With ``config.channel`` None (auto), the contact and the environment channel
    are both tried and the one whose events pair with the video is kept: the one with more
    used events, contact on a tie.

    Args:
        contact_frames: the contact frames given by hand (``--contact-frames``); no video is
            decoded then.

    Raises:
        ConfigError: when the channel does not exist or the contact frames are outside the
            recording.
    """
    ws = Workspace.of(workspace)
    rec = ws.recording(recording_id)
    if config.channel is not None:
        if not 0 <= config.channel < rec.channels:
            raise ConfigError(
                f"recording {recording_id} has {rec.channels} audio channel(s); "
                f"channel {config.channel} does not exist"
            )
        return _calibrate_channel(ws, recording_id, config.channel, config, contact_frames)
    names = {v: k for k, v in CHANNELS.items()}
    tried = [
        _calibrate_channel(ws, recording_id, c, config, contact_frames)
        for c in sorted(CHANNELS.values())
        if c < rec.channels
    ]

    def rank(r: RecordingCalibration) -> tuple[int, int, int]:
        # the contact mic unless the other pairs more events: both hear a tap on the
        # gripper, the contact mic first and loudest
        return (r.estimate is not None, r.estimate.n_used if r.estimate else 0, -r.channel)

    best = max(tried, key=rank)
    others = "; ".join(
        f"{names[r.channel]}: "
        + (r.error if r.error else f"{r.estimate.n_used if r.estimate else 0} events used")
        for r in tried
        if r is not best
    )
    note = f"auto: {names[best.channel]}" + (f" (tried {others})" if others else "")
    return replace(best, channel_note=note)


def _calibrate_channel(
    ws: Workspace,
    recording_id: str,
    channel: int,
    config: CalibrationConfig,
    contact_frames: tuple[int, ...] | None,
) -> RecordingCalibration:
    """Calibrate one recording on one audio ``channel``: taps heard, contact frames seen
    (or given), pairing and the robust offset; a failure is returned in ``error``.

    Raises:
        ConfigError: when the contact frames are outside the recording.
    """
    rec = ws.recording(recording_id)
    frame_times = ws.frame_times_s(recording_id)
    period = (
        float(np.median(np.diff(frame_times)))
        if len(frame_times) > 1
        else 1 / float(rec.frame_rate)
    )
    audio = np.asarray(ws.audio(recording_id)[:, channel], np.float64)
    detection = detect_events(audio, rec.sample_rate_hz, config.taps)
    taps = list(detection.taps)
    tap_t = np.array([rec.audio_start_s + t.sample / rec.sample_rate_hz for t in taps], np.float64)
    method = "manual-contact-frames" if contact_frames else "tap-onset+motion-stop"
    base = _audio_result(rec, channel, period, detection, method)
    unpaired = tuple(
        TapPair(i, t, float(tap_t[i]), None, None, None, False, "no contact frame paired")
        for i, t in enumerate(taps)
    )
    if not taps:
        why = (
            f" ({len(detection.rejected)} sustained sounds rejected)" if detection.rejected else ""
        )
        return replace(base, error=f"no taps found in the audio{why}")
    if len(taps) < config.min_taps:
        return replace(
            base,
            pairs=unpaired,
            error=f"only {len(taps)} tap(s) in the audio (need {config.min_taps})",
        )
    windows = _frame_windows(tap_t, frame_times, config)
    if contact_frames:
        events = _given_events(contact_frames, len(frame_times))
    else:
        events, motion = _motion_stop_events(ws, recording_id, windows, frame_times, config)
        base = replace(base, motion=motion)
    cands = _candidates(tap_t, events, frame_times, config.max_abs_offset_s)
    try:
        _offset, choice, runner_up = pair_events(
            tap_t, [frame_times[c] for c in cands], period, config
        )
    except CalibrationError as err:
        return replace(base, pairs=unpaired, error=err.message)
    pairs = [
        unpaired[i] if j is None else _pair(unpaired[i], int(c[j]), frame_times)
        for i, (c, j) in enumerate(zip(cands, choice, strict=True))
    ]
    try:
        estimate, pairs = estimate_offset(pairs, period, config)
    except CalibrationError as err:
        return replace(base, pairs=tuple(pairs), error=err.message)
    return replace(
        base,
        pairs=tuple(pairs),
        estimate=estimate,
        runner_up_offset_s=runner_up,
        warning=_runner_up_warning(tap_t, cands, frame_times, period, estimate, runner_up, config),
    )


def _audio_result(
    rec: Recording, channel: int, period_s: float, detection: Detection, method: str
) -> RecordingCalibration:
    """The result of the audio alone: no pairs, no motion, no estimate yet.

    Its envelope for the plot is the detector's own, every 5th value (5 ms): plenty to draw.
    """
    rate = rec.sample_rate_hz
    step = 5
    env_t = rec.audio_start_s + (np.arange(0, len(detection.envelope_db), step) + 0.5) * (
        detection.hop / rate
    )
    return RecordingCalibration(
        rec.recording_id,
        rate,
        period_s,
        (),
        None,
        method,
        _no_motion(),
        env_t,
        detection.envelope_db[::step],
        channel=channel,
        rejected=detection.rejected,
        threshold_db=detection.threshold_db[::step],
    )


def _given_events(contact_frames: tuple[int, ...], n_frames: int) -> np.ndarray:
    """``(m,) int64`` the contact frames given by hand, in order.

    Raises:
        ConfigError: when one is outside the recording's ``n_frames``.
    """
    bad = [f for f in contact_frames if not 0 <= f < n_frames]
    if bad:
        raise ConfigError(f"--contact-frames {bad} outside the recording's {n_frames} frames")
    return np.array(sorted(contact_frames), np.int64)


def _motion_stop_events(
    ws: Workspace,
    recording_id: str,
    windows: list[tuple[int, int]],
    frame_times: np.ndarray,
    config: CalibrationConfig,
) -> tuple[np.ndarray, MotionTrace]:
    """``((m,) int64 frames where motion stops, the motion curve)`` over the taps'
    ``windows``, decoding only those frames."""
    energy, area = decode_motion(ws, recording_id, _merge(windows), config.visual)
    idx = np.array(sorted(energy), np.int64)
    motion = MotionTrace(idx, frame_times[idx], np.array([energy[i] for i in idx]))
    found: set[int] = set()
    for lo, hi in windows:
        frames = np.arange(lo, hi)
        m = np.array([energy.get(int(f), np.nan) for f in frames])
        a = np.array([area.get(int(f), np.nan) for f in frames])
        found.update(int(frames[k]) for k in motion_stops(m, a, config.visual))
    return np.array(sorted(found), np.int64), motion


def _candidates(
    tap_t: np.ndarray, events: np.ndarray, frame_times: np.ndarray, max_abs_offset_s: float
) -> list[np.ndarray]:
    """Per tap, the event frames within ``max_abs_offset_s`` of its onset."""
    if not len(events):
        return [events for _ in tap_t]
    return [events[np.abs(t - frame_times[events]) <= max_abs_offset_s] for t in tap_t]


def _pair(unpaired: TapPair, frame: int, frame_times: np.ndarray) -> TapPair:
    """Tap ``unpaired`` paired with contact ``frame``."""
    v = float(frame_times[frame])
    return TapPair(
        unpaired.tap_index,
        unpaired.tap,
        unpaired.audio_time_s,
        frame,
        v,
        float(unpaired.audio_time_s - v),
        False,
    )


def _runner_up_warning(
    tap_t: np.ndarray,
    cands: list[np.ndarray],
    frame_times: np.ndarray,
    period_s: float,
    estimate: OffsetEstimate,
    runner_up: float | None,
    config: CalibrationConfig,
) -> str:
    """A warning when the runner-up offset explains as many taps as the estimate, else "".

    The earlier stop was then taken as the contact (the other is a retracting finger's
    stop), which a steady rhythm can fool.
    """
    if runner_up is None:
        return ""
    backing = sum(
        1
        for t, c in zip(tap_t, cands, strict=True)
        if len(c)
        and np.min(np.abs(t - frame_times[c] - runner_up))
        <= config.pair_tolerance_frames * period_s
    )
    if backing < estimate.n_used:
        return ""
    return (
        f"offset {1e3 * runner_up:+.1f} ms explains as many taps; the earlier "
        "stop of motion was taken as the contact (check the plot; tap at irregular "
        "intervals, or give --roi / --contact-frames)"
    )


# ----------------------------------------------------------------------------- a run


@dataclass(frozen=True)
class CalibrationResult:
    """What :func:`calibrate_latency` wrote.

    Attributes:
        path, plot_path: ``calibration.json`` and its PNG.
        estimate: the pooled offset of every used tap.
        recordings: each recording's own result (failed ones carry ``error``).
        document: the JSON document written.
    """

    path: Path | str
    plot_path: Path | str | None
    estimate: OffsetEstimate
    image_latency_s: float
    audio_latency_s: float
    recordings: tuple[RecordingCalibration, ...]
    document: dict[str, Any]

    @property
    def audio_video_offset_s(self) -> float:
        return self.estimate.offset_s


def _tap_rows(result: RecordingCalibration) -> list[dict[str, Any]]:
    rows = []
    for p in result.pairs:
        rows.append(
            {
                "recording_id": result.recording_id,
                "tap_index": p.tap_index,
                "audio_sample": p.tap.sample,
                "audio_time_s": p.audio_time_s,
                "peak": p.tap.peak,
                "snr_db": p.tap.snr_db,
                "hits": p.tap.hits,
                "clipped": p.tap.clipped,
                "duration_s": p.tap.duration_s,
                "crest_db": p.tap.crest_db,
                "contact_frame": p.contact_frame,
                "video_time_s": p.video_time_s,
                "offset_s": p.offset_s,
                "used": p.used,
                "reason": p.reason,
            }
        )
    return rows


def _estimate_json(e: OffsetEstimate) -> dict[str, Any]:
    return {
        "offset_s": e.offset_s,
        "spread_s": e.spread_s,
        "std_s": e.std_s,
        "min_s": e.min_s,
        "max_s": e.max_s,
        "n_used": e.n_used,
    }


def _summary(r: RecordingCalibration) -> dict[str, Any]:
    """Events found, paired and used, and the dropped ones by reason."""
    return {
        "found": len(r.pairs),
        "paired": sum(p.offset_s is not None for p in r.pairs),
        "used": sum(p.used for p in r.pairs),
        "rejected_hits": len(r.rejected),
        "dropped": r.dropped,
    }


def summary_line(r: RecordingCalibration) -> str:
    """``"N events found, P paired, U used; dropped: ..."`` for one recording."""
    s = _summary(r)
    dropped = ", ".join(f"{n} {why}" for why, n in s["dropped"].items())
    return f"{s['found']} events found, {s['paired']} paired, {s['used']} used" + (
        f"; dropped: {dropped}" if dropped else ""
    )


def calibration_document(
    results: list[RecordingCalibration],
    config: CalibrationConfig,
    plot_name: str | None,
    cameras: dict[str, dict[str, Any]] | None = None,
) -> tuple[dict[str, Any], OffsetEstimate]:
    """The ``calibration.json`` document of per-recording results.

    ``cameras``: ``{recording_id: {"model", "serial"}}``; the document records those of
    the recordings in the estimate, the cameras the offset holds for.

    Raises:
        CalibrationError: when no recording gave an estimate.
    """
    ok = [r for r in results if r.estimate is not None]
    if not ok:
        reasons = "; ".join(f"{r.recording_id}: {r.error}" for r in results) or "no recordings"
        raise CalibrationError(f"no recording gave a calibration ({reasons})")
    used = np.array(
        [p.offset_s for r in ok for p in r.pairs if p.used and p.offset_s is not None], np.float64
    )
    pooled = robust_estimate(used)
    taps = [row for r in results for row in _tap_rows(r)]
    doc: dict[str, Any] = {
        "format_version": FORMAT_VERSION,
        "kind": "maniwav-calibration",
        "tool": tool_record(),
        "audio_video_offset_s": pooled.offset_s,
        "image_latency_s": config.image_latency_s,
        "audio_latency_s": config.image_latency_s + pooled.offset_s,
        "method": ok[0].method if len({r.method for r in ok}) == 1 else "mixed",
        "spread_s": pooled.spread_s,
        "std_s": pooled.std_s,
        "n_taps": len(taps),
        "n_used": pooled.n_used,
        "recording_ids": [r.recording_id for r in ok],
        "cameras": _distinct(
            [(cameras or {}).get(r.recording_id, {"model": None, "serial": None}) for r in ok]
        ),
        "recordings": [
            {
                "recording_id": r.recording_id,
                "status": "used" if r.estimate is not None else "skipped",
                "reason": r.error or "",
                "n_taps": len(r.pairs),
                "channel": r.channel,
                "channel_choice": r.channel_note,
                "summary": _summary(r),
                "estimate": None if r.estimate is None else _estimate_json(r.estimate),
                "runner_up_offset_s": r.runner_up_offset_s,
                "warning": r.warning,
            }
            for r in results
        ],
        "taps": taps,
        "outliers": [
            {
                "recording_id": row["recording_id"],
                "tap_index": row["tap_index"],
                "offset_s": row["offset_s"],
                "reason": row["reason"],
            }
            for row in taps
            if not row["used"] and any(r.recording_id == row["recording_id"] for r in ok)
        ],
        "channel": ok[0].channel,
        "config": {
            "max_abs_offset_s": config.max_abs_offset_s,
            "min_taps": config.min_taps,
            "outlier_frames": config.outlier_frames,
            "pair_tolerance_frames": config.pair_tolerance_frames,
            "roi": list(config.visual.roi) if config.visual.roi else None,
            "tap_threshold_db": config.taps.threshold_db,
            "min_gap_s": config.taps.min_gap_s,
        },
        "plot": plot_name,
    }
    validate(doc, "calibration")
    return doc, pooled


def _distinct(cameras: list[dict[str, Any]]) -> list[dict[str, Any]]:
    out: list[dict[str, Any]] = []
    for camera in cameras:
        if camera not in out:
            out.append(camera)
    return out


@contextlib.contextmanager
def open_source(
    workspace: str | Path | Location | Workspace, progress: ProgressCallback = no_progress
) -> Iterator[tuple[Workspace, bool]]:
    """``(opened, given)`` for ``workspace``: the workspace itself (``given``), or a
    temporary one ingested from an MP4.

    Raises:
        WorkspaceError: when ``workspace`` is a folder that is not a workspace.
        InputError / MediaError: when the MP4 cannot be ingested.
    """
    from maniwav_data.ingestion import ingest  # ingest pulls in probing; not needed for a workspace

    if isinstance(workspace, Workspace):
        yield workspace, True
        return
    path = Location.of(workspace)
    if path.exists(MANIFEST):
        yield Workspace.open(path), True
        return
    info = path.info()
    kind = None if info is None else str(info.get("type"))
    if kind is None:
        raise InputError("no such recording or workspace", path)
    if kind == "directory":  # a folder (or prefix) that is not a workspace
        raise WorkspaceError(
            "neither a workspace nor a recording; give an MP4 or run `maniwav ingest` first",
            path,
        )
    with tempfile.TemporaryDirectory(prefix="maniwav-calibrate-") as tmp:
        built = Location(Path(tmp) / "ws")
        ingest([path.path], built, workers=1, progress=progress)
        ws = Workspace.open(built)
        if not ws.recordings():
            failed = ws.failed()
            reason = failed[0].get("error") if failed else "no recording found"
            raise CalibrationError(f"cannot read the recording ({reason})", path)
        yield ws, False


def calibrate_latency(
    workspace: str | Path | Location | Workspace,
    output: str | Path | Location | None = None,
    config: CalibrationConfig | None = None,
    recordings: list[str] | None = None,
    contact_frames: tuple[int, ...] | None = None,
    workers: int | None = None,
    plot: bool = True,
    progress: ProgressCallback = no_progress,
    executor: ExecutorConfig | Executor | None = None,
) -> CalibrationResult:
    """Calibrate the audio-video offset from taps and write ``calibration.json`` (+ PNG).

    Args:
        workspace: a workspace (a folder, a URL or an opened :class:`Workspace`), or one
            MP4 recording (ingested into a temporary workspace).
        output: the JSON to write; default ``WORKSPACE/calibration.json`` for a workspace,
            ``./calibration.json`` for a recording. The PNG goes beside it.
        recordings: the recordings to calibrate (default: every ok recording; those
            without enough taps are skipped and listed).
        contact_frames: contact frames given by hand, for a single recording.
        workers: processes for several recordings (default one per core).
        executor: run the per-recording tasks on another backend (a Dask cluster), as
            :func:`maniwav_data.execution.executor.run_tasks` takes it.

    Raises:
        CalibrationError: when no recording gives a trustworthy estimate (no taps, too
            few, ambiguous pairing); nothing is written then.
        ConfigError: on bad options (channel, ROI, contact frames for several recordings).
    """
    cfg = config or CalibrationConfig()
    _check_config(cfg)
    # given_workspace: a workspace was given (not an MP4 ingested into a temporary one)
    with open_source(workspace, progress) as (ws, given_workspace):
        ids = _chosen_recordings(ws, recordings, contact_frames)
        if output is None and given_workspace:  # written through the opened workspace
            out_dir, out_name = ws.location, CALIBRATION_FILE
        else:
            out_dir, out_name = parent_and_name(output or Path(CALIBRATION_FILE))
        out_path = out_dir.child(out_name)
        ordered = _calibrate_each(ws, ids, cfg, contact_frames, workers, executor, progress)
        plot_name = str(Path(out_name).with_suffix(PLOT_SUFFIX)) if plot else None
        cameras = {rid: camera_of(ws.record(rid)) for rid in ids}
        doc, pooled = _document_or_failed_plot(ordered, cfg, plot_name, cameras, out_dir, out_name)
        plot_path = None
        if plot_name is not None:
            plot_path = _draw(out_dir, plot_name, ordered, pooled)
        _refuse_non_finite(doc, out_path)
        out_dir.write_json(out_name, doc)
    return CalibrationResult(
        path=out_path.path,
        plot_path=plot_path,
        estimate=pooled,
        image_latency_s=cfg.image_latency_s,
        audio_latency_s=cfg.image_latency_s + pooled.offset_s,
        recordings=tuple(ordered),
        document=doc,
    )


def _check_config(cfg: CalibrationConfig) -> None:
    """Refuse options no calibration can use, before any work.

    Raises:
        ConfigError: naming the option.
    """
    if cfg.min_taps < 1:
        raise ConfigError(f"--min-taps must be at least 1, got {cfg.min_taps}")
    if cfg.max_abs_offset_s <= 0:
        raise ConfigError(f"--max-offset must be positive, got {cfg.max_abs_offset_s}")
    cfg.check()


def _chosen_recordings(
    ws: Workspace, recordings: list[str] | None, contact_frames: tuple[int, ...] | None
) -> list[str]:
    """The ids to calibrate: ``recordings``, else every ok recording of ``ws``.

    Raises:
        WorkspaceError: an unknown or failed id, before any work.
        CalibrationError: no recordings. ConfigError: contact frames for several.
    """
    ids = recordings or [r.recording_id for r in ws.recordings()]
    for rid in ids:
        ws.recording(rid)
    if not ids:
        raise CalibrationError("the workspace has no recordings to calibrate", ws.location)
    if contact_frames and len(ids) != 1:
        raise ConfigError("--contact-frames applies to one recording; choose it with --recording")
    return ids


def _calibrate_each(
    ws: Workspace,
    ids: list[str],
    cfg: CalibrationConfig,
    contact_frames: tuple[int, ...] | None,
    workers: int | None,
    executor: ExecutorConfig | Executor | None,
    progress: ProgressCallback,
) -> list[RecordingCalibration]:
    """Each recording's result, in the order of ``ids``; one that fails with a
    :class:`ManiwavError` gives a result carrying the error (a recording without taps is
    skipped, not failed: the summary lists it).

    Raises:
        ConfigError: a recording's (a bad channel or ROI applies to the whole run).
    """
    tasks = [(rid, (ws, rid, cfg, contact_frames)) for rid in ids]
    results: dict[str, RecordingCalibration] = {}
    for done, outcome in enumerate(
        run_tasks(calibrate_recording, tasks, workers, executor=executor), 1
    ):
        if isinstance(outcome.error, ConfigError):
            raise outcome.error
        if outcome.error is not None:
            if not isinstance(outcome.error, ManiwavError):
                raise outcome.error
            results[outcome.key] = _failed_result(outcome.key, outcome.error.message)
        else:
            assert outcome.value is not None
            results[outcome.key] = outcome.value
        progress(ProgressEvent("calibrate", done, len(tasks), item=outcome.key))
    return [results[rid] for rid in ids]


def _document_or_failed_plot(
    results: list[RecordingCalibration],
    cfg: CalibrationConfig,
    plot_name: str | None,
    cameras: dict[str, dict[str, Any]],
    out_dir: Location,
    out_name: str,
) -> tuple[dict[str, Any], OffsetEstimate]:
    """:func:`calibration_document` of ``results``; when none gives a calibration (and a
    plot is wanted) the diagnostic plot is drawn and the error says where.

    Raises:
        CalibrationError: when no recording gave an estimate.
    """
    try:
        return calibration_document(results, cfg, plot_name, cameras)
    except CalibrationError as err:
        if plot_name is None:
            raise
        # no calibration is written, but the picture of what was heard and seen is, under
        # a name of its own: a calibration kept from an earlier run names its own plot
        failed_name = str(Path(out_name).with_suffix(FAILED_PLOT_SUFFIX))
        _draw(out_dir, failed_name, results, None)
        raise CalibrationError(
            f"{err.message}; diagnostic plot (envelope with the threshold, events, motion) "
            f"at {out_dir.child(failed_name)}: try a lower --threshold-db, a --roi around "
            "the microphone, or --contact-frames",
            err.path,
        ) from None


def _refuse_non_finite(doc: dict[str, Any], path: Where) -> None:
    """A NaN or infinity would be written as ``NaN``/``Infinity``, which is not JSON."""
    import json

    try:
        json.dumps(doc, allow_nan=False)
    except ValueError:
        raise CalibrationError(
            "the calibration holds a value that is not a finite number; nothing written", path
        ) from None


def _draw(
    out_dir: Location,
    plot_name: str,
    results: list[RecordingCalibration],
    pooled: OffsetEstimate | None,
) -> Path | str:
    from .plot import write_plot  # matplotlib only when drawing

    with out_dir.output(plot_name) as tmp:
        write_plot(tmp, results, pooled)
    return (out_dir / plot_name).path


def _no_motion() -> MotionTrace:
    """The motion curve of a result whose video was not decoded."""
    return MotionTrace(np.zeros(0, np.int64), np.zeros(0), np.zeros(0))


def _failed_result(recording_id: str, message: str) -> RecordingCalibration:
    return RecordingCalibration(
        recording_id,
        0,
        0.0,
        (),
        None,
        "tap-onset+motion-stop",
        _no_motion(),
        np.zeros(0),
        np.zeros(0),
        message,
    )
