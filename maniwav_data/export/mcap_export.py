"""``--format mcap``: MCAP files for Foxglove.

An output name ending in ``.mcap`` is one MCAP file holding every exported episode (what
Foxglove opens in one go); any other name is a folder of ``<episode_id>.mcap`` files, one
per episode (with its augmented variants' audio), plus ``export_info.json``. The export
info is also in every file (metadata ``maniwav.export`` and an attachment). All messages
are protobuf; Foxglove's panels read the ``foxglove.*`` schemas, the ``maniwav.*`` ones are
small messages defined here.

======================  ==========================================================
topic                   schema
======================  ==========================================================
/camera                 foxglove.CompressedImage (JPEG), or with ``McapConfig(video="h264")``
                        /camera/h264: foxglove.CompressedVideo (H.264 Annex B, one
                        frame per message, SPS/PPS on keyframes, no B-frames)
/audio/contact          foxglove.RawAudio, pcm-s16 mono blocks (the Audio panel plays it)
/audio/environment      foxglove.RawAudio, the camera's other channel
/augmented/<variant>/audio/...  the same for each augmented variant (--include-augmented)
/gpmf/<FOURCC>          maniwav.TelemetrySample, every GPMF stream of the recording
                        (ACCL, GYRO, GPS5, WBAL, ISOE, ...) with its units as the camera
                        wrote them (SIUN/UNIT: ACCL "m/s²", GYRO "rad/s", GPS5
                        "deg,deg,m,m/s,m/s"), empty for unitless streams
/tf                     foxglove.FrameTransform world -> gripper (when poses exist)
/pose                   foxglove.PoseInFrame in ``world`` (when poses exist)
/gripper/width          maniwav.GripperWidth (m, when poses exist)
/episode                maniwav.EpisodeEvent at each episode's start and end
======================  ==========================================================

Log times are the recording's clock: ``start_time_utc`` of the recording (UNIX ns, 0 when
unknown) plus the video-clock time; one file of several recordings holds their episodes
in order of that time (recordings without a start time all start at 0 and overlap).
Audio is shifted by the applied offset (sample ``i`` is logged at
``audio_start_s + i / rate - audio_video_offset_s``) so a tap is heard when it is seen. Metadata records ``maniwav.export``, ``maniwav.calibration`` and
``maniwav.recording`` hold the export info, the offset and its source, and the recording's
manifest record (one per recording in the file). Messages are written in log-time order,
one frame batch at a time.
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from datetime import UTC, datetime
from fractions import Fraction
from functools import partial
from pathlib import Path
from typing import Any

import av
import imagecodecs
import numpy as np
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.CompressedVideo_pb2 import CompressedVideo
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.Pose_pb2 import Pose
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
from foxglove_schemas_protobuf.RawAudio_pb2 import RawAudio
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory, timestamp_pb2
from mcap.writer import CompressionType
from mcap_protobuf.writer import Writer

from maniwav_data.errors import ExportError
from maniwav_data.execution.executor import default_workers
from maniwav_data.media.frames import FrameRequest
from maniwav_data.media.prefetch import prefetch
from maniwav_data.progress import ProgressCallback, ProgressEvent, no_progress
from maniwav_data.store.atomic import atomic_path, write_json_atomic
from maniwav_data.store.location import parent_and_name
from maniwav_data.store.offset import CALIBRATION_FILE

from .common import (
    EXPORT_INFO_FILE,
    AudioCursor,
    ExportEpisode,
    ExportPlan,
    export_info,
    iter_frame_batches,
)

_PROTO_FILE = "maniwav/export.proto"
_MESSAGES = {
    "TelemetrySample": [("fourcc", 9, False), ("units", 9, False), ("values", 1, True)],
    "GripperWidth": [("width_m", 1, False)],
    "EpisodeEvent": [
        ("event", 9, False),
        ("episode_id", 9, False),
        ("export_index", 5, False),
        ("task", 9, False),
        ("variant", 9, False),
        ("recording_id", 9, False),
    ],
}


def _message_classes() -> dict[str, Any]:
    """The ``maniwav.*`` message classes, built from a descriptor (no generated code)."""
    pool = descriptor_pool.Default()
    try:
        pool.FindFileByName(_PROTO_FILE)
    except KeyError:
        fd = descriptor_pb2.FileDescriptorProto(
            name=_PROTO_FILE, package="maniwav", syntax="proto3"
        )
        fd.dependency.append(timestamp_pb2.DESCRIPTOR.name)
        for name, fields in _MESSAGES.items():
            msg = fd.message_type.add(name=name)
            msg.field.add(
                name="timestamp",
                number=1,
                type=descriptor_pb2.FieldDescriptorProto.TYPE_MESSAGE,
                type_name=".google.protobuf.Timestamp",
                label=descriptor_pb2.FieldDescriptorProto.LABEL_OPTIONAL,
            )
            for number, (fname, ftype, repeated) in enumerate(fields, start=2):
                msg.field.add(
                    name=fname,
                    number=number,
                    type=ftype,  # type: ignore[arg-type]
                    label=descriptor_pb2.FieldDescriptorProto.LABEL_REPEATED
                    if repeated
                    else descriptor_pb2.FieldDescriptorProto.LABEL_OPTIONAL,
                )
        pool.Add(fd)
    return {
        name: message_factory.GetMessageClass(pool.FindMessageTypeByName(f"maniwav.{name}"))
        for name in _MESSAGES
    }


MESSAGES = _message_classes()


def _stamp(ns: int) -> timestamp_pb2.Timestamp:
    return timestamp_pb2.Timestamp(seconds=ns // 1_000_000_000, nanos=ns % 1_000_000_000)


def recording_epoch_ns(record: dict[str, Any]) -> int:
    """UNIX ns of the recording's first video frame (``start_time_utc``), 0 when unknown."""
    text = record.get("start_time_utc")
    if not text:
        return 0
    try:
        when = datetime.fromisoformat(str(text))
    except ValueError:
        return 0
    if when.tzinfo is None:
        when = when.replace(tzinfo=UTC)
    # integer arithmetic: a float of UNIX ns has only ~256 ns resolution
    delta = when - datetime(1970, 1, 1, tzinfo=UTC)
    return (delta.days * 86400 + delta.seconds) * 1_000_000_000 + delta.microseconds * 1000


def rotvec_to_quaternion(rotvec: np.ndarray) -> np.ndarray:
    """``(n, 3)`` rotation vectors (rad) to ``(n, 4)`` quaternions ``x, y, z, w``."""
    rotvec = np.asarray(rotvec, np.float64).reshape(-1, 3)
    angle = np.linalg.norm(rotvec, axis=1)
    half = angle / 2
    # sin(a/2)/a tends to 1/2 at a = 0; the series keeps small angles exact
    small = angle < 1e-8
    scale = np.where(small, 0.5 - angle**2 / 48, np.sin(half) / np.where(small, 1, angle))
    return np.concatenate([rotvec * scale[:, None], np.cos(half)[:, None]], axis=1)


def pcm_s16(samples: np.ndarray) -> bytes:
    """``(n,)`` float audio in [-1, 1] as little-endian 16-bit PCM bytes (clipped)."""
    return (np.clip(samples, -1.0, 1.0) * 32767.0).round().astype("<i2").tobytes()


class _Clock:
    """Video-clock seconds to log-time nanoseconds (never negative)."""

    def __init__(self, epoch_ns: int) -> None:
        self.epoch_ns = epoch_ns

    def ns(self, t_s: float) -> int:
        return max(0, self.epoch_ns + round(t_s * 1e9))


class _H264:
    """x264 encoder giving one Annex B access unit per frame: no B-frames, no lookahead,
    SPS/PPS repeated on every keyframe so a player can start at any keyframe."""

    def __init__(self, width: int, height: int, frame_rate: Fraction, gop: int) -> None:
        self.ctx = av.CodecContext.create("libx264", "w")
        self.ctx.width, self.ctx.height = width, height
        self.ctx.pix_fmt = "yuv420p"
        self.ctx.time_base = 1 / frame_rate
        self.ctx.framerate = frame_rate
        self.ctx.options = {
            "preset": "veryfast",
            "tune": "zerolatency",
            "crf": "20",
            "g": str(gop),
            "bf": "0",
            "x264-params": "repeat-headers=1:bframes=0",
        }
        self._n = 0

    def encode(self, rgb: np.ndarray) -> list[bytes]:
        frame = av.VideoFrame.from_ndarray(rgb, format="rgb24").reformat(format="yuv420p")
        frame.pts = self._n
        self._n += 1
        return [bytes(p) for p in self.ctx.encode(frame)]

    def flush(self) -> list[bytes]:
        return [bytes(p) for p in self.ctx.encode(None)]


def _jpeg(rgb: np.ndarray, quality: int) -> bytes:
    return bytes(imagecodecs.jpeg8_encode(rgb, level=quality))


def _image_size(ep: ExportEpisode, height: int) -> tuple[int, int]:
    """Output ``(width, height)``: aspect kept, even sides (H.264 4:2:0 needs them)."""
    rec = ep.recording
    h = min(height, rec.height)
    w = round(h * rec.width / rec.height)
    return w - w % 2, h - h % 2


class _AudioMessages:
    """RawAudio messages of one exported episode's continuous audio, in time order."""

    def __init__(self, plan: ExportPlan, ep: ExportEpisode, clock: _Clock, prefix: str) -> None:
        self._plan, self._ep, self._clock = plan, ep, clock
        self._topics = [f"{prefix}/audio/{name}" for name in plan.channel_names]
        self._block = plan.options.mcap.audio_block_samples
        self._pos = ep.audio_start_sample
        self._cursor = AudioCursor(ep.read_audio)  # chunk-sized reads, not one per message
        self.topics = tuple(self._topics)

    def _time_s(self, sample: int) -> float:
        rec = self._ep.recording
        return rec.audio_start_s + sample / self._plan.sample_rate_hz - self._plan.offset_s

    def until(self, t_s: float | None) -> Iterator[tuple[int, str, Any]]:
        """Messages of blocks starting before video-clock ``t_s`` (all when None)."""
        ep, rate = self._ep, self._plan.sample_rate_hz
        while self._pos < ep.audio_stop_sample and (t_s is None or self._time_s(self._pos) < t_s):
            stop = min(self._pos + self._block, ep.audio_stop_sample)
            samples = self._cursor.read(self._pos, stop)
            ns = self._clock.ns(self._time_s(self._pos))
            for c, topic in enumerate(self._topics):
                yield (
                    ns,
                    topic,
                    RawAudio(
                        timestamp=_stamp(ns),
                        data=pcm_s16(samples[:, c]),
                        format="pcm-s16",
                        sample_rate=rate,
                        number_of_channels=1,
                    ),
                )
            self._pos = stop


def _width_message(ns: int, width_m: float) -> tuple[int, str, Any]:
    return (
        ns,
        "/gripper/width",
        MESSAGES["GripperWidth"](timestamp=_stamp(ns), width_m=float(width_m)),
    )


def _pose_messages(
    ep: ExportEpisode, clock: _Clock, lo: int, hi: int
) -> list[tuple[int, str, Any]]:
    if ep.poses is None:
        # without SLAM poses the finger tags may still give the width (detect-tags)
        if ep.gripper_width_m is None:
            return []
        return [
            _width_message(clock.ns(float(ep.frame_time_s[lo + j])), ep.gripper_width_m[lo + j])
            for j in range(hi - lo)
        ]
    out: list[tuple[int, str, Any]] = []
    pose = ep.poses.pose[lo:hi]
    quats = rotvec_to_quaternion(pose[:, 3:6])
    for j in range(hi - lo):
        ns = clock.ns(float(ep.frame_time_s[lo + j]))
        x, y, z = (float(v) for v in pose[j, :3])
        qx, qy, qz, qw = (float(v) for v in quats[j])
        out.append(
            (
                ns,
                "/tf",
                FrameTransform(
                    timestamp=_stamp(ns),
                    parent_frame_id="world",
                    child_frame_id="gripper",
                    translation=Vector3(x=x, y=y, z=z),
                    rotation=Quaternion(x=qx, y=qy, z=qz, w=qw),
                ),
            )
        )
        out.append(
            (
                ns,
                "/pose",
                PoseInFrame(
                    timestamp=_stamp(ns),
                    frame_id="world",
                    pose=Pose(
                        position=Vector3(x=x, y=y, z=z),
                        orientation=Quaternion(x=qx, y=qy, z=qz, w=qw),
                    ),
                ),
            )
        )
        out.append(_width_message(ns, ep.poses.gripper_width_m[lo + j]))
    return out


def _imu_messages(
    imu: dict[str, tuple[np.ndarray, np.ndarray, str]], clock: _Clock, t0: float, t1: float
) -> list[tuple[int, str, Any]]:
    out: list[tuple[int, str, Any]] = []
    for fourcc, (times, values, units) in imu.items():
        lo, hi = np.searchsorted(times, [t0, t1], side="left")
        for i in range(int(lo), int(hi)):
            ns = clock.ns(float(times[i]))
            out.append(
                (
                    ns,
                    f"/gpmf/{fourcc}",
                    MESSAGES["TelemetrySample"](
                        timestamp=_stamp(ns),
                        fourcc=fourcc,
                        units=units,
                        values=[float(v) for v in values[i]],
                    ),
                )
            )
    return out


def _event(ep: ExportEpisode, clock: _Clock, event: str, t_s: float) -> tuple[int, str, Any]:
    ns = clock.ns(t_s)
    return (
        ns,
        "/episode",
        MESSAGES["EpisodeEvent"](
            timestamp=_stamp(ns),
            event=event,
            episode_id=ep.episode.episode_id,
            export_index=ep.export_index,
            task=ep.episode.task,
            variant="",
            recording_id=ep.recording.recording_id,
        ),
    )


def _write_group(
    writer: Writer,
    plan: ExportPlan,
    group: list[ExportEpisode],
    clock: _Clock,
    imu: dict[str, tuple[np.ndarray, np.ndarray, str]],
    pool: ThreadPoolExecutor,
    on_batch: Any,
    sequences: dict[str, int],
) -> set[str]:
    """Write one episode (and its augmented variants' audio) in log-time order."""
    ep = group[0]
    options = plan.options
    times = ep.frame_time_s
    width, height = _image_size(ep, options.mcap.image_height)
    request = FrameRequest(size=(width, height), threads=options.decode_threads)
    h264 = (
        _H264(width, height, ep.recording.frame_rate, max(1, round(ep.recording.frame_rate)))
        if options.mcap.video == "h264"
        else None
    )
    audio = [_AudioMessages(plan, ep, clock, "")] + [
        _AudioMessages(plan, v, clock, f"/augmented/{v.variant}") for v in group[1:]
    ]
    topics: set[str] = set()
    batches = iter_frame_batches(plan.workspace, ep, request, options.batch_frames)
    for lo, frames in prefetch(batches, depth=2):
        hi = lo + len(frames)
        last = hi == ep.n_frames
        t_lo = ep.episode.start_s if lo == 0 else float(times[lo])
        t_hi = ep.episode.end_s if last else float(times[hi])
        msgs: list[tuple[int, str, Any]] = []
        if lo == 0:
            msgs.append(_event(ep, clock, "start", ep.episode.start_s))
        msgs += _camera_messages(
            times[lo:hi], frames, last, clock, h264, pool, options.mcap.jpeg_quality
        )
        msgs += _pose_messages(ep, clock, lo, hi)
        for a in audio:
            msgs += a.until(None if last else t_hi)
        msgs += _imu_messages(imu, clock, t_lo, t_hi)
        if last:
            msgs.append(_event(ep, clock, "end", ep.episode.end_s))
        msgs.sort(key=lambda m: m[0])  # stable: same-time messages keep their topic order
        topics |= _write_messages(writer, msgs, sequences)
        on_batch(hi - lo)
    return topics


def _camera_messages(
    times: np.ndarray,
    frames: np.ndarray,
    last: bool,
    clock: _Clock,
    h264: _H264 | None,
    pool: ThreadPoolExecutor,
    jpeg_quality: int,
) -> list[tuple[int, str, Any]]:
    """``(log ns, topic, message)`` of a batch of ``(b, H, W, 3)`` frames at video-clock
    ``times`` ``(b,)``: H.264 packets on ``/camera/h264`` (the encoder flushed after the
    episode's ``last`` batch), else JPEGs encoded in ``pool`` on ``/camera``."""
    msgs: list[tuple[int, str, Any]] = []
    if h264 is not None:
        packets = [h264.encode(f) for f in frames]
        if last:
            packets[-1] = packets[-1] + h264.flush()
        for j, frame_packets in enumerate(packets):
            ns = clock.ns(float(times[j]))
            for data in frame_packets:
                msgs.append(
                    (
                        ns,
                        "/camera/h264",
                        CompressedVideo(
                            timestamp=_stamp(ns), frame_id="camera", data=data, format="h264"
                        ),
                    )
                )
        return msgs
    jpegs = list(pool.map(partial(_jpeg, quality=jpeg_quality), frames))
    for j, data in enumerate(jpegs):
        ns = clock.ns(float(times[j]))
        msgs.append(
            (
                ns,
                "/camera",
                CompressedImage(timestamp=_stamp(ns), frame_id="camera", data=data, format="jpeg"),
            )
        )
    return msgs


def _write_messages(
    writer: Writer, msgs: list[tuple[int, str, Any]], sequences: dict[str, int]
) -> set[str]:
    """Write ``(log ns, topic, message)`` in the given order, numbering each topic's
    messages on from ``sequences`` (updated); returns the topics written."""
    topics: set[str] = set()
    for ns, topic, msg in msgs:
        seq = sequences.get(topic, 0)
        sequences[topic] = seq + 1
        writer.write_message(topic, msg, log_time=ns, publish_time=ns, sequence=seq)
        topics.add(topic)
    return topics


def _calibration(plan: ExportPlan) -> dict[str, str]:
    """The ``maniwav.calibration`` metadata: the offset, where it came from, and that
    calibration file's text (read once per export; it may be an object on storage)."""
    calibration = {"audio_video_offset_s": repr(plan.offset_s), "source": plan.offset_source}
    if plan.offset_source not in ("given", "none"):  # the file (or object) the offset came from
        folder, name = parent_and_name(plan.offset_source)
        calibration["calibration_json"] = folder.read_bytes(name).decode()
    elif plan.workspace.location.exists(CALIBRATION_FILE):
        calibration["workspace_calibration_json"] = plan.workspace.location.read_bytes(
            CALIBRATION_FILE
        ).decode()
    return calibration


def _file_metadata(
    writer: Writer, info: dict[str, Any], calibration: dict[str, str], log_time_ns: int
) -> None:
    """The export's own records, once per file."""
    writer.add_metadata("maniwav.export", {"export_info": json.dumps(info)})
    writer.add_metadata("maniwav.calibration", calibration)
    # The export info also travels as an attachment (Foxglove lists attachments), which
    # keeps the attachment index group non-empty: mcap's Python writer otherwise points a
    # SummaryOffset at an empty group, which `pymcap-cli doctor` reports as an error.
    writer.add_attachment(
        create_time=0,
        log_time=log_time_ns,
        name=EXPORT_INFO_FILE,
        media_type="application/json",
        data=json.dumps(info, indent=2).encode(),
    )


def _recording_metadata(writer: Writer, ep: ExportEpisode) -> None:
    """``maniwav.recording``: one record per recording in the file."""
    rec = ep.recording
    writer.add_metadata(
        "maniwav.recording",
        {
            "recording_id": rec.recording_id,
            "session_id": rec.session_id,
            "start_time_utc": str(rec.raw.get("start_time_utc")),
            "log_time_epoch_ns": str(recording_epoch_ns(rec.raw)),
            "frame_rate": f"{rec.frame_rate.numerator}/{rec.frame_rate.denominator}",
            "sample_rate_hz": str(rec.sample_rate_hz),
            "audio_start_s": repr(rec.audio_start_s),
            "camera": json.dumps(rec.raw.get("camera")),
            "manifest_record": json.dumps(rec.raw),
        },
    )


def _groups(plan: ExportPlan) -> dict[str, list[list[ExportEpisode]]]:
    """``{recording_id: [[original, variants...], ...]}`` in time order per recording."""
    out: dict[str, list[list[ExportEpisode]]] = {}
    for ep in plan.episodes:
        groups = out.setdefault(ep.recording.recording_id, [])
        if ep.variant is None:
            groups.append([ep])
        else:
            groups[-1].append(ep)
    for groups in out.values():
        groups.sort(key=lambda g: (g[0].episode.start_s, g[0].export_index))
    return out


def single_file(output: Path) -> bool:
    """Whether an MCAP export to ``output`` is one file (a ``.mcap`` name) or a folder."""
    return output.suffix.lower() == ".mcap"


def _file_name(export_id: str) -> str:
    return re.sub(r"[^A-Za-z0-9._+-]", "_", export_id) + ".mcap"


def _files(plan: ExportPlan) -> dict[str, list[list[ExportEpisode]]]:
    """``{file name: [[episode, variants...], ...]}``: every group in one file named as
    the output, or one file per episode; groups in log-time order within a file."""
    groups = [g for per_recording in _groups(plan).values() for g in per_recording]
    if single_file(plan.output):

        def start_ns(group: list[ExportEpisode]) -> int:
            ep = group[0]
            return _Clock(recording_epoch_ns(ep.recording.raw)).ns(ep.episode.start_s)

        return {plan.output.name: sorted(groups, key=start_ns)}
    return {_file_name(g[0].export_id): [g] for g in groups}


def _telemetry(
    plan: ExportPlan, ep: ExportEpisode
) -> dict[str, tuple[np.ndarray, np.ndarray, str]]:
    """The recording's GPMF streams: ``{fourcc: (times_s, values, units)}``; units as the
    camera wrote them, ``""`` when it wrote none."""
    units_of = ep.recording.raw.get("imu", {})
    return {
        fourcc: (t, v, str(units_of.get(fourcc, {}).get("units") or ""))
        for fourcc, (t, v) in plan.workspace.imu(ep.recording.recording_id).items()
    }


def _format_details(plan: ExportPlan, files: list[str], single: bool) -> dict[str, Any]:
    """The export info's ``format_details``: the layout, the files and the topics."""
    mcap = plan.options.mcap
    return {
        "layout": "one file" if single else "one file per episode",
        "files": files,
        "camera_topic": "/camera/h264" if mcap.video == "h264" else "/camera",
        "telemetry_topics": "/gpmf/<FOURCC>",
        "camera_format": mcap.video,
        "image_height": mcap.image_height,
        "audio_block_samples": mcap.audio_block_samples,
        "log_time": "recording start_time_utc (UNIX ns, 0 when unknown) + video-clock time",
    }


def export_mcap(plan: ExportPlan, progress: ProgressCallback = no_progress) -> dict[str, Any]:
    """Write the MCAP file ``plan.output`` (a ``.mcap`` name) with every episode, or the
    folder ``plan.output`` of one file per episode plus ``export_info.json``.

    Raises:
        ExportError: fewer frames written than planned (nothing is published then).
    """
    files = _files(plan)
    single = single_file(plan.output)
    details = _format_details(plan, list(files), single)
    info = export_info(plan, details)
    calibration = _calibration(plan)
    total, done = plan.n_frames, 0
    progress(ProgressEvent("export", 0, total))
    workers = plan.options.encode_threads or default_workers()
    telemetry: dict[str, dict[str, tuple[np.ndarray, np.ndarray, str]]] = {}
    with atomic_path(plan.output) as tmp, ThreadPoolExecutor(max_workers=workers) as pool:
        if not single:
            tmp.mkdir(parents=True)
        for name, groups in files.items():
            path = tmp if single else tmp / name
            with path.open("wb") as fh:
                writer = Writer(fh, compression=CompressionType.ZSTD, profile="")
                first = groups[0][0]
                _file_metadata(
                    writer,
                    info,
                    calibration,
                    _Clock(recording_epoch_ns(first.recording.raw)).ns(first.episode.start_s),
                )
                sequences: dict[str, int] = {}
                described: set[str] = set()
                for group in groups:
                    ep = group[0]
                    rec_id = ep.recording.recording_id
                    if rec_id not in described:
                        _recording_metadata(writer, ep)
                        described.add(rec_id)
                    if rec_id not in telemetry:
                        telemetry[rec_id] = _telemetry(plan, ep)
                    clock = _Clock(recording_epoch_ns(ep.recording.raw))

                    # the variants' frames are the original's (decoded once), each
                    # exported with its own audio: a batch counts once per episode
                    def on_batch(n: int, item: str = ep.export_id, k: int = len(group)) -> None:
                        nonlocal done
                        done += n * k
                        progress(ProgressEvent("export", done, total, item=item))

                    _write_group(
                        writer, plan, group, clock, telemetry[rec_id], pool, on_batch, sequences
                    )
                writer.finish()
        # checked before the output is published: a short export never appears as done
        if done != total:
            raise ExportError(f"wrote {done} of {total} frames", plan.output)
        if not single:
            write_json_atomic(tmp / EXPORT_INFO_FILE, info)
    return details
