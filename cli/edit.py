"""``maniwav remove``, ``maniwav exclude`` and ``maniwav merge``: editing a workspace."""

from __future__ import annotations

from typing import Any

import typer

from .app import Done, command, split_list, workspace_argument
from .output import result

DRY_RUN = typer.Option(False, "--dry-run", "-n", help="Print what would change and change nothing.")


def _report(summary: Any, what: str) -> Done:
    head = "would" if summary.dry_run else "did"
    result(f"{summary.workspace}: {len(summary.changes)} change(s) {what} ({head} apply)")
    for line in summary.changes:
        result(f"  {'would ' if summary.dry_run else ''}{line}")
    for name, why in summary.skipped:
        result(f"  skipped {name}: {why}")
    return Done(
        {
            "workspace": str(summary.workspace),
            "dry_run": summary.dry_run,
            "changes": list(summary.changes),
            "recordings": list(summary.recordings),
            "episodes": list(summary.episodes),
            "skipped": [{"id": n, "reason": w} for n, w in summary.skipped],
        }
    )


@command(
    "remove",
    examples=[
        "maniwav remove ws -r gopro-GX0042 --dry-run",
        "maniwav remove ws -r a,b",
    ],
)
def remove_command(
    workspace: str = workspace_argument("after maniwav ingest"),
    recording: list[str] = typer.Option(
        ...,
        "--recording",
        "-r",
        metavar="ID[,ID...]",
        help="Recordings to remove (repeat or comma-separate).",
    ),
    dry_run: bool = DRY_RUN,
) -> Done:
    """Remove recordings from a workspace, with their episodes, stores and finger tags.

    The source files are never touched; ingesting them again brings the recordings back.
    """
    from maniwav_data.store.editing import remove_recordings

    from .paths import location

    ids = split_list(recording) or []
    summary = remove_recordings(location(workspace), ids, dry_run=dry_run)
    return _report(summary, "removing " + ", ".join(ids))


@command(
    "exclude",
    examples=[
        'maniwav exclude ws -e 3,7 --reason "gripper slipped"',
        'maniwav exclude ws -e gopro-hero7-e000 --reason "check audio" --mark',
        "maniwav exclude ws -e 3 --undo",
    ],
)
def exclude_command(
    workspace: str = workspace_argument("after maniwav split"),
    episodes: list[str] = typer.Option(
        ...,
        "--episodes",
        "-e",
        metavar="ID[,ID...]",
        help="Episode ids or indices to exclude or mark (repeat or comma-separate).",
    ),
    reason: str = typer.Option(
        "", "--reason", metavar="TEXT", help="Why (kept with the episode); required but for --undo."
    ),
    mark: bool = typer.Option(
        False, "--mark", help="Only mark the episodes with the reason; keep exporting them."
    ),
    undo: bool = typer.Option(False, "--undo", help="Clear the exclusion or mark."),
    dry_run: bool = DRY_RUN,
) -> Done:
    """Exclude episodes from exports (or mark them), with a reason kept in the table.

    Excluded episodes stay in episodes.parquet with their reason: export leaves them out
    (and says so), the report lists them, and a new split keeps the choice.
    """
    from maniwav_data.store.editing import exclude_episodes

    from .paths import location

    summary = exclude_episodes(
        location(workspace),
        split_list(episodes) or [],
        reason,
        exclude=not mark,
        undo=undo,
        dry_run=dry_run,
    )
    return _report(summary, "to episodes")


@command(
    "merge",
    examples=[
        "maniwav merge ws other-ws --dry-run",
        "maniwav merge ws week1 week2",
    ],
)
def merge_command(
    workspace: str = typer.Argument(..., metavar="WORKSPACE", help="The workspace to merge into."),
    others: list[str] = typer.Argument(..., metavar="OTHER", help="Workspaces to merge from."),
    dry_run: bool = DRY_RUN,
) -> Done:
    """Merge other workspaces' recordings and episodes into one.

    Recordings are known by content: one the workspace has already is skipped with its
    episodes. Ids that are taken get a suffix (-2). Calibrations and augmented audio are
    not merged.
    """
    from maniwav_data.store.editing import merge_workspaces

    summary = merge_workspaces(workspace, list(others), dry_run=dry_run)
    return _report(summary, "merging " + ", ".join(others))
