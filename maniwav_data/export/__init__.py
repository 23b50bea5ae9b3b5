"""``maniwav export``: episodes to UMI/ManiWAV zarr, LeRobot v3, MCAP, or parquet tables.

Every export is planned first, then streamed episode by episode into a temporary name
that is renamed when complete. Modules, one step each:

* :mod:`.run`: :func:`export_workspace`, the run from workspace to output;
* :mod:`.common`: :func:`build_plan` (episodes, latency, poses, output path; every
  problem raised before writing) and what the formats share (the audio block rule,
  frame batches, the ``export_info`` document);
* :mod:`.umi_zarr` (with :mod:`.zarr_v2`), :mod:`.lerobot`, :mod:`.mcap_export`,
  :mod:`.parquet_tables`: the format writers;
* :mod:`.sharded`: a sharded export, episode shards written by parallel tasks, then
  assembled;
* :mod:`.ownership`: which outputs are earlier exports (and may be replaced).

Python equivalent of the command::

    from maniwav_data.export import export_workspace
    summary = export_workspace("ws", "umi-zarr", "ws/export/dataset.zarr.zip")

The same call runs a sharded export when it is given an executor, a number of workers, or
a URL output::

    export_workspace("ws", "lerobot", "s3://bucket/ds", executor=ExecutorConfig("dask"))
"""

from __future__ import annotations

from maniwav_data.config.export import (
    FORMATS,
    SHARDED_FORMATS,
    ExportConfig,
    LeRobotConfig,
    McapConfig,
    UmiZarrConfig,
)

from .common import (
    BLOCK_RULE,
    ExportEpisode,
    ExportPlan,
    ExportRequest,
    block_starts,
    build_plan,
    cut_blocks,
)
from .run import ExportSummary, export_workspace

__all__ = [
    "BLOCK_RULE",
    "FORMATS",
    "SHARDED_FORMATS",
    "ExportConfig",
    "ExportEpisode",
    "ExportPlan",
    "ExportRequest",
    "ExportSummary",
    "LeRobotConfig",
    "McapConfig",
    "UmiZarrConfig",
    "block_starts",
    "build_plan",
    "cut_blocks",
    "export_workspace",
]
