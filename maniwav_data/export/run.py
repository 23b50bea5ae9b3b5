"""``export_workspace``: plan an export, hand it to its format's writer (or to the
sharded run), and record what was written in the workspace.

Every export is planned first (:func:`~.common.build_plan`: episodes, latency, poses,
output path; every problem raised before writing), then streamed episode by episode into
a temporary name that is renamed when complete. A sharded export (:mod:`.sharded`) runs
when the call is given an executor, a number of workers, or a URL output.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from maniwav_data.config.export import FORMATS, SHARDED_FORMATS, ExportConfig
from maniwav_data.errors import ConfigError
from maniwav_data.execution.executor import Executor, ExecutorConfig
from maniwav_data.progress import ProgressCallback, no_progress
from maniwav_data.store.location import Location
from maniwav_data.store.workspace import Workspace

from .common import COMMIT_KEYS, ExportPlan, ExportRequest, build_plan, export_info
from .ownership import read_export_info, remote_export_info

__all__ = ["ExportSummary", "export_workspace"]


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
        shards_written: a sharded export's episode shards written in this run (None: the
            export ran in one process).
        shards_reused: a sharded export's finished shards reused from an earlier run.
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
    shards_written: tuple[str, ...] | None = None
    shards_reused: tuple[str, ...] = ()

    @property
    def frames_per_s(self) -> float:
        return self.n_frames / self.seconds if self.seconds > 0 else 0.0


def export_workspace(
    workspace: str | Path | Location | Workspace,
    format: str,
    out: str | Path | Location | None = None,
    episodes: list[str] | None = None,
    latency: float | str | Path | None = None,
    include_augmented: bool = False,
    require_poses: bool = False,
    progress: ProgressCallback = no_progress,
    *,
    force: bool = False,
    config: ExportConfig | None = None,
    executor: ExecutorConfig | Executor | None = None,
    workers: int | None = None,
    allow_other_camera: bool = False,
) -> ExportSummary:
    """Export the workspace's episodes in ``format``.

    Args:
        workspace: the workspace (ingested and split): its folder or URL, or an opened
            :class:`~maniwav_data.store.workspace.Workspace`.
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
        config: tuning (block length, image size, codecs); defaults match UMI/ManiWAV.
        executor: run a sharded export on it (an :class:`ExecutorConfig`, opened and
            closed for the call, or an open executor); a Dask cluster's workers must see
            the workspace at the same path.
        workers: run a sharded export on that many local processes (or, with a Dask
            config that starts a local cluster, that many Dask workers).
        allow_other_camera: apply the calibration to recordings of a camera other than
            the one it was measured on (each such recording is named in a warning);
            without it such an export is refused. The export info records, per episode,
            the camera and whether the offset was measured on it (``calibration_match``).

    Sharded when ``executor`` or ``workers`` is given or ``out`` is a URL (``s3://...``),
    for the formats in :data:`SHARDED_FORMATS` (umi-zarr, lerobot); the dataset equals
    the one-process export's. A failed shard leaves no output and a re-run reuses the
    finished shards (docs/scale-out.md). mcap and parquet outputs on object storage (and
    the default output of a workspace there) are written locally and uploaded whole.

    On glibc, the first export fixes the process's mmap threshold at 1 MiB for the rest
    of its life (:func:`~maniwav_data.media.allocator.keep_large_blocks_mapped`), so that
    peak memory stays flat in the number of episodes.

    Raises:
        ConfigError: bad options, or sharding asked for mcap or parquet.
        WorkspaceError, ExportError, MediaError, SchemaError: with the path.
    """
    t0 = time.perf_counter()
    where = Location.of(out) if out is not None else None
    request = ExportRequest(
        format=format,
        out=where,
        episodes=tuple(episodes) if episodes else None,
        latency=latency,
        include_augmented=include_augmented,
        require_poses=require_poses,
        force=force,
        options=config or ExportConfig(),
        allow_other_camera=allow_other_camera,
    )
    # a URL output of a sharded format is written shard by shard (resumable); other
    # formats, and the default output of a workspace on object storage, are written here
    # and uploaded when complete
    remote_out = where is not None and where.remote
    sharded = executor is not None or workers is not None
    if sharded or (remote_out and format in SHARDED_FORMATS):
        _check_shardable(format, executor)
    request.check()  # bad options are reported before the workspace is looked at
    ws = Workspace.of(workspace)
    if sharded or (remote_out and format in SHARDED_FORMATS):
        summary, written = _export_sharded(ws, request, progress, executor, workers)
        return _record_export(ws, summary, written, None)
    plan = build_plan(ws, request)
    _write(plan, _writer(format), progress)
    summary = _summary(plan, time.perf_counter() - t0)
    if plan.destination is None:
        return _record_export(ws, summary, Location(plan.output), None)
    return _record_export(ws, summary, plan.destination, export_info(plan))


Writer = Callable[[ExportPlan, ProgressCallback], Any]
"""A format's writer: streams the plan's episodes into ``plan.output``."""


def _writer(format: str) -> Writer:
    """The writer of ``format`` (imported on use: each pulls in its own libraries)."""
    if format == "umi-zarr":
        from .umi_zarr import export_umi_zarr

        return export_umi_zarr
    if format == "lerobot":
        from .lerobot import export_lerobot

        return export_lerobot
    if format == "mcap":
        from .mcap_export import export_mcap

        return export_mcap
    from .parquet_tables import export_parquet

    return export_parquet


def _write(plan: ExportPlan, writer: Writer, progress: ProgressCallback) -> None:
    """Run the writer; an output on object storage is built locally and uploaded when
    complete (no half dataset appears)."""
    if plan.destination is None:
        writer(plan, progress)
        return
    with plan.destination.output(commit_keys=COMMIT_KEYS[plan.format]) as tmp:
        writer(dataclasses.replace(plan, output=tmp), progress)


def _summary(plan: ExportPlan, seconds: float) -> ExportSummary:
    """What a one-process export of ``plan`` wrote."""
    return ExportSummary(
        format=plan.format,
        output=plan.destination.path if plan.destination else plan.output,
        episodes=tuple(e.export_id for e in plan.episodes),
        n_frames=plan.n_frames,
        n_audio_samples=plan.n_audio_samples,
        offset_s=plan.offset_s,
        offset_source=plan.offset_source,
        has_poses=plan.has_poses,
        warnings=plan.warnings,
        seconds=seconds,
    )


def _record_export(
    ws: Workspace, summary: ExportSummary, output: Location, info: dict[str, Any] | None
) -> ExportSummary:
    """Record the export finished at ``output`` in the workspace
    (:mod:`~maniwav_data.store.export_records`), with its export ``info`` (None: read from
    the output); a record that cannot be written is a warning, the export is complete."""
    from maniwav_data.store.export_records import record_quietly

    if not output.remote:
        info = read_export_info(output.local)
    elif info is None:
        info = remote_export_info(output, summary.format)
    problem = record_quietly(ws.location, output.url, info)
    if problem is None:
        return summary
    return dataclasses.replace(summary, warnings=(*summary.warnings, problem))


def _check_shardable(format: str, executor: ExecutorConfig | Executor | None) -> None:
    if format not in SHARDED_FORMATS:
        if format not in FORMATS:
            raise ConfigError(
                f"unknown export format {format!r}; choose one of {', '.join(FORMATS)}"
            )
        raise ConfigError(
            f"{format} exports run in one process: executors, workers and URL outputs are "
            f"for {' and '.join(SHARDED_FORMATS)}"
        )
    if isinstance(executor, ExecutorConfig):
        executor.check()


def _export_sharded(
    ws: Workspace,
    request: ExportRequest,
    progress: ProgressCallback,
    executor: ExecutorConfig | Executor | None,
    workers: int | None,
) -> tuple[ExportSummary, Location]:
    """The sharded export's summary, and the dataset it wrote."""
    from .sharded import run_sharded, sharded_output

    output = sharded_output(ws, request)
    sharded = run_sharded(ws, request, executor=executor, workers=workers, progress=progress)
    summary = ExportSummary(
        format=request.format,
        output=output.path,
        episodes=sharded.episodes,
        n_frames=sharded.n_frames,
        n_audio_samples=sharded.n_audio_samples,
        offset_s=sharded.offset_s,
        offset_source=sharded.offset_source,
        has_poses=sharded.has_poses,
        warnings=sharded.warnings,
        seconds=sharded.seconds,
        shards_written=sharded.written,
        shards_reused=sharded.reused,
    )
    return summary, output
