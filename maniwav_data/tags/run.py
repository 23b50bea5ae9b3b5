"""The ``detect-tags`` stage: tag poses of every recording, and gripper ranges.

A pure task per recording (:func:`detect_recording`): decode its frames (at ``scale`` of
the video size; the intrinsics follow), detect and localise the tags, write
``tags/<recording_id>.npz``; for a ``gripper_calibration`` recording also the gripper range
``tags/gripper_range/<recording_id>.json``. :func:`detect_tags` runs the tasks on the
executor (one per recording, in parallel) and collects per-recording summaries; a failed
recording does not stop the others.
"""

from __future__ import annotations

import traceback
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from maniwav_data.config.tags import DetectConfig
from maniwav_data.errors import CalibrationError, ConfigError, ManiwavError
from maniwav_data.execution.executor import Executor, ExecutorConfig, TaskOutcome, run_tasks
from maniwav_data.media.frames import FrameRequest, iter_frames
from maniwav_data.progress import ProgressCallback, ProgressEvent, no_progress
from maniwav_data.store.location import Location
from maniwav_data.store.schema import parse_json, validate
from maniwav_data.store.workspace import Workspace

from .config import TagConfig
from .detect import TagDetections, TagDetector, collect
from .fisheye import FisheyeIntrinsics, read_umi_intrinsics, umi_gopro_intrinsics
from .gripper_range import calibrate_gripper_range, range_rel
from .store import base_meta, encode, read_tags, source_fingerprint, tags_rel
from .width import gripper_width_m, identify_gripper


@dataclass(frozen=True)
class RecordingTags:
    """What one recording's task did.

    Attributes:
        skipped: detections were already there for the same source and options.
        detection_rate: per tag id.
        gripper_id: identified gripper, None with ``reason``.
        frames_without_width: frames of that gripper with no width (NaN).
        gripper_range: ``(min_width, max_width)`` for a calibration recording.
        error: why it failed, "" when it did not.
        traceback: the failure's traceback, as the worker raised it ("" when it did not
            fail); for ``--debug``, not part of :meth:`to_json`.
    """

    recording_id: str
    role: str
    n_frames: int = 0
    skipped: bool = False
    detection_rate: dict[int, float] | None = None
    gripper_id: int | None = None
    reason: str = ""
    frames_without_width: int = 0
    gripper_range: tuple[float, float] | None = None
    error: str = ""
    traceback: str = field(default="", repr=False, compare=False)

    def to_json(self) -> dict[str, Any]:
        """The summary as the CLI's ``--json`` prints it."""
        return {
            "recording_id": self.recording_id,
            "role": self.role,
            "n_frames": self.n_frames,
            "skipped": self.skipped,
            "detection_rate": {str(k): v for k, v in (self.detection_rate or {}).items()},
            "gripper_id": self.gripper_id,
            "reason": self.reason,
            "frames_without_width": self.frames_without_width,
            "gripper_range_m": list(self.gripper_range) if self.gripper_range else None,
            "error": self.error,
        }


def _even(x: float) -> int:
    return max(2, round(x / 2) * 2)


def _intrinsics(config: DetectConfig) -> FisheyeIntrinsics:
    return read_umi_intrinsics(config.intrinsics) if config.intrinsics else umi_gopro_intrinsics()


def detect_recording(
    workspace: Workspace | Location | str | Path, recording_id: str, config: DetectConfig
) -> RecordingTags:
    """Detect the tags of one recording and write its files (the per-recording task; the
    opened workspace pickles to a worker without its open arrays; a folder is opened)."""
    ws = Workspace.of(workspace)
    rec = ws.recording(recording_id)
    fingerprint = source_fingerprint(rec.raw)
    size = (
        None
        if config.scale == 1
        else (_even(rec.width * config.scale), _even(rec.height * config.scale))
    )
    out_w, out_h = size or (rec.width, rec.height)
    intr = _intrinsics(config).at_resolution(out_w, out_h)
    rel = tags_rel(recording_id)
    if not config.force and ws.location.exists(rel):
        try:
            det, meta = read_tags(ws, recording_id, current=False)
        except ManiwavError:
            meta = None  # damaged: detect again
        if (
            meta is not None
            and meta.get("source_fingerprint") == fingerprint
            and meta["intrinsics"] == intr.to_json()
            and meta.get("mask_mirrors") == config.mask_mirrors
            and det.n_frames == rec.n_frames
        ):
            summary = _summary(ws, rec.role, meta, skipped=True)
            if rec.role == "gripper_calibration" and not ws.location.exists(
                range_rel(recording_id)
            ):
                # an earlier calibration failed (or its file was lost): the detections are
                # current, so compute it from them again rather than report success without one
                summary = _write_range(ws, rec.recording_id, rec.session_id, det, summary)
            return summary
    detector = TagDetector(TagConfig(), intr, mask_mirrors=config.mask_mirrors)
    pts, _tb = ws.frame_pts(recording_id)
    time_s = ws.frame_times_s(recording_id)
    decoded = 0

    def count(_i: int) -> None:
        nonlocal decoded
        decoded += 1

    request = FrameRequest(size=size, threads=1)
    det = collect(iter_frames(rec, pts, 0, len(pts), request), time_s, detector, count)
    meta = base_meta(det, recording_id)
    meta["source_fingerprint"] = fingerprint
    meta["n_decoded"] = decoded
    meta["mask_mirrors"] = config.mask_mirrors
    meta["gripper"] = _gripper_meta(det)
    ws.location.write_bytes(rel, encode(det, meta))
    summary = _summary(ws, rec.role, meta, skipped=False)
    if rec.role == "gripper_calibration":
        summary = _write_range(ws, rec.recording_id, rec.session_id, det, summary)
    return summary


def _gripper_meta(det: TagDetections) -> dict[str, Any]:
    who, why = identify_gripper(det)
    if who is None:
        return {"gripper_id": None, "reason": why}
    track = gripper_width_m(det, who.left_finger_tag_id, who.right_finger_tag_id)
    has = ~np.isnan(track.width_m)
    return {
        "gripper_id": who.gripper_id,
        "left_finger_tag_id": who.left_finger_tag_id,
        "right_finger_tag_id": who.right_finger_tag_id,
        "probability": who.probability,
        "reason": "",
        "frames_with_width": int(has.sum()),
        "frames_with_both_tags": int((track.n_tags == 2).sum()),
        "frames_without_width": int((~has).sum()),
    }


def _summary(ws: Workspace, role: str, meta: dict[str, Any], skipped: bool) -> RecordingTags:
    g = meta["gripper"]
    out = RecordingTags(
        recording_id=meta["recording_id"],
        role=role,
        n_frames=int(meta["n_frames"]),
        skipped=skipped,
        detection_rate={int(k): float(v) for k, v in meta["detection_rate"].items()},
        gripper_id=g.get("gripper_id"),
        reason=g.get("reason", ""),
        frames_without_width=int(g.get("frames_without_width", meta["n_frames"])),
    )
    if (
        skipped
        and role == "gripper_calibration"
        and ws.location.exists(range_rel(out.recording_id))
    ):
        doc = parse_json(ws.location.read_bytes(range_rel(out.recording_id)), "gripper_range")
        out = replace(out, gripper_range=(float(doc["min_width"]), float(doc["max_width"])))
    return out


def _write_range(
    ws: Workspace, rid: str, sid: str, det: TagDetections, summary: RecordingTags
) -> RecordingTags:
    rel = range_rel(rid)
    try:
        rng = calibrate_gripper_range(det)
    except CalibrationError as err:
        ws.location.remove(rel)  # a stale range must not outlive a failed calibration
        return replace(summary, error=err.message)
    serial = (ws.record(rid).get("camera") or {}).get("serial")
    doc = rng.to_json(rid, sid, serial)
    validate(doc, "gripper_range")
    ws.location.write_json(rel, doc)
    return replace(summary, gripper_range=(rng.min_width, rng.max_width))


def detect_tags(
    workspace: str | Path | Location | Workspace,
    recordings: Sequence[str] | None = None,
    config: DetectConfig | None = None,
    workers: int | None = None,
    progress: ProgressCallback = no_progress,
    executor: ExecutorConfig | Executor | None = None,
) -> list[RecordingTags]:
    """Detect finger tags in every ok recording (or ``recordings``) of a workspace.

    Returns one summary per recording, in id order; a recording that failed has
    ``error`` set (the others are still done).

    Raises:
        ConfigError: on a bad ``scale``; WorkspaceError: on an unknown recording id.
    """
    config = config or DetectConfig()
    if not 0.1 <= config.scale <= 1:
        raise ConfigError(f"--scale must be within 0.1..1, got {config.scale}")
    _intrinsics(config)  # a bad intrinsics file is an error before any work
    ws = Workspace.of(workspace)
    ids = list(recordings) if recordings else [r.recording_id for r in ws.recordings()]
    roles = {rid: ws.recording(rid).role for rid in ids}
    tasks = [(rid, (ws, rid, config)) for rid in ids]
    results: dict[str, RecordingTags] = {}
    with ws.lock("detect-tags"):  # it writes tags/, as ingest its arrays
        for done, outcome in enumerate(
            run_tasks(detect_recording, tasks, workers, executor=executor), 1
        ):
            _collect(outcome, roles, results)
            progress(ProgressEvent("detect-tags", done, len(tasks), item=outcome.key))
    return [results[rid] for rid in ids]


def _collect(
    outcome: TaskOutcome[RecordingTags], roles: dict[str, str], results: dict[str, RecordingTags]
) -> None:
    """Record one task's outcome in ``results``."""
    if outcome.error is not None:
        err = outcome.error
        if isinstance(err, KeyboardInterrupt):
            raise err
        # any other failure (a dead worker, an unexpected decoder or OpenCV error) is
        # this recording's, as ingest records it: the batch goes on
        why = err.one_line() if isinstance(err, ManiwavError) else f"{type(err).__name__}: {err}"
        results[outcome.key] = RecordingTags(
            outcome.key,
            roles[outcome.key],
            error=" ".join(why.split()),  # one line: OpenCV's messages end in a newline
            # a worker's exception carries its own traceback as its cause (loky, Dask)
            traceback="".join(traceback.format_exception(err)),
        )
    else:
        assert outcome.value is not None
        results[outcome.key] = outcome.value
