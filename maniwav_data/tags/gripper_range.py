"""Gripper range calibration, as UMI's ``scripts/calibrate_gripper_range.py``.

From the tag detections of a session's ``gripper_calibration`` recording (the gripper
opened and closed fully in front of the camera): the gripper is identified by its finger
tags (:func:`~.width.identify_gripper`, detection rate >= 0.8), its raw width
(:func:`~.width.gripper_width_m`) is computed at every frame, and the range is the
smallest and largest width over the frames that have one (UMI's ``nanmin``/``nanmax``).
The plan step maps ``min_width`` to a closed gripper (0) and holds widths outside the
range at its ends (:func:`~.width.calibrated_widths`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from maniwav_data.errors import CalibrationError, InputError
from maniwav_data.version import tool_record

from .config import GRIPPER_DETECTION_THRESHOLD, NOMINAL_Z_M
from .detect import TagDetections
from .width import gripper_width_m, identify_gripper

RANGE_DIR = "tags/gripper_range"
FORMAT_VERSION = 1


def range_rel(recording_id: str) -> str:
    """The workspace-relative path of a calibration recording's gripper range."""
    return f"{RANGE_DIR}/{recording_id}.json"


@dataclass(frozen=True)
class GripperRange:
    """UMI's ``gripper_range.json`` fields (widths in m)."""

    gripper_id: int
    left_finger_tag_id: int
    right_finger_tag_id: int
    min_width: float
    max_width: float
    detection_rate: float
    frames_with_width: int

    def to_json(self, recording_id: str, session_id: str, serial: str | None) -> dict[str, Any]:
        return {
            "format_version": FORMAT_VERSION,
            "kind": "maniwav-gripper-range",
            "tool": tool_record(),
            "recording_id": recording_id,
            "session_id": session_id,
            "camera_serial": serial,
            "gripper_id": self.gripper_id,
            "left_finger_tag_id": self.left_finger_tag_id,
            "right_finger_tag_id": self.right_finger_tag_id,
            "max_width": self.max_width,
            "min_width": self.min_width,
            "detection_rate": self.detection_rate,
            "frames_with_width": self.frames_with_width,
        }


def checked_range(doc: Any, where: str) -> dict[str, Any]:
    """A gripper range document (UMI's ``gripper_range.json`` or ours) whose fields the plan
    step uses are checked: an int ``gripper_id`` and finite ``min_width <= max_width``.

    Raises:
        InputError: naming ``where``, when it is not that.
    """
    if not isinstance(doc, dict):
        raise InputError("a gripper range must be a JSON object", where)
    gid = doc.get("gripper_id")
    if not isinstance(gid, int) or isinstance(gid, bool) or gid < 0:
        raise InputError(f"gripper range gripper_id must be an int >= 0, got {gid!r}", where)
    widths = {}
    for key in ("min_width", "max_width"):
        value = doc.get(key)
        if not isinstance(value, int | float) or isinstance(value, bool) or not np.isfinite(value):
            raise InputError(f"gripper range {key} must be a finite number, got {value!r}", where)
        widths[key] = float(value)
    if widths["min_width"] > widths["max_width"]:
        raise InputError(
            f"gripper range min_width {widths['min_width']} > max_width {widths['max_width']}",
            where,
        )
    return {**doc, **widths}


def calibrate_gripper_range(
    det: TagDetections,
    threshold: float = GRIPPER_DETECTION_THRESHOLD,
    nominal_z: float = NOMINAL_Z_M,
) -> GripperRange:
    """The gripper range of one calibration recording's detections.

    Raises:
        CalibrationError: when no gripper's finger tags are seen often enough (UMI exits
            with "No grippers detected!" or "Detection rate ... < threshold"), or no
            frame has a width.
    """
    who, why = identify_gripper(det, threshold)
    if who is None:
        raise CalibrationError(f"gripper range: {why}")
    track = gripper_width_m(det, who.left_finger_tag_id, who.right_finger_tag_id, nominal_z)
    ok = ~np.isnan(track.width_m)
    if not ok.any():
        raise CalibrationError(
            f"gripper range: no frame has finger tags {who.left_finger_tag_id}/"
            f"{who.right_finger_tag_id} at the nominal depth {nominal_z} m"
        )
    return GripperRange(
        gripper_id=who.gripper_id,
        left_finger_tag_id=who.left_finger_tag_id,
        right_finger_tag_id=who.right_finger_tag_id,
        min_width=float(np.nanmin(track.width_m)),
        max_width=float(np.nanmax(track.width_m)),
        detection_rate=who.probability,
        frames_with_width=int(ok.sum()),
    )
