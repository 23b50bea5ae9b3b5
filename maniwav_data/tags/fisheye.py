"""UMI's fisheye camera model of the GoPro (Kannala-Brandt, OpenCV's ``cv2.fisheye``).

Transcribed from UMI's ``umi/common/cv_util.py`` (MIT): :func:`parse_umi_intrinsics` is
``parse_fisheye_intrinsics`` (``fx = fy = focal_length``: UMI ignores ``aspect_ratio``),
:meth:`FisheyeIntrinsics.at_resolution` is ``convert_fisheye_intrinsics_resolution`` (the
image is scaled to the target height and cropped or padded symmetrically in width).
UMI's calibration of the GoPro at 2.7K (``gopro_intrinsics_2_7k.json``) ships with the
package (:func:`umi_gopro_intrinsics`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from maniwav_data.errors import InputError

UMI_INTRINSICS_FILE = "gopro_intrinsics_2_7k.json"


@dataclass(frozen=True, eq=False)
class FisheyeIntrinsics:
    """A fisheye camera at one resolution.

    Attributes:
        width, height: image size (pixels) these intrinsics are for.
        K: ``(3, 3) float64`` camera matrix.
        D: ``(4, 1) float64`` Kannala-Brandt coefficients k1..k4.
    """

    width: int
    height: int
    K: np.ndarray
    D: np.ndarray

    def at_resolution(self, width: int, height: int) -> FisheyeIntrinsics:
        """UMI's ``convert_fisheye_intrinsics_resolution``: the same camera at another size."""
        iw, ih = self.width, self.height
        ow, oh = int(width), int(height)
        k = self.K
        out = np.array(
            [
                [k[0, 0] / ih * oh, 0.0, (k[0, 2] - iw / 2) / ih * oh + ow / 2],
                [0.0, k[1, 1] / ih * oh, k[1, 2] / ih * oh],
                [0.0, 0.0, 1.0],
            ],
            np.float64,
        )
        return FisheyeIntrinsics(ow, oh, out, self.D.copy())

    def project(self, points_m: np.ndarray, rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray:
        """``(n, 3)`` points in an object frame posed by ``rvec, tvec`` -> ``(n, 2)`` pixels."""
        import cv2

        pts = np.asarray(points_m, np.float64).reshape(-1, 1, 3)
        img, _ = cv2.fisheye.projectPoints(
            pts,
            np.asarray(rvec, np.float64).reshape(3, 1),
            np.asarray(tvec, np.float64).reshape(3, 1),
            self.K,
            self.D,
        )
        return np.asarray(img, np.float64).reshape(-1, 2)

    def rays(self, pixels: np.ndarray) -> np.ndarray:
        """``(n, 2)`` pixels -> ``(n, 2)`` normalised pinhole coordinates ``(x/z, y/z)``."""
        import cv2

        pts = np.asarray(pixels, np.float64).reshape(-1, 1, 2)
        und = cv2.fisheye.undistortPoints(pts, self.K, self.D)
        return np.asarray(und, np.float64).reshape(-1, 2)

    def to_json(self) -> dict[str, Any]:
        return {
            "width": self.width,
            "height": self.height,
            "K": self.K.tolist(),
            "D": self.D.reshape(-1).tolist(),
        }


def parse_umi_intrinsics(doc: Any, path: str | Path | None = None) -> FisheyeIntrinsics:
    """UMI's ``parse_fisheye_intrinsics`` of an OpenImuCameraCalibrator JSON document.

    Raises:
        InputError: when it is not a FISHEYE calibration with UMI's fields.
    """
    try:
        if doc["intrinsic_type"] != "FISHEYE":
            raise InputError(f"intrinsic_type is {doc['intrinsic_type']!r}, not FISHEYE", path)
        intr = doc["intrinsics"]
        w, h = int(doc["image_width"]), int(doc["image_height"])
        f, px, py = (float(intr[k]) for k in ("focal_length", "principal_pt_x", "principal_pt_y"))
        kb = [float(intr[f"radial_distortion_{i}"]) for i in range(1, 5)]
    except (KeyError, TypeError, ValueError) as err:
        raise InputError(f"not UMI camera intrinsics ({err!r})", path) from err
    if not (0 < w <= 16384 and 0 < h <= 16384 and f > 0):
        raise InputError(f"implausible intrinsics: {w}x{h}, focal length {f}", path)
    cam = np.array([[f, 0, px], [0, f, py], [0, 0, 1]], np.float64)
    return FisheyeIntrinsics(w, h, cam, np.array([kb], np.float64).T)


def read_umi_intrinsics(path: str | Path) -> FisheyeIntrinsics:
    """Read a UMI intrinsics JSON file (``gopro_intrinsics_2_7k.json``)."""
    try:
        doc = json.loads(Path(path).read_bytes())
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as err:
        raise InputError(f"not readable camera intrinsics ({err})", path) from err
    return parse_umi_intrinsics(doc, path)


def umi_gopro_intrinsics() -> FisheyeIntrinsics:
    """UMI's GoPro calibration at 2704x2028 (bundled copy of its MIT-licensed JSON)."""
    ref = resources.files(__package__).joinpath(f"data/{UMI_INTRINSICS_FILE}")
    return parse_umi_intrinsics(json.loads(ref.read_bytes()), UMI_INTRINSICS_FILE)
