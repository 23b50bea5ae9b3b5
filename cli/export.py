"""``maniwav export``."""

from __future__ import annotations

from enum import StrEnum

import typer

from .app import Done, choice, command, episodes_option, split_list, workspace_argument
from .executor_options import (
    executor_config,
    executor_option,
    scheduler_option,
    workers_option,
)
from .output import log, plural, result
from .progress import progress_bar


class ExportFormat(StrEnum):
    """The library's ``maniwav_data.export.FORMATS`` (a test keeps the two equal; the
    library module is not imported to print ``--help``)."""

    umi_zarr = "umi-zarr"
    lerobot = "lerobot"
    mcap = "mcap"
    parquet = "parquet"


class DecodeMode(StrEnum):
    """``ExportConfig.decode_skip_loop_filter``: None, True, False."""

    auto = "auto"
    fast = "fast"
    exact = "exact"


class CameraCodec(StrEnum):
    """``ExportConfig.camera_codec`` (``maniwav_data.export.common.CAMERA_CODECS``)."""

    jpeg = "jpeg"
    jpegxl = "jpegxl"


SHARDED = "umi-zarr, lerobot"  # maniwav_data.export.SHARDED_FORMATS


@command(
    "export",
    aliases={
        "encode_threads": "--threads",
        "lerobot_audio_in_features": "--lerobot-audio-features",
    },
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
    format: ExportFormat = typer.Option(
        ...,
        "--format",
        "-f",
        case_sensitive=False,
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
        "Default: WORKSPACE/export/dataset.zarr.zip (umi-zarr; a name ending in "
        ".zip writes a ZIP store, else a folder), WORKSPACE/export/lerobot, "
        "WORKSPACE/export/mcap, WORKSPACE/export/tables.",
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
    camera_codec: CameraCodec = typer.Option(
        CameraCodec.jpeg,
        "--camera-codec",
        help="Image codec of umi-zarr's camera0_rgb: 'jpeg' (4:4:4; ~10x cheaper to encode "
        "and ~4x to decode in training than JPEG XL, ~1 dB lower PSNR) or 'jpegxl' (level 99, "
        "UMI's own codec). UMI's and ManiWAV's readers open both.",
    ),
    camera_jpeg_quality: int = typer.Option(
        97, "--camera-jpeg-quality", help="JPEG quality 1-100 of camera0_rgb (umi-zarr, jpeg)."
    ),
    jpegxl_effort: int = typer.Option(
        2, "--jpegxl-effort", help="JPEG XL encoder effort 1-9 of camera0_rgb (umi-zarr, jpegxl)."
    ),
    mcap_video: str = typer.Option(
        "jpeg",
        "--mcap-video",
        click_type=choice("jpeg", "h264"),
        help="MCAP camera encoding: jpeg (CompressedImage) or h264.",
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
    lerobot_audio_blocks: bool = typer.Option(
        False,
        "--lerobot-audio-blocks",
        help="Also store each channel's per-frame blocks as a float32 feature "
        "observation.audio.mic_<k> (samples-per-block long), which lerobot 0.4.x loads as is.",
    ),
    threads: int = typer.Option(
        0, "--threads", help="Image encoder threads (umi-zarr camera0_rgb, mcap); 0 = one per core."
    ),
    decode: DecodeMode = typer.Option(
        DecodeMode.auto,
        "--decode",
        help="Frame decoding of umi-zarr and lerobot: 'exact'; 'fast' skips FFmpeg's in-loop "
        "deblocking (about 20 % less decoding of a camera's stream); 'auto' skips it only "
        "when the source's centre square is >= 4x the image size (2.7K to 224 px: 49 dB from "
        "exact; 848x480 to 224 px would be 38 dB, so it is decoded exactly).",
    ),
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
    from maniwav_data.export import ExportConfig, export_workspace
    from maniwav_data.store.remote import as_path_or_url

    options = ExportConfig(
        samples_per_block=samples_per_block,
        image_size=image_size,
        camera_codec=camera_codec.value,
        camera_jpeg_quality=camera_jpeg_quality,
        jpegxl_effort=jpegxl_effort,
        mcap_video=mcap_video,
        mcap_image_height=mcap_image_height,
        lerobot_audio_in_features=lerobot_audio_in_features,
        lerobot_audio_blocks=lerobot_audio_blocks,
        encode_threads=threads,
        decode_skip_loop_filter={"auto": None, "fast": True, "exact": False}[decode.value],
    )
    run_on = executor_config(executor, workers, scheduler)
    with progress_bar("export") as progress:
        summary = export_workspace(
            as_path_or_url(workspace),
            format.value,
            as_path_or_url(output) if output is not None else None,
            episodes=split_list(episodes),
            latency=latency,
            include_augmented=include_augmented,
            require_poses=require_poses,
            progress=progress,
            force=force,
            options=options,
            executor=run_on,
            workers=workers or None,
            allow_other_camera=allow_other_camera,
        )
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
