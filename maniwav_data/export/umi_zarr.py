"""``--format umi-zarr``: the replay buffer UMI's and ManiWAV's training code reads.

Layout (zarr format 2; a folder, or a ``.zarr.zip`` when the output name ends in ``.zip``)::

    .zattrs                       {"maniwav_export": export info (schemas/export)}
    meta/episode_ends             (E,) int64 cumulative frame counts, uncompressed
    data/camera0_rgb              (N, S, S, 3) uint8, chunks (1, S, S, 3), imagecodecs_jpeg
                                  (4:4:4) or, with camera_codec="jpegxl", imagecodecs_jpegxl
    data/robot0_eef_pos           (N, 3) float32        } only when every episode has poses
    data/robot0_eef_rot_axis_angle (N, 3) float32       }
    data/robot0_gripper_width     (N, 1) float32        }
    data/robot0_demo_start_pose   (N, 6) float32        }
    data/robot0_demo_end_pose     (N, 6) float32        }
                                  (robot0_gripper_width alone when no episode has poses
                                  but all have finger-tag widths: ``maniwav detect-tags``)
    data/mic_0, data/mic_1        (N, samples_per_block) float32: block k of the block rule
    data/audio_frame_index        (N,) int64: sample of audio/<channel> where block k starts
    data/frame_time_s             (N,) float64: frame k's time on its recording's video clock
    audio/contact, audio/environment  (M,) float32 continuous audio at the native rate
    audio/episode_ends            (E,) int64 cumulative audio sample counts

``audio/<channel>[audio_frame_index[k] : audio_frame_index[k] + samples_per_block]`` equals
``mic_<c>[k]`` for every frame. Low-dim arrays are uncompressed, as UMI's. Frames are decoded
once, encoded in a thread pool (imagecodecs releases the GIL) and written chunk by chunk.

Both camera codecs are numcodecs classes whose config holds exactly the keys of UMI's
vendored classes (``diffusion_policy/codecs/imagecodecs_numcodecs.py``), whose constructors
reject any other key: a config written by today's imagecodecs classes would not open there.
"""

from __future__ import annotations

import tempfile
from collections.abc import Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any, BinaryIO

import imagecodecs
import numcodecs
import numpy as np
from numcodecs.abc import Codec

from maniwav_data.config.export import ExportConfig
from maniwav_data.execution.executor import default_workers
from maniwav_data.media.prefetch import prefetch
from maniwav_data.progress import ProgressCallback, ProgressEvent, no_progress
from maniwav_data.store.atomic import atomic_path

from .common import (
    BLOCK_RULE,
    AudioCursor,
    ExportEpisode,
    ExportPlan,
    cut_blocks,
    export_info,
    iter_frame_batches,
    square_request,
)
from .zarr_v2 import CHUNK_TABLE, RowStream, V2Array, V2Store, rows_per_chunk

UMI_JPEGXL_KEYS = (
    "level",
    "effort",
    "distance",
    "lossless",
    "decodingspeed",
    "photometric",
    "planar",
    "usecontainer",
    "index",
    "keeporientation",
    "numthreads",
)
UMI_JPEG_KEYS = (
    "bitspersample",
    "tables",
    "header",
    "colorspace_data",
    "colorspace_jpeg",
    "level",
    "subsampling",
    "optimize",
    "smoothing",
)
_CHUNK_BYTES = 1 << 20
_AUDIO_CHUNK_SAMPLES = 1 << 19


def _one_image(buf: Any) -> np.ndarray:
    """A chunk to encode as an image: a ``(1, H, W, C)`` chunk is its one ``(H, W, C)``
    image (what UMI's ``protective_squeeze`` does); anything else is passed as it is."""
    image = np.asarray(buf)
    if image.ndim > 3 and np.prod(image.shape[:-3]) == 1:
        image = image.reshape(image.shape[-3:])
    return image


class JpegXl(Codec):  # type: ignore[misc]
    """JPEG XL numcodecs codec compatible with UMI's vendored ``JpegXl`` class.

    UMI's class takes only the keys in :data:`UMI_JPEGXL_KEYS` and turns ``lossless=None``
    into lossy; newer imagecodecs classes add ``bitspersample``/``squeeze`` to the config
    (which UMI's constructor rejects) and default to lossless. This class writes only UMI's
    keys, is lossy unless asked, and tolerates (ignores) the newer keys when reading.
    """

    codec_id = "imagecodecs_jpegxl"

    def __init__(
        self,
        level: int | None = None,
        effort: int | None = None,
        distance: float | None = None,
        lossless: bool | None = None,
        decodingspeed: int | None = None,
        photometric: int | str | None = None,
        planar: bool | None = None,
        usecontainer: bool | None = None,
        index: int | None = None,
        keeporientation: bool | None = None,
        numthreads: int | None = None,
        **newer_keys: Any,
    ) -> None:
        unknown = set(newer_keys) - {"bitspersample", "squeeze"}
        if unknown:
            raise TypeError(f"unexpected JpegXl config keys {sorted(unknown)}")
        self.level = level
        self.effort = effort
        self.distance = distance
        self.lossless = bool(lossless)  # as UMI: None means lossy
        self.decodingspeed = decodingspeed
        self.photometric = photometric
        self.planar = planar
        self.usecontainer = usecontainer
        self.index = index
        self.keeporientation = keeporientation
        self.numthreads = numthreads

    def get_config(self) -> dict[str, Any]:
        return {"id": self.codec_id, **{k: getattr(self, k) for k in UMI_JPEGXL_KEYS}}

    def encode(self, buf: Any) -> bytes:
        return bytes(
            imagecodecs.jpegxl_encode(
                _one_image(buf),
                level=self.level,
                effort=self.effort,
                distance=self.distance,
                lossless=self.lossless,
                decodingspeed=self.decodingspeed,
                photometric=self.photometric,
                planar=self.planar,
                usecontainer=self.usecontainer,
                numthreads=self.numthreads,
            )
        )

    def decode(self, buf: Any, out: Any = None) -> Any:
        return imagecodecs.jpegxl_decode(
            buf,
            index=self.index,
            keeporientation=self.keeporientation,
            numthreads=self.numthreads,
            out=out,
        )


class Jpeg(Codec):  # type: ignore[misc]
    """JPEG numcodecs codec compatible with UMI's vendored ``Jpeg`` class.

    UMI's class takes only the keys in :data:`UMI_JPEG_KEYS`; today's imagecodecs class adds
    ``lossless``, ``predictor`` and ``squeeze``, which UMI's constructor rejects. This class
    writes only UMI's keys and tolerates (ignores, when unset) the newer keys when reading.
    ``tables``/``header`` (abbreviated JPEG streams) are never written, so only ``None`` is
    accepted for them.
    """

    codec_id = "imagecodecs_jpeg"

    def __init__(
        self,
        bitspersample: int | None = None,
        tables: Any = None,
        header: Any = None,
        colorspace_data: int | str | None = None,
        colorspace_jpeg: int | str | None = None,
        level: int | None = None,
        subsampling: str | None = None,
        optimize: bool | None = None,
        smoothing: bool | None = None,
        **newer_keys: Any,
    ) -> None:
        unknown = set(newer_keys) - {"lossless", "predictor", "squeeze"}
        if unknown:
            raise TypeError(f"unexpected Jpeg config keys {sorted(unknown)}")
        if newer_keys.get("lossless") or tables is not None or header is not None:
            raise TypeError("Jpeg: lossless, tables and header streams are not supported")
        self.bitspersample = bitspersample
        self.tables = tables
        self.header = header
        self.colorspace_data = colorspace_data
        self.colorspace_jpeg = colorspace_jpeg
        self.level = level
        self.subsampling = subsampling
        self.optimize = optimize
        self.smoothing = smoothing

    def get_config(self) -> dict[str, Any]:
        return {"id": self.codec_id, **{k: getattr(self, k) for k in UMI_JPEG_KEYS}}

    def encode(self, buf: Any) -> bytes:
        return bytes(
            imagecodecs.jpeg8_encode(
                _one_image(buf),
                level=self.level,
                colorspace=self.colorspace_data,
                outcolorspace=self.colorspace_jpeg,
                subsampling=self.subsampling,
                optimize=self.optimize,
                smoothing=self.smoothing,
            )
        )

    def decode(self, buf: Any, out: Any = None) -> Any:
        image = imagecodecs.jpeg8_decode(
            buf, colorspace=self.colorspace_jpeg, outcolorspace=self.colorspace_data
        )
        if out is None:
            return image
        # zarr 2 decodes a whole (1, H, W, C) chunk into ``out``; copyto writes through
        # any view (a reshape of a non-contiguous one would write into a copy)
        np.copyto(out, image.reshape(np.shape(out)))
        return out


def camera_codec(options: ExportConfig) -> Codec:
    """The numcodecs codec of ``camera0_rgb`` that ``options`` ask for (one encoder thread:
    frames are encoded in parallel by the export's pool)."""
    if options.umi_zarr.camera_codec == "jpeg":
        return Jpeg(level=options.umi_zarr.camera_jpeg_quality, subsampling="444")
    return JpegXl(
        level=options.umi_zarr.jpegxl_level, effort=options.umi_zarr.jpegxl_effort, numthreads=1
    )


def register_codec() -> None:
    """Register :class:`JpegXl` and :class:`Jpeg` under ``imagecodecs_jpegxl`` and
    ``imagecodecs_jpeg`` (replacing any other)."""
    numcodecs.register_codec(JpegXl, codec_id=JpegXl.codec_id)
    numcodecs.register_codec(Jpeg, codec_id=Jpeg.codec_id)


register_codec()


class _Spool:
    """Encoded frames of one episode kept on disk, for its augmented variants.

    Variants share the original's video, so its frames are decoded and encoded once; the
    encoded bytes are replayed from this temporary file (bounded memory).
    """

    def __init__(self, folder: Path) -> None:
        self._fh: BinaryIO = tempfile.TemporaryFile(dir=folder)  # noqa: SIM115
        self._sizes: list[int] = []

    def add(self, chunks: list[bytes]) -> None:
        for c in chunks:
            self._fh.write(c)
            self._sizes.append(len(c))

    def replay(self, batch_frames: int) -> Iterator[list[bytes]]:
        self._fh.seek(0)
        for lo in range(0, len(self._sizes), batch_frames):
            yield [self._fh.read(n) for n in self._sizes[lo : lo + batch_frames]]

    def close(self) -> None:
        self._fh.close()


def _encoded_frames(
    plan: ExportPlan, ep: ExportEpisode, codec: Codec, pool: ThreadPoolExecutor
) -> Iterator[list[bytes]]:
    """Decode the episode's frames once (threaded) and encode them in ``pool``.

    Four stages overlap: a thread decodes (:func:`~maniwav_data.media.frames.iter_frames`), a
    prefetch thread resizes (FFmpeg releases the GIL), ``pool`` encodes (libjpeg-turbo and
    libjxl release it too), and the caller writes. One batch is submitted to the pool before
    the previous one is handed to the caller, so the encoders keep working while the caller
    writes; at most a few decoded frames and two decoded and two encoded batches are held
    (memory is bounded by ``batch_frames``, not by the episode).
    """
    options = plan.options
    request = square_request(options, ep.recording)
    batches = iter_frame_batches(plan.workspace, ep, request, options.batch_frames)
    pending: list[Future[bytes]] = []
    for _lo, frames in prefetch(batches, depth=2):
        submitted = [pool.submit(codec.encode, frame) for frame in frames]
        if pending:
            yield [f.result() for f in pending]
        pending = submitted
    if pending:
        yield [f.result() for f in pending]


class _Arrays:
    """The frame-axis and audio arrays of the export, written as streams."""

    def __init__(self, store: V2Store, plan: ExportPlan, camera_config: dict[str, Any]) -> None:
        n = plan.n_frames
        spb = plan.options.samples_per_block
        size = plan.options.image_size
        rate = plan.sample_rate_hz
        block_attrs = {
            "samples_per_block": spb,
            "sample_rate_hz": rate,
            "audio_video_offset_s": plan.offset_s,
            "block_rule": BLOCK_RULE,
        }

        def rows(name: str, row: tuple[int, ...], dtype: str, attrs: Any = None) -> RowStream:
            per = min(max(1, n), rows_per_chunk(row, dtype, _CHUNK_BYTES))
            return RowStream(
                store.array(f"data/{name}", (n, *row), (per, *row), dtype, None, attrs)
            )

        self.camera: V2Array = store.array(
            "data/camera0_rgb",
            (n, size, size, 3),
            (1, size, size, 3),
            "uint8",
            camera_config,
        )
        self.streams: dict[str, RowStream] = {}
        if plan.has_poses:
            self.streams["robot0_eef_pos"] = rows("robot0_eef_pos", (3,), "float32")
            self.streams["robot0_eef_rot_axis_angle"] = rows(
                "robot0_eef_rot_axis_angle", (3,), "float32"
            )
            self.streams["robot0_gripper_width"] = rows("robot0_gripper_width", (1,), "float32")
            self.streams["robot0_demo_start_pose"] = rows("robot0_demo_start_pose", (6,), "float32")
            self.streams["robot0_demo_end_pose"] = rows("robot0_demo_end_pose", (6,), "float32")
        elif plan.has_gripper_width:
            # no SLAM poses, but widths from the finger tags
            self.streams["robot0_gripper_width"] = rows("robot0_gripper_width", (1,), "float32")
        for c, name in enumerate(plan.channel_names):
            self.streams[f"mic_{c}"] = rows(
                f"mic_{c}", (spb,), "float32", {**block_attrs, "channel": name}
            )
        self.streams["audio_frame_index"] = rows(
            "audio_frame_index", (), "int64", {"audio_group": "audio", **block_attrs}
        )
        self.streams["frame_time_s"] = rows("frame_time_s", (), "float64")
        m = plan.n_audio_samples
        per = min(max(1, m), _AUDIO_CHUNK_SAMPLES)
        self.audio = [
            RowStream(
                store.array(
                    f"audio/{name}",
                    (m,),
                    (per,),
                    "float32",
                    None,
                    {"sample_rate_hz": rate, "channel": name},
                )
            )
            for name in plan.channel_names
        ]

    def close(self) -> None:
        for s in (*self.streams.values(), *self.audio):
            s.close()


def _write_episode(
    arrays: _Arrays,
    plan: ExportPlan,
    ep: ExportEpisode,
    chunks: Iterator[list[bytes]],
    frame_base: int,
    audio_base: int,
    spool: _Spool | None,
    on_batch: Any,
) -> None:
    """Write one episode's frames, poses, blocks and continuous audio (in frame order)."""
    spb = plan.options.samples_per_block
    starts = ep.block_start_sample
    cursor = AudioCursor(ep.read_audio)
    lo = 0
    for encoded in chunks:
        hi = lo + len(encoded)
        for i, data in enumerate(encoded):
            arrays.camera.put_chunk((frame_base + lo + i, 0, 0, 0), data)
        if spool is not None:
            spool.add(encoded)
        # one audio read per batch: its blocks and the continuous piece up to the next batch
        piece_stop = int(starts[hi]) if hi < ep.n_frames else ep.audio_stop_sample
        first = int(starts[lo])
        read_stop = max(piece_stop, int(starts[hi - 1]) + spb)
        segment = cursor.read(first, read_stop)
        blocks = cut_blocks(segment, first, starts[lo:hi], spb)
        for c in range(len(plan.channel_names)):
            arrays.streams[f"mic_{c}"].append(blocks[:, :, c])
            arrays.audio[c].append(segment[: piece_stop - first, c])
        arrays.streams["audio_frame_index"].append(audio_base + starts[lo:hi] - starts[0])
        arrays.streams["frame_time_s"].append(ep.frame_time_s[lo:hi])
        if plan.has_poses:
            assert ep.poses is not None
            pose = ep.poses.pose[lo:hi]
            arrays.streams["robot0_eef_pos"].append(pose[:, :3])
            arrays.streams["robot0_eef_rot_axis_angle"].append(pose[:, 3:6])
            arrays.streams["robot0_gripper_width"].append(ep.poses.gripper_width_m[lo:hi])
            n = hi - lo
            arrays.streams["robot0_demo_start_pose"].append(
                np.tile(ep.poses.demo_start_pose, (n, 1))
            )
            arrays.streams["robot0_demo_end_pose"].append(np.tile(ep.poses.demo_end_pose, (n, 1)))
        elif plan.has_gripper_width:
            assert ep.gripper_width_m is not None
            arrays.streams["robot0_gripper_width"].append(ep.gripper_width_m[lo:hi])
        on_batch(hi - lo)
        lo = hi
    if lo != ep.n_frames:
        raise AssertionError(f"{ep.export_id}: wrote {lo} of {ep.n_frames} frames")


def export_umi_zarr(plan: ExportPlan, progress: ProgressCallback = no_progress) -> dict[str, Any]:
    """Write ``plan`` as a UMI/ManiWAV replay buffer at ``plan.output``.

    Returns:
        format details stored in the export info (array names, layout).
    """
    as_zip = plan.output.name.endswith(".zip")
    codec = camera_codec(plan.options)
    details = _format_details(plan, codec, as_zip)
    info = export_info(plan, details)
    with atomic_path(plan.output) as tmp, V2Store(tmp, as_zip=as_zip) as store:
        _write_groups(store, plan, info)
        arrays = _Arrays(store, plan, codec.get_config())
        _write_episodes(arrays, plan, codec, tmp.parent, progress)
        arrays.close()
    return details


def _format_details(plan: ExportPlan, codec: Codec, as_zip: bool) -> dict[str, Any]:
    """The export info's ``format_details``: the store, the codec and the array names."""
    if plan.has_poses:
        pose_arrays = [
            "robot0_eef_pos",
            "robot0_eef_rot_axis_angle",
            "robot0_gripper_width",
            "robot0_demo_start_pose",
            "robot0_demo_end_pose",
        ]
    else:
        pose_arrays = ["robot0_gripper_width"] if plan.has_gripper_width else []
    return {
        "store": "zip" if as_zip else "directory",
        "zarr_format": 2,
        "image_size": plan.options.image_size,
        "camera_codec": codec.get_config(),
        "frame_arrays": ["camera0_rgb"]
        + pose_arrays
        + [f"mic_{c}" for c in range(len(plan.channel_names))]
        + ["audio_frame_index", "frame_time_s"],
        "audio_arrays": [f"audio/{name}" for name in plan.channel_names],
        # every chunk's CRC-32 and length (zarr_v2.CHUNK_TABLE): the training loader
        # refuses a chunk that is not the one written under its key
        "chunk_table": CHUNK_TABLE,
    }


def _episode_ends(plan: ExportPlan) -> tuple[np.ndarray, np.ndarray]:
    """``(n_episodes,) int64`` cumulative frame and audio-sample ends of the episodes."""
    frame_ends = np.cumsum([e.n_frames for e in plan.episodes]).astype(np.int64)
    audio_ends = np.cumsum([e.n_audio_samples for e in plan.episodes]).astype(np.int64)
    return frame_ends, audio_ends


def _write_groups(store: V2Store, plan: ExportPlan, info: dict[str, Any]) -> None:
    """The root, ``meta``, ``data`` and ``audio`` groups with their attributes, and the
    episode ends (``meta/episode_ends``, ``audio/episode_ends``)."""
    store.group("", {"maniwav_export": info})
    store.group("meta")
    store.group("data")
    store.group(
        "audio",
        {
            "sample_rate_hz": plan.sample_rate_hz,
            "channel_names": list(plan.channel_names),
            "audio_video_offset_s": plan.offset_s,
            "offset_source": plan.offset_source,
            "samples_per_block": plan.options.samples_per_block,
            "block_rule": BLOCK_RULE,
            "episode_start_sample": [e.audio_start_sample for e in plan.episodes],
        },
    )
    frame_ends, audio_ends = _episode_ends(plan)
    ends = store.array("meta/episode_ends", frame_ends.shape, frame_ends.shape, "int64")
    ends.put_raw((0,), frame_ends)
    aends = store.array("audio/episode_ends", audio_ends.shape, audio_ends.shape, "int64")
    aends.put_raw((0,), audio_ends)


def _write_episodes(
    arrays: _Arrays, plan: ExportPlan, codec: Codec, spool_dir: Path, progress: ProgressCallback
) -> None:
    """Write every episode in order: an original's frames are decoded and encoded once,
    and spooled (in ``spool_dir``) for the augmented variants that follow it."""
    options = plan.options
    frame_ends, audio_ends = _episode_ends(plan)
    workers = options.encode_threads or default_workers()
    total = plan.n_frames
    done = 0
    progress(ProgressEvent("export", 0, total))
    spool: _Spool | None = None
    with ThreadPoolExecutor(max_workers=workers, thread_name_prefix="camera-codec") as pool:
        for k, ep in enumerate(plan.episodes):
            nxt = plan.episodes[k + 1] if k + 1 < len(plan.episodes) else None
            has_variants = nxt is not None and nxt.variant is not None and nxt.episode is ep.episode
            if ep.variant is None:
                if spool is not None:
                    spool.close()
                spool = _Spool(spool_dir) if has_variants else None
                chunks = _encoded_frames(plan, ep, codec, pool)
                writing_spool = spool
            else:
                assert spool is not None, "a variant follows its original"
                chunks = spool.replay(options.batch_frames)
                writing_spool = None

            def on_batch(n: int, item: str = ep.export_id) -> None:
                nonlocal done
                done += n
                progress(ProgressEvent("export", done, total, item=item))

            _write_episode(
                arrays,
                plan,
                ep,
                chunks,
                int(frame_ends[k] - ep.n_frames),
                int(audio_ends[k] - ep.n_audio_samples),
                writing_spool,
                on_batch,
            )
    if spool is not None:
        spool.close()
