"""Frame rendering: textured moving background, gripper, contact mic, tapping finger, and a
machine-readable frame-number barcode.

Frames are rendered directly as yuv420p planes (what the encoder takes), from a texture
precomputed once per (size, seed) and sliced at the camera's shift, so a 2.7K frame costs a
few milliseconds. :func:`expected_frame` returns the RGB of that exact picture, converted by
libswscale exactly as ``av.VideoFrame.to_ndarray(format="rgb24")`` converts decoded frames.

Barcode (how to read it without this module): let ``S = min(W, H)`` and take the centred
``S x S`` square (``x0 = (W - S) / 2``, ``y0 = (H - S) / 2``), which is the region a
centre-crop export keeps. In square units ``u = S / 30``, block ``j`` (0..23) covers
``x in [x0 + (3 + j) u, x0 + (4 + j) u)``, ``y in [y0 + u, y0 + 3 u)``. Block 0 is white
(luma 235), block 1 black (luma 16), blocks 2..21 are the 20 bits of the frame number, most
significant first (white = 1), block 22 makes the number of white blocks among 2..22 even,
block 23 is black. Sample the centre of each block (``x0 + (3.5 + j) u, y0 + 2 u``) and
threshold halfway between blocks 0 and 1. The blocks are ``H / 30`` pixels wide (8 px at 240
lines, 68 px at 2028 lines), so they stay ~7.5 px wide after a centre crop resized to 224.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import av
import numpy as np

from maniwav_data.errors import MediaError
from maniwav_data.synth.motion import CameraMotion, max_image_shift_px
from maniwav_data.synth.spec import RecordingSpec, contact_frame, tap_frames

BARCODE_BITS = 20
BARCODE_BLOCKS = BARCODE_BITS + 4
_WHITE, _BLACK = 235, 16


@dataclass(frozen=True, eq=False)
class _Scene:
    """Static parts of a recording's pictures."""

    width: int
    height: int
    margin_x: int  # even
    margin_y: int  # even
    tex_y: np.ndarray  # (H + 2 my, W + 2 mx) uint8
    tex_u: np.ndarray  # (H/2 + my, W/2 + mx) uint8
    tex_v: np.ndarray
    rects: tuple[tuple[int, int, int, int, int, int, int], ...]  # y0, y1, x0, x1, Y, U, V (even)
    barcode_x: np.ndarray  # (BARCODE_BLOCKS + 1,) even block edges
    barcode_y: tuple[int, int]  # even
    finger_mask: np.ndarray  # (fh, fw) bool, luma resolution, fh/fw even
    finger_mask_c: np.ndarray  # (fh/2, fw/2) bool
    finger_luma: np.ndarray  # (fh, fw) uint8, shaded
    finger_uv: tuple[int, int]
    mic_top_y: int  # the finger's tip touches this row
    mic_centre_x: int


def _even(x: float) -> int:
    return 2 * round(x / 2)


def _interp_matrix(n_out: int, n_in: int, scale: float) -> np.ndarray:
    """(n_out, n_in) float32 linear-interpolation weights from a grid ``scale`` times coarser."""
    x = np.clip((np.arange(n_out) + 0.5) / scale - 0.5, 0, n_in - 1)
    lo = np.minimum(np.floor(x).astype(np.int64), n_in - 2)
    frac = (x - lo).astype(np.float32)
    m = np.zeros((n_out, n_in), np.float32)
    rows = np.arange(n_out)
    m[rows, lo] = 1 - frac
    m[rows, lo + 1] += frac
    return m


def _smooth_noise(rng: np.random.Generator, h: int, w: int, scale: float) -> np.ndarray:
    """(h, w) float32 noise of about unit variance with features of ``scale`` pixels
    (bilinear upsampling of coarse white noise, done as two small matrix products)."""
    s = max(1.0, scale)
    ch, cw = int(np.ceil(h / s)) + 2, int(np.ceil(w / s)) + 2
    coarse = rng.standard_normal((ch, cw)).astype(np.float32)
    return _interp_matrix(h, ch, s) @ coarse @ _interp_matrix(w, cw, s).T


@functools.lru_cache(maxsize=4)
def _scene(width: int, height: int, seed: int) -> _Scene:
    rng = np.random.default_rng([seed, 21])
    motion_bound = max_image_shift_px(width)
    mx, my = _even(motion_bound[0] + 2), _even(motion_bound[1] + 2)
    th, tw = height + 2 * my, width + 2 * mx
    luma = np.full((th, tw), 120.0, np.float32)
    for scale, amp in ((height / 3, 38.0), (height / 14, 22.0), (height / 55, 12.0)):
        luma += amp * _smooth_noise(rng, th, tw, scale)
    # Objects on the table: flat rectangles give edges for motion estimation and coding.
    for _ in range(40):
        rh = int(rng.uniform(0.04, 0.2) * height)
        rw = int(rng.uniform(0.04, 0.2) * height)
        y0 = int(rng.integers(0, th - rh))
        x0 = int(rng.integers(0, tw - rw))
        luma[y0 : y0 + rh, x0 : x0 + rw] = rng.uniform(40, 210) + 0.3 * (
            luma[y0 : y0 + rh, x0 : x0 + rw] - 120
        )
    # Fine grain (fixed per scene, so frames cost nothing extra).
    luma += rng.normal(0, 2.0, size=luma.shape).astype(np.float32)
    tex_y = np.clip(luma, 20, 230).astype(np.uint8)
    ch, cw = th // 2, tw // 2
    tex_u = np.clip(
        128
        + 14 * _smooth_noise(rng, ch, cw, height / 6)
        + 6 * _smooth_noise(rng, ch, cw, height / 20),
        90,
        166,
    ).astype(np.uint8)
    tex_v = np.clip(
        128
        + 14 * _smooth_noise(rng, ch, cw, height / 6)
        + 6 * _smooth_noise(rng, ch, cw, height / 20),
        90,
        166,
    ).astype(np.uint8)

    h, w = height, width
    # Gripper fingers at the bottom corners (static: they are fixed to the camera), and the
    # contact mic on top of the left finger.
    finger_top = _even(0.80 * h)
    mic_top = _even(0.76 * h)
    rects = (
        (finger_top, h, _even(0.12 * w), _even(0.38 * w), 70, 126, 130),
        (finger_top, h, _even(0.62 * w), _even(0.88 * w), 70, 126, 130),
        (mic_top, finger_top, _even(0.24 * w), _even(0.32 * w), 28, 128, 128),
    )
    s = min(w, h)
    x0 = (w - s) // 2
    y0 = (h - s) // 2
    u = s / 30
    barcode_x = np.array([_even(x0 + (3 + j) * u) for j in range(BARCODE_BLOCKS + 1)])
    barcode_y = (_even(y0 + u), _even(y0 + 3 * u))
    # Finger: an ellipse pointing down, skin coloured.
    fw, fh = _even(0.10 * h), _even(0.26 * h)
    yy, xx = np.mgrid[0:fh, 0:fw]
    mask = ((xx + 0.5 - fw / 2) / (fw / 2)) ** 2 + ((yy + 0.5 - fh / 2) / (fh / 2)) ** 2 <= 1.0
    rel = np.hypot((xx + 0.5 - fw / 2) / (fw / 2), (yy + 0.5 - fh / 2) / (fh / 2))
    finger_luma = np.clip(186 - 40 * rel**2, 16, 235).astype(np.uint8)
    yyc, xxc = np.mgrid[0 : fh // 2, 0 : fw // 2]
    mask_c = ((xxc + 0.5 - fw / 4) / (fw / 4)) ** 2 + ((yyc + 0.5 - fh / 4) / (fh / 4)) ** 2 <= 1.0
    return _Scene(
        width=w,
        height=h,
        margin_x=mx,
        margin_y=my,
        tex_y=tex_y,
        tex_u=tex_u,
        tex_v=tex_v,
        rects=rects,
        barcode_x=barcode_x,
        barcode_y=barcode_y,
        finger_mask=mask,
        finger_mask_c=mask_c,
        finger_luma=finger_luma,
        finger_uv=(108, 156),
        mic_top_y=mic_top,
        mic_centre_x=_even(0.28 * w),
    )


def barcode_bits(number: int) -> list[int]:
    """Block values (1 = white) of the barcode of ``number``."""
    if not 0 <= number < 2**BARCODE_BITS:
        raise MediaError(f"frame number {number} does not fit the {BARCODE_BITS}-bit barcode")
    data = [(number >> (BARCODE_BITS - 1 - i)) & 1 for i in range(BARCODE_BITS)]
    parity = sum(data) % 2
    return [1, 0, *data, parity, 0]


class FrameRenderer:
    """Renders the yuv420p pictures of one recording by nominal frame number."""

    def __init__(self, spec: RecordingSpec) -> None:
        self.spec = spec
        self.scene = _scene(spec.width, spec.height, spec.seed)
        motion = CameraMotion.from_spec(spec)
        n = spec.n_frames
        times = np.arange(n) / float(spec.frame_rate)
        self.shifts = motion.image_shift_px(times, spec.width)
        sc = self.scene
        np.clip(self.shifts[:, 0], -sc.margin_x, sc.margin_x, out=self.shifts[:, 0])
        np.clip(self.shifts[:, 1], -sc.margin_y, sc.margin_y, out=self.shifts[:, 1])
        self.finger_pos, self.finger_visible = self._finger_positions(n)
        self._buf = np.empty(spec.width * spec.height * 3 // 2, np.uint8)

    def _finger_positions(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Finger sprite top-left ``(y, x)`` (n, 2) int64 and visibility (n,) bool per frame."""
        sc = self.scene
        fh, fw = sc.finger_mask.shape
        pos = np.zeros((n, 2), np.int64)
        visible = np.zeros(n, bool)
        approach, hold, retract = tap_frames(self.spec)
        target = np.array([sc.mic_top_y - fh, sc.mic_centre_x - fw // 2], np.float64)
        start = target + np.array([-0.34 * sc.height, 0.16 * sc.height])
        for tap in self.spec.taps:
            c = contact_frame(self.spec, tap)
            # Constant speed in, an abrupt stop on contact at frame c (the last frame that
            # moves), still for `hold` frames, then out again.
            for k in range(approach + 1):  # frames c - approach .. c
                pos[c - k] = np.round(target + (k / approach) * (start - target))
            for k in range(1, hold + 1):
                pos[c + k] = target
            for k in range(1, retract + 1):
                pos[c + hold + k] = np.round(target + (k / retract) * (start - target))
            visible[c - approach : c + hold + retract + 1] = True
        return pos, visible

    def render(self, number: int) -> np.ndarray:
        """The yuv420p picture of nominal frame ``number`` as a ``(H*3//2, W)`` uint8 view of
        an internal buffer (valid until the next call)."""
        sc, w, h = self.scene, self.spec.width, self.spec.height
        buf = self._buf
        y = buf[: w * h].reshape(h, w)
        u = buf[w * h : w * h + (w // 2) * (h // 2)].reshape(h // 2, w // 2)
        v = buf[w * h + (w // 2) * (h // 2) :].reshape(h // 2, w // 2)
        dx, dy = (int(s) for s in self.shifts[min(number, self.shifts.shape[0] - 1)])
        oy, ox = sc.margin_y + dy, sc.margin_x + dx
        y[:] = sc.tex_y[oy : oy + h, ox : ox + w]
        u[:] = sc.tex_u[oy // 2 : oy // 2 + h // 2, ox // 2 : ox // 2 + w // 2]
        v[:] = sc.tex_v[oy // 2 : oy // 2 + h // 2, ox // 2 : ox // 2 + w // 2]
        for y0, y1, x0, x1, ly, lu, lv in sc.rects:
            y[y0:y1, x0:x1] = ly
            u[y0 // 2 : y1 // 2, x0 // 2 : x1 // 2] = lu
            v[y0 // 2 : y1 // 2, x0 // 2 : x1 // 2] = lv
        if 0 <= number < self.finger_visible.shape[0] and self.finger_visible[number]:
            self._draw_finger(y, u, v, *(int(p) for p in self.finger_pos[number]))
        by0, by1 = sc.barcode_y
        for j, bit in enumerate(barcode_bits(number)):
            x0, x1 = int(sc.barcode_x[j]), int(sc.barcode_x[j + 1])
            y[by0:by1, x0:x1] = _WHITE if bit else _BLACK
            u[by0 // 2 : by1 // 2, x0 // 2 : x1 // 2] = 128
            v[by0 // 2 : by1 // 2, x0 // 2 : x1 // 2] = 128
        return buf.reshape(h * 3 // 2, w)

    def _draw_finger(self, y: np.ndarray, u: np.ndarray, v: np.ndarray, py: int, px: int) -> None:
        sc = self.scene
        _paste(y, sc.finger_mask, sc.finger_luma, py, px)
        lu, lv = sc.finger_uv
        cy, cx = py // 2, px // 2
        _paste(u, sc.finger_mask_c, lu, cy, cx)
        _paste(v, sc.finger_mask_c, lv, cy, cx)

    def video_frame(self, number: int) -> av.VideoFrame:
        """An encoder-ready ``av.VideoFrame`` (yuv420p) of nominal frame ``number``."""
        return av.VideoFrame.from_ndarray(self.render(number), format="yuv420p")


def _paste(plane: np.ndarray, mask: np.ndarray, value: np.ndarray | int, py: int, px: int) -> None:
    """Write ``value`` (scalar or sprite shaped like ``mask``) where ``mask`` at ``(py, px)``."""
    h, w = plane.shape
    mh, mw = mask.shape
    y0, y1, x0, x1 = max(py, 0), min(py + mh, h), max(px, 0), min(px + mw, w)
    if y0 >= y1 or x0 >= x1:
        return
    m = mask[y0 - py : y1 - py, x0 - px : x1 - px]
    if isinstance(value, np.ndarray):
        plane[y0:y1, x0:x1][m] = value[y0 - py : y1 - py, x0 - px : x1 - px][m]
    else:
        plane[y0:y1, x0:x1][m] = value


@functools.lru_cache(maxsize=2)
def _renderer(spec: RecordingSpec) -> FrameRenderer:
    return FrameRenderer(spec)


def expected_frame(spec: RecordingSpec, index: int) -> np.ndarray:
    """The RGB image of nominal frame ``index`` (its barcode value), ``(H, W, 3)`` uint8.

    This is the exact yuv420p picture fed to the encoder, converted to RGB by libswscale as
    ``VideoFrame.to_ndarray(format="rgb24")`` converts a decoded frame (BT.601, limited
    range). Without dropped frames ``index`` is also the frame's position in the file.
    """
    if not 0 <= index < spec.n_frames:
        raise MediaError(f"frame index {index} outside 0..{spec.n_frames - 1}")
    frame = _renderer(spec).video_frame(index)
    return np.asarray(frame.to_ndarray(format="rgb24"))


def exact_square_rgb(frame: av.VideoFrame, size: int) -> np.ndarray:
    """The ``(size, size, 3)`` float32 RGB of a decoded 8-bit 4:2:0 frame's centre square,
    by exact arithmetic: the published YCbCr -> RGB equations on every pixel (BT.709 where
    the frame says so, otherwise BT.601 as libswscale assumes; full or limited range),
    chroma repeated over its 2x2 block, then a float area average (OpenCV's ``INTER_AREA``,
    what UMI resizes with). The yardstick the exports' frame path is measured against
    (tests/test_frames.py, benchmarks/bench_export.py).

    Raises:
        MediaError: the frame is not 8-bit 4:2:0.
    """
    import cv2  # only this yardstick needs OpenCV; the rest of synth must not pay for it

    if frame.format.name not in ("yuv420p", "yuvj420p"):
        raise MediaError(f"not an 8-bit 4:2:0 frame: {frame.format.name}")
    h, w = frame.height, frame.width
    y, u, v = (
        np.frombuffer(memoryview(p), np.uint8).reshape(-1, p.line_size)[: -(-h // s), : -(-w // s)]
        for p, s in zip(frame.planes, (1, 2, 2), strict=True)
    )
    full = frame.format.name == "yuvj420p" or frame.color_range == 2  # AVCOL_RANGE_JPEG
    black, luma_span, chroma_span = (0.0, 255.0, 255.0) if full else (16.0, 219.0, 224.0)
    luma = (y.astype(np.float64) - black) / luma_span
    pb, pr = ((c.astype(np.float64) - 128) / chroma_span for c in (u, v))
    pb, pr = (c.repeat(2, 0).repeat(2, 1)[:h, :w] for c in (pb, pr))
    kr, kb = (0.2126, 0.0722) if frame.colorspace == 1 else (0.299, 0.114)  # 1: BT.709
    r, b = luma + 2 * (1 - kr) * pr, luma + 2 * (1 - kb) * pb
    g = (luma - kr * r - kb * b) / (1 - kr - kb)
    rgb = np.clip(np.stack([r, g, b], -1) * 255, 0, 255).astype(np.float32)
    side = min(h, w)
    y0, x0 = (h - side) // 2, (w - side) // 2
    square = np.ascontiguousarray(rgb[y0 : y0 + side, x0 : x0 + side])
    return np.asarray(cv2.resize(square, (size, size), interpolation=cv2.INTER_AREA))


def read_frame_index(rgb: np.ndarray) -> int:
    """Read the frame-number barcode of an RGB frame ``(H, W, 3)`` uint8.

    Works on full frames and on centre-square crops at any scale (e.g. 224x224 after a
    2028x2028 crop of 2704x2028), see the module docstring.

    Raises:
        MediaError: no readable barcode (low contrast or parity error).
    """
    img = np.asarray(rgb)
    if img.ndim != 3 or img.shape[2] < 3:
        raise MediaError(f"expected an (H, W, 3) RGB image, got shape {img.shape}")
    h, w = img.shape[:2]
    luma = img[..., 0] * 0.299 + img[..., 1] * 0.587 + img[..., 2] * 0.114
    s = min(w, h)
    x0, y0 = (w - s) / 2, (h - s) / 2
    u = s / 30
    yc = y0 + 2 * u
    ry = max(0, int(u / 2))
    rx = max(0, int(u / 4))
    values = []
    for j in range(BARCODE_BLOCKS):
        xc = x0 + (3.5 + j) * u
        ya, yb = round(yc - ry), round(yc + ry) + 1
        xa, xb = round(xc - rx), round(xc + rx) + 1
        values.append(float(luma[max(ya, 0) : yb, max(xa, 0) : xb].mean()))
    white, black = values[0], values[1]
    if white - black < 60:
        raise MediaError(f"no frame-number barcode found (contrast {white - black:.0f})")
    threshold = 0.5 * (white + black)
    bits = [1 if val > threshold else 0 for val in values]
    if bits[23] != 0 or sum(bits[2:23]) % 2:
        raise MediaError("frame-number barcode parity error")
    number = 0
    for b in bits[2 : 2 + BARCODE_BITS]:
        number = (number << 1) | b
    return number
