"""Decode video frames of a recording by frame index, across GoPro chapters.

Frames are identified by their presentation timestamp, never by counting decoder output,
so B-frames, dropped frames and chapter joins cannot shift an index. Decoding uses
FFmpeg's frame threads; an optional centre square crop and area-averaging resize run in an
FFmpeg filter graph (as UMI's ``INTER_AREA`` on a 2028x2028 crop). The crop only moves plane
pointers and libswscale scales the Y, U and V planes at their native 4:2:0 subsampling
straight into planar RGB at the output size, so no full-size RGB frame is ever made.
Decoding runs in its own thread a few frames ahead of the scaling
(:func:`~.prefetch.prefetch`), so the decoder's frame threads are fed while the previous
frame is scaled. With ``segment_decoders``, a resized range is instead cut at the
container's keyframes into pieces of about :data:`SEGMENT_FRAMES` frames that single-threaded
decoders decode and scale at once, handed out in order: the same frames, but no decoder
thread waits on another's reference rows, so the cores stay busy.
What to decode comes as a :class:`ChapteredVideo` (the store's ``Recording`` is one): its
chapters in the recording's global frame numbering, and a local file for each (for a
remote source, the workspace's cached copy), so this layer reads files, not workspaces.
"""

from __future__ import annotations

import os
import queue
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import av
import numpy as np

from maniwav_data.errors import MediaError

from .chapters import ChapteredVideo
from .prefetch import prefetch
from .probe import ffmpeg_reason


@dataclass(frozen=True)
class FrameRequest:
    """How frames should come out.

    Attributes:
        size: ``(width, height)`` of the output, or None for the source size.
        center_crop_square: crop the centre ``min(w, h)`` square first (UMI: 2028x2028 of
            2704x2028) so that the resize keeps the aspect ratio.
        threads: decoder threads; 0 lets FFmpeg choose.
        skip_loop_filter: skip H.264/HEVC in-loop deblocking (FFmpeg's
            ``skip_loop_filter=all``). Decoding a deblocked stream is cheaper, but every
            frame differs slightly from the exact decode and the difference drifts until
            the next keyframe: invisible after a 9x area reduction, not meant for full size
            (figures: docs/performance.md, Export).
            Off here; the 224 px exports turn it on for sources at least 4x their image size
            (``ExportConfig.decode_skip_loop_filter``).
        segment_decoders: with ``size`` set, decode keyframe-aligned pieces of the range
            with this many single-threaded decoders at once (0: one per core, at most
            :data:`MAX_SEGMENT_DECODERS`) instead of one decoder with ``threads`` frame
            threads; 1 turns it off. The frames are the same (each piece starts at a
            keyframe, which no later frame looks behind). A range too short for two pieces,
            or a container without a keyframe index, is decoded the usual way.
    """

    size: tuple[int, int] | None = None
    center_crop_square: bool = False
    threads: int = 0
    skip_loop_filter: bool = False
    segment_decoders: int = 1


# a piece ends at the first keyframe this many frames after its start: 2 s at 59.94 fps,
# a few GoPro GOPs; each decoder holds one piece being made and one made, so memory is
# about 2 x decoders x SEGMENT_FRAMES scaled frames (224 px RGB: 18 MB a piece)
SEGMENT_FRAMES = 120
MAX_SEGMENT_DECODERS = 4


def _graph(
    stream: av.VideoStream, request: FrameRequest, threads: int | None = None
) -> av.filter.Graph | None:
    if request.size is None and not request.center_crop_square:
        return None
    graph = av.filter.Graph()
    if threads is not None:
        graph.threads = threads
    src = graph.add_buffer(template=stream)
    ctx = stream.codec_context
    link_request_filters(graph, src, ctx.width, ctx.height, request)
    graph.configure()
    return graph


def link_request_filters(
    graph: av.filter.Graph, src: Any, width: int, height: int, request: FrameRequest
) -> None:
    """Link ``request``'s crop, resize and RGB conversion from ``src`` (a ``width`` x
    ``height`` buffer) to a buffer sink: the chain every export's frames go through, also
    used on live frames at deployment (:mod:`maniwav_data.deploy.images`)."""
    last = src
    if request.center_crop_square:
        side = min(width, height)
        last_crop = graph.add("crop", f"{side}:{side}:{(width - side) // 2}:{(height - side) // 2}")
        last.link_to(last_crop)
        last = last_crop
    if request.size is not None:
        w, h = request.size
        scale = graph.add("scale", f"{w}:{h}:flags=area")
        last.link_to(scale)
        # scaled straight into planar RGB, then repacked (a shuffle, no arithmetic): each
        # output pixel gets its own chroma and swscale's vectorised planar writer, where
        # scaling into packed rgb24 runs the vertical filter in C and shares one chroma
        # sample between two pixels: faster, and without packed rgb24's colour cast
        # (bench_export.py prints both; docs/performance.md, Export)
        planar = graph.add("format", "gbrp")
        scale.link_to(planar)
        last = planar
    fmt = graph.add("format", "rgb24")
    last.link_to(fmt)
    sink = graph.add("buffersink")
    fmt.link_to(sink)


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


def _open(
    path: Path, name: Path | str, request: FrameRequest, threads: int
) -> tuple[av.container.InputContainer, av.VideoStream]:
    try:
        container = av.open(str(path), mode="r", metadata_errors="replace")
    except (av.error.FFmpegError, OSError) as err:
        raise MediaError(f"cannot open video ({ffmpeg_reason(err)})", name) from err
    stream = container.streams.video[0]
    stream.thread_type = "AUTO"
    stream.codec_context.thread_count = threads
    if request.skip_loop_filter:
        stream.codec_context.options = {"skip_loop_filter": "all"}
    return container, stream


def _convert(graph: av.filter.Graph | None, frame: av.VideoFrame, name: Path | str) -> np.ndarray:
    try:
        if graph is not None:
            graph.push(frame)
            return graph.pull().to_ndarray()
        return frame.to_ndarray(format="rgb24")
    except av.error.FFmpegError as err:
        raise MediaError(f"video frame conversion failed ({err})", name) from err


def _decode_range(
    path: Path,
    name: Path | str,
    local_pts: np.ndarray,
    lo: int,
    hi: int,
    index_base: int,
    request: FrameRequest,
) -> Iterator[tuple[int, np.ndarray]]:
    if request.segment_decoders != 1 and request.size is not None:
        decoders = request.segment_decoders or min(os.cpu_count() or 1, MAX_SEGMENT_DECODERS)
        if decoders > 1:
            pieces = _keyframe_pieces(path, name, local_pts, lo, hi)
            if len(pieces) > 1:
                yield from _decode_pieces(
                    path, name, local_pts, pieces, index_base, request, decoders
                )
                return
    container, stream = _open(path, name, request, request.threads)
    with container:
        graph = _graph(stream, request)
        # decoding runs in its own thread, a few frames ahead, while this one scales and
        # converts the previous frame (both release the GIL): the decoder's frame threads
        # are fed without waiting for the filter graph. The filter graph runs here, outside
        # the decoding thread's handler, so _convert names the file in its own errors
        for i, frame in prefetch(_decoded(container, stream, local_pts, lo, hi, name), 4):
            yield index_base + i, _convert(graph, frame, name)


def keyframe_pieces(
    keyframe_dts: np.ndarray, first_dts: int, local_pts: np.ndarray, lo: int, hi: int
) -> list[tuple[int, int]]:
    """Cut local frames ``lo..hi`` into ``[(start, stop)]`` pieces that start at keyframes.

    Args:
        keyframe_dts: ``(k,)`` decoding timestamps of the keyframes (the container's index).
        first_dts: decoding timestamp of the stream's first frame; ``local_pts[0] -
            first_dts`` is the stream's reordering delay, which turns a keyframe's
            decoding timestamp into its presentation timestamp.
        local_pts: ``(n,)`` presentation timestamps of the chapter's frames, in order.

    Returns:
        Consecutive pieces covering ``lo..hi``; each after the first starts at a keyframe
        and each is at least :data:`SEGMENT_FRAMES` frames long, except a piece at the end
        too short to stand alone, which joins the one before.
    """
    key_pts = np.asarray(keyframe_dts, np.int64) + (int(local_pts[0]) - int(first_dts))
    at = np.searchsorted(local_pts, key_pts)
    inside = at < len(local_pts)
    at, key_pts = at[inside], key_pts[inside]
    # a keyframe whose estimated pts is no frame's pts is not cut at (the estimate is off
    # for this stream, and a cut elsewhere would decode from the keyframe before it)
    kf = at[local_pts[at] == key_pts]
    starts = [lo]
    for k in np.unique(kf).tolist():
        if k >= starts[-1] + SEGMENT_FRAMES and k <= hi - SEGMENT_FRAMES // 2:
            starts.append(int(k))
    return list(zip(starts, [*starts[1:], hi], strict=True))


def _keyframe_pieces(
    path: Path, name: Path | str, local_pts: np.ndarray, lo: int, hi: int
) -> list[tuple[int, int]]:
    if hi - lo < 2 * SEGMENT_FRAMES:
        return [(lo, hi)]
    container, stream = _open(path, name, FrameRequest(), 1)
    with container:
        entries = stream.index_entries
        if len(entries) == 0:
            return [(lo, hi)]
        dts = np.fromiter((e.timestamp for e in entries), np.int64, len(entries))
        key = np.fromiter((e.is_keyframe for e in entries), bool, len(entries))
    return keyframe_pieces(dts[key], int(dts.min()), local_pts, lo, hi)


def _decode_pieces(
    path: Path,
    name: Path | str,
    local_pts: np.ndarray,
    pieces: list[tuple[int, int]],
    index_base: int,
    request: FrameRequest,
    decoders: int,
) -> Iterator[tuple[int, np.ndarray]]:
    """Decode ``pieces`` with ``decoders`` threads, piece ``j`` on thread ``j % decoders``,
    each with its own single-threaded decoder and filter graph; yield their frames in order."""
    decoders = min(decoders, len(pieces))
    assert request.size is not None
    width, height = request.size
    # one made piece waits per decoder; a decoder makes its next one meanwhile
    slots: list[queue.Queue[tuple[str, Any]]] = [queue.Queue(maxsize=1) for _ in range(decoders)]
    stop = threading.Event()

    def put(slot: queue.Queue[tuple[str, Any]], item: tuple[str, Any]) -> bool:
        while not stop.is_set():
            try:
                slot.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def run(w: int) -> None:
        try:
            container, stream = _open(path, name, request, 1)
            with container:
                # one slice thread: the decoders already fill the cores, and swscale's
                # slice threads cost hand-offs
                graph = _graph(stream, request, threads=1)
                for j in range(w, len(pieces), decoders):
                    a, b = pieces[j]
                    # one array a piece, not one a frame: fewer, larger blocks, which the
                    # exports keep out of the allocator's heaps (media/allocator.py)
                    out = np.empty((b - a, height, width, 3), np.uint8)
                    got: list[int] = []
                    for i, frame in _decoded(container, stream, local_pts, a, b, name):
                        if stop.is_set():
                            return
                        out[len(got)] = _convert(graph, frame, name)
                        got.append(index_base + i)
                    if not put(slots[w], ("piece", (got, out))):
                        return
        except BaseException as err:  # handed to the consumer, re-raised there
            put(slots[w], ("error", err))

    threads = [
        threading.Thread(target=run, args=(w,), name=f"maniwav-decoder-{w}", daemon=True)
        for w in range(decoders)
    ]
    for t in threads:
        t.start()
    try:
        for j in range(len(pieces)):
            kind, value = slots[j % decoders].get()
            if kind == "error":
                raise value
            indices, frames = value
            del value
            for k, index in enumerate(indices):
                # a copy: a view would keep the whole piece alive for as long as a consumer
                # keeps one of its frames (the copy is cheap)
                yield index, frames[k].copy()
            # the piece's memory goes back now, not when the next piece has arrived
            del frames
    finally:
        stop.set()
        for t, slot in zip(threads, slots, strict=True):
            while t.is_alive():
                try:
                    slot.get_nowait()
                except queue.Empty:
                    t.join(timeout=0.05)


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
