"""Probe one MP4: streams, exact frame timestamps, timecode, camera, without decoding video.

Frame presentation times come from the container's sample index (``stream.index_entries``,
decode timestamps after FFmpeg applied the edit list) plus the ``ctts`` composition offsets
read by :mod:`maniwav_data.media.mp4box`. That reads no video bytes, so probing a 60 s 2.7K
file costs milliseconds. Where the index cannot be trusted (not MP4, or FFmpeg changed the
sample count while applying an edit list) the video packets are demuxed instead: slower but
still no decoding.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import av
import numpy as np

from maniwav_data.errors import InputError, MediaError

from .mp4box import MovieBoxes, read_movie_boxes
from .timebase import Timecode, fraction_str, parse_timecode

GPMD_HANDLER = "GoPro MET"


@dataclass(frozen=True)
class VideoInfo:
    """The video track.

    Attributes:
        frame_rate: exact average rate as ``"num/den"`` (``"60000/1001"``).
        time_base: the stream's time base as ``"num/den"``.
        first_pts: presentation timestamp of the first frame, in ``time_base`` units.
    """

    codec: str
    width: int
    height: int
    pix_fmt: str | None
    frame_rate: str
    time_base: str
    frame_count: int
    duration_s: float
    has_b_frames: bool
    first_pts: int
    bit_rate: int | None


@dataclass(frozen=True)
class AudioInfo:
    """The audio track as the container declares it (decoding refines the start time).

    Attributes:
        container_start_offset_s: the audio stream's start time minus the video's, from the
            container's timestamps; positive when audio starts after the first frame.
    """

    codec: str
    sample_rate_hz: int
    channels: int
    layout: str
    time_base: str
    container_start_offset_s: float


@dataclass(frozen=True)
class CameraInfo:
    """Camera identity where the file records it."""

    model: str | None
    serial: str | None
    firmware: str | None


@dataclass(frozen=True)
class ProbeResult:
    """Everything ingest learns from a file without decoding video.

    Attributes:
        frame_pts: ``(frame_count,) int64`` presentation timestamps in presentation order,
            in units of ``video.time_base``.
        gpmd_stream_index: index of the GoPro telemetry stream, or None.
    """

    path: Path
    size_bytes: int
    format_name: str
    duration_s: float
    video: VideoInfo
    audio: AudioInfo
    camera: CameraInfo
    timecode: Timecode | None
    creation_time: str | None
    frame_pts: np.ndarray
    gpmd_stream_index: int | None


def _frame_pts(
    container: av.container.InputContainer, stream: av.VideoStream, boxes: MovieBoxes | None
) -> np.ndarray:
    entries = stream.index_entries
    track = boxes.tracks.get(stream.id) if boxes is not None else None
    if entries is not None and len(entries) > 0 and track is not None:
        dts = np.fromiter((e.timestamp for e in entries), dtype=np.int64, count=len(entries))
        keep = np.fromiter((not e.is_discard for e in entries), dtype=bool, count=len(entries))
        if track.ctts is None:
            return np.sort(dts[keep])
        if track.sample_count == len(entries) and len(track.ctts) == len(entries):
            return np.sort((dts + track.ctts)[keep])
    # Fallback: demux the video packets (reads the bytes, still decodes nothing), in a
    # container of its own: the caller's must stay unread, since seeking back to 0 lands on
    # the first video keyframe and would skip audio that starts before it.
    with av.open(container.name, mode="r", metadata_errors="replace") as own:
        pts = [p.pts for p in own.demux(own.streams.video[stream.index]) if p.pts is not None]
    return np.sort(np.asarray(pts, dtype=np.int64))


def _past_end(stream: av.stream.Stream, file_size: int) -> tuple[int, int]:
    """(index entries whose bytes lie past ``file_size``, index entries) of a stream."""
    entries = stream.index_entries
    if entries is None or len(entries) == 0:
        return 0, 0
    ends = np.fromiter((e.pos + e.size for e in entries), dtype=np.int64, count=len(entries))
    return int(np.count_nonzero(ends > file_size)), len(entries)


def _check_present(
    container: av.container.InputContainer, boxes: MovieBoxes | None, path: Path, size: int
) -> None:
    """Fail a file whose index lists media the file does not hold.

    A copy cut short after a front ``moov`` (``faststart``) keeps a whole index: FFmpeg
    then serves the frames and samples still there and stops, which would pass for a
    short recording. Each sample's byte range from the index is compared with the file.
    """
    lost = []
    for kind, stream in (
        ("video", container.streams.video[0]),
        ("audio", container.streams.audio[0]),
    ):
        track = boxes.tracks.get(stream.id) if boxes is not None else None
        if track is not None and track.timescale == 0:
            raise MediaError(f"{kind} track's mdhd timescale is 0 (corrupt header)", path)
        missing, listed = _past_end(stream, size)
        unit = "frames" if kind == "video" else "packets"
        if missing:
            lost.append(f"{missing} of {listed} {kind} {unit}")
        if (
            track is not None
            and track.sized_samples
            and track.sample_count is not None
            and listed < track.sample_count
        ):
            # a corrupt stsc/stco drops samples from FFmpeg's index; an edit list only adds
            raise MediaError(
                f"corrupt {kind} index: it places {listed} of the {track.sample_count} "
                f"{unit} its stsz lists",
                path,
            )
    if lost:
        raise MediaError(
            f"truncated: {' and '.join(lost)} lie past the end of the file ({size} bytes)", path
        )


def _camera(container: av.container.InputContainer, boxes: MovieBoxes | None) -> CameraInfo:
    meta = dict(container.metadata)
    firmware = meta.get("firmware")
    model = meta.get("model") or meta.get("com.apple.quicktime.model")
    serial = meta.get("serial") or meta.get("camera_serial")
    if boxes is not None and boxes.udta_gpmf:
        try:
            from .gpmf import device_info

            info = device_info(boxes.udta_gpmf)
        except Exception:
            info = {}
        model = info.get("model") or model
        serial = info.get("serial") or serial
        firmware = info.get("firmware") or firmware
    return CameraInfo(model=model, serial=serial, firmware=firmware)


def read_camera(path: str | Path) -> CameraInfo:
    """The camera a file records (model, serial, firmware), from its tags and its GPMF
    device header, without reading frames: what ingest groups chapters by.

    Raises:
        InputError, MediaError: as :func:`open_media`.
    """
    path = Path(path)
    try:
        boxes: MovieBoxes | None = read_movie_boxes(path)
    except MediaError:
        boxes = None
    if boxes is not None and boxes.udta_gpmf:
        # a GoPro says it in moov/udta/GPMF: no need to open the container (FFmpeg
        # decodes a frame to open a 2.7K file, ~0.1 s)
        try:
            from .gpmf import device_info

            info = device_info(boxes.udta_gpmf)
        except Exception:
            info = {}
        if info.get("serial"):
            return CameraInfo(info.get("model"), info["serial"], info.get("firmware"))
    with open_media(path) as container:
        return _camera(container, boxes)


def _timecode(container: av.container.InputContainer, frame_rate: Fraction) -> Timecode | None:
    texts = [s.metadata.get("timecode") for s in container.streams]
    texts.append(container.metadata.get("timecode"))
    for text in texts:
        if text:
            return parse_timecode(text, frame_rate)
    return None


def ffmpeg_reason(err: BaseException) -> str:
    """PyAV's error as the reason part of a one-line message: FFmpeg's text, lower case,
    without the ``[Errno 1094995529]`` and the quoted path that ``str(err)`` adds (the
    :class:`MediaError` names the file already)."""
    text = getattr(err, "strerror", None) or str(err)
    text = str(text).strip().rstrip(".")
    return text[:1].lower() + text[1:] if text[1:2].islower() else text


def open_media(path: str | Path) -> av.container.InputContainer:
    """Open a media file read-only, with the errors ingest reports.

    Raises:
        InputError: when the file cannot be read.
        MediaError: when it is empty or not a media file.
    """
    path = Path(path)
    try:
        size = path.stat().st_size
    except OSError as err:
        raise InputError(f"cannot read file ({err.strerror})", path) from err
    if size == 0:
        raise MediaError("file is empty (0 bytes)", path)
    try:
        # a bit error in a tag must not make the file unreadable: tags are not media
        return av.open(str(path), mode="r", metadata_errors="replace")
    except (av.error.FFmpegError, OSError) as err:
        raise MediaError(f"not a readable media file ({ffmpeg_reason(err)})", path) from err


def probe(path: str | Path, container: av.container.InputContainer | None = None) -> ProbeResult:
    """Probe an MP4 recording read-only.

    Args:
        path: the file.
        container: the file already opened with :func:`open_media` (opening a 2.7K file
            costs about 0.1 s, as FFmpeg decodes a frame to learn the stream parameters,
            so ingest opens each file once); left open.

    Raises:
        MediaError: when the file is empty, not a media file, truncated, or lacks a video
            or an audio track.
    """
    path = Path(path)
    if container is None:
        with open_media(path) as opened:
            return _probe(opened, path)
    return _probe(container, path)


def _probe(container: av.container.InputContainer, path: Path) -> ProbeResult:
    size = path.stat().st_size
    try:
        boxes: MovieBoxes | None = read_movie_boxes(path)
    except MediaError:
        if "mp4" in container.format.name or "mov" in container.format.name:
            raise
        boxes = None
    if not container.streams.video:
        raise MediaError("no video track", path)
    if not container.streams.audio:
        raise MediaError("no audio track", path)
    _check_present(container, boxes, path, size)
    vs = container.streams.video[0]
    as_ = container.streams.audio[0]
    if vs.time_base is None or as_.time_base is None:
        raise MediaError("stream without a time base", path)
    frame_pts = _frame_pts(container, vs, boxes)
    if len(frame_pts) == 0:
        raise MediaError("video track has no frames (truncated?)", path)
    v_tb = Fraction(vs.time_base.numerator, vs.time_base.denominator)
    a_tb = Fraction(as_.time_base.numerator, as_.time_base.denominator)
    first_pts = int(frame_pts[0])
    if len(frame_pts) > 1:
        # The nominal rate is the most common frame interval: FFmpeg's average rate is
        # frames / duration, which a few dropped frames turn into 16000/273 for 59.94 fps.
        deltas, counts = np.unique(np.diff(frame_pts), return_counts=True)
        frame_duration = int(deltas[np.argmax(counts)])
        if frame_duration <= 0:
            raise MediaError("video frames share a timestamp", path)
        frame_rate = 1 / (frame_duration * v_tb)
    else:
        rate = vs.average_rate or vs.guessed_rate
        if not rate:
            raise MediaError("video frame rate unknown", path)
        frame_rate = Fraction(rate.numerator, rate.denominator)
        frame_duration = round(1 / (frame_rate * v_tb))
    duration_s = float((int(frame_pts[-1]) - first_pts + frame_duration) * v_tb)
    a_start = as_.start_time if as_.start_time is not None else 0
    gpmd = None
    for s in container.streams:
        if s.type == "data" and GPMD_HANDLER in (s.metadata.get("handler_name") or ""):
            gpmd = s.index
    ctx = vs.codec_context
    # a corrupt sample description (stsd) leaves FFmpeg without a decoder for the track
    for kind, codec in (("video", ctx), ("audio", as_.codec_context)):
        if codec is None or not getattr(codec, "name", None):
            raise MediaError(f"{kind} track has no known codec (corrupt sample description)", path)
    return ProbeResult(
        path=path,
        size_bytes=size,
        format_name=container.format.name,
        duration_s=duration_s,
        video=VideoInfo(
            codec=ctx.name,
            width=ctx.width,
            height=ctx.height,
            pix_fmt=ctx.pix_fmt,
            frame_rate=fraction_str(frame_rate),
            time_base=fraction_str(v_tb),
            frame_count=len(frame_pts),
            duration_s=duration_s,
            has_b_frames=bool(ctx.has_b_frames),
            first_pts=first_pts,
            bit_rate=ctx.bit_rate or None,
        ),
        audio=AudioInfo(
            codec=as_.codec_context.name,
            sample_rate_hz=int(as_.codec_context.sample_rate),
            channels=int(as_.codec_context.channels),
            layout=as_.codec_context.layout.name,
            time_base=fraction_str(a_tb),
            container_start_offset_s=float(a_start * a_tb - first_pts * v_tb),
        ),
        camera=_camera(container, boxes),
        timecode=_timecode(container, frame_rate),
        creation_time=container.metadata.get("creation_time"),
        frame_pts=frame_pts,
        gpmd_stream_index=gpmd,
    )
