"""Relative local paths given to a stage reach its workers as paths that work from anywhere.

A Dask worker on another machine (or started in another folder) does not share the
caller's working directory, so each entry point that hands tasks to an executor makes
local paths absolute itself (the CLI used to do it for them). The executor here runs every
task in this process but from another, empty working directory, as such a worker would.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import pytest

from maniwav_data.errors import CalibrationError
from maniwav_data.execution.executor import Task, TaskOutcome


class ElsewhereExecutor:
    """Runs each task from the empty folder ``cwd``; keeps every outcome."""

    name = "elsewhere"

    def __init__(self, cwd: Path) -> None:
        cwd.mkdir()
        self.cwd = cwd
        self.outcomes: list[TaskOutcome[Any]] = []

    def map_unordered(self, fn: Callable[..., Any], tasks: Sequence[Task]) -> Iterator[TaskOutcome]:
        for key, args in tasks:
            here = Path.cwd()
            os.chdir(self.cwd)
            try:
                outcome = TaskOutcome(key, fn(*args), None)
            except Exception as err:
                outcome = TaskOutcome(key, None, err)
            finally:
                os.chdir(here)
            self.outcomes.append(outcome)
            yield outcome

    def errors(self) -> list[str]:
        return [f"{o.key}: {o.error!r}" for o in self.outcomes if o.error is not None]


@pytest.mark.slow
def test_stages_given_relative_paths_run_their_tasks_from_another_folder(
    tmp_path: Path, gopro_dir: Path, fixtures_dir: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from maniwav_data import build_report, calibrate_latency, ingest, split_workspace
    from maniwav_data.augment import AugmentConfig, augment_workspace, read_augmented
    from maniwav_data.report import ReportConfig

    monkeypatch.chdir(tmp_path)
    source = Path(os.path.relpath(gopro_dir / "hero7.mp4"))
    noise = Path(os.path.relpath(fixtures_dir / "noise" / "esc50-mini"))
    ws = Path("ws")

    on = ElsewhereExecutor(tmp_path / "ingest-worker")
    summary = ingest([source], ws, executor=on)
    assert [o.key for o in on.outcomes] == list(summary.ingested) and len(on.outcomes) == 1
    assert not on.errors() and not summary.failed

    split_workspace(ws)

    on = ElsewhereExecutor(tmp_path / "calibrate-worker")
    # this recording has no taps: the task got as far as the video (it read the workspace)
    with pytest.raises(CalibrationError, match="no contact frame was found near any tap"):
        calibrate_latency(ws, plot=False, executor=on)
    assert len(on.outcomes) == 1 and not on.errors(), on.errors()

    on = ElsewhereExecutor(tmp_path / "report-worker")
    report = build_report(ws, Path("report"), ReportConfig(format="json"), executor=on)
    assert len(on.outcomes) >= 2 and not on.errors(), on.errors()  # a recording, an episode
    assert (tmp_path / "report" / "report.json").is_file(), report

    on = ElsewhereExecutor(tmp_path / "augment-worker")
    config = AugmentConfig(esc50=noise, copies=1, seed=1, cache_dir=Path("cache"))
    augment_workspace(ws, config, executor=on)
    assert len(on.outcomes) == 1 and not on.errors(), on.errors()
    assert len(read_augmented(ws)) == 1
