"""Split a workspace's recordings into episodes (``maniwav split``).

Every source proposes frame ranges per recording; :func:`~.common.finalize` applies the
same rules to all of them (inside the recording, at least ``min_frames`` frames, no
overlaps) and :func:`split_workspace` writes ``episodes.parquet`` (and
``episode_poses.parquet`` when the source has poses) with a summary of what was kept and
what was dropped and why. Sources, one module each:

* ``file`` (:mod:`.by_file`): one episode per recording, chapters joined;
* ``umi-plan`` (:mod:`.umi_plan`): UMI's ``dataset_plan.pkl`` (or its inputs);
* ``hilight`` (:mod:`.hilight`): GoPro HiLight tags;
* ``imu-still`` (:mod:`.imu_still`): the gripper held still for a while;
* ``csv`` (:mod:`.by_csv`): boundaries typed by the user.

:mod:`.run` holds :func:`split_workspace`, the run from workspace to episodes table;
:mod:`.common` the rules every source shares. Python equivalent of the command::

    from maniwav_data.split import split_workspace
    summary = split_workspace("./ws", "imu-still")
"""

from __future__ import annotations

from maniwav_data.config.split import SplitConfig, StillConfig

from .run import MAX_DROPPED_LISTED, SplitSummary, source_of, split_workspace

__all__ = [
    "MAX_DROPPED_LISTED",
    "SplitConfig",
    "SplitSummary",
    "StillConfig",
    "source_of",
    "split_workspace",
]
