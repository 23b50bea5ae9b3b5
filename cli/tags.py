"""``maniwav detect-tags``: finger-tag poses and gripper width of the recordings."""

from __future__ import annotations

from typing import TYPE_CHECKING

import typer

from maniwav_data.config.tags import DetectConfig
from maniwav_data.errors import ConfigError, ManiwavError

from .app import Done, command, workspace_argument
from .executor_options import executor_config, executor_option, scheduler_option, workers_option
from .options import ConfigOptions, Flag
from .output import MODE, error, plural, result
from .progress import progress_bar

if TYPE_CHECKING:
    from maniwav_data.tags.run import RecordingTags


DETECT_OPTIONS = ConfigOptions(
    DetectConfig,
    {
        "scale": Flag("--scale"),
        "intrinsics": Flag("--intrinsics"),
        "force": Flag("--force"),
        # a flag that turns the field off
        "mask_mirrors": Flag(
            "--no-mirror-mask",
            type=bool,
            parse=lambda no_mask: not no_mask,
            unparse=lambda mask: not mask,
            help="Do not black out UMI's mirror regions before detecting.",
        ),
    },
)


@command(
    "detect-tags",
    examples=[
        "maniwav detect-tags                  # ./workspace, every recording",
        "maniwav detect-tags ws -r GX010042 --scale 0.5",
    ],
)
def detect_tags_command(
    workspace: str = workspace_argument("after maniwav ingest"),
    recording: list[str] = typer.Option(
        [], "--recording", "-r", help="Only this recording id (repeatable). Default: all."
    ),
    config: DetectConfig = DETECT_OPTIONS,  # type: ignore[assignment]
    workers: int = workers_option(),
    executor: str = executor_option("per-recording tasks"),
    scheduler: str | None = scheduler_option(),
) -> Done:
    """Detect UMI's finger tags in every frame and write WORKSPACE/tags/.

    Per recording: tag poses per frame (tags/<id>.npz), the detection rate of each tag, the
    gripper identified as UMI does and the frames without a width; for a
    gripper_calibration recording also its gripper range (tags/gripper_range/<id>.json).
    The exit code is 1 when a recording failed; the others are still done.
    """
    try:
        import cv2  # noqa: F401  (the detector's one heavy dependency)
    except ModuleNotFoundError:
        raise ConfigError("detect-tags needs OpenCV: pip install opencv-python-headless") from None
    from maniwav_data.tags.run import detect_tags

    from .paths import location

    with progress_bar("detect-tags") as progress:
        results = detect_tags(
            location(workspace),
            recordings=recording or None,
            config=config,
            workers=workers or None,
            progress=progress,
            executor=executor_config(executor, workers, scheduler),
        )
    for r in results:  # a failure is an error line (stderr, shown with -q), not a result
        if r.error and MODE.debug and r.traceback:
            error(r.traceback.rstrip())  # the worker's own, not the CLI's
        (error if r.error else result)(_line(r))
    failed = [r for r in results if r.error]
    failure = None
    if failed:
        failure = ManiwavError(f"{plural(len(failed), 'recording')} failed (see above)", workspace)
    return Done({"recordings": [r.to_json() for r in results]}, failure)


def _line(r: RecordingTags) -> str:
    if r.n_frames == 0:
        return f"failed {r.recording_id}: {r.error}"  # as ingest says it
    rates = ", ".join(f"tag {k} {v:.0%}" for k, v in sorted((r.detection_rate or {}).items()))
    who = (
        f"gripper {r.gripper_id}, {r.frames_without_width} of {r.n_frames} frames without width"
        if r.gripper_id is not None
        else f"no gripper ({r.reason})"
    )
    line = f"{r.recording_id}: {r.n_frames} frames, {rates or 'no tags'}; {who}"
    if r.gripper_range:
        line += (
            f"; gripper range {r.gripper_range[0] * 1000:.1f}..{r.gripper_range[1] * 1000:.1f} mm"
        )
    if r.error:  # detected, then failed (a gripper calibration): a failure all the same
        return f"failed {line}; {r.error}"
    return line + (" (unchanged)" if r.skipped else "")
