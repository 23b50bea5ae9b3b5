"""``--format parquet``: per-frame and per-episode tables for pandas and duckdb users.

Output folder::

    frames.parquet     one row per exported frame (columns :data:`FRAME_COLUMNS`)
    episodes.parquet   one row per exported episode (columns :data:`EPISODE_COLUMNS`)
    export_info.json   the export info (schemas/export); also in both files' parquet
                       metadata under the key ``maniwav``

Audio is described, not copied: ``audio_start_sample``/``audio_stop_sample`` are the
recording samples of frame k's block (the block rule), so
``Workspace.read_audio(recording_id, start, stop)`` returns exactly that block. Frames are
not decoded. Rows are written one batch at a time (a parquet row group per batch).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from maniwav_data.progress import ProgressCallback, ProgressEvent, no_progress
from maniwav_data.store.atomic import atomic_path, write_json_atomic
from maniwav_data.store.episodes import POSE_COLUMNS

from .common import (
    EXPORT_INFO_FILE,
    AudioCursor,
    ExportEpisode,
    ExportPlan,
    cut_blocks,
    export_info,
)

CLIP_LEVEL = 0.999
"""A sample at or above this magnitude (full scale 1.0) counts as clipped."""
GAP_FACTOR = 1.5
"""A frame interval longer than this many nominal frame durations is a gap."""

FRAME_COLUMNS = (
    "export_index",
    "episode_id",
    "variant",
    "recording_id",
    "frame_index",
    "episode_frame_index",
    "time_s",
    "episode_time_s",
    "audio_start_sample",
    "audio_stop_sample",
    "audio_time_s",
    *POSE_COLUMNS,
    "gripper_width_m",
    "contact_peak",
    "environment_peak",
    "qa_has_pose",
    "qa_frame_gap",
    "qa_audio_outside",
    "qa_audio_clipped",
)
EPISODE_COLUMNS = (
    "export_index",
    "episode_id",
    "variant",
    "episode_index",
    "recording_id",
    "session_id",
    "task",
    "start_frame",
    "stop_frame",
    "n_frames",
    "start_s",
    "end_s",
    "duration_s",
    "frame_rate",
    "sample_rate_hz",
    "audio_video_offset_s",
    "audio_start_sample",
    "audio_stop_sample",
    "has_poses",
    "n_frame_gaps",
    "n_audio_outside",
    "n_audio_clipped",
    "contact_peak",
    "environment_peak",
)


def _frame_schema(meta: bytes) -> pa.Schema:
    fields = [
        pa.field("export_index", pa.int32()),
        pa.field("episode_id", pa.string()),
        pa.field("variant", pa.string()),
        pa.field("recording_id", pa.string()),
        pa.field("frame_index", pa.int64()),
        pa.field("episode_frame_index", pa.int64()),
        pa.field("time_s", pa.float64()),
        pa.field("episode_time_s", pa.float64()),
        pa.field("audio_start_sample", pa.int64()),
        pa.field("audio_stop_sample", pa.int64()),
        pa.field("audio_time_s", pa.float64()),
        *[pa.field(c, pa.float64()) for c in (*POSE_COLUMNS, "gripper_width_m")],
        pa.field("contact_peak", pa.float32()),
        pa.field("environment_peak", pa.float32()),
        pa.field("qa_has_pose", pa.bool_()),
        pa.field("qa_frame_gap", pa.bool_()),
        pa.field("qa_audio_outside", pa.bool_()),
        pa.field("qa_audio_clipped", pa.bool_()),
    ]
    return pa.schema(fields, metadata={b"maniwav": meta})


def frame_gaps(frame_time_s: np.ndarray, frame_rate: float) -> np.ndarray:
    """``(n,) bool``: frame k came more than :data:`GAP_FACTOR` frame durations after k-1."""
    gaps = np.zeros(len(frame_time_s), bool)
    if len(frame_time_s) > 1:
        gaps[1:] = np.diff(frame_time_s) > GAP_FACTOR / frame_rate
    return gaps


def _frame_batch(
    plan: ExportPlan, ep: ExportEpisode, cursor: AudioCursor, lo: int, hi: int, gaps: np.ndarray
) -> dict[str, Any]:
    rec = ep.recording
    spb = plan.options.samples_per_block
    starts = ep.block_start_sample[lo:hi]
    first = int(starts[0])
    blocks = cut_blocks(cursor.read(first, int(starts[-1]) + spb), first, starts, spb)
    peaks = np.abs(blocks).max(axis=1)  # (n, channels)
    n = hi - lo
    cols: dict[str, Any] = {
        "export_index": np.full(n, ep.export_index, np.int32),
        "episode_id": [ep.episode.episode_id] * n,
        "variant": [ep.variant] * n,
        "recording_id": [rec.recording_id] * n,
        "frame_index": np.arange(ep.episode.start_frame + lo, ep.episode.start_frame + hi),
        "episode_frame_index": np.arange(lo, hi, dtype=np.int64),
        "time_s": ep.frame_time_s[lo:hi],
        "episode_time_s": ep.frame_time_s[lo:hi] - ep.frame_time_s[0],
        "audio_start_sample": starts,
        "audio_stop_sample": starts + spb,
        "audio_time_s": rec.audio_start_s + starts / plan.sample_rate_hz,
        "contact_peak": peaks[:, 0].astype(np.float32),
        "environment_peak": (
            peaks[:, 1].astype(np.float32) if peaks.shape[1] > 1 else pa.nulls(n, pa.float32())
        ),
        "qa_has_pose": np.full(n, ep.poses is not None),
        "qa_frame_gap": gaps[lo:hi],
        "qa_audio_outside": (starts < 0) | (starts + spb > rec.n_samples),
        "qa_audio_clipped": (peaks >= CLIP_LEVEL).any(axis=1),
    }
    for j, c in enumerate(POSE_COLUMNS):
        cols[c] = ep.poses.pose[lo:hi, j] if ep.poses is not None else pa.nulls(n, pa.float64())
    cols["gripper_width_m"] = (
        ep.gripper_width_m[lo:hi] if ep.gripper_width_m is not None else pa.nulls(n, pa.float64())
    )
    return cols


def export_parquet(plan: ExportPlan, progress: ProgressCallback = no_progress) -> dict[str, Any]:
    """Write ``frames.parquet``, ``episodes.parquet`` and ``export_info.json``."""
    details = {"files": ["frames.parquet", "episodes.parquet"], "clip_level": CLIP_LEVEL}
    info = export_info(plan, details)
    meta = json.dumps(info).encode()
    schema = _frame_schema(meta)
    batch = plan.options.batch_frames * 8  # no decoding here: bigger row groups are cheaper
    total, done = plan.n_frames, 0
    episode_rows: list[dict[str, Any]] = []
    progress(ProgressEvent("export", 0, total))
    with atomic_path(plan.output) as tmp:
        tmp.mkdir(parents=True)
        with pq.ParquetWriter(tmp / "frames.parquet", schema) as writer:
            for ep in plan.episodes:
                cursor = AudioCursor(ep.read_audio)
                gaps = frame_gaps(ep.frame_time_s, float(ep.recording.frame_rate))
                stats: dict[str, Any] = {"outside": 0, "clipped": 0, "peak": [0.0, 0.0]}
                for lo in range(0, ep.n_frames, batch):
                    hi = min(ep.n_frames, lo + batch)
                    cols = _frame_batch(plan, ep, cursor, lo, hi, gaps)
                    writer.write_table(pa.table(cols, schema=schema))
                    stats["outside"] += int(np.sum(cols["qa_audio_outside"]))
                    stats["clipped"] += int(np.sum(cols["qa_audio_clipped"]))
                    stats["peak"][0] = max(stats["peak"][0], float(np.max(cols["contact_peak"])))
                    if isinstance(cols["environment_peak"], np.ndarray):
                        stats["peak"][1] = max(
                            stats["peak"][1], float(np.max(cols["environment_peak"]))
                        )
                    done += hi - lo
                    progress(ProgressEvent("export", done, total, item=ep.export_id))
                episode_rows.append(_episode_row(plan, ep, gaps, stats))
        table = pa.Table.from_pylist(episode_rows)
        # `variant` is a nullable string, as in frames.parquet: inferred from rows that are
        # all originals (None) it would be typed null
        at = table.schema.get_field_index("variant")
        table = table.set_column(
            at, pa.field("variant", pa.string()), table.column(at).cast(pa.string())
        ).replace_schema_metadata({b"maniwav": meta})
        pq.write_table(table, tmp / "episodes.parquet")
        write_json_atomic(tmp / EXPORT_INFO_FILE, info)
    return details


def _episode_row(
    plan: ExportPlan, ep: ExportEpisode, gaps: np.ndarray, stats: dict[str, Any]
) -> dict[str, Any]:
    e = ep.episode
    return {
        "export_index": ep.export_index,
        "episode_id": e.episode_id,
        "variant": ep.variant,
        "episode_index": e.episode_index,
        "recording_id": e.recording_id,
        "session_id": ep.recording.session_id,
        "task": e.task,
        "start_frame": e.start_frame,
        "stop_frame": e.stop_frame,
        "n_frames": ep.n_frames,
        "start_s": e.start_s,
        "end_s": e.end_s,
        "duration_s": e.end_s - e.start_s,
        "frame_rate": f"{ep.recording.frame_rate.numerator}/{ep.recording.frame_rate.denominator}",
        "sample_rate_hz": plan.sample_rate_hz,
        "audio_video_offset_s": plan.offset_s,
        "audio_start_sample": ep.audio_start_sample,
        "audio_stop_sample": ep.audio_stop_sample,
        "has_poses": ep.poses is not None,
        "n_frame_gaps": int(gaps.sum()),
        "n_audio_outside": stats["outside"],
        "n_audio_clipped": stats["clipped"],
        "contact_peak": stats["peak"][0],
        "environment_peak": stats["peak"][1] if len(plan.channel_names) > 1 else None,
    }


def read_tables(folder: str | Path) -> tuple[Any, Any]:
    """``(frames, episodes)`` pandas DataFrames of a parquet export."""
    folder = Path(folder)
    return (
        pq.read_table(folder / "frames.parquet").to_pandas(),
        pq.read_table(folder / "episodes.parquet").to_pandas(),
    )
