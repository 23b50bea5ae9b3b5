"""Gripper finger tags: UMI's ArUco detection, fisheye camera model and gripper width.

Modules: :mod:`.config` (UMI's tag dictionary, ids and sizes), :mod:`.fisheye` (UMI's GoPro
camera model), :mod:`.detect` (per-frame tag poses), :mod:`.width` (gripper width as UMI
computes it), :mod:`.gripper_range` (a gripper's calibrated range), :mod:`.store` (the
stored detections), :mod:`.plan` (a demo's widths from them), :mod:`.run` (``maniwav
detect-tags``). Everything that needs OpenCV (``opencv-python-headless``) imports it when
called.

The names below are what the other stages use (split, export and report read the widths
and detections through them, never through the modules). They are imported on first use,
as the root package's are (the list is ``__init__.pyi``): importing
``maniwav_data.tags`` (or one of its light modules, such as :mod:`.config`) loads neither
the workspace, zarr nor PyAV.
"""

import lazy_loader

__getattr__, __dir__, __all__ = lazy_loader.attach_stub(__name__, __file__)
