"""``maniwav split``: cut the workspace's recordings into episodes."""

from __future__ import annotations

import typer

from .app import Done, choice, command, next_step, workspace_argument
from .output import log, plural, result

_DROPPED_SHOWN = 50


@command(
    "split",
    aliases={"min_still_s": "--still-s", "gyro_rad_s": "--gyro-max", "accel_m_s2": "--accel-max"},
    examples=[
        "maniwav split                           # ./workspace, one episode per recording",
        "maniwav split ws --by umi-plan",
        "maniwav split ws --by csv --csv cuts.csv --task pick",
        "maniwav split ws --by imu-still --still-s 0.8",
    ],
)
def split_command(
    workspace: str = workspace_argument("after maniwav ingest"),
    by: str | None = typer.Option(
        None,
        "--by",
        click_type=choice("file", "umi-plan", "hilight", "imu-still", "csv"),
        help="Where boundaries come from: file (one episode per recording), umi-plan (UMI's "
        "dataset_plan.pkl or camera_trajectory.csv), hilight (GoPro HiLight tags), imu-still "
        "(gripper held still), csv (your own). Default: csv with --csv, umi-plan with "
        "--plan, else file.",
    ),
    min_frames: int = typer.Option(
        24, "--min-frames", help="Shorter episodes are dropped, frames. Default: 24 (as UMI)."
    ),
    recording: list[str] = typer.Option(
        [],
        "--recording",
        "-r",
        help="Split only this recording id (repeatable). Default: every demo (and unknown-role) recording.",
    ),
    csv_path: str | None = typer.Option(
        None,
        "--csv",
        help="--by csv: CSV with recording,start_s,end_s or recording,start_frame,stop_frame "
        "(+ optional task); a path or an s3://, gs:// URL.",
    ),
    plan: str | None = typer.Option(
        None,
        "--plan",
        help="--by umi-plan: a dataset_plan.pkl other than each session's own (a path or an s3://, gs:// URL).",
    ),
    hilight_mode: str = typer.Option(
        "cuts",
        "--hilight-mode",
        click_type=choice("cuts", "pairs"),
        help="--by hilight: cuts (every tag splits) or pairs (tags 1-2, 3-4 ... are start and end). Default: cuts.",
    ),
    still_s: float = typer.Option(
        0.5,
        "--still-s",
        help="--by imu-still: a boundary is a still interval at least this long, seconds. Default: 0.5.",
    ),
    gyro_rad_s: float = typer.Option(
        0.05,
        "--gyro-max",
        help="--by imu-still: still when the mean gyro magnitude is below this, rad/s. Default: 0.05.",
    ),
    accel_m_s2: float = typer.Option(
        0.3,
        "--accel-max",
        help="--by imu-still: still when the accelerometer magnitude stays within this of its mean, m/s^2. Default: 0.3.",
    ),
    task: str = typer.Option(
        "",
        "--task",
        help="Task label for every episode (CSV rows may carry their own). Default: none.",
    ),
) -> Done:
    """Split recordings into episodes and write WORKSPACE/episodes.parquet.

    Every source's candidates are checked the same way: inside the recording, at least
    --min-frames long, no overlaps. The summary says how many episodes were written, their
    total duration, and what was dropped and why. UMI plans are loaded with a restricted
    unpickler: a pickle that would run code is refused.
    """
    from maniwav_data.split import MAX_DROPPED_LISTED, SplitConfig, StillConfig, split_workspace
    from maniwav_data.store.remote import as_path_or_url

    options = SplitConfig(
        min_frames=min_frames,
        recordings=tuple(recording),
        csv_path=as_path_or_url(csv_path) if csv_path is not None else None,
        plan_path=None if plan is None else as_path_or_url(plan),
        hilight_mode=hilight_mode,
        still=StillConfig(min_still_s=still_s, gyro_rad_s=gyro_rad_s, accel_m_s2=accel_m_s2),
        task=task,
    )
    summary = split_workspace(as_path_or_url(workspace), by, options)
    by = summary.source
    result(
        f"{plural(len(summary.episodes), 'episode')} from "
        f"{plural(summary.recordings, 'recording')} by {by}, "
        f"{summary.total_duration_s:.1f} s in all"
        + (", with poses" if summary.has_poses else "")
        + f"; {len(summary.dropped)} dropped -> {summary.path}"
    )
    for d in summary.dropped[:_DROPPED_SHOWN]:
        where = "" if d.start_s is None else f" at {d.start_s:.3f} s"
        log(f"  dropped {d.recording_id}{where}: {d.reason}")
    if len(summary.dropped) > _DROPPED_SHOWN:  # 200k lines would take minutes to print
        more = len(summary.dropped) - _DROPPED_SHOWN
        log(
            f"  ... and {more} more (the first {MAX_DROPPED_LISTED} are in the episodes"
            " table's summary)"
        )
    for g in summary.gripper:  # umi-plan: where each demo's gripper widths came from
        note = f"; {g['reason']}" if g.get("reason") else ""
        log(
            f"  gripper width of {g['recording_id']}: {g['width_source']}, "
            f"{g.get('frames_without_width', 0)} frame(s) without{note}"
        )
    result(next_step("report", workspace) + "   (look at the episodes before exporting them)")
    return Done(
        {
            "path": str(summary.path),
            "by": by,
            "episodes": [e.episode_id for e in summary.episodes],
            "recordings": summary.recordings,
            "total_duration_s": summary.total_duration_s,
            "has_poses": summary.has_poses,
            # the first MAX_DROPPED_LISTED, as the stored summary (a 200k-row CSV)
            "dropped": [d.to_json() for d in summary.dropped[:MAX_DROPPED_LISTED]],
            "dropped_count": len(summary.dropped),
            "gripper": list(summary.gripper),
        }
    )
