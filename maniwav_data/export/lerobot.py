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

With ``LeRobotConfig.audio_blocks`` the data rows also hold, per channel ``k``,
``observation.audio.mic_<k>``: ``(samples_per_block,) float32``, frame k's block by the
block rule (what umi-zarr's ``data/mic_<k>`` holds), a plain feature that lerobot 0.4.x
loads and windows with ``delta_timestamps`` (``info.json["maniwav"]["audio_blocks"]``
names the block length and rule).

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

import contextlib
import os
import shutil
import tempfile
from collections.abc import Callable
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

from maniwav_data.config.export import ExportConfig
from maniwav_data.errors import ExportError, StorageError
from maniwav_data.media.prefetch import prefetch
from maniwav_data.progress import ProgressCallback, ProgressEvent, no_progress
from maniwav_data.store.atomic import atomic_path, storage_error, write_json_atomic

from .common import (
    BLOCK_RULE,
    EXPORT_INFO_FILE,
    AudioCursor,
    ExportEpisode,
    ExportPlan,
    episode_blocks,
    export_info,
    iter_audio_segment,
    iter_frame_batches,
    shard_groups,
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
SEGMENT_FILE = "video.mp4"
ROWS_FILE = "data.parquet"


def lerobot_fps(plan: ExportPlan) -> tuple[int, Fraction]:
    """``(declared integer fps, capture frame rate)`` shared by all exported episodes.

    Raises:
        ExportError: when recordings have different frame rates.
    """
    rates = {e.recording.frame_rate for e in plan.episodes}
    if len(rates) != 1:
        raise ExportError(
            f"LeRobot needs one fps; recordings have {sorted(str(r) for r in rates)}",
            plan.workspace.location,
        )
    rate = rates.pop()
    return plan.options.lerobot.fps or max(1, round(rate)), rate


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
    stream.codec_context.options = x264_options(plan.options)
    stream.codec_context.thread_count = plan.options.lerobot.x264_threads
    return container, stream


def x264_options(options: ExportConfig) -> dict[str, str]:
    """libx264 options of the LeRobot videos (also what bench_export.py measures)."""
    return {
        "crf": str(options.lerobot.crf),
        "g": str(options.lerobot.gop),
        "bf": "0",
        # superfast: a faster encode than veryfast at the same quality for a few more
        # bytes; fastdecode (CAVLC, no in-loop deblocking) halves the training loader's
        # decode, paid every epoch (figures: docs/performance.md, Export)
        "preset": "superfast",
        "tune": "fastdecode",
    }


_SFC_SET_ADD_PEAK_CHUNK = 0x1050  # libsndfile's sf_command: add a PEAK chunk or not


def _wav_error(err: Exception, path: Path) -> StorageError:
    """A WAV write that libsndfile refused, as the storage error it is.

    libsndfile reports a failed ``write(2)`` as "System error", without its errno; the
    files are ours and float PCM always encodes, so the cause is the disk: full when it
    has no room left (what other writers say on ENOSPC), else not writable.
    """
    try:
        free = shutil.disk_usage(path.parent).free
    except OSError:
        free = 0
    problem = "disk full" if free < _FULL_BELOW_BYTES else "cannot write"
    # its error string alone: the full message names the file, here a scratch path
    why = getattr(err, "error_string", None) or str(err)
    return StorageError(f"{problem} (libsndfile: {why.rstrip('.')})", path)


_FULL_BELOW_BYTES = 1 << 20


@contextlib.contextmanager
def _writing_wav(path: Path) -> Any:
    """Map libsndfile's errors while writing ``path`` to :func:`_wav_error`."""
    try:
        yield
    except sf.LibsndfileError as err:
        raise _wav_error(err, path) from err


def float_wav(path: Path, rate_hz: int) -> sf.SoundFile:
    """A float32 mono WAV opened for writing, without libsndfile's PEAK chunk.

    libsndfile adds a PEAK chunk (each channel's peak and a write time stamp) to float
    files by default; the time stamp would make two exports of the same audio differ.
    soundfile has no option for it, so the libsndfile command is sent through its
    cffi handle before any sample is written.
    """
    with _writing_wav(path):
        wav = sf.SoundFile(path, "w", samplerate=rate_hz, channels=1, subtype="FLOAT", format="WAV")
    # another soundfile build without the handle: the files are still valid WAVs
    with contextlib.suppress(AttributeError):
        sf._snd.sf_command(wav._file, _SFC_SET_ADD_PEAK_CHUNK, sf._ffi.NULL, 0)
    return wav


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
    _extradata: bytes = b""
    _time_base: Any = None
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

    def append_segment(self, path: Path, n_frames: int) -> int:
        """Copy the packets of one episode's encoded segment into the current video file
        (no re-encoding), shifted to follow what the file holds; returns its first frame.

        A new file starts past the size limit, or when the segment's H.264 parameter sets
        differ from the file's (a file has one ``avcC``; LeRobot v3 episodes name their
        file, so either way the dataset stays valid).

        Raises:
            ExportError: the segment is unreadable or has another frame count.
        """
        try:
            src = av.open(str(path))
        except av.FFmpegError as err:
            raise ExportError(f"video segment unreadable: {err}", path) from err
        with src:
            stream = src.streams.video[0]
            extradata = bytes(stream.codec_context.extradata or b"")
            if self._container is not None and (
                self.video_path().stat().st_size > self.video.limit_bytes
                or extradata != self._extradata
                or stream.time_base != self._time_base
            ):
                self._close_video()
                self.video.next_file()
            if self._container is None:
                self.video_path().parent.mkdir(parents=True, exist_ok=True)
                self._container = av.open(str(self.video_path()), mode="w", format="mp4")
                self._stream = self._container.add_stream_from_template(stream)
                self._extradata, self._time_base = extradata, stream.time_base
            first = self.video.position
            base = stream.time_base
            shift = Fraction(first, self.fps) / base if base else Fraction(1, 3)
            if shift.denominator != 1:
                raise ExportError(f"segment time base {base} cannot hold 1/{self.fps} s", path)
            count = 0
            for packet in src.demux(stream):
                if packet.dts is None or packet.pts is None:  # the end-of-stream packet
                    continue
                packet.pts = packet.pts + int(shift)
                packet.dts = packet.dts + int(shift)
                packet.stream = self._stream
                self._container.mux(packet)
                count += 1
        if count != n_frames:
            raise ExportError(f"video segment has {count} frames, expected {n_frames}", path)
        self.video.position += n_frames
        return first

    def _close_video(self) -> None:
        if self._container is not None:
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
                self._wavs.append(float_wav(path, self.audio_rate))

    def write_audio(self, samples: np.ndarray) -> None:
        for c, wav in enumerate(self._wavs):
            with _writing_wav(Path(wav.name)):
                wav.write(np.ascontiguousarray(samples[:, c], np.float32))
        self.audio.position += len(samples)

    def _close_audio(self) -> None:
        wavs, self._wavs = self._wavs, []
        for wav in wavs:
            with _writing_wav(Path(wav.name)):
                wav.close()

    def close(self) -> None:
        if self._data_writer is not None:
            self._data_writer.close()
            self._data_writer = None
        self._close_video()
        self._close_audio()


_VALUES = np.arange(256, dtype=np.float64)
_SQUARES = _VALUES**2


def stats_frame_indices(n_frames: int) -> np.ndarray:
    """The frames of an ``n_frames`` episode whose pixels make its image statistics, as
    LeRobot chooses them (``lerobot.datasets.compute_stats.sample_indices``): ``n ** 0.75``
    frames, at least 100 (or all, when fewer), at most 10 000, evenly spaced by
    ``round(linspace(0, n - 1, k))``. LeRobot computes its own datasets' image statistics
    on these frames and stores their number as ``count``; a 30 s episode at 59.94 fps
    samples 276 of 1798 frames. ``(k,) int64``, sorted, unique."""
    if n_frames <= 0:
        return np.zeros(0, np.int64)
    low = min(100, n_frames)
    k = max(low, min(int(n_frames**0.75), 10_000))
    return np.unique(np.round(np.linspace(0, n_frames - 1, k)).astype(np.int64))


class _ImageStats:
    """Per-channel stats of uint8 RGB frames in LeRobot's convention (values in [0, 1],
    shape (3, 1, 1)), from exact integer sums over the frames LeRobot samples
    (:func:`stats_frame_indices`)."""

    def __init__(self) -> None:
        self.frames = 0
        self.pixels = 0
        self.sum = np.zeros(3, np.float64)
        self.sq = np.zeros(3, np.float64)
        self.min = np.full(3, 255.0)
        self.max = np.zeros(3)

    def add(self, frames: np.ndarray) -> None:
        """Add ``(b, H, W, 3) uint8`` frames.

        Sums come from a 256-bin histogram per channel (exact, as the direct sums): axis-0
        reductions over ``(n, 3)`` pixels cost more than the frame's H.264 encoding, a
        ``bincount`` a tenth of that (docs/performance.md, Export).
        """
        flat = frames.reshape(-1, 3)
        self.frames += len(frames)
        self.pixels += len(flat)
        for c in range(3):
            counts = np.bincount(flat[:, c], minlength=256).astype(np.float64)
            seen = np.flatnonzero(counts)
            self.sum[c] += counts @ _VALUES
            self.sq[c] += counts @ _SQUARES
            self.min[c] = min(self.min[c], float(seen[0]))
            self.max[c] = max(self.max[c], float(seen[-1]))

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

    def to_doc(self) -> dict[str, Any]:
        """The exact sums as JSON (integers below 2**53 are exact in float64 and JSON)."""
        return {
            "frames": self.frames,
            "pixels": self.pixels,
            **{k: getattr(self, k).tolist() for k in ("sum", "sq", "min", "max")},
        }

    @classmethod
    def from_doc(cls, doc: dict[str, Any]) -> _ImageStats:
        out = cls()
        out.frames, out.pixels = int(doc["frames"]), int(doc["pixels"])
        for k in ("sum", "sq", "min", "max"):
            setattr(out, k, np.asarray(doc[k], np.float64))
        return out

    def merged(self, other: _ImageStats) -> _ImageStats:
        out = _ImageStats()
        out.frames, out.pixels = self.frames + other.frames, self.pixels + other.pixels
        out.sum, out.sq = self.sum + other.sum, self.sq + other.sq
        out.min, out.max = np.minimum(self.min, other.min), np.maximum(self.max, other.max)
        return out


def block_keys(plan: ExportPlan) -> list[str]:
    """The per-frame block features (``lerobot_audio_blocks``), one per channel, named as
    umi-zarr's ``data/mic_<k>``; empty when the option is off."""
    if not plan.options.lerobot.audio_blocks:
        return []
    return [f"observation.audio.mic_{k}" for k in range(len(plan.channel_names))]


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
    for key in block_keys(plan):
        features[key] = {
            "dtype": "float32",
            "shape": [plan.options.samples_per_block],
            "names": None,
        }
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


def _schema(has_poses: bool, blocks: list[str], samples_per_block: int) -> pa.Schema:
    fields = []
    if has_poses:
        vec = pa.list_(pa.float32(), len(STATE_NAMES))
        fields += [pa.field("observation.state", vec), pa.field("action", vec)]
    fields += [
        pa.field("capture_time_s", pa.float64()),
        pa.field("audio_sample_index", pa.int64()),
        *(pa.field(key, pa.list_(pa.float32(), samples_per_block)) for key in blocks),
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
    ep: ExportEpisode,
    fps: int,
    index_base: int,
    task_index: int,
    audio_base: int,
    has_poses: bool,
    episode_index: int,
    blocks: dict[str, np.ndarray] | None = None,
) -> dict[str, np.ndarray]:
    """The episode's rows; ``blocks``: ``{feature: (n, samples_per_block) float32}``."""
    n = ep.n_frames
    frame_index = np.arange(n, dtype=np.int64)
    cols: dict[str, np.ndarray] = {}
    if has_poses:
        state = _state(ep)
        cols["observation.state"] = state
        cols["action"] = np.concatenate([state[1:], state[-1:]], axis=0)
    cols["capture_time_s"] = np.asarray(ep.frame_time_s, np.float64)
    cols["audio_sample_index"] = audio_base + ep.block_start_sample - ep.block_start_sample[0]
    cols.update(blocks or {})
    cols["timestamp"] = (frame_index / fps).astype(np.float32)
    cols["frame_index"] = frame_index
    cols["episode_index"] = np.full(n, episode_index, np.int64)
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


def _columns(table: pa.Table) -> dict[str, np.ndarray]:
    """``{column: (n,) or (n, k) numpy}`` of a table in our schema (the inverse of _arrow)."""
    cols: dict[str, np.ndarray] = {}
    for f in table.schema:
        col = table.column(f.name).combine_chunks()
        if pa.types.is_fixed_size_list(f.type):
            flat = col.flatten().to_numpy(zero_copy_only=False)
            cols[f.name] = flat.reshape(len(col), f.type.list_size)
        else:
            cols[f.name] = col.to_numpy(zero_copy_only=False)
    return cols


@dataclass(frozen=True)
class _Layout:
    """What every shard and the assembly derive from the plan alike."""

    fps: int
    frame_rate: Fraction
    audio_rate: int
    features: dict[str, Any]
    audio_features: dict[str, Any]
    schema: pa.Schema
    block_keys: list[str]

    @property
    def audio_keys(self) -> list[str]:
        return list(self.audio_features)


def _layout(plan: ExportPlan) -> _Layout:
    fps, frame_rate = lerobot_fps(plan)
    audio_rate = declared_audio_rate(plan.sample_rate_hz, fps, frame_rate)
    features, audio_features = _features(plan, fps, audio_rate)
    blocks = block_keys(plan)
    schema = _schema(plan.has_poses, blocks, plan.options.samples_per_block)
    return _Layout(fps, frame_rate, audio_rate, features, audio_features, schema, blocks)


def segment_audio_file(k: int, key: str) -> str:
    """File of the shard holding channel ``key`` of the group's ``k``-th episode."""
    return f"audio-{k:03d}.{key}.wav"


def write_lerobot_shard(
    plan: ExportPlan,
    indices: tuple[int, ...],
    folder: Path,
    progress: ProgressCallback = no_progress,
    done_base: int = 0,
) -> dict[str, Any]:
    """Write one shard: an original episode (``plan.episodes[indices[0]]``) and its
    augmented variants (the rest of ``indices``), into ``folder``.

    The shard holds what is expensive or position-free; :class:`LeRobotAssembler` places
    it in the dataset:

    - ``video.mp4``: the original's frames, one H.264 segment starting with a keyframe,
      frame i at i/fps (variants share their original's frames, as in LeRobot's files);
    - ``audio-<k>.<feature>.wav``: episode k's audio per channel, float32 mono at the
      declared rate;
    - ``data.parquet``: the rows of the group's episodes in the dataset's schema with
      group-local ``episode_index`` (k), ``index`` (from 0), ``audio_sample_index`` (from
      the start of the episode's own audio) and ``task_index`` 0.

    ``progress`` gets ``ProgressEvent("export", done_base + frames, plan.n_frames)``.

    Returns:
        The original's image statistics as exact sums (the marker's ``image_stats``).
    """
    lay = _layout(plan)
    folder.mkdir(parents=True, exist_ok=True)
    done = done_base

    def advance(n_frames: int, item: str) -> None:
        nonlocal done
        done += n_frames
        progress(ProgressEvent("export", done, plan.n_frames, item=item))

    original = plan.episodes[indices[0]]
    image_doc = _encode_segment(
        plan, original, folder / SEGMENT_FILE, lay.fps, lambda n: advance(n, original.export_id)
    )
    tables = []
    index_base = 0
    for k, i in enumerate(indices):
        ep = plan.episodes[i]
        if k:  # a variant's frames are its original's, already encoded
            advance(ep.n_frames, ep.export_id)
        _write_episode_audio(ep, folder, k, lay)
        tables.append(_shard_rows(plan, lay, ep, k, index_base))
        index_base += ep.n_frames
    pq.write_table(pa.concat_tables(tables), folder / ROWS_FILE)
    return image_doc


def _encode_segment(
    plan: ExportPlan,
    ep: ExportEpisode,
    path: Path,
    fps: int,
    on_batch: Callable[[int], None],
) -> dict[str, Any]:
    """Encode the episode's frames into one H.264 segment at ``path`` (frame i at i/fps),
    calling ``on_batch(frames)`` per batch.

    Returns:
        The episode's image statistics as exact sums (:meth:`_ImageStats.to_doc`).
    """
    container, stream = _video_stream(path, plan.options.image_size, fps, plan)
    image = _ImageStats()
    sampled = stats_frame_indices(ep.n_frames)
    try:
        position = 0
        batches = iter_frame_batches(
            plan.workspace,
            ep,
            square_request(plan.options, ep.recording),
            plan.options.batch_frames,
        )
        for lo, frames in prefetch(batches, depth=2):
            for rgb in frames:
                frame = av.VideoFrame.from_ndarray(rgb, format="rgb24")
                frame.pts = position
                frame.time_base = Fraction(1, fps)
                position += 1
                for packet in stream.encode(frame):
                    container.mux(packet)
            picked = sampled[(sampled >= lo) & (sampled < lo + len(frames))] - lo
            if len(picked):
                image.add(frames[picked])
            on_batch(len(frames))
        for packet in stream.encode(None):
            container.mux(packet)
    finally:
        container.close()
    return image.to_doc()


def _write_episode_audio(ep: ExportEpisode, folder: Path, k: int, lay: _Layout) -> None:
    """The episode's continuous audio, one float32 WAV per channel
    (:func:`segment_audio_file`) at the declared rate."""
    wavs = [
        float_wav(folder / segment_audio_file(k, key), lay.audio_rate) for key in lay.audio_keys
    ]
    try:
        for _offset, samples in iter_audio_segment(ep):
            for c, wav in enumerate(wavs):
                with _writing_wav(Path(wav.name)):
                    wav.write(np.ascontiguousarray(samples[:, c], np.float32))
    finally:
        for wav in wavs:
            with _writing_wav(Path(wav.name)):
                wav.close()


def _shard_rows(
    plan: ExportPlan, lay: _Layout, ep: ExportEpisode, k: int, index_base: int
) -> pa.Table:
    """The episode's rows in the dataset's schema, group-local (``episode_index`` k,
    ``index`` from ``index_base``), with the block rule's blocks where exported."""
    blocks = None
    if lay.block_keys:
        # the block rule's blocks, as umi-zarr's data/mic_<k> (one read of the episode)
        cut = episode_blocks(
            ep, AudioCursor(ep.read_audio), 0, ep.n_frames, plan.options.samples_per_block
        )
        blocks = {key: cut[:, :, c] for c, key in enumerate(lay.block_keys)}
    cols = _episode_table(
        ep, lay.fps, index_base, 0, 0, plan.has_poses, episode_index=k, blocks=blocks
    )
    return _arrow(cols, lay.schema)


def _format_details(plan: ExportPlan, lay: _Layout) -> dict[str, Any]:
    """The export info's ``format_details`` (also ``info.json["maniwav"]``): the time
    and audio rates LeRobot declares against the captured ones, and the audio blocks."""
    details: dict[str, Any] = {
        "fps": lay.fps,
        "capture_frame_rate": f"{lay.frame_rate.numerator}/{lay.frame_rate.denominator}",
        "lerobot_time_per_capture_time": str(lay.frame_rate / lay.fps),
        "audio_declared_sample_rate_hz": lay.audio_rate,
        "audio_capture_sample_rate_hz": plan.sample_rate_hz,
        "audio_features": lay.audio_features,
        "audio_features_in_info_features": plan.options.lerobot.audio_in_features,
        "camera_key": CAMERA_KEY,
    }
    if lay.block_keys:
        details["audio_blocks"] = {
            "features": dict(zip(lay.block_keys, plan.channel_names, strict=True)),
            "samples_per_block": plan.options.samples_per_block,
            "sample_rate_hz": plan.sample_rate_hz,
            "audio_video_offset_s": plan.offset_s,
            "block_rule": BLOCK_RULE,
            "start_column": "audio_sample_index",
        }
    return details


class LeRobotAssembler:
    """Builds the dataset folder ``root`` from the shards of a plan, group by group in
    export order: video segments are remuxed into the rolling video files (packets copied,
    never re-encoded), audio appended to the rolling WAVs, rows shifted to their dataset
    positions and written to the rolling data files; :meth:`finish` writes ``meta/``.

    The one-process export and the sharded export both go through this class, so their
    datasets are the same file for file.
    """

    def __init__(self, plan: ExportPlan, root: Path) -> None:
        self.plan = plan
        self.lay = _layout(plan)
        self.root = root
        root.mkdir(parents=True)
        self.writer = _Writer(root, plan, self.lay.fps, self.lay.audio_rate, self.lay.schema)
        self.tasks: dict[str, int] = {}
        for ep in plan.episodes:
            self.tasks.setdefault(ep.episode.task, len(self.tasks))
        self.rows: list[dict[str, Any]] = []
        self.totals: dict[str, RunningStats] = {}
        self.image_total = _ImageStats()
        self.index_base = 0

    def add(self, indices: tuple[int, ...], folder: Path, image_doc: dict[str, Any]) -> None:
        """Append the shard in ``folder`` of the episodes ``indices`` (one original and
        its variants, the next ones in export order).

        Raises:
            ExportError: the shard does not hold what the plan says (naming the file).
        """
        plan, lay, w, fps = self.plan, self.lay, self.writer, self.lay.fps
        original = plan.episodes[indices[0]]
        first = w.append_segment(folder / SEGMENT_FILE, original.n_frames)
        video_entry = {
            f"videos/{CAMERA_KEY}/chunk_index": w.video.chunk,
            f"videos/{CAMERA_KEY}/file_index": w.video.file,
            f"videos/{CAMERA_KEY}/from_timestamp": first / fps,
            f"videos/{CAMERA_KEY}/to_timestamp": w.video.position / fps,
        }
        image_stats = _ImageStats.from_doc(image_doc)
        rows_path = folder / ROWS_FILE
        table = pq.read_table(rows_path)
        if not table.schema.equals(lay.schema):
            raise ExportError("shard rows do not have the dataset's columns", rows_path)
        local = _columns(table)
        lo = 0
        for k, i in enumerate(indices):
            ep = plan.episodes[i]
            n = ep.n_frames
            cols = {key: values[lo : lo + n].copy() for key, values in local.items()}
            if len(cols["frame_index"]) != n or np.any(cols["episode_index"] != k):
                raise ExportError(f"shard rows of {ep.export_id} are not its {n} frames", rows_path)
            self.image_total = self.image_total.merged(image_stats)

            w.start_audio(lay.audio_keys)
            audio_first = w.audio.position
            self._append_audio(folder, k, ep)
            audio_entry = self._audio_entry(audio_first)

            # group-local positions become dataset positions
            cols["audio_sample_index"] += audio_first
            cols["episode_index"][:] = ep.export_index
            cols["index"] += self.index_base - lo
            cols["task_index"][:] = self.tasks[ep.episode.task]
            w.start_data()
            w.write_rows(_arrow(cols, lay.schema))
            ep_stats = self._episode_stats(cols, n)
            ep_stats[CAMERA_KEY] = image_stats.as_dict()
            self.rows.append(self._episode_row(ep, {**video_entry, **audio_entry}, ep_stats))
            self.index_base += n
            lo += n

    def _audio_entry(self, audio_first: int) -> dict[str, Any]:
        """The episode row's ``audio/<key>/...`` file and time range, from sample
        ``audio_first`` of the current audio file to its end."""
        w, rate = self.writer, self.lay.audio_rate
        entry: dict[str, Any] = {}
        for key in self.lay.audio_keys:
            entry[f"audio/{key}/chunk_index"] = w.audio.chunk
            entry[f"audio/{key}/file_index"] = w.audio.file
            entry[f"audio/{key}/from_timestamp"] = audio_first / rate
            entry[f"audio/{key}/to_timestamp"] = w.audio.position / rate
        return entry

    def _episode_stats(self, cols: dict[str, np.ndarray], n: int) -> dict[str, Any]:
        """Per-feature statistics of one episode's rows, also merged into the dataset's."""
        ep_stats: dict[str, Any] = {}
        for key, values in cols.items():
            st = RunningStats(values.shape[1:] or (1,))
            st.add(values.reshape(len(values), -1))
            self.totals.setdefault(key, RunningStats(st.sum.shape)).merge(st, st.n)
            ep_stats[key] = st.as_dict(n)
        return ep_stats

    def _episode_row(
        self, ep: ExportEpisode, files: dict[str, Any], ep_stats: dict[str, Any]
    ) -> dict[str, Any]:
        """The episode's row of ``meta/episodes``: its place in the data, video and audio
        ``files`` (their entries), our ids, and its statistics."""
        w, n = self.writer, ep.n_frames
        return {
            "episode_index": ep.export_index,
            "tasks": [ep.episode.task],
            "length": n,
            "data/chunk_index": w.data.chunk,
            "data/file_index": w.data.file,
            "dataset_from_index": self.index_base,
            "dataset_to_index": self.index_base + n,
            **files,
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

    def _append_audio(self, folder: Path, k: int, ep: ExportEpisode) -> None:
        lay = self.lay
        paths = [folder / segment_audio_file(k, key) for key in lay.audio_keys]
        try:
            wavs = [sf.SoundFile(p) for p in paths]
        except (sf.LibsndfileError, OSError) as err:
            raise ExportError(f"shard audio of {ep.export_id} unreadable: {err}", folder) from err
        try:
            for p, wav in zip(paths, wavs, strict=True):
                if wav.frames != ep.n_audio_samples or wav.samplerate != lay.audio_rate:
                    raise ExportError(
                        f"shard audio holds {wav.frames} samples at {wav.samplerate} Hz, expected "
                        f"{ep.n_audio_samples} at {lay.audio_rate} Hz",
                        p,
                    )
            step = 480_000
            for _lo in range(0, ep.n_audio_samples, step):
                block = [wav.read(step, dtype="float32") for wav in wavs]
                self.writer.write_audio(np.stack(block, axis=1))
        finally:
            for wav in wavs:
                wav.close()

    def abort(self) -> None:
        """Close open files (after an error; the caller removes the folder)."""
        self.writer.close()

    def finish(self) -> dict[str, Any]:
        """Close the file series and write ``meta/`` and the export info; returns the
        format details (``export_info.format_details``)."""
        plan, lay = self.plan, self.lay
        self.writer.close()
        details = _format_details(plan, lay)
        stats = {key: st.as_dict(st.n) for key, st in self.totals.items()}
        stats[CAMERA_KEY] = self.image_total.as_dict()
        info = {
            "codebase_version": CODEBASE_VERSION,
            "robot_type": "umi_gripper",
            "total_episodes": len(plan.episodes),
            "total_frames": plan.n_frames,
            "total_tasks": len(self.tasks),
            "chunks_size": CHUNKS_SIZE,
            "data_files_size_in_mb": DATA_FILE_MB,
            "video_files_size_in_mb": VIDEO_FILE_MB,
            "audio_files_size_in_mb": AUDIO_FILE_MB,
            "fps": lay.fps,
            "splits": {"train": f"0:{len(plan.episodes)}"},
            "data_path": DATA_PATH,
            "video_path": VIDEO_PATH,
            "audio_path": AUDIO_PATH,
            "features": {
                **lay.features,
                **(lay.audio_features if plan.options.lerobot.audio_in_features else {}),
            },
            "maniwav": details,
        }
        meta = self.root / "meta"
        (meta / "episodes/chunk-000").mkdir(parents=True)
        write_json_atomic(meta / "stats.json", stats)
        pd.DataFrame({"task_index": list(self.tasks.values())}, index=list(self.tasks)).to_parquet(
            meta / "tasks.parquet"
        )
        episodes = pa.Table.from_pylist(self.rows)
        # a column of None would be typed null; keep the variant a string column
        column = episodes.schema.get_field_index("maniwav/variant")
        episodes = episodes.set_column(
            column, "maniwav/variant", episodes.column(column).cast(pa.string())
        )
        pq.write_table(episodes, self.root / EPISODES_PATH)
        write_json_atomic(self.root / EXPORT_INFO_FILE, export_info(plan, details))
        write_json_atomic(meta / "info.json", info)  # last: what LeRobot opens first
        return details


def export_lerobot(plan: ExportPlan, progress: ProgressCallback = no_progress) -> dict[str, Any]:
    """Write ``plan`` as a LeRobot v3.0 dataset folder at ``plan.output``, in this process.

    Each original episode (with its variants) is written as a shard into a scratch folder
    beside the output and appended by :class:`LeRobotAssembler` at once (then removed), the
    same two steps a sharded export runs on workers, so both give the same dataset.
    """
    groups = shard_groups(plan)
    total, done = plan.n_frames, 0
    progress(ProgressEvent("export", 0, total))
    with (
        atomic_path(plan.output) as tmp,
        # named with our pid, so a later export removes it if this one is killed
        tempfile.TemporaryDirectory(
            prefix=f".{plan.output.name}.shard-{os.getpid()}-", dir=tmp.parent
        ) as scratch,
    ):
        assembler = LeRobotAssembler(plan, tmp)
        try:
            for group, indices in groups:
                folder = Path(scratch) / group
                image = write_lerobot_shard(plan, indices, folder, progress, done)
                done += sum(plan.episodes[i].n_frames for i in indices)
                assembler.add(indices, folder, image)
                shutil.rmtree(folder)  # scratch stays one episode's size
            details = assembler.finish()
        except (StorageError, OSError) as err:
            assembler.abort()
            named = err if isinstance(err, StorageError) else storage_error(err, scratch, True)
            if named is None or not (named.path or "").startswith(scratch):
                raise
            # the scratch folder is ours and gone: name the output the user asked for
            rel = Path(named.path or scratch).relative_to(scratch).as_posix()
            raise StorageError(f"{named.message} (writing the shard {rel})", plan.output) from err
        except BaseException:
            assembler.abort()
            raise
    return details
