"""``maniwav export``: episodes to UMI/ManiWAV zarr, LeRobot v3, MCAP, or parquet tables.

Python equivalent of the command::

    from maniwav_data.export import export_workspace
    summary = export_workspace("ws", "umi-zarr", "ws/export/dataset.zarr.zip")

Every export is planned first (:func:`~maniwav_data.export.common.build_plan`: episodes,
latency, poses, output path; every problem raised before writing), then streamed episode
by episode into a temporary name that is renamed when complete.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from pathlib import Path

from ..location import parent_and_name
from ..progress import ProgressCallback, no_progress
from .common import (
    BLOCK_RULE,
    FORMATS,
    ExportEpisode,
    ExportOptions,
    ExportPlan,
    block_starts,
    build_plan,
    cut_blocks,
)

__all__ = [
    "BLOCK_RULE",
    "FORMATS",
    "ExportEpisode",
    "ExportOptions",
    "ExportPlan",
    "ExportSummary",
    "block_starts",
    "build_plan",
    "cut_blocks",
    "export_workspace",
]


@dataclass(frozen=True)
class ExportSummary:
    """What one export wrote.

    Attributes:
        format: one of :data:`FORMATS`.
        output: the file or folder written.
        episodes: exported episode ids (``<id>+<variant>`` for augmented variants).
        n_frames: frames written.
        n_audio_samples: continuous audio samples per channel written.
        offset_s: the audio-video offset applied, and ``offset_source`` where it came from.
        has_poses: whether poses (robot0_*, observation.state, action, pose topics) exist.
        warnings: what could not be exported and why.
        seconds: wall time of the export.
    """

    format: str
    output: Path | str
    episodes: tuple[str, ...]
    n_frames: int
    n_audio_samples: int
    offset_s: float
    offset_source: str
    has_poses: bool
    warnings: tuple[str, ...]
    seconds: float

    @property
    def frames_per_s(self) -> float:
        return self.n_frames / self.seconds if self.seconds > 0 else 0.0


def export_workspace(
    ws_root: str | Path,
    format: str,
    out: str | Path | None = None,
    episodes: list[str] | None = None,
    latency: float | str | Path | None = None,
    include_augmented: bool = False,
    require_poses: bool = False,
    progress: ProgressCallback = no_progress,
    *,
    force: bool = False,
    options: ExportOptions | None = None,
) -> ExportSummary:
    """Export the workspace's episodes in ``format``.

    Args:
        ws_root: the workspace (ingested and split).
        format: ``umi-zarr``, ``lerobot``, ``mcap`` or ``parquet``.
        out: output path; default ``WS/export/dataset.zarr.zip``, ``WS/export/lerobot``,
            ``WS/export/mcap`` or ``WS/export/tables``. For umi-zarr a name ending in
            ``.zip`` writes a ZIP store, anything else a folder store.
        episodes: episode ids or indices; None or empty exports all.
        latency: audio-video offset in seconds, a calibration.json, or None for the
            workspace's calibration.json (0 when there is none).
        include_augmented: also export the augmented variants (``maniwav augment``).
        require_poses: fail when an episode has no poses instead of exporting without.
        progress: receives ``ProgressEvent("export", frames done, frames total)``.
        force: replace an existing output.
        options: tuning (block length, image size, codecs); defaults match UMI/ManiWAV.

    Raises:
        ConfigError, WorkspaceError, ExportError, MediaError, SchemaError: with the path.
    """
    t0 = time.perf_counter()
    plan = build_plan(
        ws_root,
        format,
        out,
        episodes=episodes,
        latency=latency,
        include_augmented=include_augmented,
        require_poses=require_poses,
        force=force,
        options=options,
    )
    if format == "umi-zarr":
        from .umi_zarr import export_umi_zarr as writer
    elif format == "lerobot":
        from .lerobot import export_lerobot as writer
    elif format == "mcap":
        from .mcap_export import export_mcap as writer
    else:
        from .parquet_tables import export_parquet as writer
    if plan.destination is None:
        writer(plan, progress)
    else:  # object storage: built here, uploaded when complete (no half dataset appears)
        folder, name = parent_and_name(plan.destination)
        with folder.output(name) as tmp:
            writer(dataclasses.replace(plan, output=tmp), progress)
    return ExportSummary(
        format=format,
        output=plan.destination or plan.output,
        episodes=tuple(e.export_id for e in plan.episodes),
        n_frames=plan.n_frames,
        n_audio_samples=plan.n_audio_samples,
        offset_s=plan.offset_s,
        offset_source=plan.offset_source,
        has_poses=plan.has_poses,
        warnings=plan.warnings,
        seconds=time.perf_counter() - t0,
    )
