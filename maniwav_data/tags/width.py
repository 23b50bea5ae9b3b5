"""Gripper width per frame from the finger tags, as UMI computes it.

:func:`gripper_width_m` is UMI's ``get_gripper_width`` (``umi/common/cv_util.py``) over all
frames at once: a tag counts only when its depth is within ``nominal_z +- z_tolerance``
(anything else is a misdetection); with both finger tags the width is ``x_right - x_left``
(camera frame), with one it is twice that tag's ``|x|`` (UMI assumes the fingers are
symmetric about the camera axis), with none there is no width (NaN, never a guess).

:func:`identify_gripper` is UMI's gripper hardware identification (stage 3 of
``06_generate_dataset_plan.py``, also ``calibrate_gripper_range.py``): gripper ``g`` has
tags ``6g, 6g + 1``; its probability is the smaller detection rate of the two, and the
most probable gripper is taken when that is at least 0.8.

:func:`calibrated_widths` is what UMI's plan step makes of them: raw widths mapped through
the gripper range (``get_gripper_calibration_interpolator``: ``min_width`` becomes 0), then
linearly interpolated in time over frames without a width (``get_interp1d``, holding the
first/last value beyond the ends).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import (
    GRIPPER_DETECTION_THRESHOLD,
    NOMINAL_Z_M,
    TAGS_PER_GRIPPER,
    Z_TOLERANCE_M,
    finger_tag_ids,
)
from .detect import TagDetections


@dataclass(frozen=True)
class WidthTrack:
    """Raw finger-tag width per frame.

    Attributes:
        width_m: ``(n,) float64``, NaN where neither tag gives a width.
        n_tags: ``(n,) int8``: 2 both tags, 1 one tag (width assumes symmetry), 0 none.
    """

    width_m: np.ndarray
    n_tags: np.ndarray


def _tag_x(det: TagDetections, tag_id: int, nominal_z: float, z_tolerance: float) -> np.ndarray:
    col = det.column(tag_id)
    if col is None:
        return np.full(det.n_frames, np.nan)
    tvec = det.tvec[:, col]
    z = tvec[:, -1]
    ok = det.detected[:, col] & (z > nominal_z - z_tolerance) & (z < nominal_z + z_tolerance)
    return np.where(ok, tvec[:, 0], np.nan)


def gripper_width_m(
    det: TagDetections,
    left_id: int,
    right_id: int,
    nominal_z: float = NOMINAL_Z_M,
    z_tolerance: float = Z_TOLERANCE_M,
) -> WidthTrack:
    """UMI's ``get_gripper_width`` at every frame (see the module docstring)."""
    left = _tag_x(det, left_id, nominal_z, z_tolerance)
    right = _tag_x(det, right_id, nominal_z, z_tolerance)
    has_l, has_r = ~np.isnan(left), ~np.isnan(right)
    width = np.full(det.n_frames, np.nan)
    both = has_l & has_r
    width[both] = right[both] - left[both]
    only_l = has_l & ~has_r
    width[only_l] = np.abs(left[only_l]) * 2
    only_r = has_r & ~has_l
    width[only_r] = np.abs(right[only_r]) * 2
    return WidthTrack(width_m=width, n_tags=(has_l.astype(np.int8) + has_r.astype(np.int8)))


@dataclass(frozen=True)
class GripperIdentity:
    """Which UMI gripper a recording shows, and how often both its finger tags were seen."""

    gripper_id: int
    left_finger_tag_id: int
    right_finger_tag_id: int
    probability: float


def gripper_probabilities(det: TagDetections) -> dict[int, float]:
    """UMI's per-gripper probability: min of its two finger tags' detection rates (> 0 only)."""
    if det.tag_ids.size == 0:
        return {}
    out = {}
    for gid in range(int(det.tag_ids.max()) // TAGS_PER_GRIPPER + 1):
        left, right = finger_tag_ids(gid)
        p = min(det.detection_rate(left), det.detection_rate(right))
        if p > 0:
            out[gid] = p
    return out


def identify_gripper(
    det: TagDetections, threshold: float = GRIPPER_DETECTION_THRESHOLD
) -> tuple[GripperIdentity | None, str]:
    """The gripper of ``det`` and "" , or None and why not (for diagnostics)."""
    probs = gripper_probabilities(det)
    if not probs:
        return None, "no gripper finger tag pair detected in any frame"
    # UMI sorts by probability and takes the last: ties go to the higher gripper id
    gid, p = sorted(probs.items(), key=lambda kv: kv[1])[-1]
    if p < threshold:
        return None, (
            f"finger tags of gripper {gid} detected in only {p:.0%} of frames "
            f"(UMI needs {threshold:.0%})"
        )
    left, right = finger_tag_ids(gid)
    return GripperIdentity(gid, left, right, p), ""


def calibrated_widths(
    time_s: np.ndarray,
    raw_width_m: np.ndarray,
    min_width_m: float,
    max_width_m: float,
    at_time_s: np.ndarray,
) -> np.ndarray:
    """UMI's plan-step widths at ``at_time_s``: calibrated, then interpolated over time.

    ``raw_width_m`` ``(n,)`` at ``time_s`` (NaN = no width); returns ``(m,)``, all NaN when
    no frame has a width.
    """
    ok = ~np.isnan(raw_width_m)
    if not ok.any():
        return np.full(len(at_time_s), np.nan)
    lo, hi = min(min_width_m, max_width_m), max(min_width_m, max_width_m)
    if hi > lo:
        # get_interp1d([min, max], [0, max - min]): linear, held constant outside
        cal = np.clip(raw_width_m[ok], lo, hi) - lo
    else:
        cal = np.zeros(int(ok.sum()))
    t = np.asarray(time_s, np.float64)[ok]
    return np.interp(np.asarray(at_time_s, np.float64), t, cal)
