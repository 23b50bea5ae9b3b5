"""``maniwav export``."""

from __future__ import annotations

import typer

from maniwav_data.export import FORMATS, SHARDED_FORMATS, ExportOptions, export_workspace
from maniwav_data.remote import as_path_or_url

from .app import app
from .executor_options import (
    executor_config,
    executor_option,
    scheduler_option,
    workers_option,
)
from .progress import console, progress_bar


def _episodes(values: list[str] | None) -> list[str] | None:
    """``--episodes a,b --episodes c`` as ``[a, b, c]``."""
    if not values:
        return None
    return [v.strip() for value in values for v in value.split(",") if v.strip()]


@app.command("export")
def export_command(
    workspace: str = typer.Argument(
        ..., help="Workspace folder or URL (s3://bucket/ws), ingested and split."
    ),
    format: str = typer.Option(..., "--format", "-f", help=f"Output format: {', '.join(FORMATS)}."),
    output: str | None = typer.Option(
        None,
        "-o",
        "--output",
        help="Output path or fsspec URL (s3://bucket/x.zarr, gs://...; umi-zarr and lerobot "
        "are then written shard by shard, the others uploaded when complete). "
        "Default: WS/export/dataset.zarr.zip (umi-zarr; a name ending in "
        ".zip writes a ZIP store, else a folder), WS/export/lerobot, WS/export/mcap, "
        "WS/export/tables.",
    ),
    episodes: list[str] | None = typer.Option(
        None,
        "--episodes",
        "-e",
        help="Episode ids or indices to export (repeat or comma-separate). Default: all.",
    ),
    latency: str | None = typer.Option(
        None,
        "--latency",
        help="Audio-video offset in seconds (audio time minus video time of one event), or "
        "a calibration.json. Default: the workspace's calibration.json, else 0 s.",
    ),
    include_augmented: bool = typer.Option(
        False, "--include-augmented", help="Also export augmented variants (maniwav augment)."
    ),
    require_poses: bool = typer.Option(
        False, "--require-poses", help="Fail when an episode has no poses. Default: export without."
    ),
    force: bool = typer.Option(False, "--force", help="Replace an existing output."),
    samples_per_block: int = typer.Option(
        800,
        "--samples-per-block",
        help="Samples in each per-frame audio block (umi-zarr mic_0/mic_1, parquet ranges).",
    ),
    image_size: int = typer.Option(
        224,
        "--image-size",
        help="Side of the square centre-crop frames, pixels (umi-zarr, lerobot).",
    ),
    jpegxl_effort: int = typer.Option(
        2, "--jpegxl-effort", help="JPEG XL encoder effort 1-9 of camera0_rgb (umi-zarr, level 99)."
    ),
    mcap_video: str = typer.Option(
        "jpeg", "--mcap-video", help="MCAP camera encoding: jpeg (CompressedImage) or h264."
    ),
    mcap_image_height: int = typer.Option(
        480, "--mcap-image-height", help="MCAP image height, pixels (aspect ratio kept)."
    ),
    lerobot_audio_in_features: bool = typer.Option(
        False,
        "--lerobot-audio-features",
        help="Declare audio as dtype 'audio' features (LeRobot's audio branch); off keeps "
        "meta/info.json loadable by lerobot 0.4.x.",
    ),
    threads: int = typer.Option(
        0, "--threads", help="Image encoder threads (umi-zarr JPEG XL, mcap); 0 = one per core."
    ),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar."),
    executor: str = executor_option(
        f"the tasks writing episode shards ({', '.join(SHARDED_FORMATS)})",
        " (one process unless --workers or a URL output)",
    ),
    scheduler: str | None = scheduler_option(),
    workers: int = workers_option(
        f"Processes writing episode shards ({', '.join(SHARDED_FORMATS)}; sharded)"
    ),
) -> None:
    """Export episodes as a UMI/ManiWAV zarr, a LeRobot v3.0 dataset, MCAP files for
    Foxglove, or parquet tables.

    Audio block k starts at the sample of frame k's own timestamp plus the latency (no
    44.1 kHz, no 60.00 fps drift). Frames are decoded once; the output appears under its
    final name only when complete.
    """
    options = ExportOptions(
        samples_per_block=samples_per_block,
        image_size=image_size,
        jpegxl_effort=jpegxl_effort,
        mcap_video=mcap_video,
        mcap_image_height=mcap_image_height,
        lerobot_audio_in_features=lerobot_audio_in_features,
        encode_threads=threads,
    )
    run_on = executor_config(executor, workers, scheduler)
    with progress_bar("export", quiet) as progress:
        summary = export_workspace(
            as_path_or_url(workspace),
            format,
            as_path_or_url(output) if output is not None else None,
            episodes=_episodes(episodes),
            latency=latency,
            include_augmented=include_augmented,
            require_poses=require_poses,
            progress=progress,
            force=force,
            options=options,
            executor=run_on,
            workers=workers or None,
        )
    shards = (
        ""
        if summary.shards_written is None
        else f"; {len(summary.shards_written)} shards written, {len(summary.shards_reused)} reused"
    )
    console.print(
        f"{summary.format}: {len(summary.episodes)} episodes, {summary.n_frames} frames, "
        f"{summary.n_audio_samples} audio samples -> {summary.output} "
        f"({summary.seconds:.1f} s, {summary.frames_per_s:.0f} frames/s{shards}); "
        f"offset {summary.offset_s:+.4f} s ({summary.offset_source})",
        soft_wrap=True,
        highlight=False,
    )
    for warning in summary.warnings:
        console.print(f"  warning: {warning}", soft_wrap=True, highlight=False)
