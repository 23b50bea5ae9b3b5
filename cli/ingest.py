"""``maniwav ingest``."""

from __future__ import annotations

import typer

from maniwav_data.errors import ManiwavError
from maniwav_data.executor import ExecutorConfig
from maniwav_data.ingest import ingest

from .app import app
from .paths import for_workers, location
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
    workers: int = typer.Option(0, "--workers", "-j", help="Parallel processes; 0 = one per core."),
    force: bool = typer.Option(
        False, "--force", help="Re-ingest recordings even when their sources are unchanged."
    ),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar."),
    executor: str = typer.Option(
        "local",
        "--executor",
        help="Where tasks run: local (process pool on this machine) or dask. Default local.",
    ),
    scheduler: str | None = typer.Option(
        None,
        "--scheduler",
        help="Dask scheduler address (tcp://host:8786); default: start a local Dask cluster of --workers processes.",
    ),
) -> None:
    """Build or update a workspace from GoPro/UMI recordings.

    Discovers recordings, probes every MP4 (video, audio, GPMF IMU, timecode) without
    decoding video, and extracts audio losslessly at its native rate.

    Re-running skips unchanged sources. The exit code is 1 when any recording failed; the
    others are still ingested and the manifest says why each failure happened.
    """
    config = ExecutorConfig(kind=executor, workers=workers or None, scheduler_address=scheduler)
    config.check()
    # a URL stays a string; local paths are absolute for workers that run elsewhere
    paths = [location(s) for s in sources]
    workspace = location(output)
    if config.kind != "local":
        paths = [for_workers(p) for p in paths]
        workspace = for_workers(workspace)
    with progress_bar("ingest", quiet) as progress:
        summary = ingest(
            paths,
            workspace,
            workers=workers or None,
            force=force,
            progress=progress,
            executor=config if config.kind != "local" else None,
        )
    console.print(
        f"{summary.recordings} recordings in {summary.workspace} "
        f"({summary.hours:.3f} h): {len(summary.ingested) - len(summary.failed)} ingested, "
        f"{len(summary.skipped)} unchanged, {len(summary.failed)} failed"
    )
    for rec_id, reason in summary.failed:
        console.print(f"  failed {rec_id}: {reason}", soft_wrap=True, highlight=False)
    if summary.failed:
        raise ManiwavError(
            f"{len(summary.failed)} recording(s) failed to ingest (see above)", summary.workspace
        )
