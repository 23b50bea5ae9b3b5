"""The report's finger-tag section: detection rates, gripper width per episode, and the
``tag_detection`` check (from ``maniwav detect-tags``; recordings without detections are
not listed and not flagged)."""

from __future__ import annotations

from typing import Any

import numpy as np

from maniwav_data.store.episodes import Episode, EpisodePoses
from maniwav_data.store.workspace import Workspace
from maniwav_data.tags import (
    GRIPPER_DETECTION_THRESHOLD,
    TagReader,
    demo_widths,
    gripper_probabilities,
    gripper_width_m,
)

from .checks import TAG_DETECTION, Finding

_FLAGGED_ROLES = ("demo", "gripper_calibration", "unknown")  # the mapping video needs no gripper


def tag_section(
    ws: Workspace, ok_ids: list[str], tags: TagReader | None = None
) -> tuple[list[dict[str, Any]], list[Finding]]:
    """Per recording with detections: its tags' detection rates and gripper; findings.
    ``tags``: the report's reader, shared with :func:`episode_gripper` (one decode each)."""
    tags = tags or TagReader(ws)
    rows: list[dict[str, Any]] = []
    findings: list[Finding] = []
    for rid in ok_ids:
        got = tags.get(rid)
        if got is None:
            continue
        det, meta = got
        g = meta["gripper"]
        role = ws.record(rid)["role"]
        probs = gripper_probabilities(det)
        best = max(probs.values()) if probs else 0.0
        rows.append(
            {
                "recording_id": rid,
                "role": role,
                "n_frames": det.n_frames,
                "detection_rate": meta["detection_rate"],
                "gripper_id": g.get("gripper_id"),
                "finger_tag_rate": best,
                "frames_without_width": g.get("frames_without_width", det.n_frames),
                "reason": g.get("reason", ""),
            }
        )
        if role in _FLAGGED_ROLES and (
            g.get("gripper_id") is None or best < GRIPPER_DETECTION_THRESHOLD
        ):
            findings.append(
                Finding(
                    TAG_DETECTION.name,
                    TAG_DETECTION.severity,
                    rid,
                    None,
                    best,
                    GRIPPER_DETECTION_THRESHOLD,
                    f"{g.get('reason') or 'finger tags rarely detected'}: it has no gripper width",
                )
            )
    return rows, findings


def episode_gripper(
    ws: Workspace, e: Episode, poses: EpisodePoses | None, tags: TagReader | None = None
) -> dict[str, Any] | None:
    """Gripper width over an episode (m): from its poses, else its recording's tags
    (``tags``: the report's reader, so a recording is decoded once for all its episodes)."""
    tags = tags or TagReader(ws)
    if poses is not None:
        width = np.asarray(poses.gripper_width_m, np.float64)
        source = "poses"
        missing = int(np.isnan(width).sum())
    elif (found := tags.get(e.recording_id)) is not None:
        det = found[0]
        rec = ws.recording(e.recording_id)
        frames = np.arange(e.start_frame, e.stop_frame)
        got = demo_widths(ws, rec, frames, None, tags=tags)
        if got is None or got.width_m is None:
            return None
        width = got.width_m
        source = "finger tags"
        gid = got.diagnostics["gripper_id"]
        raw = gripper_width_m(det, 6 * gid, 6 * gid + 1).width_m
        missing = int(np.isnan(raw[frames]).sum())  # demo_widths checked the frames
    else:
        return None
    ok = ~np.isnan(width)
    if not ok.any():
        return {"source": source, "min_m": None, "max_m": None, "mean_m": None,
                "frames_without_width": len(width)}  # fmt: skip
    return {
        "source": source,
        "min_m": float(width[ok].min()),
        "max_m": float(width[ok].max()),
        "mean_m": float(width[ok].mean()),
        "frames_without_width": missing,
    }
