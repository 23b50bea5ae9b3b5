"""Gripper width of a demo for ``split --by umi-plan``, export and report.

From UMI's ``tag_detection.pkl`` (:func:`detections_from_umi`) or, for a demo without one,
from ``maniwav detect-tags``; both go the same way, UMI's ``06_generate_dataset_plan.py``:
the demo's gripper is identified by its finger tags (both seen in >= 80% of frames, else
the demo is dropped: UMI's "invalid gripper hardware id"), the gripper range is the
session's (UMI's ``gripper_range.json`` when the session has one, else ours from its
gripper_calibration recording; matched by gripper id, else by camera serial, else the only
one), and widths are calibrated and interpolated over frames without one
(:func:`~.width.calibrated_widths`). Without any gripper range the raw tag distance is used
(UMI stops there with "Gripper calibration not found"); the diagnostics say so.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from maniwav_data.errors import InputError
from maniwav_data.store.workspace import Recording, Workspace

from .config import TagConfig
from .detect import TagDetections, TagPose, from_poses
from .fisheye import umi_gopro_intrinsics
from .gripper_range import range_rel
from .store import TagReader, tags_rel
from .width import calibrated_widths, gripper_width_m, identify_gripper


@dataclass(frozen=True)
class DemoWidths:
    """Widths of one demo at the requested frames, or why there are none.

    Attributes:
        width_m: ``(m,) float64``, None when the demo is dropped (``dropped_reason``).
        diagnostics: what the split summary reports for the demo.
    """

    width_m: np.ndarray | None
    diagnostics: dict[str, Any]
    dropped_reason: str = ""


def session_ranges(ws: Workspace, session_id: str) -> list[dict[str, Any]]:
    """Our gripper ranges of a session's calibration recordings."""
    out = []
    for rec in ws.recordings("gripper_calibration"):
        rel = range_rel(rec.recording_id)
        if rec.session_id == session_id and ws.location.exists(rel):
            out.append(ws.location.read_json(rel, "gripper_range"))
    return out


def _pick_range(
    ranges: list[dict[str, Any]], gripper_id: int, serial: str | None
) -> dict[str, Any] | None:
    by_id = [r for r in ranges if r.get("gripper_id") == gripper_id]
    if by_id:
        return by_id[0]
    by_serial = [r for r in ranges if serial and r.get("camera_serial") == serial]
    if by_serial:
        return by_serial[0]
    return ranges[0] if len(ranges) == 1 else None


def _vec(value: Any, n: int, what: str, path: str) -> np.ndarray:
    try:
        arr = np.asarray(value, np.float64).reshape(-1)
    except (TypeError, ValueError) as err:
        raise InputError(f"{what} is not numeric ({err})", path) from err
    if arr.shape != (n,):
        raise InputError(f"{what} has {arr.size} values, expected {n}", path)
    return arr


def detections_from_umi(doc: Any, path: str) -> TagDetections:
    """UMI's ``tag_detection.pkl`` content (per frame ``{frame_idx, time, tag_dict}``, one
    entry per video frame in order) as :class:`~.detect.TagDetections`.

    Raises:
        InputError: when it is not that structure.
    """
    if not isinstance(doc, list):
        raise InputError("tag detections must be a list of per-frame dicts", path)
    per_frame: dict[int, dict[int, TagPose]] = {}
    times = np.zeros(len(doc))
    for i, frame in enumerate(doc):
        if not isinstance(frame, dict) or not isinstance(frame.get("tag_dict", {}), dict):
            raise InputError(f"tag detections frame {i} is not {{frame_idx, time, tag_dict}}", path)
        try:
            times[i] = float(frame.get("time", np.nan))
        except (TypeError, ValueError) as err:
            raise InputError(f"tag detections frame {i} has a bad time ({err})", path) from err
        tags: dict[int, TagPose] = {}
        for tag_id, tag in frame.get("tag_dict", {}).items():
            ok_id = isinstance(tag_id, int | np.integer) and 0 <= int(tag_id) < 1000
            if not ok_id or not isinstance(tag, dict) or "tvec" not in tag:
                raise InputError(f"tag detections frame {i} tag {tag_id!r} is malformed", path)
            tvec = _vec(tag["tvec"], 3, f"frame {i} tag {tag_id} tvec", path)
            rvec = _vec(tag.get("rvec", np.zeros(3)), 3, f"frame {i} tag {tag_id} rvec", path)
            corners = np.full((4, 2), np.nan)
            if "corners" in tag:
                corners = _vec(tag["corners"], 8, f"frame {i} tag {tag_id} corners", path)
            tags[int(tag_id)] = TagPose(rvec, tvec, corners.reshape(4, 2))
        per_frame[i] = tags
    if np.isnan(times).any():  # UMI always writes times; without them, frames stand in
        times = np.arange(len(doc), dtype=np.float64)
    return from_poses(per_frame, times, umi_gopro_intrinsics(), TagConfig())


def demo_widths(
    ws: Workspace,
    rec: Recording,
    frames: np.ndarray,
    umi_ranges: list[dict[str, Any]] | None,
    det: TagDetections | None = None,
    source: str = "maniwav detect-tags",
    where: str | None = None,
    tags: TagReader | None = None,
) -> DemoWidths | None:
    """Widths at ``frames`` from ``det`` (default: our detections of the recording, which
    must be current: :func:`~.store.read_tags`); None when there are none (detect-tags has
    not run on it; ``tags`` decodes each recording once over many calls). ``where`` names
    ``det``'s file in errors. ``umi_ranges``: the session's UMI gripper ranges (checked:
    :func:`~.gripper_range.checked_range`); the one of the demo's gripper id is used, else
    ours of the session (:func:`session_ranges`).

    Raises:
        WorkspaceError: our detections are of an older ingest; InputError: ``frames``
            reach past the detections' frames (the detections are of another video).
    """
    if det is None:
        got = (tags or TagReader(ws)).get(rec.recording_id)
        if got is None:
            return None
        det = got[0]
        where = str(ws.location / tags_rel(rec.recording_id))
    if det.n_frames == 0:
        return None
    frames = np.asarray(frames, np.int64)
    if frames.size and (frames.min() < 0 or frames.max() >= det.n_frames):
        # clipping would repeat the last frame's width over the frames the detections lack
        raise InputError(
            f"{source} has {det.n_frames} frames, but frames "
            f"{int(frames.min())}..{int(frames.max())} of {rec.recording_id} are asked for",
            where or source,
        )
    diag: dict[str, Any] = {
        "recording_id": rec.recording_id,
        "width_source": source,
        "n_frames": det.n_frames,
        "detection_rate": {str(t): det.detection_rate(int(t)) for t in det.tag_ids.tolist()},
    }
    who, why = identify_gripper(det)
    if who is None:
        diag.update(gripper_id=None, reason=why)
        return DemoWidths(None, diag, f"gripper not identified: {why}")
    track = gripper_width_m(det, who.left_finger_tag_id, who.right_finger_tag_id)
    has = ~np.isnan(track.width_m)
    rng, from_umi, note = _demo_range(ws, rec, who.gripper_id, umi_ranges)
    diag.update(
        gripper_id=who.gripper_id,
        frames_with_both_tags=int((track.n_tags == 2).sum()),
        frames_with_one_tag=int((track.n_tags == 1).sum()),
        frames_without_width=int((~has).sum()),
        gripper_range=None
        if rng is None
        else {"min_width": float(rng["min_width"]), "max_width": float(rng["max_width"])},
        gripper_range_source=None
        if rng is None
        else ("UMI" if from_umi else "maniwav detect-tags"),
        reason=note,
    )
    lo, hi = (0.0, 0.0) if rng is None else (float(rng["min_width"]), float(rng["max_width"]))
    if rng is None:
        width = _interp_raw(det.time_s, track.width_m, det.time_s[frames])
    else:
        width = calibrated_widths(det.time_s, track.width_m, lo, hi, det.time_s[frames])
    return DemoWidths(width, diag)


def _demo_range(
    ws: Workspace, rec: Recording, gripper_id: int, umi_ranges: list[dict[str, Any]] | None
) -> tuple[dict[str, Any] | None, bool, str]:
    """``(gripper range, whether it is UMI's, note for the diagnostics)`` of a demo whose
    gripper is ``gripper_id``: UMI's of that gripper, else ours of the session, else None."""
    # by gripper id only: in a bimanual session the other gripper's range is not this one's
    umi = [r for r in umi_ranges or [] if r.get("gripper_id") == gripper_id]
    rng = umi[0] if umi else None
    note = ""
    if umi_ranges and rng is None:
        others = sorted({int(r["gripper_id"]) for r in umi_ranges})
        note = (
            f"no UMI gripper_range.json of gripper {gripper_id} "
            f"(only of gripper {', '.join(map(str, others))})"
        )
    if rng is None:
        serial = (rec.raw.get("camera") or {}).get("serial")
        rng = _pick_range(session_ranges(ws, rec.session_id), gripper_id, serial)
        if rng is not None and note:
            note += ": maniwav's range of the session's gripper_calibration recording is used"
    if rng is None:
        note = "; ".join(filter(None, [note, "no gripper range in the session: raw tag distance"]))
    return rng, bool(umi), note


def _interp_raw(time_s: np.ndarray, width: np.ndarray, at: np.ndarray) -> np.ndarray:
    ok = ~np.isnan(width)
    if not ok.any():
        return np.full(len(at), np.nan)
    return np.interp(at, time_s[ok], width[ok])
