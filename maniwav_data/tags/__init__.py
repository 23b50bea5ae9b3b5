"""Gripper finger tags: UMI's ArUco detection, fisheye camera model and gripper width.

Modules: :mod:`.config` (UMI's tag dictionary, ids and sizes), :mod:`.fisheye` (UMI's GoPro
camera model), :mod:`.detect` (per-frame tag poses), :mod:`.width` (gripper width as UMI
computes it), :mod:`.gripper_range` (a gripper's calibrated range), :mod:`.store` (the
stored detections), :mod:`.plan` (a demo's widths from them), :mod:`.run` (``maniwav
detect-tags``). Everything that needs OpenCV (``opencv-python-headless``) imports it when
called, so importing this package stays cheap.

The names below are what the other stages use (split, export and report read the widths
and detections through them, never through the modules).
"""

from .config import GRIPPER_DETECTION_THRESHOLD
from .gripper_range import checked_range
from .plan import demo_widths, detections_from_umi
from .store import TagReader
from .width import gripper_probabilities, gripper_width_m

__all__ = [
    "GRIPPER_DETECTION_THRESHOLD",
    "TagReader",
    "checked_range",
    "demo_widths",
    "detections_from_umi",
    "gripper_probabilities",
    "gripper_width_m",
]
