"""``maniwav ingest``."""

from __future__ import annotations

import os
from typing import Any

import typer

from maniwav_data.config.ingest import IngestConfig

from .app import WORKSPACE_DEFAULT, Done, command, next_step
from .executor_options import (
    executor_config,
    executor_option,
    scheduler_option,
    workers_option,
)
from .options import ConfigOptions, Flag
from .output import duration, error, log, plural, result
from .progress import progress_bar

INGEST_OPTIONS = ConfigOptions(IngestConfig, {"force": Flag("--force")})


@command(
    "ingest",
    examples=[
        "maniwav ingest /media/GOPRO              # an SD card, into ./workspace",
        "maniwav ingest session1/ session2/ -o ws  # UMI sessions into ws/",
        "maniwav ingest s3://bucket/raw -o s3://bucket/ws --executor dask",
        "maniwav ingest gopro/ --json | jq .result.failed",
    ],
)
def ingest_command(
    sources: list[str] = typer.Argument(
        ...,
        metavar="SOURCE",
        help="MP4 files or folders: plain folders, GoPro SD cards (DCIM/1xxGOPRO), UMI sessions; "
        "or object-storage URLs of MP4s or prefixes (s3://bucket/prefix, gs://...).",
    ),
    output: str = typer.Option(
        WORKSPACE_DEFAULT,
        "-o",
        "--output",
        metavar="WORKSPACE",
        help="Workspace folder to create or update, or an object-storage URL (s3://bucket/ws). "
        f"Default: ./{WORKSPACE_DEFAULT}.",
    ),
    workers: int = workers_option(),
    config: IngestConfig = INGEST_OPTIONS,  # type: ignore[assignment]
    executor: str = executor_option("per-recording tasks"),
    scheduler: str | None = scheduler_option(),
) -> Done:
    """Build or update a workspace from GoPro/UMI recordings.

    Discovers recordings, probes every MP4 (video, audio, GPMF IMU, timecode) without
    decoding video, and extracts audio losslessly at its native rate.

    Re-running skips unchanged sources. The exit code is 1 when any recording failed; the
    others are still ingested and the manifest says why each failure happened.
    """
    # Ingest does no linear algebra, but numpy's OpenBLAS starts a thread per core when
    # numpy is imported, and they spin before they sleep: ~0.1 s of CPU on 2 cores, more
    # on bigger machines. One thread is enough here (and in the workers, which inherit
    # it); a value the user set is kept.
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    from maniwav_data.ingestion.run import ingest

    from .paths import location

    run_on = executor_config(executor, workers, scheduler)
    # sources as given: the library makes them absolute (``~`` expanded) for its workers
    paths: list[str] = list(sources)
    workspace = location(output)
    # the summary lists the failures, so the bar does not print them as well
    with progress_bar("ingest", show_messages=False) as progress:
        summary = ingest(
            paths,
            workspace,
            workers=workers or None,
            config=config,
            progress=progress,
            executor=run_on,
        )
    return _report_ingest(summary, output)


def _report_ingest(summary: Any, output: str) -> Done:
    """Print an ``IngestSummary``; failed recordings make the run fail (exit 1)."""
    from maniwav_data.errors import ManiwavError

    ok = list(summary.ingested)
    result(
        f"{plural(summary.recordings, 'recording')} in {summary.workspace} "
        f"({duration(3600 * summary.hours)}): {len(ok)} ingested ({len(summary.new)} new), "
        f"{len(summary.skipped)} unchanged, {len(summary.moved)} moved, "
        f"{len(summary.duplicated)} duplicated, {len(summary.failed)} failed"
    )
    for rec_id, before, now in summary.moved:
        log(f"  moved {rec_id}: {before} -> {now} (re-linked)")
    for path, rec_id in summary.duplicated:
        log(f"  duplicated {path}: the workspace has it already as {rec_id}; not ingested again")
    for rec_id in summary.rebuilt:
        log(f"  rebuilt {rec_id}: its store was damaged")
    for rec_id in summary.kept:
        log(f"  kept the earlier ingest of {rec_id}: re-ingesting it failed")
    for rec_id, note in summary.warnings:
        log(f"  warning {rec_id}: {note}")
    for rec_id, reason in summary.failed:
        error(f"failed {rec_id}: {reason}")
    data = {
        "workspace": str(summary.workspace),
        "recordings": summary.recordings,
        "hours": summary.hours,
        "ingested": ok,
        "skipped": list(summary.skipped),
        "new": list(summary.new),
        "moved": [{"recording_id": r, "from": a, "to": b} for r, a, b in summary.moved],
        "duplicated": [{"path": p, "recording_id": r} for p, r in summary.duplicated],
        "failed": [{"recording_id": r, "reason": why} for r, why in summary.failed],
        "rebuilt": list(summary.rebuilt),
        "kept": list(summary.kept),
        "warnings": [{"recording_id": r, "warning": w} for r, w in summary.warnings],
        "split_needed": summary.split_needed,
    }
    if summary.split_needed:
        result(next_step("split", output))
    elif summary.recordings > len(summary.failed):
        result("the episodes are up to date: nothing new to split")
    failure = None
    if summary.failed:
        failure = ManiwavError(
            f"{plural(len(summary.failed), 'recording')} failed to ingest (see above)",
            summary.workspace,
        )
    return Done(data, failure)
