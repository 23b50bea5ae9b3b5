"""Gripper finger tags: UMI's ArUco detection, fisheye camera model and gripper width.

Modules: :mod:`.config` (UMI's tag dictionary, ids and sizes), :mod:`.fisheye` (UMI's GoPro
camera model), :mod:`.detect` (per-frame tag poses), :mod:`.width` (gripper width as UMI
computes it). Everything that needs OpenCV (``opencv-python-headless``) imports it when
called, so importing this package stays cheap.
"""
