"""The episodes table: what ``split`` writes and augment, export, report and training read.

``WORKSPACE/episodes.parquet`` has one row per episode (columns :data:`EPISODE_COLUMNS`);
``WORKSPACE/episode_poses.parquet`` (optional) has one row per frame of an episode with
the end-effector pose and gripper width when the split source provides them. Both carry a
``maniwav`` key in their parquet metadata: a JSON document validated against
``schemas/episodes.schema.json`` (format version, kind, the split source, column list).

Ranges are half-open: frames ``[start_frame, stop_frame)``, audio samples
``[audio_start_sample, audio_stop_sample)``; ``start_s`` is the first frame's time and
``end_s`` the time just after the last frame (its time plus one frame duration), both on
the recording's video clock.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from maniwav_data.errors import SchemaError, StoredDataError, WorkspaceError

from .files import EPISODES_FILE
from .location import Location
from .schema import read_parquet_meta, validate
from .writer_lock import workspace_lock

POSES_FILE = "episode_poses.parquet"
FORMAT_VERSION = 1
SPLIT_SOURCES = ("file", "umi-plan", "hilight", "imu-still", "csv")
POSE_COLUMNS = ("x", "y", "z", "rx", "ry", "rz")  # position (m) and rotation vector (rad)


@dataclass(frozen=True)
class Episode:
    """One episode: a frame range of one recording.

    Attributes:
        episode_id: unique, ``<recording_id>-e<NNN>``.
        episode_index: 0-based position in the table.
        start_s, end_s: video-clock times; ``end_s`` is just after the last frame.
        start_frame, stop_frame: frames ``[start_frame, stop_frame)``.
        audio_start_sample, audio_stop_sample: the audio samples covering ``[start_s, end_s)``.
        source: how the boundary was found (one of :data:`SPLIT_SOURCES`).
        task: a free-text task label (LeRobot's task), empty when unknown.
        has_poses: whether ``episode_poses.parquet`` has this episode's frames.
        excluded: left out of exports and training (``maniwav exclude``); it stays in
            the table, with its ``note``, so the choice is seen and can be undone.
        note: why it was excluded or marked, empty when it was not.
    """

    episode_id: str
    episode_index: int
    recording_id: str
    start_s: float
    end_s: float
    start_frame: int
    stop_frame: int
    audio_start_sample: int
    audio_stop_sample: int
    source: str
    task: str = ""
    has_poses: bool = False
    excluded: bool = False
    note: str = ""

    @property
    def n_frames(self) -> int:
        return self.stop_frame - self.start_frame

    @property
    def duration_s(self) -> float:
        return self.end_s - self.start_s


EPISODE_COLUMNS = tuple(f.name for f in fields(Episode))
OPTIONAL_COLUMNS: dict[str, Any] = {"excluded": False, "note": ""}
"""Columns tables written before them lack, read as their default."""


@dataclass(frozen=True)
class EpisodePoses:
    """Per-frame poses of one episode.

    Attributes:
        frame_index: ``(n,) int64`` recording frame indices.
        time_s: ``(n,) float64`` video-clock times of those frames.
        pose: ``(n, 6) float64``: position (m) and rotation vector (rad), UMI's tcp_pose.
        gripper_width_m: ``(n,) float64``.
        demo_start_pose, demo_end_pose: ``(6,)``, constant for the episode (UMI).
    """

    episode_id: str
    frame_index: np.ndarray
    time_s: np.ndarray
    pose: np.ndarray
    gripper_width_m: np.ndarray
    demo_start_pose: np.ndarray
    demo_end_pose: np.ndarray


def _meta(kind: str, source: str, columns: list[str], extra: dict[str, Any] | None) -> bytes:
    doc = {
        "format_version": FORMAT_VERSION,
        "kind": kind,
        "split_source": source,
        "columns": columns,
    }
    if extra:
        doc["summary"] = extra
    validate(doc, "episodes")
    return json.dumps(doc).encode()


def write_episodes(
    workspace: Location | str | Path,
    episodes: list[Episode],
    poses: list[EpisodePoses] | None = None,
    summary: dict[str, Any] | None = None,
) -> Path | str:
    """Write ``episodes.parquet`` (and ``episode_poses.parquet``) atomically.

    Args:
        summary: what the split did (counts, dropped episodes and why), stored in metadata.

    Returns:
        the path (or URL) of ``episodes.parquet``.
    """
    loc = Location.of(workspace)
    # the two tables of two splits at once must not mix: one writer at a time
    with workspace_lock(loc, "split"):
        return _write_episodes(loc, episodes, poses, summary)


def _write_episodes(
    loc: Location,
    episodes: list[Episode],
    poses: list[EpisodePoses] | None,
    summary: dict[str, Any] | None,
) -> Path | str:
    ids = [e.episode_id for e in episodes]
    if len(set(ids)) != len(ids):
        raise SchemaError("episode ids are not unique", loc.child(EPISODES_FILE))
    source = episodes[0].source if episodes else "file"
    df = pd.DataFrame([asdict(e) for e in episodes], columns=list(EPISODE_COLUMNS))
    table = pa.Table.from_pandas(df, preserve_index=False)
    table = table.replace_schema_metadata(
        {b"maniwav": _meta("episodes", source, list(EPISODE_COLUMNS), summary)}
    )
    if poses:
        rows: dict[str, list[Any]] = {
            "episode_id": [],
            "frame_index": [],
            "time_s": [],
            "gripper_width_m": [],
        }
        for col in POSE_COLUMNS:
            rows[col] = []
        for name in ("start", "end"):
            for col in POSE_COLUMNS:
                rows[f"demo_{name}_{col}"] = []
        for p in poses:
            n = len(p.frame_index)
            rows["episode_id"] += [p.episode_id] * n
            rows["frame_index"] += list(np.asarray(p.frame_index, np.int64))
            rows["time_s"] += list(np.asarray(p.time_s, np.float64))
            rows["gripper_width_m"] += list(np.asarray(p.gripper_width_m, np.float64))
            for j, col in enumerate(POSE_COLUMNS):
                rows[col] += list(np.asarray(p.pose, np.float64)[:, j])
                rows[f"demo_start_{col}"] += [float(p.demo_start_pose[j])] * n
                rows[f"demo_end_{col}"] += [float(p.demo_end_pose[j])] * n
        ptable = pa.Table.from_pydict(rows)
        ptable = ptable.replace_schema_metadata(
            {b"maniwav": _meta("episode_poses", source, list(rows), None)}
        )
        with loc.output(POSES_FILE) as tmp:
            pq.write_table(ptable, tmp)
    # the episodes table last: it is what readers look for, so with it come its poses
    with loc.output(EPISODES_FILE) as tmp:
        pq.write_table(table, tmp)
    if not poses:
        # poses of an earlier split must not outlive it, but are removed only once the
        # new table is written: a split that fails (a full disk) keeps the old one whole
        loc.remove(POSES_FILE)
    return (loc / EPISODES_FILE).path


def _read_table(loc: Location, name: str, kind: str) -> tuple[dict[str, Any], pa.Table]:
    """The validated maniwav document and the table of ``name`` (read once)."""
    data = loc.read_bytes(name)
    doc = read_parquet_meta(
        loc.child(name), "episodes", kind, "`maniwav split`", pa.BufferReader(data)
    )
    try:
        return doc, pq.read_table(pa.BufferReader(data))
    except (pa.ArrowException, OSError, ValueError) as err:  # garbled pages, bad snappy
        raise StoredDataError(
            f"the table cannot be decoded ({err}); the file is damaged, re-run `maniwav split`",
            loc.child(name),
        ) from err


def read_episodes(workspace: Location | str | Path) -> list[Episode]:
    """Read and validate ``episodes.parquet``.

    Raises:
        WorkspaceError: when the workspace has not been split yet.
        SchemaError: when the table is not ours or lacks columns.
    """
    loc = Location.of(workspace)
    try:
        _, table = _read_table(loc, EPISODES_FILE, "episodes")
    except FileNotFoundError:
        raise WorkspaceError("no episodes yet; run `maniwav split` first", loc.path) from None
    df = table.to_pandas()
    for column, default in OPTIONAL_COLUMNS.items():
        if column not in df.columns:
            df[column] = default
    missing = [c for c in EPISODE_COLUMNS if c not in df.columns]
    if missing:
        raise SchemaError(f"episodes table lacks columns {missing}", loc.child(EPISODES_FILE))
    out = []
    for row in df.itertuples(index=False):
        values = {c: getattr(row, c) for c in EPISODE_COLUMNS}
        out.append(
            Episode(
                **{k: (v.item() if isinstance(v, np.generic) else v) for k, v in values.items()}
            )
        )
    return out


def read_split_summary(workspace: Location | str | Path) -> dict[str, Any]:
    """The summary the split stored in the episodes table's metadata (may be empty)."""
    loc = Location.of(workspace)
    data = loc.read_bytes(EPISODES_FILE)
    doc = read_parquet_meta(
        loc.child(EPISODES_FILE), "episodes", "episodes", "`maniwav split`", pa.BufferReader(data)
    )
    return dict(doc.get("summary") or {})


def read_poses(workspace: Location | str | Path) -> dict[str, EpisodePoses]:
    """Per-episode poses, ``{}`` when the split source had none."""
    loc = Location.of(workspace)
    try:
        _, table = _read_table(loc, POSES_FILE, "episode_poses")
    except FileNotFoundError:
        return {}
    df = table.to_pandas()
    out = {}
    for episode_id, g in df.groupby("episode_id", sort=False):
        g = g.sort_values("frame_index")
        out[str(episode_id)] = EpisodePoses(
            episode_id=str(episode_id),
            frame_index=g["frame_index"].to_numpy(np.int64),
            time_s=g["time_s"].to_numpy(np.float64),
            pose=g[list(POSE_COLUMNS)].to_numpy(np.float64),
            gripper_width_m=g["gripper_width_m"].to_numpy(np.float64),
            demo_start_pose=g[[f"demo_start_{c}" for c in POSE_COLUMNS]].to_numpy(np.float64)[0],
            demo_end_pose=g[[f"demo_end_{c}" for c in POSE_COLUMNS]].to_numpy(np.float64)[0],
        )
    return out


def select(episodes: list[Episode], wanted: list[str] | None) -> list[Episode]:
    """Episodes whose id or index is in ``wanted`` (all when ``wanted`` is empty).

    Raises:
        WorkspaceError: naming an id that does not exist.
    """
    if not wanted:
        return episodes
    by_key = {e.episode_id: e for e in episodes} | {str(e.episode_index): e for e in episodes}
    missing = [w for w in wanted if w not in by_key]
    if missing:
        from .known_ids import valid_ids_hint

        ids = [e.episode_id for e in episodes]
        if all(m.isdigit() for m in missing):
            hint = (
                f"; indices run from 0 to {len(episodes) - 1}" if episodes else "; there are none"
            )
        else:
            hint = valid_ids_hint(missing[0], ids)
        raise WorkspaceError(f"no such episode(s): {', '.join(missing)}{hint}")
    return [by_key[w] for w in wanted]
