"""Decode video frames of a recording by frame index, across GoPro chapters.

Frames are identified by their presentation timestamp, never by counting decoder output,
so B-frames, dropped frames and chapter joins cannot shift an index. Decoding uses
FFmpeg's frame threads; an optional centre square crop and area-averaging resize run in an
FFmpeg filter graph (as UMI's ``INTER_AREA`` on a 2028x2028 crop). The crop only moves plane
pointers and libswscale scales the Y, U and V planes at their native 4:2:0 subsampling
straight into planar RGB at the output size, so no full-size RGB frame is ever made.
Decoding runs in its own thread a few frames ahead of the scaling
(:func:`~.prefetch.prefetch`), so the decoder's frame threads are fed while the previous
frame is scaled.
What to decode comes as a :class:`ChapteredVideo` (the store's ``Recording`` is one): its
chapters in the recording's global frame numbering, and a local file for each (for a
remote source, the workspace's cached copy), so this layer reads files, not workspaces.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import av
import numpy as np

from maniwav_data.errors import MediaError

from .chapters import ChapteredVideo
from .prefetch import prefetch


@dataclass(frozen=True)
class FrameRequest:
    """How frames should come out.

    Attributes:
        size: ``(width, height)`` of the output, or None for the source size.
        center_crop_square: crop the centre ``min(w, h)`` square first (UMI: 2028x2028 of
            2704x2028) so that the resize keeps the aspect ratio.
        threads: decoder threads; 0 lets FFmpeg choose.
        skip_loop_filter: skip H.264/HEVC in-loop deblocking (FFmpeg's
            ``skip_loop_filter=all``). Decoding costs about 20 % less on a deblocked 2.7K
            stream, but every frame differs slightly from the exact decode and the
            difference drifts until the next keyframe (worst frame 49.0 dB PSNR at 224x224
            on a 30-frame GOP; invisible after a 9x area reduction, not meant for full size).
            Off here; the 224 px exports turn it on for sources at least 4x their image size
            (``ExportOptions.decode_skip_loop_filter``).
    """

    size: tuple[int, int] | None = None
    center_crop_square: bool = False
    threads: int = 0
    skip_loop_filter: bool = False


def _graph(stream: av.VideoStream, request: FrameRequest) -> av.filter.Graph | None:
    if request.size is None and not request.center_crop_square:
        return None
    graph = av.filter.Graph()
    src = graph.add_buffer(template=stream)
    last = src
    ctx = stream.codec_context
    if request.center_crop_square:
        side = min(ctx.width, ctx.height)
        last_crop = graph.add(
            "crop", f"{side}:{side}:{(ctx.width - side) // 2}:{(ctx.height - side) // 2}"
        )
        last.link_to(last_crop)
        last = last_crop
    if request.size is not None:
        w, h = request.size
        scale = graph.add("scale", f"{w}:{h}:flags=area")
        last.link_to(scale)
        # scaled straight into planar RGB, then repacked (a shuffle, no arithmetic): each
        # output pixel gets its own chroma and swscale's vectorised planar writer, where
        # scaling into packed rgb24 runs the vertical filter in C and shares one chroma
        # sample between two pixels. 2028^2 to 224^2: 0.3 ms a frame less, and a worst
        # frame of 54.7-59.2 dB from an exact float conversion + area average instead of
        # 42.2-43.9 dB with a colour cast (bench_export.py prints both)
        planar = graph.add("format", "gbrp")
        scale.link_to(planar)
        last = planar
    fmt = graph.add("format", "rgb24")
    last.link_to(fmt)
    sink = graph.add("buffersink")
    fmt.link_to(sink)
    graph.configure()
    return graph


def iter_frames(
    rec: ChapteredVideo,
    frame_pts: np.ndarray,
    start: int,
    stop: int,
    request: FrameRequest | None = None,
) -> Iterator[tuple[int, np.ndarray]]:
    """Yield ``(frame index, (H, W, 3) uint8 RGB)`` for frames ``start <= i < stop``.

    Args:
        rec: the recording's video (its chapters and their pts offsets).
        frame_pts: ``(n_frames,)`` global frame pts from :meth:`Workspace.frame_pts`.
        start, stop: global frame index range.
        request: output size and crop.

    Raises:
        MediaError: when a source cannot be opened or decoded.
    """
    request = request or FrameRequest()
    start, stop = max(0, start), min(stop, len(frame_pts))
    for k, chapter in enumerate(rec.video_chapters()):
        first, count = chapter.first_frame, chapter.n_frames
        lo, hi = max(start, first), min(stop, first + count)
        if lo >= hi:
            continue
        local_pts = frame_pts[first : first + count] - chapter.pts_offset
        yield from _decode_range(
            rec.chapter_file(k),
            chapter.source,
            local_pts,
            lo - first,
            hi - first,
            first,
            request,
        )


def _decode_range(
    path: Path,
    name: Path | str,
    local_pts: np.ndarray,
    lo: int,
    hi: int,
    index_base: int,
    request: FrameRequest,
) -> Iterator[tuple[int, np.ndarray]]:
    try:
        container = av.open(str(path), mode="r", metadata_errors="replace")
    except (av.error.FFmpegError, OSError) as err:
        raise MediaError(f"cannot open video ({err})", name) from err
    with container:
        stream = container.streams.video[0]
        stream.thread_type = "AUTO"
        stream.codec_context.thread_count = request.threads
        if request.skip_loop_filter:
            stream.codec_context.options = {"skip_loop_filter": "all"}
        graph = _graph(stream, request)
        # decoding runs in its own thread, a few frames ahead, while this one scales and
        # converts the previous frame (both release the GIL): the decoder's frame threads
        # are fed without waiting for the filter graph
        for i, frame in prefetch(_decoded(container, stream, local_pts, lo, hi, name), 4):
            # the filter graph runs here, outside the decoding thread's handler: its errors
            # need their own (one line naming the file, as a decoding error)
            try:
                if graph is not None:
                    graph.push(frame)
                    rgb = graph.pull().to_ndarray()
                else:
                    rgb = frame.to_ndarray(format="rgb24")
            except av.error.FFmpegError as err:
                raise MediaError(f"video frame conversion failed ({err})", name) from err
            yield index_base + i, rgb


def _decoded(
    container: av.container.InputContainer,
    stream: av.VideoStream,
    local_pts: np.ndarray,
    lo: int,
    hi: int,
    name: Path | str,
) -> Iterator[tuple[int, av.VideoFrame]]:
    """Yield ``(local frame index, decoded frame)`` for local frames ``lo <= i < hi``, by pts."""
    target = int(local_pts[lo])
    last = int(local_pts[hi - 1])
    if lo > 0:
        container.seek(target, stream=stream, backward=True, any_frame=False)
    try:
        for frame in container.decode(stream):
            if frame.pts is None:
                continue
            pts = int(frame.pts)
            if pts < target:
                continue
            if pts > last:
                break
            i = int(np.searchsorted(local_pts, pts))
            if i >= len(local_pts) or local_pts[i] != pts:
                continue  # a frame the index does not list (should not happen in MP4)
            yield i, frame
    except av.error.FFmpegError as err:
        raise MediaError(f"video decode failed ({err})", name) from err
