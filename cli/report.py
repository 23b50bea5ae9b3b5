"""``maniwav report``."""

from __future__ import annotations

import json
from enum import StrEnum

import typer

from maniwav_data.errors import QualityCheckError
from maniwav_data.location import parent_and_name
from maniwav_data.remote import as_path_or_url
from maniwav_data.report import build_report

from .app import app
from .executor_options import (
    executor_config,
    executor_option,
    scheduler_option,
    workers_option,
)
from .paths import for_workers
from .progress import console, progress_bar


class ReportFormat(StrEnum):
    html = "html"
    json = "json"


class FailOn(StrEnum):
    warning = "warning"
    error = "error"


@app.command("report")
def report_command(
    workspace: str = typer.Argument(
        ..., help="Workspace folder or URL (s3://bucket/ws), from `maniwav ingest`."
    ),
    output: str | None = typer.Option(
        None,
        "-o",
        "--output",
        help="Report folder. Default: WORKSPACE/report. Replaced as a whole.",
    ),
    episodes: list[str] | None = typer.Option(
        None,
        "--episodes",
        "-e",
        help="Episode ids or indices to draw (comma-separated or repeated). Default: all. Checks always cover the whole workspace.",
    ),
    fmt: ReportFormat = typer.Option(
        ReportFormat.html,
        "--format",
        "-f",
        help="html: pages, figures, audio and report.json; json: report.json only (no figures), also printed to stdout. Default: html.",
    ),
    fail_on: FailOn | None = typer.Option(
        None,
        "--fail-on",
        help="Exit with code 7 when a check of this severity or worse fires (warning or error). Default: never.",
    ),
    workers: int = workers_option(
        "Processes drawing episodes (locally fewer than 24 are drawn in-process), or the "
        "local Dask cluster's workers"
    ),
    thumbnails: int = typer.Option(
        8, "--thumbnails", help="Frames in each episode's thumbnail strip. Default: 8."
    ),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar."),
    executor: str = executor_option("per-recording and per-episode tasks"),
    scheduler: str | None = scheduler_option(),
) -> None:
    """Spectrogram and data-quality report: dataset summary, checks with thresholds,
    latency calibration, augmentation, and per episode the waveform, the model's log-mel,
    contact onsets, IMU, thumbnails and an audio player. Self-contained HTML (open
    index.html) plus report.json for scripts and CI.
    """
    run_on = executor_config(executor, workers, scheduler)
    ws = as_path_or_url(workspace)
    out = as_path_or_url(output) if output is not None else None
    if run_on is not None:  # workers run elsewhere: hand them absolute paths
        ws = for_workers(ws)
        out = for_workers(out) if out is not None else None
    with progress_bar("report", quiet) as progress:
        summary = build_report(
            ws,
            out,
            episodes=[e for value in episodes or [] for e in value.split(",") if e] or None,
            fmt=fmt.value,
            workers=workers or None,
            executor=run_on,
            thumbnails=thumbnails,
            progress=progress,
        )
    c = summary.counts
    console.print(
        f"report of {summary.recordings} recording(s), {summary.episodes} episode(s) in "
        f"{summary.seconds:.1f} s: {c['error']} error(s), {c['warning']} warning(s), "
        f"{c['info']} info",
        highlight=False,
    )
    for f in summary.findings:
        if f.severity != "info":
            where = f.episode_id or f.recording_id
            console.print(
                f"  {f.severity} {f.check} {where}: {f.message}", soft_wrap=True, highlight=False
            )
    for problem in summary.problems:
        console.print(f"  [red]not drawn[/red] {problem}", soft_wrap=True, highlight=False)
    console.print(f"  {summary.html_path or summary.json_path}", highlight=False)
    if fmt is ReportFormat.json:
        folder, name = parent_and_name(summary.json_path)
        typer.echo(json.dumps(json.loads(folder.read_bytes(name)), indent=2))
    if fail_on is not None:
        hits = summary.at_least(fail_on.value)
        if hits:
            raise QualityCheckError(
                f"{len(hits)} finding(s) of severity {fail_on.value} or worse "
                f"(first: {hits[0].check} on {hits[0].episode_id or hits[0].recording_id})",
                summary.json_path,
            )
