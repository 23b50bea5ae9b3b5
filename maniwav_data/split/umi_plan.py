"""``--by umi-plan``: episodes of UMI's ``dataset_plan.pkl``, or of the plan's inputs.

UMI's ``06_generate_dataset_plan.py`` writes a list of episodes, each::

    {"episode_timestamps": (N,) float, "grippers": [{"tcp_pose": (N, 6),
     "gripper_width": (N,), "demo_start_pose": (6,), "demo_end_pose": (6,)}, ...],
     "cameras": [{"video_path": "demo_<serial>_<time>/raw_video.mp4",
                  "video_start_end": (start_frame, end_frame)}, ...]}

``video_path`` is relative to the session's ``demos/`` folder and ``video_start_end`` is a
half-open frame range of that video. A plan video is matched to a workspace recording by
its resolved path (its URL, for a session ingested from object storage), or, when the session has not been processed yet (videos still in
``raw_videos/``), by UMI's folder name ``demo_<camera serial>_<start>``, whose start is
UMI's reading of the recording's timecode and creation date. Camera ``i`` carries gripper
``i`` (UMI orders the gripper cameras first); its episode gets that gripper's poses. The
pickle is loaded with :func:`~.safe_pickle.load_pickle`.

Without a plan, the plan's inputs are used per demo: ``camera_trajectory.csv``
(``frame_idx, timestamp, state, is_lost, is_keyframe, x, y, z, q_x, q_y, q_z, q_w``) gives
poses, and tracked runs become episodes (as UMI segments a demo); gripper widths come from
``tag_detection.pkl`` or, for a demo without one, from ``maniwav detect-tags``, as UMI's
plan step computes them (:mod:`maniwav_data.tags.plan`: the x distance of the two finger
tags at the nominal depth, mapped through the session's gripper range so that its
``min_width`` is 0, interpolated over frames without one). The summary
lists per demo where its widths came from, the tags' detection rates, the frames without a
width and why a demo was dropped. The camera pose
is used as the pose: the SLAM-to-table and camera-to-TCP transforms need UMI's calibration
files, which only UMI's own plan step applies.

A session ingested from an fsspec URL (``s3://bucket/session``) keeps its files there:
they are read through :class:`~maniwav_data.store.location.Location` (fsspec), a local
session's from its folder.
"""

from __future__ import annotations

import io
import itertools
import json
import re
from datetime import datetime, timedelta
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from scipy.spatial.transform import Rotation

from maniwav_data.errors import InputError, Where, WorkspaceError
from maniwav_data.store.location import Location
from maniwav_data.store.workspace import Recording, Workspace
from maniwav_data.tags import checked_range, demo_widths, detections_from_umi

from .common import Candidate, Dropped, PoseTrack, Proposal
from .safe_pickle import load_pickle

PLAN_FILE = "dataset_plan.pkl"
TRAJECTORY_FILE = "camera_trajectory.csv"
TAGS_FILE = "tag_detection.pkl"
RANGE_FILE = "gripper_range.json"
_TRAJ_COLUMNS = ("frame_idx", "is_lost", "x", "y", "z", "q_x", "q_y", "q_z", "q_w")


def _session_roots(ws: Workspace, recordings: list[Recording]) -> dict[str, Location]:
    """Session roots: local folders, or prefixes for sessions ingested from storage."""
    roots = {s["session_id"]: Location(s["root"]) for s in ws.manifest["sessions"]}
    return {r.session_id: roots[r.session_id] for r in recordings if r.session_id in roots}


_TIMECODE = re.compile(r"^(\d{1,2}):(\d{2}):(\d{2})[:;.,](\d{2,3})$")


def umi_start(rec: Recording) -> datetime | None:
    """UMI's start time of a recording (``mp4_get_start_datetime``): the date of its
    creation time plus its timecode read as frames at the rounded rate over the real rate."""
    tc = (rec.raw.get("timecode") or {}).get("text")
    created = rec.raw.get("creation_time")
    m = _TIMECODE.match(tc or "")
    if not m or not created:
        return None
    try:
        day = datetime.fromisoformat(str(created).replace("Z", "+00:00"))
    except ValueError:
        return None
    h, mi, sec, f = (int(g) for g in m.groups())
    frames = (3600 * h + 60 * mi + sec) * round(rec.frame_rate) + f
    midnight = day.replace(hour=0, minute=0, second=0, microsecond=0, tzinfo=None)
    return midnight + timedelta(seconds=float(Fraction(frames) / rec.frame_rate))


def umi_folder_names(rec: Recording) -> list[str]:
    """The ``demos/`` folder names UMI's pipeline gives this recording."""
    start = umi_start(rec)
    serial = (rec.raw.get("camera") or {}).get("serial")
    if start is None or not serial:
        return []
    stamp = start.strftime("%Y.%m.%d_%H.%M.%S.%f")
    return [f"{kind}_{serial}_{stamp}" for kind in ("demo", "gripper_calibration")]


def _video_index(recordings: list[Recording]) -> dict[Location | str, Recording]:
    """Recordings by the resolved location of their first chapter (a URL is its own key:
    plans name local files) and by UMI folder name."""
    out: dict[Location | str, Recording] = {}
    for r in recordings:
        if r.sources:
            out[r.locations[0].resolved()] = r
        for name in umi_folder_names(r):
            out.setdefault(name, r)
    return out


def _as_array(value: Any, shape_tail: tuple[int, ...], what: str, path: Where) -> np.ndarray:
    try:
        arr = np.asarray(value, np.float64)
    except (TypeError, ValueError) as err:
        raise InputError(f"{what} is not numeric ({err})", path) from err
    if arr.shape[1:] != shape_tail:
        raise InputError(f"{what} has shape {arr.shape}, expected (N, {shape_tail})", path)
    return arr


def _plan_episodes(plan: Any, path: Where) -> list[dict[str, Any]]:
    if not isinstance(plan, list) or not all(isinstance(e, dict) for e in plan):
        raise InputError("a dataset plan must be a list of episode dicts", path)
    for i, ep in enumerate(plan):
        missing = [k for k in ("episode_timestamps", "grippers", "cameras") if k not in ep]
        if missing:
            raise InputError(f"plan episode {i} lacks {', '.join(missing)}", path)
    return plan


def _plan_video(demos_dir: Location, rel: str) -> Location:
    """The key of a plan's ``video_path`` in :func:`_video_index`: its resolved location
    below ``demos_dir`` (on storage, the URL its recording is keyed by)."""
    return (demos_dir / rel).resolved()


def propose_from_plan(
    plan_path: Location | Path | str,
    demos_dir: Location | Path | str,
    by_video: dict[Location | str, Recording],
) -> Proposal:
    """Candidates from one ``dataset_plan.pkl`` (a local file or a URL; ``demos_dir``
    likewise).

    Raises:
        UnsafePickleError: when the plan would run code.
        InputError: when it is not a UMI plan.
    """
    out = Proposal()
    plan_path, demos_dir = Location.of(plan_path), Location.of(demos_dir)
    for i, ep in enumerate(_plan_episodes(load_pickle(plan_path), plan_path)):
        try:
            _episode_candidates(i, ep, plan_path, demos_dir, by_video, out)
        except (KeyError, TypeError, ValueError, AttributeError, IndexError, OverflowError) as err:
            # a pickle can hold anything: a wrong type anywhere is this file's fault
            raise InputError(
                f"plan episode {i} is malformed ({type(err).__name__}: {err})", plan_path
            ) from err
    return out


def _finite(arr: np.ndarray, what: str, path: Where) -> np.ndarray:
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{what} has non-finite values (inf or NaN)", path)
    return arr


def _episode_candidates(
    i: int,
    ep: dict[str, Any],
    plan_path: Location,
    demos_dir: Location,
    by_video: dict[Location | str, Recording],
    out: Proposal,
) -> None:
    """Append the candidates (or drops) of plan episode ``i`` to ``out``."""
    timestamps = np.asarray(ep["episode_timestamps"], np.float64).reshape(-1)
    n = len(_finite(timestamps, f"plan episode {i} episode_timestamps", plan_path))
    grippers = ep["grippers"] or []
    for cam_i, cam in enumerate(ep["cameras"] or []):
        try:
            rel = str(cam["video_path"])
            if "\0" in rel:
                raise ValueError("video_path holds a null byte")
            start, stop = (int(v) for v in cam["video_start_end"])
        except (KeyError, TypeError, ValueError) as err:
            raise InputError(
                f"plan episode {i} camera {cam_i} is malformed ({err})", plan_path
            ) from err
        rec = (
            by_video.get(_plan_video(demos_dir, rel))
            or by_video.get(Location(Path(rel)).resolved())
            or by_video.get(Path(rel).parts[0] if Path(rel).parts else rel)
        )
        if rec is None:
            out.dropped.append(
                Dropped(rel, None, None, f"plan episode {i}: video {rel} is not in the workspace")
            )
            continue
        poses = None
        if cam_i < len(grippers):
            g = grippers[cam_i]
            pose = _as_array(g["tcp_pose"], (6,), f"plan episode {i} tcp_pose", plan_path)
            _finite(pose, f"plan episode {i} tcp_pose", plan_path)
            # UMI's plan step interpolates widths over frames without tags, so a real plan
            # has one for every frame; NaN here would be exported as the gripper's width
            width = _finite(
                np.asarray(g["gripper_width"], np.float64).reshape(-1),
                f"plan episode {i} gripper_width",
                plan_path,
            )
            ends = [
                _finite(
                    np.asarray(g.get(key, pose[row]), np.float64).reshape(6),
                    f"plan episode {i} {key}",
                    plan_path,
                )
                for key, row in (("demo_start_pose", 0), ("demo_end_pose", -1))
            ]
            poses = PoseTrack(
                pose=pose, gripper_width_m=width, demo_start_pose=ends[0], demo_end_pose=ends[1]
            )
            if len(width) != len(pose):
                raise InputError(
                    f"plan episode {i}: {len(pose)} poses but {len(width)} gripper widths",
                    plan_path,
                )
        if stop - start != n:
            out.dropped.append(
                Dropped(
                    rec.recording_id,
                    None,
                    None,
                    f"plan episode {i}: video range {start}..{stop} does not match its "
                    f"{n} timestamps",
                )
            )
            continue
        out.candidates.append(
            Candidate(rec.recording_id, start, stop, poses=poses, label=f"plan episode {i}")
        )


def _tracked_runs(tracked: np.ndarray) -> list[tuple[int, int]]:
    padded = np.concatenate([[False], tracked, [False]])
    edges = np.diff(padded.astype(np.int8))
    return list(
        zip(np.flatnonzero(edges == 1).tolist(), np.flatnonzero(edges == -1).tolist(), strict=True)
    )


def _gripper_ranges(demo_dir: Location) -> list[dict[str, Any]]:
    """Every UMI gripper range of the demo's session (one per gripper of a bimanual
    session), in path order; the demo's is picked by its gripper id."""
    out = []
    for path in sorted(demo_dir.parent.glob(f"gripper*/{RANGE_FILE}"), key=str):
        try:
            doc = json.loads(path.read_bytes())
        except (OSError, json.JSONDecodeError, UnicodeDecodeError) as err:
            raise InputError(f"not a readable gripper range ({err})", path) from err
        out.append(checked_range(doc, str(path)))
    return out


def _widths(
    rec: Recording, demo_dir: Location, frames: np.ndarray, ws: Workspace
) -> tuple[np.ndarray | None, dict[str, Any], str]:
    """Widths at ``frames``, the demo's diagnostics, and why it is dropped (width None)."""
    diag: dict[str, Any] = {"recording_id": rec.recording_id}
    umi_tags = demo_dir / TAGS_FILE
    umi_ranges = _gripper_ranges(demo_dir)
    if umi_tags.is_file():
        det = detections_from_umi(load_pickle(umi_tags), str(umi_tags))
        ours = demo_widths(ws, rec, frames, umi_ranges, det, f"UMI {TAGS_FILE}", str(umi_tags))
    else:
        ours = demo_widths(ws, rec, frames, umi_ranges)
    if ours is None:
        diag.update(
            width_source="none",
            frames_without_width=len(frames),
            reason=f"no {TAGS_FILE} and `maniwav detect-tags` has not run on it",
        )
        return np.full(len(frames), np.nan), diag, ""
    return ours.width_m, ours.diagnostics, ours.dropped_reason


def propose_from_trajectory(
    rec: Recording, demo_dir: Location | Path | str, ws: Workspace
) -> Proposal:
    """Candidates of one demo from ``camera_trajectory.csv`` (+ ``tag_detection.pkl``, or
    our detections in ``ws`` when the demo has none); ``demo_dir`` is a local folder or a
    URL. A demo whose gripper our detections cannot identify is dropped (as UMI drops it).

    Raises:
        InputError: when the CSV lacks UMI's columns.
    """
    out = Proposal()
    demo_dir = Location.of(demo_dir)
    csv_path = demo_dir / TRAJECTORY_FILE
    try:
        df = pd.read_csv(io.BytesIO(csv_path.read_bytes()))
    except (OSError, UnicodeDecodeError, pd.errors.ParserError, pd.errors.EmptyDataError) as err:
        raise InputError(f"not a readable camera trajectory ({err})", csv_path) from err
    missing = [c for c in _TRAJ_COLUMNS if c not in df.columns]
    if missing:
        raise InputError(f"camera trajectory lacks columns {', '.join(missing)}", csv_path)
    df = df.sort_values("frame_idx")
    frames = df["frame_idx"].to_numpy(np.int64)
    tracked = ~df["is_lost"].astype(bool).to_numpy()
    pos = df[["x", "y", "z"]].to_numpy(np.float64)
    quat = df[["q_x", "q_y", "q_z", "q_w"]].to_numpy(np.float64)
    quat[~tracked] = (0.0, 0.0, 0.0, 1.0)  # lost frames carry no rotation (UMI does the same)
    rotvec = Rotation.from_quat(quat).as_rotvec()
    pose = np.hstack([pos, rotvec])
    bad = tracked & ~np.isfinite(pose).all(axis=1)
    if bad.any():  # a lost frame may hold anything, a tracked one must be a pose
        raise InputError(
            f"camera trajectory has non-finite poses in {int(bad.sum())} tracked frames "
            f"(first: frame_idx {int(frames[np.argmax(bad)])})",
            csv_path,
        )
    width, diag, why = _widths(rec, demo_dir, frames, ws)
    out.diagnostics.append(diag)
    if width is None:
        out.dropped.append(Dropped(rec.recording_id, None, None, why))
        return out
    # A run is consecutive tracked frames; a gap in frame_idx also ends it.
    contiguous = np.concatenate([[True], np.diff(frames) == 1])
    runs = []
    for a, b in _tracked_runs(tracked):
        cut = [a] + [k for k in range(a + 1, b) if not contiguous[k]] + [b]
        runs += list(itertools.pairwise(cut))
    for a, b in runs:
        out.candidates.append(
            Candidate(
                rec.recording_id,
                int(frames[a]),
                int(frames[b - 1]) + 1,
                poses=PoseTrack(
                    pose=pose[a:b],
                    gripper_width_m=width[a:b],
                    demo_start_pose=pose[a],
                    demo_end_pose=pose[b - 1],
                ),
                label=f"tracked frames {int(frames[a])}..{int(frames[b - 1]) + 1} of {TRAJECTORY_FILE}",
            )
        )
    if not runs:
        out.dropped.append(
            Dropped(rec.recording_id, None, None, f"no tracked frames in {csv_path}")
        )
    return out


def propose(ws: Workspace, recordings: list[Recording], plan: str | Path | None = None) -> Proposal:
    """Candidates of every UMI session among ``recordings``.

    A session ingested from object storage (its root a URL) has its plan, trajectories,
    tag detections and gripper range read from there (through fsspec), as a local
    session's are read from its folder.

    Args:
        plan: an explicit ``dataset_plan.pkl`` (its ``demos/`` folder is beside it), a
            path or a URL; default: each session's own plan, else its demos' trajectories.

    Raises:
        WorkspaceError: when no session has a plan or trajectories.
    """
    by_video = _video_index(recordings)
    out = Proposal()
    if plan is not None:
        plan_path = Location.of(plan)
        if not plan_path.is_file():
            raise InputError("no such dataset plan", plan_path)
        return propose_from_plan(plan_path, plan_path.parent / "demos", by_video)
    found_any = False
    for _sid, root in sorted(_session_roots(ws, recordings).items()):
        plan_path = root / PLAN_FILE
        if plan_path.is_file():
            found_any = True
            got = propose_from_plan(plan_path, root / "demos", by_video)
            out.candidates += got.candidates
            out.dropped += got.dropped
    if found_any:
        return out
    for rec in recordings:
        if not rec.sources:
            continue
        demo_dir = rec.locations[0].parent  # a demo's files are beside its video
        if (demo_dir / TRAJECTORY_FILE).is_file():
            found_any = True
            got = propose_from_trajectory(rec, demo_dir, ws)
            out.candidates += got.candidates
            out.dropped += got.dropped
            out.diagnostics += got.diagnostics
    if not found_any:
        raise WorkspaceError(
            f"no {PLAN_FILE} in any session and no demo has a {TRAJECTORY_FILE}; run UMI's "
            "SLAM pipeline first, or pass --plan PATH",
            ws.location,
        )
    return out
