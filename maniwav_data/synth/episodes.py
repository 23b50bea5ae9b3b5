"""Episodes of chosen frame ranges, for tests and benchmarks that need a split workspace
without going through a split source (and, optionally, random poses for every frame)."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from maniwav_data.store.episodes import Episode, EpisodePoses
from maniwav_data.store.workspace import Workspace

Ranges = Callable[[int], Sequence[tuple[int, int]]]
"""``ranges(n_frames) -> [(start_frame, stop_frame), ...]`` (half-open) per recording."""


def frame_range_episodes(
    ws: Workspace,
    ranges: Ranges,
    *,
    rng: np.random.Generator | None = None,
    task: Callable[[int], str] | None = None,
) -> tuple[list[Episode], list[EpisodePoses]]:
    """Episodes ``<recording>-e<j>`` of each ok recording's ``ranges``, in recording order.

    Args:
        rng: draws a random pose (position and rotation vector, shape ``(n, 6)``) and
            gripper width for every frame; None gives episodes without poses.
        task: ``task(j)`` names episode ``j`` of a recording (None: no task).

    Returns:
        ``(episodes, poses)``, ready for :func:`maniwav_data.store.episodes.write_episodes`.
    """
    episodes: list[Episode] = []
    poses: list[EpisodePoses] = []
    for rec in ws.recordings():
        times = ws.frame_times_s(rec.recording_id)
        period = float(np.median(np.diff(times))) if len(times) > 1 else 0.0
        for j, (a, b) in enumerate(ranges(rec.n_frames)):
            eid = f"{rec.recording_id}-e{j:03d}"
            end_s = float(times[b]) if b < len(times) else float(times[-1]) + period
            episodes.append(
                Episode(
                    episode_id=eid,
                    episode_index=len(episodes),
                    recording_id=rec.recording_id,
                    start_s=float(times[a]),
                    end_s=end_s,
                    start_frame=a,
                    stop_frame=b,
                    audio_start_sample=int(ws.sample_index(rec.recording_id, float(times[a]))),
                    audio_stop_sample=int(ws.sample_index(rec.recording_id, end_s)),
                    source="file",
                    task=task(j) if task is not None else "",
                    has_poses=rng is not None,
                )
            )
            if rng is not None:
                n = b - a
                poses.append(
                    EpisodePoses(
                        episode_id=eid,
                        frame_index=np.arange(a, b),
                        time_s=times[a:b],
                        pose=rng.normal(size=(n, 6)),
                        gripper_width_m=rng.uniform(0, 0.08, n),
                        demo_start_pose=rng.normal(size=6),
                        demo_end_pose=rng.normal(size=6),
                    )
                )
    return episodes, poses
