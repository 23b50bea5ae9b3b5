"""The settings of ``maniwav split``: every source's (:class:`SplitConfig`) and the
IMU stillness thresholds of ``--by imu-still`` (:class:`StillConfig`).

A field the command line sets is declared with :func:`~maniwav_data.config.setting` and
carries its help there."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from . import setting

DEFAULT_ROLES = ("demo", "unknown")
HILIGHT_MODES = ("cuts", "pairs")


@dataclass(frozen=True)
class StillConfig:
    """Stillness thresholds.

    Attributes:
        window_s: the averaging window.
    """

    min_still_s: float = setting(
        0.5, "--by imu-still: a boundary is a still interval at least this long, seconds."
    )
    gyro_rad_s: float = setting(
        0.05, "--by imu-still: still when the mean gyro magnitude is below this, rad/s."
    )
    accel_m_s2: float = setting(
        0.3,
        "--by imu-still: still when the accelerometer magnitude stays within this of its "
        "mean, m/s^2.",
    )
    window_s: float = 0.05


@dataclass(frozen=True)
class SplitConfig:
    """Options of every split source (each uses its own).

    Attributes:
        recordings: default: every ok recording of ``roles``.
        roles: recording roles split by default (mapping and gripper calibration videos
            are not demonstrations).
        still: ``--by imu-still`` thresholds.
    """

    min_frames: int = setting(24, "Shorter episodes are dropped, frames. Default: 24 (as UMI).")
    recordings: tuple[str, ...] = setting(
        (),
        "Split only this recording id (repeatable). Default: every demo (and unknown-role) "
        "recording.",
    )
    roles: tuple[str, ...] = DEFAULT_ROLES
    csv_path: Path | str | None = setting(
        None,
        "--by csv: CSV with recording,start_s,end_s or recording,start_frame,stop_frame "
        "(+ optional task); a path or an s3://, gs:// URL.",
    )
    plan_path: Path | str | None = setting(
        None,
        "--by umi-plan: a dataset_plan.pkl other than each session's own (a path or an "
        "s3://, gs:// URL).",
    )
    hilight_mode: str = setting(
        "cuts",
        "--by hilight: cuts (every tag splits) or pairs (tags 1-2, 3-4 ... are start and end).",
        choices=HILIGHT_MODES,
    )
    still: StillConfig = field(default_factory=StillConfig)
    task: str = setting(
        "", "Task label for every episode (CSV rows may carry their own). Default: none."
    )
