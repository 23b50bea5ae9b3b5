"""Synthetic gripper videos with UMI's two finger tags at known 3D positions.

The tags (ArUco ``DICT_4X4_50`` ids 0 and 1, 16 mm, a one-cell white quiet zone around
each) are rendered through UMI's fisheye model (:mod:`maniwav_data.tags.fisheye`): every
output pixel is turned into its camera ray, intersected with the tag's plane and sampled
from the marker's texture, at 3x3 sub-pixels (anti-aliasing). The gripper opens and closes
over the clip (:func:`finger_width_m`); on chosen frames the fingers move fast during the
exposure (motion blur: the average of sub-frame renders) or a dark occluder covers part of
one or both tags. :class:`TagVideoTruth` holds each tag's true camera-frame position per
frame, so a width computed from detections can be checked against
``x_right - x_left`` of the truth.

:func:`write_tag_recording` writes a whole GoPro-like recording (audio, GPMF, timecode) with
these pictures through :func:`maniwav_data.synth.recording.write_recording`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import av
import numpy as np

from maniwav_data.synth.spec import RecordingSpec
from maniwav_data.tags.fisheye import FisheyeIntrinsics, umi_gopro_intrinsics

TAG_SIZE_M = 0.016
TAG_Y_M = 0.040  # below the optical axis, where UMI's fingers are
TAG_Z_M = 0.072  # UMI's nominal finger-tag depth
CLOSED_WIDTH_M = 0.035
OPEN_WIDTH_M = 0.100
_SUPERSAMPLE = 3
_BLUR_SUBFRAMES = 7
_BLUR_SHIFT_M = 0.0015  # finger travel during one exposure on blurred frames


def finger_width_m(t_s: np.ndarray, period_s: float = 2.0) -> np.ndarray:
    """Tag-centre distance (m) at times ``t_s``: closed -> open -> closed every period."""
    phase = 0.5 - 0.5 * np.cos(2 * np.pi * np.asarray(t_s, np.float64) / period_s)
    return CLOSED_WIDTH_M + (OPEN_WIDTH_M - CLOSED_WIDTH_M) * phase


@dataclass(frozen=True, eq=False)
class TagVideoTruth:
    """What the pictures show.

    Attributes:
        tvec_m: ``(n, 2, 3)`` camera-frame centre of tag 0 (left) and tag 1 (right).
        width_m: ``(n,)`` true ``x_right - x_left``.
        blurred: ``(n,) bool`` frames with motion blur.
        occluded: ``(n, 2) bool`` frames where each tag is partly covered.
    """

    tvec_m: np.ndarray
    width_m: np.ndarray
    blurred: np.ndarray
    occluded: np.ndarray


def _marker_texture(tag_id: int, cells_px: int) -> np.ndarray:
    """The marker with a one-cell white quiet zone, ``(8c, 8c) uint8`` for a 6-cell tag."""
    import cv2

    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    marker = cv2.aruco.generateImageMarker(dictionary, tag_id, 6 * cells_px)
    return np.pad(marker, cells_px, constant_values=255)


class TagRenderer:
    """Renders the frames of a tag video by frame number (RGB and encoder-ready yuv420p)."""

    def __init__(
        self,
        spec: RecordingSpec,
        intrinsics: FisheyeIntrinsics | None = None,
        blurred_frames: tuple[int, ...] = (),
        occluded: dict[int, tuple[int, ...]] | None = None,
        period_s: float = 2.0,
    ) -> None:
        self.spec = spec
        self.intrinsics = (intrinsics or umi_gopro_intrinsics()).at_resolution(
            spec.width, spec.height
        )
        n = spec.n_frames
        t = np.arange(n) / float(spec.frame_rate)
        width = finger_width_m(t, period_s)
        self.width_m = width
        blurred = np.zeros(n, bool)
        blurred[[f for f in blurred_frames if 0 <= f < n]] = True
        occ = np.zeros((n, 2), bool)
        for f, tags in (occluded or {}).items():
            if 0 <= f < n:
                occ[f, list(tags)] = True
        self.truth = TagVideoTruth(
            tvec_m=np.stack([self._centres(w) for w in width]),
            width_m=width,
            blurred=blurred,
            occluded=occ,
        )
        self._texture = [_marker_texture(i, 16).astype(np.float32) for i in (0, 1)]
        # a tag faces the camera: marker x right, y up (image y down), z towards the camera
        self._rvec = np.array([np.pi, 0.0, 0.0])
        w, h = self.intrinsics.width, self.intrinsics.height
        grid = np.stack(np.meshgrid(np.arange(w), np.arange(h)), axis=-1).reshape(-1, 2)
        rays = self.intrinsics.rays(grid).astype(np.float32)
        self._ray_x = rays[:, 0].reshape(h, w).copy()
        self._ray_y = rays[:, 1].reshape(h, w).copy()
        rng = np.random.default_rng(spec.seed)
        small = rng.uniform(60, 200, (h // 16 + 2, w // 16 + 2)).astype(np.float32)
        import cv2

        self._background = cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)

    @staticmethod
    def _centres(width_m: float, shift_m: float = 0.0) -> np.ndarray:
        half = width_m / 2
        return np.array(
            [[-half + shift_m, TAG_Y_M, TAG_Z_M], [half + shift_m, TAG_Y_M, TAG_Z_M]], np.float64
        )

    def _tag_layer(
        self, centre: np.ndarray, tex: np.ndarray
    ) -> tuple[np.ndarray, tuple[slice, slice]]:
        """Gray values times coverage, and coverage, of one tag over its pixel box:
        ``(2, h, w)`` float32 and the box."""
        import cv2

        intr = self.intrinsics
        side = TAG_SIZE_M * 8 / 6  # with the quiet zone
        h = side / 2
        square = np.array([[-h, h, 0], [h, h, 0], [h, -h, 0], [-h, -h, 0]])
        px = intr.project(square, self._rvec, centre)
        x0, y0 = np.floor(px.min(axis=0)).astype(int) - 2
        x1, y1 = np.ceil(px.max(axis=0)).astype(int) + 2
        x0, y0 = max(x0, 0), max(y0, 0)
        x1, y1 = min(x1, intr.width), min(y1, intr.height)
        if x1 <= x0 or y1 <= y0:
            return np.zeros((2, 0, 0), np.float32), (slice(0, 0), slice(0, 0))
        s = _SUPERSAMPLE
        gx = (x0 - 0.5 + (np.arange((x1 - x0) * s) + 0.5) / s).astype(np.float32)
        gy = (y0 - 0.5 + (np.arange((y1 - y0) * s) + 0.5) / s).astype(np.float32)
        mx, my = np.meshgrid(gx, gy)
        # rays of the sub-pixels, interpolated from the per-pixel rays (a smooth map)
        rx = cv2.remap(self._ray_x, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        ry = cv2.remap(self._ray_y, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        # the tag faces the camera: its plane is z = centre z; marker x right, y up
        cx, cy, cz = (float(c) for c in centre)
        n_tex = tex.shape[0]
        u = (rx * cz - cx + h) * (n_tex / side) - 0.5
        v = (ry * cz - cy + h) * (n_tex / side) - 0.5
        val = cv2.remap(tex, u, v, cv2.INTER_LINEAR, borderValue=0.0)
        inside = (u >= -0.5) & (u <= n_tex - 0.5) & (v >= -0.5) & (v <= n_tex - 0.5)
        cov = inside.astype(np.float32)
        out_w, out_h = x1 - x0, y1 - y0
        val = cv2.resize(val * cov, (out_w, out_h), interpolation=cv2.INTER_AREA)
        cov = cv2.resize(cov, (out_w, out_h), interpolation=cv2.INTER_AREA)
        return np.stack([val, cov]), (slice(y0, y1), slice(x0, x1))

    def _render_gray(self, number: int) -> np.ndarray:
        img = self._background.copy()
        number = min(max(number, 0), self.spec.n_frames - 1)
        width = float(self.width_m[number])
        shifts = [0.0]
        if self.truth.blurred[number]:
            shifts = list(np.linspace(-_BLUR_SHIFT_M / 2, _BLUR_SHIFT_M / 2, _BLUR_SUBFRAMES))
        acc = np.zeros(img.shape, np.float64)
        for shift in shifts:
            # both fingers close/open by `shift` during the exposure (width changes)
            layer = img.copy()
            centres = self._centres(width) + np.array([[-shift, 0, 0], [shift, 0, 0]])
            for k in (0, 1):
                (val, cov), box = self._tag_layer(centres[k], self._texture[k])
                if cov.size:
                    layer[box] = layer[box] * (1 - cov) + val
            acc += layer
        img = acc / len(shifts)
        for k in (0, 1):
            if self.truth.occluded[number, k]:
                self._occlude(img, self.truth.tvec_m[number, k])
        return np.clip(img, 0, 255).astype(np.uint8)

    def _occlude(self, img: np.ndarray, centre: np.ndarray) -> None:
        """A dark finger over the inner half of a tag (ArUco cannot decode it)."""
        import cv2

        h = TAG_SIZE_M / 2
        quad = np.array(
            [
                [-h * 0.1, -h * 1.3, 0],
                [h * 1.3, -h * 1.3, 0],
                [h * 1.3, h * 1.3, 0],
                [-h * 0.1, h * 1.3, 0],
            ]
        )
        if centre[0] > 0:
            quad[:, 0] *= -1
        px = self.intrinsics.project(quad, self._rvec, centre)
        cv2.fillPoly(img, [np.round(px).astype(np.int32)], color=25.0)

    def render(self, number: int) -> np.ndarray:
        """``(H, W, 3) uint8`` RGB picture of frame ``number``."""
        gray = self._render_gray(number)
        return np.repeat(gray[:, :, None], 3, axis=2)

    def video_frame(self, number: int) -> av.VideoFrame:
        """An encoder-ready yuv420p frame of ``number``."""
        frame = av.VideoFrame.from_ndarray(self.render(number), format="rgb24")
        return frame.reformat(format="yuv420p")


def write_tag_recording(
    path: Path,
    spec: RecordingSpec,
    blurred_frames: tuple[int, ...] = (),
    occluded: dict[int, tuple[int, ...]] | None = None,
    period_s: float = 2.0,
) -> TagVideoTruth:
    """Write a GoPro-like recording whose pictures are :class:`TagRenderer`'s."""
    from maniwav_data.synth.recording import write_recording

    renderer = TagRenderer(
        spec, blurred_frames=blurred_frames, occluded=occluded, period_s=period_s
    )
    write_recording(Path(path), spec, renderer=renderer)
    return renderer.truth
