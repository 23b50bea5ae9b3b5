"""The report's two passes, run through one executor: every ok recording measured
(:func:`.stats.recording_stats`), then every episode measured and, for HTML, drawn
(:func:`.episode.episode_task`).

Each pass returns what its tasks gave, keyed by id and in input order whatever order the
tasks finished in; a task's failure is one line of text kept for the report, except a
full disk, which stops the run.
"""

from __future__ import annotations

import itertools
import re
from collections.abc import Callable, Iterator, Mapping, Sequence, Set
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TypeVar

from maniwav_data.errors import ManiwavError, StorageError, StoredDataError
from maniwav_data.execution.executor import Executor, LocalExecutor, Task, TaskOutcome
from maniwav_data.progress import ProgressCallback, ProgressEvent
from maniwav_data.store.episodes import Episode
from maniwav_data.store.workspace import Workspace

from .checks import CheckConfig, contact_unusable
from .episode import AugmentVariant, EpisodeResult, EpisodeTask, episode_task
from .stats import RecordingStats, recording_stats

# Locally, fewer drawn episodes than this are drawn in this process: a spawned worker's
# start-up costs more than drawing a few (docs/performance.md, "Report").
POOL_MIN_TASKS = 24

T = TypeVar("T")


class Steps:
    """Reports each finished recording or episode to ``progress`` as one step of ``total``."""

    def __init__(self, progress: ProgressCallback, total: int) -> None:
        self.progress = progress
        self.total = total
        self.done = 0
        progress(ProgressEvent("report", 0, total))

    def step(self, item: str, message: str | None = None) -> None:
        self.done += 1
        self.progress(ProgressEvent("report", self.done, self.total, item=item, message=message))


@dataclass(frozen=True)
class RecordingPass:
    """What the recording pass measured.

    Attributes:
        stats: the measurements of each recording measured.
        failed: why each other recording was not (one line).
        damaged: those of ``failed`` whose stored data is damaged (not merely unreadable).
    """

    stats: dict[str, RecordingStats]
    failed: dict[str, str]
    damaged: frozenset[str]


@dataclass(frozen=True)
class EpisodePlan:
    """How every episode task of a run is set up.

    Attributes:
        report_dir: the folder being built; episode files go under its ``assets/``.
        thresholds: the checks' thresholds (whether a contact channel is usable).
        drawn: the episodes to draw (the others are only measured).
        thumbnails: frames per thumbnail strip.
        variants: augmented copies to draw beside each episode.
        return_files: workers send the episode's files back (a report on object storage
            built by workers elsewhere).
    """

    report_dir: Path
    thresholds: CheckConfig
    drawn: Set[str]
    thumbnails: int
    variants: Mapping[str, Sequence[AugmentVariant]] = field(default_factory=dict)
    return_files: bool = False


@dataclass(frozen=True)
class EpisodePass:
    """What the episode pass gave.

    Attributes:
        results: each episode measured (and drawn), in episode order.
        errors: why each other episode has no result (its recording was not measured, or
            its task failed).
        failed: ``"<episode id>: <why>"`` for each task that failed, in episode order.
    """

    results: dict[str, EpisodeResult]
    errors: dict[str, str]
    failed: tuple[str, ...]


def run_tasks(
    run_on: Executor, fn: Callable[..., T], tasks: Sequence[Task], local_workers: int | None
) -> Iterator[TaskOutcome[T]]:
    """``tasks`` on ``run_on``; on a local executor with ``local_workers`` processes
    (1: in this process; None: the executor's own count)."""
    if isinstance(run_on, LocalExecutor):
        return LocalExecutor(local_workers or run_on.workers).map_unordered(fn, tasks)
    return run_on.map_unordered(fn, tasks)


def one_line(err: BaseException | None) -> str:
    """A task's failure as one line of the report."""
    if isinstance(err, ManiwavError):
        return err.one_line()
    return f"{type(err).__name__}: {err}"


def measure_recordings(
    run_on: Executor, ws: Workspace, recording_ids: Sequence[str], steps: Steps
) -> RecordingPass:
    """Measure every recording of ``recording_ids``."""
    stats: dict[str, RecordingStats] = {}
    failed: dict[str, str] = {}
    damaged: set[str] = set()
    # the recording pass reads audio once, sequentially: I/O bound, so locally no
    # process pool; on a cluster the reading is what the workers are there for
    tasks = [(i, (ws, i)) for i in recording_ids]
    for outcome in run_tasks(run_on, recording_stats, tasks, 1):
        msg = None
        if outcome.value is not None:
            stats[outcome.key] = outcome.value
        else:
            msg = failed[outcome.key] = one_line(outcome.error)
            if isinstance(outcome.error, StoredDataError):
                damaged.add(outcome.key)
        steps.step(outcome.key, msg)
    order = {key: n for n, key in enumerate(recording_ids)}
    return RecordingPass(
        stats=dict(sorted(stats.items(), key=lambda kv: order[kv[0]])),
        failed=failed,
        damaged=frozenset(damaged),
    )


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]", "_", name)[:80]


def episode_tasks(
    ws: Workspace,
    episodes: Sequence[Episode],
    stats: Mapping[str, RecordingStats],
    plan: EpisodePlan,
) -> tuple[list[tuple[str, tuple[EpisodeTask]]], dict[str, str]]:
    """The task of each episode whose recording was measured, and why each other episode
    has none."""
    tasks: list[tuple[str, tuple[EpisodeTask]]] = []
    skipped: dict[str, str] = {}
    for e in episodes:
        s = stats.get(e.recording_id)
        if s is None:
            skipped[e.episode_id] = f"recording {e.recording_id} could not be measured"
            continue
        assets = plan.report_dir / "assets" / f"{e.episode_index:05d}-{_safe(e.episode_id)}"
        task = EpisodeTask(
            workspace=ws,
            episode=e,
            report_dir=plan.report_dir,
            assets_dir=assets,
            floor_db=s.channels[0].floor_db if s.channels else -120.0,
            contact_unusable=contact_unusable(s, plan.thresholds),
            render=e.episode_id in plan.drawn,
            thumbnails=plan.thumbnails,
            variants=tuple(plan.variants.get(e.episode_id, ())),
            return_files=plan.return_files,
        )
        tasks.append((e.episode_id, (task,)))
    return tasks, skipped


def _episode_outcomes(
    run_on: Executor, tasks: list[tuple[str, tuple[EpisodeTask]]]
) -> Iterator[TaskOutcome[EpisodeResult]]:
    # Locally: measuring an episode only reads its audio, cheaper than starting a
    # process; drawing decodes video and renders PNGs, worth a pool once there are
    # a few. A cluster's workers are running already: every task goes there.
    if not isinstance(run_on, LocalExecutor):
        return run_on.map_unordered(episode_task, tasks)
    light = [item for item in tasks if not item[1][0].render]
    heavy = [item for item in tasks if item[1][0].render]
    pool = None if len(heavy) >= POOL_MIN_TASKS else 1
    return itertools.chain(
        run_tasks(run_on, episode_task, light, 1), run_tasks(run_on, episode_task, heavy, pool)
    )


def run_episodes(
    run_on: Executor,
    ws: Workspace,
    episodes: Sequence[Episode],
    stats: Mapping[str, RecordingStats],
    plan: EpisodePlan,
    steps: Steps,
) -> EpisodePass:
    """Measure (and draw) every episode whose recording was measured; files a worker
    sends back are written under ``plan.report_dir``.

    Raises:
        StorageError: a task could not write (a full disk is no episode's fault: the
            report being replaced is kept whole instead of one with episodes "not drawn").
    """
    tasks, errors = episode_tasks(ws, episodes, stats, plan)
    for key in errors:
        steps.step(key)  # nothing to run: its recording's failure was reported
    results: dict[str, EpisodeResult] = {}
    failed: dict[str, str] = {}
    for outcome in _episode_outcomes(run_on, tasks):
        if isinstance(outcome.error, StorageError):
            raise outcome.error
        msg = None
        if outcome.value is not None:
            for rel, data in outcome.value.files:  # sent back by a worker
                (plan.report_dir / rel).parent.mkdir(parents=True, exist_ok=True)
                (plan.report_dir / rel).write_bytes(data)
            results[outcome.key] = replace(outcome.value, files=())
        else:
            msg = failed[outcome.key] = one_line(outcome.error)
        steps.step(outcome.key, msg)
    # results and failures in episode order, not completion order
    order = {key: n for n, (key, _) in enumerate(tasks)}
    return EpisodePass(
        results=dict(sorted(results.items(), key=lambda kv: order[kv[0]])),
        errors={**errors, **failed},
        failed=tuple(f"{key}: {failed[key]}" for key in sorted(failed, key=order.__getitem__)),
    )
