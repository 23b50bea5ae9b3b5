"""Finger-tag detection and pose per frame, as UMI's ``detect_localize_aruco_tags``.

Per frame (UMI ``scripts/detect_aruco.py``): the mirror regions are blacked out (tags seen
in the GoPro's side mirrors are reflections), ArUco markers are detected with sub-pixel
corner refinement, each marker's corners are undistorted with the fisheye model
(``cv2.fisheye.undistortPoints(corners, K, D, P=K)``) and its pose is solved as
``cv2.aruco.estimatePoseSingleMarkers`` does on those points with zero distortion
(``solvePnP``, iterative, corners ``(-s/2, s/2), (s/2, s/2), (s/2, -s/2), (-s/2, -s/2)``;
OpenCV >= 4.7 without the contrib module no longer has that function).

A frame where a tag is not found has no pose for it: :class:`TagDetections` stores NaN and
``detected = False``, never a guess. Frames may be decoded smaller than the video
(``scale``); the intrinsics are converted to that size (UMI's
``convert_fisheye_intrinsics_resolution``), so poses stay in metres.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from .config import TagConfig
from .fisheye import FisheyeIntrinsics

# UMI's mirror polygons (``get_mirror_canonical_polygon``): pixels of the left mirror at
# 2704x2028, in "canonical" units (pixels / height, from the image centre); the right one
# is its mirror image.
_LEFT_MIRROR_PX = np.array(
    [[540, 1700], [680, 1450], [590, 1070], [290, 1130], [290, 1770], [550, 1770]], np.float64
)
_UMI_SIZE = (2704, 2028)


@dataclass(frozen=True)
class TagPose:
    """One detected marker. ``rvec, tvec``: ``(3,)`` camera-frame pose (m); ``corners``:
    ``(4, 2)`` pixels at the detection resolution."""

    rvec: np.ndarray
    tvec: np.ndarray
    corners: np.ndarray


def mirror_polygons(width: int, height: int) -> list[np.ndarray]:
    """UMI's two mirror polygons, ``(6, 2) int32`` pixels at ``width x height``."""
    w0, h0 = _UMI_SIZE
    canon = (_LEFT_MIRROR_PX - np.array([w0, h0]) * 0.5) / h0
    right = canon.copy()
    right[:, 0] *= -1
    out = []
    for c in (canon, right):
        px = c * height + np.array([width, height]) * 0.5
        out.append(np.round(px).astype(np.int32))
    return out


def _object_points(size_m: float) -> np.ndarray:
    h = size_m / 2
    return np.array([[-h, h, 0], [h, h, 0], [h, -h, 0], [-h, -h, 0]], np.float64)


# cv2.fisheye.undistortPoints returns this for a point whose undistortion does not
# converge (a corner outside the lens model's valid field: another lens, or a tag found
# in the image's edge)
_NOT_UNDISTORTED = -1_000_000.0


def _solvable(points: np.ndarray) -> bool:
    """Whether ``(4, 2)`` undistorted corners can give a pose: all finite and undistorted,
    and a quad of non-zero area (solvePnP asserts on four equal points)."""
    if not np.all(np.isfinite(points)) or np.any(points == _NOT_UNDISTORTED):
        return False
    x, y = points[:, 0], points[:, 1]
    area = 0.5 * abs(float(np.dot(x, np.roll(y, 1)) - np.dot(y, np.roll(x, 1))))
    return area > 1e-6


class TagDetector:
    """Detects and localises tags in frames of one size (reuse it across frames)."""

    def __init__(self, config: TagConfig, intrinsics: FisheyeIntrinsics, mask_mirrors: bool = True):
        import cv2

        self._cv2 = cv2
        self.config = config
        self.intrinsics = intrinsics
        params = cv2.aruco.DetectorParameters()
        if config.refine_subpix:
            params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, config.dictionary))
        self._detector = cv2.aruco.ArucoDetector(dictionary, params)
        self._mirrors = mirror_polygons(intrinsics.width, intrinsics.height) if mask_mirrors else []

    def detect(self, image: np.ndarray) -> dict[int, TagPose]:
        """Tags in one ``(H, W)`` gray or ``(H, W, 3)`` RGB uint8 image, by id.

        The image is modified only in a copy (mirrors blacked out)."""
        cv2 = self._cv2
        if self._mirrors:
            image = image.copy()
            cv2.fillPoly(image, self._mirrors, color=(0, 0, 0))
        corners, ids, _rejected = self._detector.detectMarkers(image)
        out: dict[int, TagPose] = {}
        if ids is None or len(corners) == 0:
            return out
        cam, dist = self.intrinsics.K, self.intrinsics.D
        for this_id, this_corners in zip(ids.reshape(-1), corners, strict=True):
            tag_id = int(this_id)
            size = self.config.marker_size_m.get(tag_id)
            if size is None:
                continue
            undistorted = cv2.fisheye.undistortPoints(this_corners, cam, dist, P=cam)
            image_points = np.asarray(undistorted, np.float64).reshape(4, 2)
            if not _solvable(image_points):
                continue  # no pose for it, as for a tag not found
            try:
                ok, rvec, tvec = cv2.solvePnP(
                    _object_points(size),
                    image_points,
                    cam,
                    np.zeros((1, 5)),
                    flags=cv2.SOLVEPNP_ITERATIVE,
                )
            except cv2.error:  # a degenerate quad the checks above did not catch
                continue
            if not ok:
                continue
            out[tag_id] = TagPose(
                rvec=np.asarray(rvec, np.float64).reshape(3),
                tvec=np.asarray(tvec, np.float64).reshape(3),
                corners=np.asarray(this_corners, np.float64).reshape(4, 2),
            )
        return out


@dataclass(frozen=True, eq=False)
class TagDetections:
    """Per-frame tag poses of one recording.

    Attributes:
        frame_index: ``(n,) int64`` frame indices (all frames of the recording, in order).
        time_s: ``(n,) float64`` their timestamps on the video clock.
        tag_ids: ``(k,) int64`` ids seen at least once, ascending.
        detected: ``(n, k) bool``.
        rvec, tvec: ``(n, k, 3) float64`` camera-frame pose (m, rad); NaN where not detected.
        corners: ``(n, k, 4, 2) float32`` pixels at ``intrinsics``' size; NaN likewise.
        intrinsics: the camera model at the detection resolution.
        config: what was detected.
    """

    frame_index: np.ndarray
    time_s: np.ndarray
    tag_ids: np.ndarray
    detected: np.ndarray
    rvec: np.ndarray
    tvec: np.ndarray
    corners: np.ndarray
    intrinsics: FisheyeIntrinsics
    config: TagConfig

    @property
    def n_frames(self) -> int:
        return int(self.frame_index.shape[0])

    def column(self, tag_id: int) -> int | None:
        """Index of ``tag_id`` in :attr:`tag_ids`, None when it was never seen."""
        hits = np.flatnonzero(self.tag_ids == tag_id)
        return int(hits[0]) if hits.size else None

    def detection_rate(self, tag_id: int) -> float:
        """Fraction of frames where ``tag_id`` was detected (0 when never)."""
        col = self.column(tag_id)
        if col is None or self.n_frames == 0:
            return 0.0
        return float(self.detected[:, col].mean())

    def to_umi(self) -> list[dict[str, Any]]:
        """UMI's ``tag_detection.pkl`` content: per frame ``{frame_idx, time, tag_dict}``."""
        out = []
        for i in range(self.n_frames):
            tags = {}
            for col, tag_id in enumerate(self.tag_ids.tolist()):
                if self.detected[i, col]:
                    tags[int(tag_id)] = {
                        "rvec": self.rvec[i, col].copy(),
                        "tvec": self.tvec[i, col].copy(),
                        "corners": self.corners[i, col].astype(np.float32),
                    }
            out.append(
                {
                    "frame_idx": int(self.frame_index[i]),
                    "time": float(self.time_s[i]),
                    "tag_dict": tags,
                }
            )
        return out


def collect(
    frames: Iterable[tuple[int, np.ndarray]],
    time_s: np.ndarray,
    detector: TagDetector,
    on_frame: Callable[[int], None] | None = None,
) -> TagDetections:
    """Detect tags in ``(frame index, image)`` pairs; ``time_s`` is indexed by frame index.

    Frames the iterator skips (not decodable) stay undetected."""
    per_frame: dict[int, dict[int, TagPose]] = {}
    for index, image in frames:
        per_frame[index] = detector.detect(image)
        if on_frame is not None:
            on_frame(index)
    return from_poses(per_frame, time_s, detector.intrinsics, detector.config)


def from_poses(
    per_frame: dict[int, dict[int, TagPose]],
    time_s: np.ndarray,
    intrinsics: FisheyeIntrinsics,
    config: TagConfig,
) -> TagDetections:
    """Pack ``{frame index: {tag id: pose}}`` over all ``len(time_s)`` frames."""
    n = len(time_s)
    ids = np.array(sorted({t for tags in per_frame.values() for t in tags}), np.int64)
    k = len(ids)
    col = {int(t): j for j, t in enumerate(ids.tolist())}
    detected = np.zeros((n, k), bool)
    rvec = np.full((n, k, 3), np.nan)
    tvec = np.full((n, k, 3), np.nan)
    corners = np.full((n, k, 4, 2), np.nan, np.float32)
    for i, tags in per_frame.items():
        for tag_id, pose in tags.items():
            j = col[tag_id]
            detected[i, j] = True
            rvec[i, j], tvec[i, j], corners[i, j] = pose.rvec, pose.tvec, pose.corners
    return TagDetections(
        frame_index=np.arange(n, dtype=np.int64),
        time_s=np.asarray(time_s, np.float64),
        tag_ids=ids,
        detected=detected,
        rvec=rvec,
        tvec=tvec,
        corners=corners,
        intrinsics=intrinsics,
        config=config,
    )
