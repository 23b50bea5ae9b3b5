"""``maniwav report``."""

from __future__ import annotations

import json
import sys
from typing import Any

import typer

from maniwav_data.config.report import ReportConfig

from .app import Done, command, episodes_option, split_list, workspace_argument
from .executor_options import (
    executor_config,
    executor_option,
    scheduler_option,
    workers_option,
)
from .options import ConfigOptions, Flag
from .output import MODE, error, log, plural, result
from .progress import progress_bar

REPORT_OPTIONS = ConfigOptions(
    ReportConfig,
    {
        "format": Flag("--format", "-f"),
        "fail_on": Flag("--fail-on"),
        "thumbnails": Flag("--thumbnails"),
    },
)


@command(
    "report",
    examples=[
        "maniwav report                        # ./workspace -> workspace/report/index.html",
        "maniwav report ws -e 0,3 -o /tmp/report",
        "maniwav report ws -f json -q | jq .counts",
        "maniwav report ws -f json --fail-on error   # exit 7 in CI when a check fails",
    ],
)
def report_command(
    workspace: str = workspace_argument("after maniwav ingest"),
    output: str | None = typer.Option(
        None,
        "-o",
        "--output",
        metavar="FOLDER",
        help="Report folder. Default: WORKSPACE/report. Replaced as a whole (-f json: the "
        "folder then holds report.json only; pages of an earlier run are removed, with a note).",
    ),
    episodes: list[str] | None = episodes_option(
        "to draw (checks always cover the whole workspace)"
    ),
    config: ReportConfig = REPORT_OPTIONS,  # type: ignore[assignment]
    workers: int = workers_option(
        "Processes drawing episodes (locally fewer than 24 are drawn in-process), or the "
        "local Dask cluster's workers"
    ),
    executor: str = executor_option("per-recording and per-episode tasks"),
    scheduler: str | None = scheduler_option(),
) -> Done:
    """Spectrogram and data-quality report: dataset summary, checks with thresholds,
    latency calibration, augmentation, and per episode the waveform, the model's log-mel,
    contact onsets, IMU, thumbnails and an audio player. Self-contained HTML (open
    index.html) plus report.json for scripts and CI.
    """
    from maniwav_data.report import build_report

    from .paths import location

    run_on = executor_config(executor, workers, scheduler)
    ws = location(workspace)
    out = location(output) if output is not None else None
    with progress_bar("report") as progress:
        summary = build_report(
            ws,
            out,
            config,
            episodes=split_list(episodes),
            workers=workers or None,
            executor=run_on,
            progress=progress,
        )
    return _report_summary(summary, config)


def _report_summary(summary: Any, config: ReportConfig) -> Done:
    """Print a ``ReportSummary`` (the report itself on stdout with ``-f json``); a
    finding at ``--fail-on`` or worse makes the run fail."""
    from maniwav_data.errors import QualityCheckError
    from maniwav_data.store.location import parent_and_name

    c = summary.counts
    # with -f json the report itself is the result on stdout, so the summary is a log line
    as_json = config.format == "json"
    say = log if as_json else result
    say(
        f"report of {plural(summary.recordings, 'recording')}, "
        f"{plural(summary.episodes, 'episode')} in {summary.seconds:.1f} s: "
        f"{plural(c['error'], 'error')}, {plural(c['warning'], 'warning')}, {c['info']} info"
    )
    for f in summary.findings:
        if f.severity != "info":  # errors in the data are printed even with -q
            say_finding = error if f.severity == "error" else log
            say_finding(f"  {f.severity} {f.check} {f.episode_id or f.recording_id}: {f.message}")
    for problem in summary.problems:
        error(f"  not drawn {problem}")
    for note in summary.notes:
        log(f"  note: {note}")
    say(f"  {summary.html_path or summary.json_path}")
    if as_json and not MODE.json:
        folder, name = parent_and_name(summary.json_path)
        sys.stdout.write(json.dumps(json.loads(folder.read_bytes(name)), indent=2) + "\n")
    failure = None
    if hits := summary.failing:
        failure = QualityCheckError(
            f"{plural(len(hits), 'finding')} of severity {config.fail_on} or worse "
            f"(first: {hits[0].check} on {hits[0].episode_id or hits[0].recording_id})",
            summary.json_path,
        )
    return Done(
        {
            "out_dir": str(summary.out_dir),
            "json_path": str(summary.json_path),
            "html_path": None if summary.html_path is None else str(summary.html_path),
            "format": config.format,
            "recordings": summary.recordings,
            "episodes": summary.episodes,
            "counts": dict(c),
            "findings": [f.to_json() for f in summary.findings if f.severity != "info"],
            "problems": list(summary.problems),
            "notes": list(summary.notes),
            "seconds": summary.seconds,
        },
        failure,
    )
