"""Frame decoding: the decoding thread ahead of the scaling keeps order, errors and cleanup."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import av
import numpy as np
import pytest
from _export_support import SPEC, make_workspace, psnr_db, reference_square

from maniwav_data import Workspace
from maniwav_data.errors import MediaError
from maniwav_data.media.frames import FrameRequest, iter_frames
from maniwav_data.media.prefetch import prefetch
from maniwav_data.synth import exact_square_rgb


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


class _FailingGraph:
    """A filter graph whose every push fails as FFmpeg does on bad data."""

    def push(self, frame: av.VideoFrame) -> None:
        raise av.error.InvalidDataError(-1094995529, "Invalid data found")


def test_a_filter_graph_failure_is_a_media_error_naming_the_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
):
    """The crop/resize runs outside the decoding thread; an FFmpeg error there is still the
    one-line MediaError naming the source, not a bare PyAV exception."""
    import maniwav_data.media.frames as frames_module

    monkeypatch.setattr(frames_module, "_graph", lambda stream, request: _FailingGraph())
    gen = make_workspace(tmp_path, frames=((0, 10),))
    ws = Workspace.open(gen.root)
    rec = ws.recordings()[0]
    pts, _ = ws.frame_pts(rec.recording_id)
    with pytest.raises(MediaError, match="video frame conversion failed") as err:
        next(iter_frames(rec, pts, 0, 10, FrameRequest((224, 224), True)))
    assert rec.sources[0].name in str(err.value)
    assert not _prefetch_threads()


def _decoder_threads() -> list[threading.Thread]:
    return [t for t in threading.enumerate() if t.name.startswith("maniwav-decoder")]


def _ingested(tmp_path: Path, source: Path) -> tuple[Workspace, np.ndarray]:
    from maniwav_data import ingest

    src = tmp_path / "src"
    src.mkdir()
    (src / source.name).symlink_to(source)
    ingest([src], tmp_path / "ws", workers=1)
    ws = Workspace.open(tmp_path / "ws")
    return ws, ws.frame_pts(ws.recordings()[0].recording_id)[0]


@pytest.mark.parametrize("skip_loop_filter", [False, True])
def test_decoding_in_pieces_gives_the_frames_of_one_decoder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, skip_loop_filter: bool
):
    """Keyframe-aligned pieces on two single-threaded decoders: the same indices and
    bit-identical frames as one frame-threaded decoder, on a stream with B-frames (pts !=
    dts) and a range that starts and ends between keyframes."""
    import maniwav_data.media.frames as frames_module

    monkeypatch.setattr(frames_module, "SEGMENT_FRAMES", 40)
    spec = replace(SPEC, b_frames=2, video_preset="veryfast")
    gen = make_workspace(tmp_path, spec=spec, frames=((0, 40),))
    ws = Workspace.open(gen.root)
    rec = ws.recordings()[0]
    pts, _ = ws.frame_pts(rec.recording_id)
    one = FrameRequest((224, 224), True, threads=2, skip_loop_filter=skip_loop_filter)
    pieces = replace(one, segment_decoders=2)
    cuts = frames_module._keyframe_pieces(rec.chapter_file(0), "clip", pts, 7, 233)
    assert len(cuts) >= 4 and cuts[0][0] == 7 and cuts[-1][1] == 233
    assert all(a % spec.gop == 0 for a, _ in cuts[1:])  # the generator's keyframes
    want = list(iter_frames(rec, pts, 7, 233, one))
    running = iter_frames(rec, pts, 7, 233, pieces)
    first = next(running)
    assert len(_decoder_threads()) == 2  # the pieces' decoders, not the one-decoder path
    got = [first, *running]
    assert [i for i, _ in got] == [i for i, _ in want] == list(range(7, 233))
    assert all(np.array_equal(a, b) for (_, a), (_, b) in zip(got, want, strict=True))
    assert not _decoder_threads()


def test_pieces_of_a_real_gopro_file_start_at_its_keyframes_and_match_one_decoder(
    tmp_path: Path, gopro_dir: Path, monkeypatch: pytest.MonkeyPatch
):
    import maniwav_data.media.frames as frames_module

    monkeypatch.setattr(frames_module, "SEGMENT_FRAMES", 60)
    ws, pts = _ingested(tmp_path, gopro_dir / "hero7.mp4")
    rec = ws.recordings()[0]
    with av.open(str(gopro_dir / "hero7.mp4")) as container:
        key_pts = {f.pts for f in container.decode(video=0) if f.key_frame}
    cuts = frames_module._keyframe_pieces(gopro_dir / "hero7.mp4", "hero7", pts, 0, len(pts))
    assert len(cuts) >= 4
    assert all(int(pts[a]) in key_pts for a, _ in cuts[1:])
    one = FrameRequest((224, 224), True, threads=2)
    want = list(iter_frames(rec, pts, 0, len(pts), one))
    running = iter_frames(rec, pts, 0, len(pts), replace(one, segment_decoders=3))
    first = next(running)
    assert len(_decoder_threads()) == 3
    got = [first, *running]
    assert [i for i, _ in got] == [i for i, _ in want] == list(range(len(pts)))
    assert all(np.array_equal(a, b) for (_, a), (_, b) in zip(got, want, strict=True))


def test_a_piece_decoders_error_is_a_media_error_and_no_decoder_is_left(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
):
    import maniwav_data.media.frames as frames_module

    monkeypatch.setattr(frames_module, "SEGMENT_FRAMES", 40)
    gen = make_workspace(tmp_path, frames=((0, 10),))
    ws = Workspace.open(gen.root)
    rec = ws.recordings()[0]
    pts, _ = ws.frame_pts(rec.recording_id)
    request = FrameRequest((224, 224), True, segment_decoders=2)
    early = iter_frames(rec, pts, 0, 200, request)
    assert next(early)[0] == 0
    early.close()  # a consumer that stops early stops the decoders with it
    assert not _decoder_threads()
    monkeypatch.setattr(
        frames_module, "_graph", lambda stream, request, threads=None: _FailingGraph()
    )
    with pytest.raises(MediaError, match="video frame conversion failed") as err:
        next(iter_frames(rec, pts, 0, 200, request))
    assert rec.sources[0].name in str(err.value)
    assert not _decoder_threads()


def _flat_frame(y: int, cb: int, cr: int, fmt: str, colorspace: int) -> av.VideoFrame:
    frame = av.VideoFrame(64, 48, fmt)
    for plane, value in zip(frame.planes, (y, cb, cr), strict=True):
        plane.update(bytes([value]) * plane.buffer_size)
    frame.colorspace = colorspace
    return frame


@pytest.mark.parametrize(
    ("fmt", "colorspace", "ycbcr", "rgb"),
    [
        # limited range, unspecified matrix (BT.601): 16..235 luma is black..white
        ("yuv420p", 2, (235, 128, 128), (255, 255, 255)),
        ("yuv420p", 2, (16, 128, 128), (0, 0, 0)),
        # BT.601 limited: R = (60 - 16) / 219 + 1.402 * (200 - 128) / 224
        ("yuv420p", 2, (60, 128, 200), (255 * (44 / 219 + 1.402 * 72 / 224), None, None)),
        # BT.709 full range: Cb 200 gives B = 100 / 255 + 1.8556 * 72 / 255
        ("yuvj420p", 1, (100, 200, 128), (None, None, 100 + 1.8556 * 72)),
    ],
)
def test_exact_square_rgb_applies_the_published_matrices_and_ranges(
    fmt: str, colorspace: int, ycbcr: tuple[int, int, int], rgb: tuple[float | None, ...]
):
    """The yardstick of the frame tests and bench_export.py: flat pictures come out as the
    BT.601 / BT.709 equations give, full or limited range, and the centre square of any
    picture is what is averaged."""
    out = exact_square_rgb(_flat_frame(*ycbcr, fmt, colorspace), 16)
    assert out.shape == (16, 16, 3)
    for channel, want in enumerate(rgb):
        if want is not None:
            np.testing.assert_allclose(out[..., channel], want, atol=0.01)
    # the 709 / 601 green differ: the matrix is the frame's, not a fixed one
    g601 = exact_square_rgb(_flat_frame(100, 200, 60, "yuvj420p", 2), 4)[0, 0, 1]
    g709 = exact_square_rgb(_flat_frame(100, 200, 60, "yuvj420p", 1), 4)[0, 0, 1]
    assert abs(g601 - g709) > 5


def test_exact_square_rgb_rejects_frames_that_are_not_8_bit_420():
    with pytest.raises(MediaError, match="not an 8-bit 4:2:0 frame: yuv444p"):
        exact_square_rgb(av.VideoFrame(16, 16, "yuv444p"), 8)


def test_square_frames_of_a_real_gopro_file_match_exact_colour_conversion(
    tmp_path: Path, gopro_dir: Path
):
    """The crop + area resize of a real GoPro recording (yuvj420p, BT.709) lands within
    50 dB of exact float arithmetic, without a colour cast. Scaling into packed rgb24 (the
    earlier path) reached 42 dB and had a -0.9 level cast in green."""
    ws, pts = _ingested(tmp_path, gopro_dir / "hero7.mp4")
    rec = ws.recordings()[0]
    n = 12
    got = [rgb for _, rgb in iter_frames(rec, pts, 0, n, FrameRequest((224, 224), True))]
    with av.open(str(gopro_dir / "hero7.mp4")) as container:
        decoded = [f for _, f in zip(range(n), container.decode(video=0), strict=False)]
    assert all(f.format.name == "yuvj420p" and f.colorspace == 1 for f in decoded)  # BT.709
    exact = [exact_square_rgb(f, 224) for f in decoded]
    assert len(got) == len(exact) == n
    worst = min(psnr_db(a, b) for a, b in zip(got, exact, strict=True))
    cast = np.mean([a.astype(np.float64) - b for a, b in zip(got, exact, strict=True)], (0, 1, 2))
    assert worst > 50, worst
    assert np.all(np.abs(cast) < 0.25), cast
