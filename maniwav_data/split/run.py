"""The split run: propose candidates from one source, apply the common rules, write.

:func:`split_workspace` asks the source (:data:`SPLIT_SOURCES`) for frame ranges per
recording, applies :func:`~.common.finalize` to them, keeps the exclusions of an earlier
split, and writes ``episodes.parquet`` (and ``episode_poses.parquet``) with a
:class:`SplitSummary`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from maniwav_data.config.split import SplitConfig
from maniwav_data.errors import ConfigError, ManiwavError, WorkspaceError
from maniwav_data.store.episodes import EPISODES_FILE, SPLIT_SOURCES, Episode, write_episodes
from maniwav_data.store.location import Location
from maniwav_data.store.workspace import Workspace

from . import by_csv, by_file, hilight, imu_still, umi_plan
from .common import Dropped, Proposal, finalize, select_recordings

MAX_DROPPED_LISTED = 1000


@dataclass(frozen=True)
class SplitSummary:
    """What a split wrote.

    Attributes:
        path: ``episodes.parquet``.
        episodes: the episodes written.
        dropped: candidates that did not become episodes, with reasons.
        has_poses: whether ``episode_poses.parquet`` was written.
        gripper: per-demo gripper-width diagnostics (``umi-plan`` from trajectories).
    """

    path: Path | str
    source: str
    episodes: tuple[Episode, ...]
    dropped: tuple[Dropped, ...]
    recordings: int
    has_poses: bool
    gripper: tuple[dict[str, Any], ...] = ()

    @property
    def total_duration_s(self) -> float:
        return float(sum(e.duration_s for e in self.episodes))

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "episodes": len(self.episodes),
            "total_duration_s": self.total_duration_s,
            "recordings": self.recordings,
            # the first ones only: a 200k-row CSV of overlapping rows would otherwise write
            # (and schema-check) 200k reasons, minutes and most of a GB
            "dropped": [d.to_json() for d in self.dropped[:MAX_DROPPED_LISTED]],
            "dropped_count": len(self.dropped),
        }
        if self.gripper:
            out["gripper"] = list(self.gripper)
        return out


def _propose(ws: Workspace, by: str, config: SplitConfig) -> tuple[Proposal, int]:
    recordings = select_recordings(ws, list(config.recordings), config.roles)
    if not recordings:
        raise WorkspaceError(
            f"no recordings to split (roles {', '.join(config.roles)}); name them with --recording",
            ws.location,
        )
    if by == "file":
        return by_file.propose(ws, recordings), len(recordings)
    if by == "csv":
        if config.csv_path is None:
            raise ConfigError("--by csv needs --csv PATH")
        # a CSV may name any ok recording, not only those of the default roles
        named = recordings if config.recordings else ws.recordings()
        return by_csv.propose(ws, named, config.csv_path), len(named)
    if by == "umi-plan":
        return umi_plan.propose(ws, recordings, config.plan_path), len(recordings)
    if by == "hilight":
        return hilight.propose(ws, recordings, config.hilight_mode), len(recordings)
    if by == "imu-still":
        return imu_still.propose(ws, recordings, config.still), len(recordings)
    raise ConfigError(f"--by must be one of {', '.join(SPLIT_SOURCES)}, got {by!r}")


def _keep_exclusions(ws: Workspace, episodes: list[Episode]) -> list[Episode]:
    """An episode split again with the same id and frames keeps its exclusion and note
    (``maniwav exclude``): a new split must not silently put a bad episode back."""
    if not ws.location.exists(EPISODES_FILE):
        return episodes
    try:
        before = {
            (e.episode_id, e.start_frame, e.stop_frame): e
            for e in ws.episodes()
            if e.excluded or e.note
        }
    except ManiwavError:
        return episodes  # a damaged table holds no choices to keep; it is replaced
    return [
        replace(e, excluded=old.excluded, note=old.note)
        if (old := before.get((e.episode_id, e.start_frame, e.stop_frame)))
        else e
        for e in episodes
    ]


def source_of(by: str | None, config: SplitConfig) -> str:
    """The split source: ``by``, or the one a source's own option names (``csv_path``:
    ``csv``; ``plan_path``: ``umi-plan``), else ``file``.

    Raises:
        ConfigError: ``by`` names another source than such an option (``--csv`` with
            ``--by file`` is refused, not ignored).
    """
    implied = [
        (source, flag)
        for source, flag, value in (
            ("csv", "--csv", config.csv_path),
            ("umi-plan", "--plan", config.plan_path),
        )
        if value is not None
    ]
    if len(implied) > 1:
        raise ConfigError("--csv and --plan are for different split sources; give one")
    if not implied:
        return by or "file"
    source, flag = implied[0]
    if by is not None and by != source:
        raise ConfigError(f"{flag} is for --by {source}, not --by {by}; drop one of them")
    return source


def split_workspace(
    workspace: str | Path | Location | Workspace,
    by: str | None = None,
    config: SplitConfig | None = None,
) -> SplitSummary:
    """Split the workspace (a folder, a URL or an opened :class:`Workspace`) into episodes
    and write the episodes table.

    ``by`` is the source of the boundaries (:data:`SPLIT_SOURCES`); None means the one
    the config implies (``csv_path``: csv, ``plan_path``: umi-plan), else ``file``.

    Raises:
        ConfigError: on an unknown source or missing source option, or an option of
            another source than ``by``.
        WorkspaceError: when there is nothing to split, or no candidate survives.
        UnsafePickleError: when a UMI plan would run code.
    """
    config = config or SplitConfig()
    by = source_of(by, config)
    ws = Workspace.of(workspace)
    proposal, n_recordings = _propose(ws, by, config)
    candidates = proposal.candidates
    if config.task:
        candidates = [c if c.task else replace(c, task=config.task) for c in candidates]
    episodes, poses, dropped = finalize(ws, candidates, by, config.min_frames)
    episodes = _keep_exclusions(ws, episodes)
    all_dropped = tuple(proposal.dropped + dropped)
    if not episodes:
        reasons = "; ".join(f"{d.recording_id}: {d.reason}" for d in all_dropped[:5])
        raise WorkspaceError(
            f"no episodes from --by {by}" + (f" ({reasons})" if reasons else ""), ws.location
        )
    summary = SplitSummary(
        path=(ws.location / EPISODES_FILE).path,
        source=by,
        episodes=tuple(episodes),
        dropped=all_dropped,
        recordings=n_recordings,
        has_poses=bool(poses),
        gripper=tuple(proposal.diagnostics),
    )
    path = write_episodes(ws.location, episodes, poses or None, summary.to_json())
    return SplitSummary(
        path=path,
        source=by,
        episodes=summary.episodes,
        dropped=summary.dropped,
        recordings=n_recordings,
        has_poses=bool(poses),
        gripper=summary.gripper,
    )
