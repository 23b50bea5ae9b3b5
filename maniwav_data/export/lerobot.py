"""``--format lerobot``: a LeRobot dataset v3.0 folder, with audio as our extension.

Layout (what lerobot 0.4.x reads with ``LeRobotDataset(repo_id, root=OUT)``)::

    meta/info.json                        codebase_version v3.0, fps, features, paths
    meta/stats.json                       min/max/mean/std/count per feature
    meta/tasks.parquet                    task strings (index) -> task_index
    meta/episodes/chunk-000/file-000.parquet   one row per episode (lengths, file indices,
                                          video/audio from/to timestamps, per-episode stats)
    data/chunk-000/file-NNN.parquet       one row per frame
    videos/observation.images.camera0/chunk-000/file-NNN.mp4   CFR H.264, frame i at i/fps
    audio/observation.audio.<channel>/chunk-000/file-NNN.wav   our extension (LeRobot's
                                          audio branch layout), float32 mono
    export_info.json                      the export info (schemas/export)

Time. LeRobot's ``fps`` is an integer and a frame's ``timestamp`` is ``frame_index / fps``.
59.94 fps footage is declared as ``fps = 60``: LeRobot time runs at 1000/1001 of capture
time. So that LeRobot's timestamp lookup lands on the captured audio, each audio file
declares ``sample_rate * fps / frame_rate`` (48048 Hz for 48 kHz audio at 59.94 fps); the
samples are the recorded ones, untouched. Per frame, ``capture_time_s`` keeps the true
video-clock time and ``audio_sample_index`` the exact sample (in the episode's audio file)
where the frame's block starts, by the block rule.

``observation.state`` and ``action`` are ``[x, y, z, rx, ry, rz, gripper_width_m]`` (UMI's
tcp pose and width); ``action`` at frame k is the state at frame k+1 (the last frame repeats
its own), the target the next step reaches. Both exist only when every episode has poses.
Augmented variants are extra episodes whose video entries point at their original's
frames (decoded and encoded once) and whose audio is the variant's.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path
from typing import Any

import av
import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import soundfile as sf

from ..atomic import atomic_path, write_json_atomic
from ..errors import ExportError
from ..progress import ProgressCallback, ProgressEvent, no_progress
from .common import (
    EXPORT_INFO_FILE,
    ExportEpisode,
    ExportPlan,
    export_info,
    iter_audio_segment,
    iter_frame_batches,
    prefetch,
    square_request,
)

CODEBASE_VERSION = "v3.0"
CHUNKS_SIZE = 1000
DATA_FILE_MB = 100
VIDEO_FILE_MB = 500
AUDIO_FILE_MB = 500
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
AUDIO_PATH = "audio/{audio_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.wav"
EPISODES_PATH = "meta/episodes/chunk-000/file-000.parquet"
CAMERA_KEY = "observation.images.camera0"
STATE_NAMES = ["x", "y", "z", "rx", "ry", "rz", "gripper_width_m"]
STATS = ("min", "max", "mean", "std", "count")


def lerobot_fps(plan: ExportPlan) -> tuple[int, Fraction]:
    """``(declared integer fps, capture frame rate)`` shared by all exported episodes.

    Raises:
        ExportError: when recordings have different frame rates.
    """
    rates = {e.recording.frame_rate for e in plan.episodes}
    if len(rates) != 1:
        raise ExportError(
            f"LeRobot needs one fps; recordings have {sorted(str(r) for r in rates)}",
            plan.workspace.root,
        )
    rate = rates.pop()
    return plan.options.lerobot_fps or max(1, round(rate)), rate


def declared_audio_rate(sample_rate_hz: int, fps: int, frame_rate: Fraction) -> int:
    """Audio rate in LeRobot time: ``sample_rate * fps / frame_rate`` (48048 for 48 kHz at
    59.94 fps declared as 60), rounded when it is not a whole number."""
    return max(1, round(Fraction(sample_rate_hz) * fps / frame_rate))


class RunningStats:
    """min/max/mean/std/count over rows, per component, in float64 (bounded memory)."""

    def __init__(self, shape: tuple[int, ...]) -> None:
        self.n = 0
        self.sum = np.zeros(shape)
        self.sq = np.zeros(shape)
        self.min = np.full(shape, np.inf)
        self.max = np.full(shape, -np.inf)

    def add(
        self, values: np.ndarray, axis: tuple[int, ...] = (0,), count: int | None = None
    ) -> None:
        v = np.asarray(values, np.float64)
        self.n += len(v) if count is None else count
        self.sum += v.sum(axis=axis)
        self.sq += (v * v).sum(axis=axis)
        self.min = np.minimum(self.min, v.min(axis=axis))
        self.max = np.maximum(self.max, v.max(axis=axis))

    def merge(self, other: RunningStats, n: int) -> None:
        self.n += n
        self.sum += other.sum
        self.sq += other.sq
        self.min = np.minimum(self.min, other.min)
        self.max = np.maximum(self.max, other.max)

    def as_dict(self, frames: int, reshape: tuple[int, ...] | None = None) -> dict[str, Any]:
        mean = self.sum / max(1, self.n)
        std = np.sqrt(np.maximum(self.sq / max(1, self.n) - mean * mean, 0.0))
        shape = reshape or self.sum.shape
        return {
            "min": self.min.reshape(shape).tolist(),
            "max": self.max.reshape(shape).tolist(),
            "mean": mean.reshape(shape).tolist(),
            "std": std.reshape(shape).tolist(),
            "count": [frames],
        }


@dataclass
class _Rolling:
    """Chunk/file indices of one file series, rolling to a new file past a size limit."""

    limit_bytes: int
    chunk: int = 0
    file: int = 0
    opened: bool = False
    position: int = 0  # frames (video) or samples (audio) already in the current file

    def next_file(self) -> None:
        self.file += 1
        if self.file == CHUNKS_SIZE:
            self.chunk, self.file = self.chunk + 1, 0
        self.position = 0


def _video_stream(path: Path, size: int, fps: int, plan: ExportPlan) -> tuple[Any, Any]:
    path.parent.mkdir(parents=True, exist_ok=True)
    container = av.open(str(path), mode="w", format="mp4")
    stream = container.add_stream("libx264", rate=fps)
    stream.width = stream.height = size
    stream.pix_fmt = "yuv420p"
    stream.time_base = Fraction(1, fps)
    stream.codec_context.options = {
        "crf": str(plan.options.lerobot_crf),
        "g": str(plan.options.lerobot_gop),
        "bf": "0",
        "preset": "veryfast",
    }
    return container, stream


@dataclass
class _Writer:
    """The data, video and audio file series of one export (streams, one episode at a time)."""

    root: Path
    plan: ExportPlan
    fps: int
    audio_rate: int
    schema: pa.Schema
    data: _Rolling = field(default_factory=lambda: _Rolling(DATA_FILE_MB << 20))
    video: _Rolling = field(default_factory=lambda: _Rolling(VIDEO_FILE_MB << 20))
    audio: _Rolling = field(default_factory=lambda: _Rolling(AUDIO_FILE_MB << 20))
    _data_writer: Any = None
    _container: Any = None
    _stream: Any = None
    _wavs: list[Any] = field(default_factory=list)

    def data_path(self) -> Path:
        return self.root / DATA_PATH.format(chunk_index=self.data.chunk, file_index=self.data.file)

    def start_data(self) -> None:
        if (
            self._data_writer is not None
            and self.data_path().stat().st_size > self.data.limit_bytes
        ):
            self._data_writer.close()
            self._data_writer = None
            self.data.next_file()
        if self._data_writer is None:
            self.data_path().parent.mkdir(parents=True, exist_ok=True)
            self._data_writer = pq.ParquetWriter(self.data_path(), self.schema)

    def write_rows(self, table: pa.Table) -> None:
        self._data_writer.write_table(table)

    def video_path(self) -> Path:
        return self.root / VIDEO_PATH.format(
            video_key=CAMERA_KEY, chunk_index=self.video.chunk, file_index=self.video.file
        )

    def start_video(self) -> None:
        if (
            self._container is not None
            and self.video_path().stat().st_size > self.video.limit_bytes
        ):
            self._close_video()
            self.video.next_file()
        if self._container is None:
            size = self.plan.options.image_size
            self._container, self._stream = _video_stream(
                self.video_path(), size, self.fps, self.plan
            )

    def write_frames(self, frames: np.ndarray) -> None:
        for rgb in frames:
            frame = av.VideoFrame.from_ndarray(rgb, format="rgb24")
            frame.pts = self.video.position
            frame.time_base = Fraction(1, self.fps)
            self.video.position += 1
            for packet in self._stream.encode(frame):
                self._container.mux(packet)

    def _close_video(self) -> None:
        if self._container is not None:
            for packet in self._stream.encode(None):
                self._container.mux(packet)
            self._container.close()
            self._container = None

    def audio_path(self, key: str) -> Path:
        return self.root / AUDIO_PATH.format(
            audio_key=key, chunk_index=self.audio.chunk, file_index=self.audio.file
        )

    def start_audio(self, keys: list[str]) -> None:
        bytes_now = self.audio.position * 4
        if self._wavs and bytes_now > self.audio.limit_bytes:
            self._close_audio()
            self.audio.next_file()
        if not self._wavs:
            for key in keys:
                path = self.audio_path(key)
                path.parent.mkdir(parents=True, exist_ok=True)
                self._wavs.append(
                    sf.SoundFile(
                        path,
                        "w",
                        samplerate=self.audio_rate,
                        channels=1,
                        subtype="FLOAT",
                        format="WAV",
                    )
                )

    def write_audio(self, samples: np.ndarray) -> None:
        for c, wav in enumerate(self._wavs):
            wav.write(np.ascontiguousarray(samples[:, c], np.float32))
        self.audio.position += len(samples)

    def _close_audio(self) -> None:
        for wav in self._wavs:
            wav.close()
        self._wavs = []

    def close(self) -> None:
        if self._data_writer is not None:
            self._data_writer.close()
            self._data_writer = None
        self._close_video()
        self._close_audio()


class _ImageStats:
    """Per-channel stats of uint8 RGB frames in LeRobot's convention (values in [0, 1],
    shape (3, 1, 1)), from exact integer sums."""

    def __init__(self) -> None:
        self.frames = 0
        self.pixels = 0
        self.sum = np.zeros(3, np.float64)
        self.sq = np.zeros(3, np.float64)
        self.min = np.full(3, 255.0)
        self.max = np.zeros(3)

    def add(self, frames: np.ndarray) -> None:
        flat = frames.reshape(-1, 3)
        self.frames += len(frames)
        self.pixels += len(flat)
        self.sum += flat.sum(axis=0, dtype=np.uint64)
        self.sq += np.square(flat, dtype=np.uint32).sum(axis=0, dtype=np.uint64)
        self.min = np.minimum(self.min, flat.min(axis=0))
        self.max = np.maximum(self.max, flat.max(axis=0))

    def as_dict(self) -> dict[str, Any]:
        n = max(1, self.pixels)
        mean = self.sum / n
        std = np.sqrt(np.maximum(self.sq / n - mean * mean, 0.0))
        shape = (3, 1, 1)
        return {
            "min": (self.min / 255).reshape(shape).tolist(),
            "max": (self.max / 255).reshape(shape).tolist(),
            "mean": (mean / 255).reshape(shape).tolist(),
            "std": (std / 255).reshape(shape).tolist(),
            "count": [self.frames],
        }

    def merged(self, other: _ImageStats) -> _ImageStats:
        out = _ImageStats()
        out.frames, out.pixels = self.frames + other.frames, self.pixels + other.pixels
        out.sum, out.sq = self.sum + other.sum, self.sq + other.sq
        out.min, out.max = np.minimum(self.min, other.min), np.maximum(self.max, other.max)
        return out


def _features(plan: ExportPlan, fps: int, audio_rate: int) -> tuple[dict[str, Any], dict[str, Any]]:
    """``(features, audio features)`` of ``meta/info.json``."""
    size = plan.options.image_size
    features: dict[str, Any] = {}
    if plan.has_poses:
        for key in ("observation.state", "action"):
            features[key] = {"dtype": "float32", "shape": [len(STATE_NAMES)], "names": STATE_NAMES}
    features[CAMERA_KEY] = {
        "dtype": "video",
        "shape": [size, size, 3],
        "names": ["height", "width", "channels"],
        "info": {
            "video.height": size,
            "video.width": size,
            "video.codec": "h264",
            "video.pix_fmt": "yuv420p",
            "video.is_depth_map": False,
            "video.fps": fps,
            "video.channels": 3,
            "has_audio": False,
        },
    }
    features["capture_time_s"] = {"dtype": "float64", "shape": [1], "names": None}
    features["audio_sample_index"] = {"dtype": "int64", "shape": [1], "names": None}
    features["timestamp"] = {"dtype": "float32", "shape": [1], "names": None}
    for key in ("frame_index", "episode_index", "index", "task_index"):
        features[key] = {"dtype": "int64", "shape": [1], "names": None}
    audio = {
        f"observation.audio.{name}": {
            "dtype": "audio",
            "shape": [1],
            "names": ["channels"],
            "info": {
                "audio.channels": 1,
                "audio.codec": "pcm_f32le",
                "audio.bit_rate": audio_rate * 32,
                "audio.sample_rate": audio_rate,
                "audio.bit_depth": 32,
                "audio.channel_layout": "mono",
                "has_audio": True,
            },
        }
        for name in plan.channel_names
    }
    return features, audio


def _schema(has_poses: bool) -> pa.Schema:
    fields = []
    if has_poses:
        vec = pa.list_(pa.float32(), len(STATE_NAMES))
        fields += [pa.field("observation.state", vec), pa.field("action", vec)]
    fields += [
        pa.field("capture_time_s", pa.float64()),
        pa.field("audio_sample_index", pa.int64()),
        pa.field("timestamp", pa.float32()),
        pa.field("frame_index", pa.int64()),
        pa.field("episode_index", pa.int64()),
        pa.field("index", pa.int64()),
        pa.field("task_index", pa.int64()),
    ]
    return pa.schema(fields)


def _state(ep: ExportEpisode) -> np.ndarray:
    """``(n, 7) float32`` ``[x, y, z, rx, ry, rz, gripper_width_m]``."""
    assert ep.poses is not None
    return np.concatenate([ep.poses.pose, ep.poses.gripper_width_m[:, None]], axis=1).astype(
        np.float32
    )


def _episode_table(
    ep: ExportEpisode, fps: int, index_base: int, task_index: int, audio_base: int, has_poses: bool
) -> dict[str, np.ndarray]:
    n = ep.n_frames
    frame_index = np.arange(n, dtype=np.int64)
    cols: dict[str, np.ndarray] = {}
    if has_poses:
        state = _state(ep)
        cols["observation.state"] = state
        cols["action"] = np.concatenate([state[1:], state[-1:]], axis=0)
    cols["capture_time_s"] = np.asarray(ep.frame_time_s, np.float64)
    cols["audio_sample_index"] = audio_base + ep.block_start_sample - ep.block_start_sample[0]
    cols["timestamp"] = (frame_index / fps).astype(np.float32)
    cols["frame_index"] = frame_index
    cols["episode_index"] = np.full(n, ep.export_index, np.int64)
    cols["index"] = index_base + frame_index
    cols["task_index"] = np.full(n, task_index, np.int64)
    return cols


def _arrow(cols: dict[str, np.ndarray], schema: pa.Schema) -> pa.Table:
    arrays = []
    for f in schema:
        v = cols[f.name]
        if pa.types.is_fixed_size_list(f.type):
            arrays.append(pa.FixedSizeListArray.from_arrays(pa.array(v.reshape(-1)), v.shape[1]))
        else:
            arrays.append(pa.array(v, type=f.type))
    return pa.Table.from_arrays(arrays, schema=schema)


def export_lerobot(plan: ExportPlan, progress: ProgressCallback = no_progress) -> dict[str, Any]:
    """Write ``plan`` as a LeRobot v3.0 dataset folder at ``plan.output``."""
    fps, frame_rate = lerobot_fps(plan)
    audio_rate = declared_audio_rate(plan.sample_rate_hz, fps, frame_rate)
    features, audio_features = _features(plan, fps, audio_rate)
    audio_keys = list(audio_features)
    details: dict[str, Any] = {
        "fps": fps,
        "capture_frame_rate": f"{frame_rate.numerator}/{frame_rate.denominator}",
        "lerobot_time_per_capture_time": str(frame_rate / fps),
        "audio_declared_sample_rate_hz": audio_rate,
        "audio_capture_sample_rate_hz": plan.sample_rate_hz,
        "audio_features": audio_features,
        "audio_features_in_info_features": plan.options.lerobot_audio_in_features,
        "camera_key": CAMERA_KEY,
    }
    info_doc = export_info(plan, details)
    schema = _schema(plan.has_poses)
    tasks: dict[str, int] = {}
    for ep in plan.episodes:
        tasks.setdefault(ep.episode.task, len(tasks))

    total, done = plan.n_frames, 0
    progress(ProgressEvent("export", 0, total))
    rows: list[dict[str, Any]] = []
    totals: dict[str, RunningStats] = {}
    image_total = _ImageStats()
    with atomic_path(plan.output) as tmp:
        tmp.mkdir(parents=True)
        w = _Writer(tmp, plan, fps, audio_rate, schema)
        index_base = 0
        video_entry: dict[str, Any] = {}
        image_stats = _ImageStats()
        for ep in plan.episodes:
            if ep.variant is None:  # decode and encode the frames once per original
                w.start_video()
                first = w.video.position
                image_stats = _ImageStats()
                batches = iter_frame_batches(
                    plan.workspace, ep, square_request(plan.options), plan.options.batch_frames
                )
                for _lo, frames in prefetch(batches, depth=2):
                    w.write_frames(frames)
                    image_stats.add(frames)
                    done += len(frames)
                    progress(ProgressEvent("export", done, total, item=ep.export_id))
                video_entry = {
                    f"videos/{CAMERA_KEY}/chunk_index": w.video.chunk,
                    f"videos/{CAMERA_KEY}/file_index": w.video.file,
                    f"videos/{CAMERA_KEY}/from_timestamp": first / fps,
                    f"videos/{CAMERA_KEY}/to_timestamp": w.video.position / fps,
                }
            else:
                done += ep.n_frames
                progress(ProgressEvent("export", done, total, item=ep.export_id))
            image_total = image_total.merged(image_stats)

            w.start_audio(audio_keys)
            audio_first = w.audio.position
            for _offset, samples in iter_audio_segment(ep):
                w.write_audio(samples[:, : len(audio_keys)])
            audio_entry: dict[str, Any] = {}
            for key in audio_keys:
                audio_entry[f"audio/{key}/chunk_index"] = w.audio.chunk
                audio_entry[f"audio/{key}/file_index"] = w.audio.file
                audio_entry[f"audio/{key}/from_timestamp"] = audio_first / audio_rate
                audio_entry[f"audio/{key}/to_timestamp"] = w.audio.position / audio_rate

            w.start_data()
            cols = _episode_table(
                ep, fps, index_base, tasks[ep.episode.task], audio_first, plan.has_poses
            )
            w.write_rows(_arrow(cols, schema))
            ep_stats: dict[str, Any] = {}
            for key, values in cols.items():
                st = RunningStats(values.shape[1:] or (1,))
                st.add(values.reshape(len(values), -1))
                totals.setdefault(key, RunningStats(st.sum.shape)).merge(st, st.n)
                ep_stats[key] = st.as_dict(ep.n_frames)
            ep_stats[CAMERA_KEY] = image_stats.as_dict()
            rows.append(
                {
                    "episode_index": ep.export_index,
                    "tasks": [ep.episode.task],
                    "length": ep.n_frames,
                    "data/chunk_index": w.data.chunk,
                    "data/file_index": w.data.file,
                    "dataset_from_index": index_base,
                    "dataset_to_index": index_base + ep.n_frames,
                    **video_entry,
                    **audio_entry,
                    "meta/episodes/chunk_index": 0,
                    "meta/episodes/file_index": 0,
                    "maniwav/episode_id": ep.episode.episode_id,
                    "maniwav/variant": ep.variant,
                    "maniwav/recording_id": ep.recording.recording_id,
                    **{
                        f"stats/{key}/{stat}": value
                        for key, s in ep_stats.items()
                        for stat, value in s.items()
                    },
                }
            )
            index_base += ep.n_frames
        w.close()

        stats = {key: st.as_dict(st.n) for key, st in totals.items()}
        stats[CAMERA_KEY] = image_total.as_dict()
        info = {
            "codebase_version": CODEBASE_VERSION,
            "robot_type": "umi_gripper",
            "total_episodes": len(plan.episodes),
            "total_frames": total,
            "total_tasks": len(tasks),
            "chunks_size": CHUNKS_SIZE,
            "data_files_size_in_mb": DATA_FILE_MB,
            "video_files_size_in_mb": VIDEO_FILE_MB,
            "audio_files_size_in_mb": AUDIO_FILE_MB,
            "fps": fps,
            "splits": {"train": f"0:{len(plan.episodes)}"},
            "data_path": DATA_PATH,
            "video_path": VIDEO_PATH,
            "audio_path": AUDIO_PATH,
            "features": {
                **features,
                **(audio_features if plan.options.lerobot_audio_in_features else {}),
            },
            "maniwav": details,
        }
        meta = tmp / "meta"
        (meta / "episodes/chunk-000").mkdir(parents=True)
        write_json_atomic(meta / "info.json", info)
        write_json_atomic(meta / "stats.json", stats)
        pd.DataFrame({"task_index": list(tasks.values())}, index=list(tasks)).to_parquet(
            meta / "tasks.parquet"
        )
        episodes = pa.Table.from_pylist(rows)
        # a column of None would be typed null; keep the variant a string column
        column = episodes.schema.get_field_index("maniwav/variant")
        episodes = episodes.set_column(
            column, "maniwav/variant", episodes.column(column).cast(pa.string())
        )
        pq.write_table(episodes, tmp / EPISODES_PATH)
        write_json_atomic(tmp / EXPORT_INFO_FILE, info_doc)
    return details
