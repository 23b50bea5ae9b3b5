"""``maniwav ingest``."""

from __future__ import annotations

import typer

from maniwav_data.errors import ManiwavError
from maniwav_data.ingest import ingest
from maniwav_data.remote import as_path_or_url

from .app import app
from .executor_options import (
    executor_config,
    executor_option,
    scheduler_option,
    workers_option,
)
from .paths import for_workers
from .progress import console, progress_bar


@app.command("ingest")
def ingest_command(
    sources: list[str] = typer.Argument(
        ...,
        help="MP4 files or folders: plain folders, GoPro SD cards (DCIM/1xxGOPRO), UMI sessions; "
        "or object-storage URLs of MP4s or prefixes (s3://bucket/prefix, gs://...).",
    ),
    output: str = typer.Option(
        "workspace",
        "-o",
        "--output",
        help="Workspace folder to create or update, or an object-storage URL (s3://bucket/ws).",
    ),
    workers: int = workers_option(),
    force: bool = typer.Option(
        False, "--force", help="Re-ingest recordings even when their sources are unchanged."
    ),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar."),
    executor: str = executor_option("per-recording tasks"),
    scheduler: str | None = scheduler_option(),
) -> None:
    """Build or update a workspace from GoPro/UMI recordings.

    Discovers recordings, probes every MP4 (video, audio, GPMF IMU, timecode) without
    decoding video, and extracts audio losslessly at its native rate.

    Re-running skips unchanged sources. The exit code is 1 when any recording failed; the
    others are still ingested and the manifest says why each failure happened.
    """
    run_on = executor_config(executor, workers, scheduler)
    # a URL stays a string; local paths are absolute for workers that run elsewhere
    paths = [as_path_or_url(s) for s in sources]
    workspace = as_path_or_url(output)
    if run_on is not None:
        paths = [for_workers(p) for p in paths]
        workspace = for_workers(workspace)
    with progress_bar("ingest", quiet) as progress:
        summary = ingest(
            paths,
            workspace,
            workers=workers or None,
            force=force,
            progress=progress,
            executor=run_on,
        )
    console.print(
        f"{summary.recordings} recordings in {summary.workspace} "
        f"({summary.hours:.3f} h): {len(summary.ingested) - len(summary.failed)} ingested, "
        f"{len(summary.skipped)} unchanged, {len(summary.failed)} failed"
    )
    for rec_id, note in summary.warnings:
        console.print(f"  warning {rec_id}: {note}", soft_wrap=True, highlight=False)
    for rec_id, reason in summary.failed:
        console.print(f"  failed {rec_id}: {reason}", soft_wrap=True, highlight=False)
    if summary.failed:
        raise ManiwavError(
            f"{len(summary.failed)} recording(s) failed to ingest (see above)", summary.workspace
        )
