"""UMI's ArUco configuration of the gripper tags (``aruco_config.yaml``, MIT).

Dictionary ``DICT_4X4_50``; ids 0/1 (gripper 0) and 6/7 (gripper 1) are the 16 mm finger
tags (left, right), 2-5 and 8-11 are 60 mm tags, every other id is 160 mm (UMI's
``default``), table tags included. :func:`marker_sizes` is UMI's ``parse_aruco_config``:
every id of the dictionary gets the default unless listed.
"""

from __future__ import annotations

from dataclasses import dataclass, field

DICTIONARY = "DICT_4X4_50"
DICTIONARY_SIZE = 50
DEFAULT_MARKER_SIZE_M = 0.16
MARKER_SIZE_M: dict[int, float] = {
    0: 0.016, 1: 0.016, 2: 0.06, 3: 0.06, 4: 0.06, 5: 0.06,
    6: 0.016, 7: 0.016, 8: 0.06, 9: 0.06, 10: 0.06, 11: 0.06,
}  # fmt: skip
TAGS_PER_GRIPPER = 6  # UMI: gripper g has finger tags 6g (left) and 6g + 1 (right)
NOMINAL_Z_M = 0.072  # UMI's depth of the finger tags in the camera frame
Z_TOLERANCE_M = 0.008  # detections outside nominal +- this are misdetections (UMI)
GRIPPER_DETECTION_THRESHOLD = 0.8  # UMI: a gripper is identified when both tags are seen this often


def marker_sizes(
    listed: dict[int, float] | None = None,
    default: float | None = DEFAULT_MARKER_SIZE_M,
    n_markers: int = DICTIONARY_SIZE,
) -> dict[int, float]:
    """Marker size (m) of every id of the dictionary, as UMI's ``parse_aruco_config``."""
    listed = MARKER_SIZE_M if listed is None else listed
    out = {}
    for marker_id in range(n_markers):
        size = listed.get(marker_id, default)
        if size is not None:
            out[marker_id] = float(size)
    return out


@dataclass(frozen=True)
class TagConfig:
    """What to detect: an OpenCV predefined ArUco dictionary and each id's size (m)."""

    dictionary: str = DICTIONARY
    marker_size_m: dict[int, float] = field(default_factory=marker_sizes)
    refine_subpix: bool = True


def finger_tag_ids(gripper_id: int) -> tuple[int, int]:
    """``(left, right)`` finger tag ids of UMI gripper ``gripper_id``."""
    left = gripper_id * TAGS_PER_GRIPPER
    return left, left + 1
