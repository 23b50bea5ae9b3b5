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
