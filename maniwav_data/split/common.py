"""What every split source shares: candidate episodes, time-to-frame rules, and the checks
that turn candidates into the episodes table (bounds, minimum length, no overlaps).

A split source only proposes :class:`Candidate` frame ranges per recording; the rules of
what becomes an episode live here, once, so every source drops the same things for the
same reasons.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from maniwav_data.errors import ConfigError
from maniwav_data.store.episodes import Episode, EpisodePoses
from maniwav_data.store.workspace import Recording, Workspace

TIME_TOLERANCE_S = 1e-4  # a frame "at" a boundary time within this counts as on it (LeRobot)


@dataclass(frozen=True)
class PoseTrack:
    """Per-frame end-effector data of one candidate.

    Attributes:
        pose: ``(n, 6) float64`` position (m) and rotation vector (rad), one row per frame
            of the candidate.
        gripper_width_m: ``(n,) float64``.
        demo_start_pose, demo_end_pose: ``(6,)``.
    """

    pose: np.ndarray
    gripper_width_m: np.ndarray
    demo_start_pose: np.ndarray
    demo_end_pose: np.ndarray


@dataclass(frozen=True)
class Candidate:
    """A proposed episode: frames ``[start_frame, stop_frame)`` of one recording."""

    recording_id: str
    start_frame: int
    stop_frame: int
    task: str = ""
    poses: PoseTrack | None = None
    label: str = ""  # where it came from, for messages ("plan episode 3", "csv row 2")


@dataclass(frozen=True)
class Dropped:
    """A candidate that did not become an episode, and why."""

    recording_id: str
    start_s: float | None
    end_s: float | None
    reason: str

    def to_json(self) -> dict[str, Any]:
        return {
            "recording_id": self.recording_id,
            "start_s": self.start_s,
            "end_s": self.end_s,
            "reason": self.reason,
        }


@dataclass
class Proposal:
    """What a source returns: candidates, and what it already had to drop."""

    candidates: list[Candidate] = field(default_factory=list)
    dropped: list[Dropped] = field(default_factory=list)
    # per-recording notes for the summary (umi-plan: where gripper widths came from)
    diagnostics: list[dict[str, Any]] = field(default_factory=list)


def frame_duration_s(rec: Recording) -> float:
    """One nominal frame duration (the exact rate, not 60 fps)."""
    return float(1 / rec.frame_rate)


def frames_for_times(frame_times_s: np.ndarray, start_s: float, end_s: float) -> tuple[int, int]:
    """Frames ``[start, stop)`` whose times lie in ``[start_s, end_s)`` (within 0.1 ms)."""
    start = int(np.searchsorted(frame_times_s, start_s - TIME_TOLERANCE_S, side="left"))
    stop = int(np.searchsorted(frame_times_s, end_s - TIME_TOLERANCE_S, side="left"))
    return start, stop


def end_time_s(rec: Recording, frame_times_s: np.ndarray, stop_frame: int) -> float:
    """Time just after frame ``stop_frame - 1`` (its time plus one frame duration)."""
    return float(frame_times_s[stop_frame - 1]) + frame_duration_s(rec)


def select_recordings(
    ws: Workspace, recording_ids: list[str] | None, roles: tuple[str, ...]
) -> list[Recording]:
    """The recordings a split covers: the named ones, else the ok ones of ``roles``.

    Raises:
        WorkspaceError: naming a recording that does not exist or failed.
    """
    if recording_ids:
        return [ws.recording(r) for r in recording_ids]
    return [r for r in ws.recordings() if not roles or r.role in roles]


def finalize(
    ws: Workspace,
    candidates: list[Candidate],
    source: str,
    min_frames: int,
) -> tuple[list[Episode], list[EpisodePoses], list[Dropped]]:
    """Check candidates and build the episodes (ids, audio ranges, poses).

    Rules, in order: a candidate must lie inside its recording's frames; it must have at
    least ``min_frames`` frames; it must not overlap an earlier kept episode of the same
    recording (the earlier one wins). Everything dropped is returned with its reason.

    Raises:
        ConfigError: when ``min_frames`` is not positive.
    """
    if min_frames < 1:
        raise ConfigError(f"--min-frames must be at least 1, got {min_frames}")
    episodes: list[Episode] = []
    poses: list[EpisodePoses] = []
    dropped: list[Dropped] = []
    by_rec: dict[str, list[Candidate]] = {}
    for c in candidates:
        by_rec.setdefault(c.recording_id, []).append(c)
    for rec_id in sorted(by_rec):
        rec = ws.recording(rec_id)
        times = ws.frame_times_s(rec_id)
        kept: Episode | None = None  # the last kept episode of this recording
        k = 0
        for c in sorted(by_rec[rec_id], key=lambda c: (c.start_frame, c.stop_frame)):
            why = _drop_reason(c, rec, times, min_frames, kept)
            if why is not None:
                dropped.append(why)
                continue
            kept = _episode(ws, rec, times, c, f"{rec_id}-e{k:03d}", len(episodes), source)
            k += 1
            episodes.append(kept)
            if c.poses is not None:
                poses.append(_episode_poses(kept, times, c.poses))
    return episodes, poses, dropped


def _drop_reason(
    c: Candidate,
    rec: Recording,
    times: np.ndarray,
    min_frames: int,
    kept: Episode | None,
) -> Dropped | None:
    """Why candidate ``c`` of ``rec`` (frame times ``times``) is dropped, or None to keep it.

    ``kept`` is the last episode kept before it in the recording (it wins an overlap).
    """
    rec_id = c.recording_id
    label = f" ({c.label})" if c.label else ""
    n = len(times)
    if c.start_frame >= c.stop_frame:  # reversed or empty: say so, not "outside"
        why = f"frame range {c.start_frame}..{c.stop_frame} is empty or reversed"
        return Dropped(rec_id, None, None, f"{why}{label}")
    if c.start_frame < 0 or c.stop_frame > n:
        first, last = c.start_frame, c.stop_frame - 1
        return Dropped(
            rec_id,
            float(times[first]) if 0 <= first < n else None,
            float(times[last]) if 0 <= last < n else None,
            f"frames {c.start_frame}..{c.stop_frame} are not inside the "
            f"recording's {n} frames{label}",
        )
    start_s = float(times[c.start_frame])
    end_s = end_time_s(rec, times, c.stop_frame)
    length = c.stop_frame - c.start_frame
    if length < min_frames:
        return Dropped(
            rec_id,
            start_s,
            end_s,
            f"{length} frames, shorter than the minimum {min_frames}{label}",
        )
    if kept is not None and c.start_frame < kept.stop_frame:
        return Dropped(rec_id, start_s, end_s, f"overlaps episode {kept.episode_id}{label}")
    if c.poses is not None and len(c.poses.pose) != length:
        return Dropped(
            rec_id, start_s, end_s, f"{len(c.poses.pose)} poses for {length} frames{label}"
        )
    return None


def _episode(
    ws: Workspace,
    rec: Recording,
    times: np.ndarray,
    c: Candidate,
    episode_id: str,
    episode_index: int,
    source: str,
) -> Episode:
    """The episode of a kept candidate: its times and the audio samples they cover."""
    start_s = float(times[c.start_frame])
    end_s = end_time_s(rec, times, c.stop_frame)
    a0, a1 = ws.sample_index(c.recording_id, np.array([start_s, end_s]))
    return Episode(
        episode_id=episode_id,
        episode_index=episode_index,
        recording_id=c.recording_id,
        start_s=start_s,
        end_s=end_s,
        start_frame=c.start_frame,
        stop_frame=c.stop_frame,
        audio_start_sample=int(a0),
        audio_stop_sample=int(a1),
        source=source,
        task=c.task,
        has_poses=c.poses is not None,
    )


def _episode_poses(episode: Episode, times: np.ndarray, track: PoseTrack) -> EpisodePoses:
    """The per-frame poses of ``episode`` from its candidate's track."""
    frames = np.arange(episode.start_frame, episode.stop_frame, dtype=np.int64)
    return EpisodePoses(
        episode_id=episode.episode_id,
        frame_index=frames,
        time_s=times[frames],
        pose=np.asarray(track.pose, np.float64),
        gripper_width_m=np.asarray(track.gripper_width_m, np.float64),
        demo_start_pose=np.asarray(track.demo_start_pose, np.float64),
        demo_end_pose=np.asarray(track.demo_end_pose, np.float64),
    )
