"""``maniwav split``: cut the workspace's recordings into episodes."""

from __future__ import annotations

import typer

from maniwav_data.config.split import SplitConfig

from .app import Done, choice, command, next_step, workspace_argument
from .options import ConfigOptions, Flag
from .output import log, plural, result

_DROPPED_SHOWN = 50


SPLIT_OPTIONS = ConfigOptions(
    SplitConfig,
    {
        "min_frames": Flag("--min-frames"),
        "recordings": Flag("--recording", "-r", type=list[str], parse=tuple),
        "csv_path": Flag("--csv", parse=str),
        "plan_path": Flag("--plan", parse=str),
        "hilight_mode": Flag("--hilight-mode"),
        "still.min_still_s": Flag("--still-s"),
        "still.gyro_rad_s": Flag("--gyro-max"),
        "still.accel_m_s2": Flag("--accel-max"),
        "task": Flag("--task"),
    },
)


@command(
    "split",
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
    config: SplitConfig = SPLIT_OPTIONS,  # type: ignore[assignment]
) -> Done:
    """Split recordings into episodes and write WORKSPACE/episodes.parquet.

    Every source's candidates are checked the same way: inside the recording, at least
    --min-frames long, no overlaps. The summary says how many episodes were written, their
    total duration, and what was dropped and why. UMI plans are loaded with a restricted
    unpickler: a pickle that would run code is refused.
    """
    from maniwav_data.split import MAX_DROPPED_LISTED, split_workspace

    from .paths import location

    summary = split_workspace(location(workspace), by, config)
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
