"""``maniwav export``."""

from __future__ import annotations

from typing import Any

import typer
from typer._types import TyperChoice

from maniwav_data.config.export import DEFAULT_OUTPUTS, FORMATS, SHARDED_FORMATS, ExportConfig

from .app import Done, command, episodes_option, split_list, workspace_argument
from .executor_options import (
    executor_config,
    executor_option,
    scheduler_option,
    workers_option,
)
from .options import ConfigOptions, Flag
from .output import log, plural, result
from .progress import progress_bar

EXPORT_OPTIONS = ConfigOptions(
    ExportConfig,
    {
        "samples_per_block": Flag("--samples-per-block"),
        "image_size": Flag("--image-size"),
        "umi_zarr.camera_codec": Flag("--camera-codec"),
        "umi_zarr.camera_jpeg_quality": Flag("--camera-jpeg-quality"),
        "umi_zarr.jpegxl_effort": Flag("--jpegxl-effort"),
        "mcap.video": Flag("--mcap-video"),
        "mcap.image_height": Flag("--mcap-image-height"),
        "lerobot.audio_in_features": Flag("--lerobot-audio-features"),
        "lerobot.audio_blocks": Flag("--lerobot-audio-blocks"),
        "encode_threads": Flag("--threads"),
        "decode_skip_loop_filter": Flag(
            "--decode", words={"auto": None, "fast": True, "exact": False}
        ),
    },
)

SHARDED = ", ".join(SHARDED_FORMATS)


@command(
    "export",
    examples=[
        "maniwav export -f umi-zarr                      # ./workspace -> workspace/export/",
        "maniwav export ws -f lerobot -o ds --include-augmented",
        "maniwav export ws -f mcap -o demo.mcap          # one MCAP file for Foxglove",
        "maniwav export ws -f mcap -o mcap/ -e 0,1       # one MCAP file per episode",
        "maniwav export ws -f umi-zarr -o s3://bucket/ds.zarr --executor dask",
    ],
)
def export_command(
    workspace: str = workspace_argument("ingested and split"),
    format: str = typer.Option(
        ...,
        "--format",
        "-f",
        click_type=TyperChoice(FORMATS, case_sensitive=False),
        help="Output format: umi-zarr, lerobot, mcap or parquet.",
    ),
    output: str | None = typer.Option(
        None,
        "-o",
        "--output",
        help="Output path or fsspec URL (s3://bucket/x.zarr, gs://...; umi-zarr and lerobot "
        "are then written shard by shard, the others uploaded when complete). "
        "mcap: a name ending in .mcap writes one MCAP file with every episode, any other "
        "name a folder of one file per episode. "
        "umi-zarr: a name ending in .zip writes a ZIP store, any other a folder. Default: "
        + ", ".join(f"WORKSPACE/{path} ({fmt})" for fmt, path in DEFAULT_OUTPUTS.items())
        + ".",
    ),
    episodes: list[str] | None = episodes_option("to export"),
    latency: str | None = typer.Option(
        None,
        "--latency",
        help="Audio-video offset in seconds (audio time minus video time of one event), or "
        "a calibration.json. Default: the workspace's calibration.json, else 0 s.",
    ),
    allow_other_camera: bool = typer.Option(
        False,
        "--allow-other-camera",
        help="Apply the calibration to recordings of another camera than the one it was "
        "measured on (with a warning). Default: such an export is refused.",
    ),
    include_augmented: bool = typer.Option(
        False, "--include-augmented", help="Also export augmented variants (maniwav augment)."
    ),
    require_poses: bool = typer.Option(
        False, "--require-poses", help="Fail when an episode has no poses. Default: export without."
    ),
    force: bool = typer.Option(
        False,
        "--force",
        help="Replace an existing output that an earlier maniwav export wrote (never a "
        "folder or file of your own).",
    ),
    config: ExportConfig = EXPORT_OPTIONS,  # type: ignore[assignment]
    executor: str = executor_option(
        f"the tasks writing episode shards ({SHARDED})",
        " (one process unless --workers or a URL output)",
    ),
    scheduler: str | None = scheduler_option(),
    workers: int = workers_option(
        f"Processes writing episode shards ({SHARDED}; sharded)",
        zero="one process (one per core with a URL output or --executor dask)",
    ),
) -> Done:
    """Export episodes as a UMI/ManiWAV zarr, a LeRobot v3.0 dataset, MCAP files for
    Foxglove, or parquet tables.

    Audio block k starts at the sample of frame k's own timestamp plus the latency (no
    44.1 kHz, no 60.00 fps drift). Frames are decoded once; the output appears under its
    final name only when complete.
    """
    from maniwav_data.export import export_workspace

    from .paths import location

    run_on = executor_config(executor, workers, scheduler)
    with progress_bar("export") as progress:
        summary = export_workspace(
            location(workspace),
            format,
            location(output) if output is not None else None,
            episodes=split_list(episodes),
            latency=latency,
            include_augmented=include_augmented,
            require_poses=require_poses,
            progress=progress,
            force=force,
            config=config,
            executor=run_on,
            workers=workers or None,
            allow_other_camera=allow_other_camera,
        )
    return _report_export(summary)


def _report_export(summary: Any) -> Done:
    """Print an ``ExportSummary``."""
    shards = (
        ""
        if summary.shards_written is None
        else f"; {plural(len(summary.shards_written), 'shard')} written, "
        f"{len(summary.shards_reused)} reused"
    )
    result(
        f"{summary.format}: {plural(len(summary.episodes), 'episode')}, "
        f"{plural(summary.n_frames, 'frame')}, "
        f"{plural(summary.n_audio_samples, 'audio sample')} -> {summary.output} "
        f"({summary.seconds:.1f} s, {summary.frames_per_s:.0f} frames/s{shards}); "
        f"offset {summary.offset_s:+.4f} s "
        f"({'no calibration' if summary.offset_source == 'none' else summary.offset_source})"
    )
    for warning in summary.warnings:
        log(f"  warning: {warning}")
    return Done(
        {
            "format": summary.format,
            "output": str(summary.output),
            "episodes": list(summary.episodes),
            "n_frames": summary.n_frames,
            "n_audio_samples": summary.n_audio_samples,
            "offset_s": summary.offset_s,
            "offset_source": summary.offset_source,
            "has_poses": summary.has_poses,
            "warnings": list(summary.warnings),
            "seconds": summary.seconds,
            "shards_written": None
            if summary.shards_written is None
            else list(summary.shards_written),
            "shards_reused": list(summary.shards_reused),
        }
    )
