"""Gripper finger tags: UMI's ArUco detection, fisheye camera model and gripper width.

Modules: :mod:`.config` (UMI's tag dictionary, ids and sizes), :mod:`.fisheye` (UMI's GoPro
camera model), :mod:`.detect` (per-frame tag poses), :mod:`.width` (gripper width as UMI
computes it), :mod:`.gripper_range` (a gripper's calibrated range), :mod:`.store` (the
stored detections), :mod:`.plan` (a demo's widths from them), :mod:`.run` (``maniwav
detect-tags``). Everything that needs OpenCV (``opencv-python-headless``) imports it when
called.

The names below are what the other stages use (split, export and report read the widths
and detections through them, never through the modules). They are imported on first use,
as the root package's are: importing ``maniwav_data.tags`` (or one of its light modules,
such as :mod:`.config`) loads neither the workspace, zarr nor PyAV.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

# public name -> the module that defines it
_PUBLIC = {
    "GRIPPER_DETECTION_THRESHOLD": ".config",
    "checked_range": ".gripper_range",
    "demo_widths": ".plan",
    "detections_from_umi": ".plan",
    "TagReader": ".store",
    "gripper_probabilities": ".width",
    "gripper_width_m": ".width",
}

__all__ = [
    "GRIPPER_DETECTION_THRESHOLD",
    "TagReader",
    "checked_range",
    "demo_widths",
    "detections_from_umi",
    "gripper_probabilities",
    "gripper_width_m",
]

if TYPE_CHECKING:
    from .config import GRIPPER_DETECTION_THRESHOLD
    from .gripper_range import checked_range
    from .plan import demo_widths, detections_from_umi
    from .store import TagReader
    from .width import gripper_probabilities, gripper_width_m


def __getattr__(name: str) -> Any:
    # on first use only: sys.modules caches the module, so a lookup is cheap after that
    module = _PUBLIC.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(module, __name__), name)
