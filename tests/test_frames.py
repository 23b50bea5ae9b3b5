"""Frame decoding: the decoding thread ahead of the scaling keeps order, errors and cleanup."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from _export_support import SPEC, make_workspace, psnr_db, reference_square

from maniwav_data import Workspace
from maniwav_data.errors import MediaError
from maniwav_data.media.frames import FrameRequest, iter_frames
from maniwav_data.media.prefetch import prefetch


def _prefetch_threads() -> list[threading.Thread]:
    return [t for t in threading.enumerate() if t.name == "maniwav-prefetch" and t.is_alive()]


def test_prefetch_keeps_order_and_raises_the_producers_error_in_the_consumer():
    def items() -> Iterator[int]:
        yield from range(5)
        raise MediaError("video decode failed (boom)", "clip.mp4")

    got: list[int] = []
    with pytest.raises(MediaError, match=r"clip\.mp4.*boom|boom.*clip\.mp4"):
        for x in prefetch(items(), depth=2):
            got.append(x)
    assert got == [0, 1, 2, 3, 4]


def test_prefetch_closed_early_finishes_the_producer_in_its_thread():
    closed_in: list[str] = []

    def items() -> Iterator[int]:
        try:
            yield from range(1000)
        finally:
            closed_in.append(threading.current_thread().name)

    gen = prefetch(items(), depth=2)
    assert [next(gen) for _ in range(3)] == [0, 1, 2]
    gen.close()
    assert closed_in == ["maniwav-prefetch"]
    assert not _prefetch_threads()


def test_iter_frames_gives_every_frame_in_order_and_leaves_no_thread(tmp_path: Path):
    gen = make_workspace(tmp_path, frames=((0, 40),))
    ws = Workspace.open(gen.root)
    rec = ws.recordings()[0]
    pts, _ = ws.frame_pts(rec.recording_id)
    request = FrameRequest(size=(224, 224), center_crop_square=True, threads=2)
    frames = list(iter_frames(rec, pts, 5, 25, request))
    assert [i for i, _ in frames] == list(range(5, 25))
    for i, rgb in frames[::7]:
        assert rgb.shape == (224, 224, 3) and rgb.dtype == np.uint8
        assert psnr_db(rgb, reference_square(SPEC, i)) > 35
    early = iter_frames(rec, pts, 0, 40, request)
    assert next(early)[0] == 0
    early.close()  # a consumer that stops early stops the decoding thread with it
    assert not _prefetch_threads()


def _exact_square(path: Path, n: int, size: int) -> list[np.ndarray]:
    """Frames of a BT.709 full-range 4:2:0 file by exact float arithmetic: the published
    YCbCr -> RGB equations on every pixel (chroma repeated over its 2x2 block), centre
    square, float area average (OpenCV's INTER_AREA, what UMI resizes with)."""
    import av
    import cv2

    out = []
    with av.open(str(path)) as container:
        for k, frame in enumerate(container.decode(video=0)):
            if k == n:
                break
            assert frame.format.name == "yuvj420p" and frame.colorspace == 1  # BT.709, full
            h, w = frame.height, frame.width
            y, u, v = (
                np.frombuffer(p, np.uint8).reshape(-1, p.line_size)[: h // s, : w // s]
                for p, s in zip(frame.planes, (1, 2, 2), strict=True)
            )
            luma = y.astype(np.float64) / 255
            pb, pr = ((c.astype(np.float64) - 128) / 255 for c in (u, v))
            pb, pr = (c.repeat(2, 0).repeat(2, 1) for c in (pb, pr))
            kr, kb = 0.2126, 0.0722
            r, b = luma + 2 * (1 - kr) * pr, luma + 2 * (1 - kb) * pb
            g = (luma - kr * r - kb * b) / (1 - kr - kb)
            rgb = np.clip(np.stack([r, g, b], -1) * 255, 0, 255).astype(np.float32)
            side = min(h, w)
            y0, x0 = (h - side) // 2, (w - side) // 2
            square = np.ascontiguousarray(rgb[y0 : y0 + side, x0 : x0 + side])
            out.append(cv2.resize(square, (size, size), interpolation=cv2.INTER_AREA))
    return out


def test_square_frames_of_a_real_gopro_file_match_exact_colour_conversion(
    tmp_path: Path, gopro_dir: Path
):
    """The crop + area resize of a real GoPro recording (yuvj420p, BT.709) lands within
    50 dB of exact float arithmetic, without a colour cast. Scaling into packed rgb24 (the
    earlier path) reached 42 dB and had a -0.9 level cast in green."""
    from maniwav_data import ingest

    src = tmp_path / "src"
    src.mkdir()
    (src / "hero7.mp4").symlink_to(gopro_dir / "hero7.mp4")
    ingest([src], tmp_path / "ws", workers=1)
    ws = Workspace.open(tmp_path / "ws")
    rec = ws.recordings()[0]
    pts, _ = ws.frame_pts(rec.recording_id)
    n = 12
    got = [rgb for _, rgb in iter_frames(rec, pts, 0, n, FrameRequest((224, 224), True))]
    exact = _exact_square(gopro_dir / "hero7.mp4", n, 224)
    assert len(got) == len(exact) == n
    worst = min(psnr_db(a, b) for a, b in zip(got, exact, strict=True))
    cast = np.mean([a.astype(np.float64) - b for a, b in zip(got, exact, strict=True)], (0, 1, 2))
    assert worst > 50, worst
    assert np.all(np.abs(cast) < 0.25), cast
