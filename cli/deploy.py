"""``maniwav check-deploy``: does a deployment stack give the observations of training?"""

from __future__ import annotations

import math

import typer

from maniwav_data.config.deploy import DeployCheckConfig

from .app import Done, command
from .options import ConfigOptions, Flag
from .output import result

DEPLOY_OPTIONS = ConfigOptions(
    DeployCheckConfig,
    {
        "audio_features": Flag("--features"),
        "window_end_s": Flag("--window-end"),
        "samples": Flag("--samples"),
        "replay.max_block_samples": Flag("--max-block"),
        # milliseconds on the command line
        "replay.jitter_s": Flag(
            "--jitter-ms",
            type=float,
            parse=lambda ms: ms / 1000,
            unparse=lambda s: 1000 * s,
            help="Arrival jitter of every delivery, milliseconds.",
        ),
        "replay.camera_delivery_s": Flag("--camera-delay"),
        "full_size": Flag("--full-size"),
        "seed": Flag("--seed"),
    },
)


def _fmt(value: float) -> str:
    return "inf" if math.isinf(value) else f"{value:.3g}"


@command(
    "check-deploy",
    examples=[
        "maniwav check-deploy GX010042.MP4 --export ws/export/dataset.zarr.zip",
        "maniwav check-deploy rig.MP4 --export dataset.zarr.zip --features ast --latency rig/calibration.json",
        "maniwav check-deploy ws --export dataset.zarr.zip --full-size --samples 20 --json",
    ],
)
def check_deploy_command(
    recording: str = typer.Argument(
        ...,
        metavar="RECORDING",
        help="An MP4 recording of the export's episodes (ingested to a temporary workspace) or its workspace.",
    ),
    export: str = typer.Option(
        ..., "--export", help="The umi-zarr export the policy was trained on."
    ),
    config: DeployCheckConfig = DEPLOY_OPTIONS,  # type: ignore[assignment]
    latency: str | None = typer.Option(
        None,
        "--latency",
        help="Audio-video offset the deployment applies, seconds or a calibration.json. "
        "Default: the one the training samples use.",
    ),
    recording_id: str | None = typer.Option(
        None,
        "--recording-id",
        help="The export's id of the recording, when its file name does not tell.",
    ),
) -> Done:
    """Replay a recording as live streams through the deployment observation builder and
    report, per sampled frame, the largest difference from the training sample.

    Audio arrives in random blocks with arrival jitter, frames a camera delay after
    capture, as on a robot. Audio, features and poses should differ by 0; images differ
    by the export's JPEG (PSNR shown), and with --full-size by resizing in RGB.
    """
    from maniwav_data.deploy.check import check_deploy

    report = check_deploy(recording, export, config, latency=latency, recording_id=recording_id)
    for row in report.times:  # the per-frame results, also in --json's "times"
        diffs = ", ".join(f"{k} {_fmt(v)}" for k, v in row.max_abs_diff.items())
        result(f"  {row.episode_id} frame {row.frame} ({row.time_s:.3f} s): {diffs}")
    worst = ", ".join(f"{k} {_fmt(v)}" for k, v in report.max_abs_diff.items())
    result(
        f"{len(report.times)} observation(s) of {len(report.episodes)} episode(s), offset "
        f"{report.audio_video_offset_s:+.4f} s ({report.offset_source}); largest difference: "
        f"{worst}"
    )
    return Done(report.as_dict())
