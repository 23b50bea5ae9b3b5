"""``maniwav augment`` and ``maniwav build-noise-bank``."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from maniwav_data.config.augment import AugmentConfig, NoiseReduceConfig, RobotBankConfig
from maniwav_data.errors import ConfigError, InputError

from .app import Done, command, episodes_option, split_list, workspace_argument
from .executor_options import (
    executor_config,
    executor_option,
    scheduler_option,
    workers_option,
)
from .options import Builder, ConfigOptions, Flag, config_option
from .output import error, log, plural, result
from .paths import local_path
from .progress import progress_bar


def _ints(text: str | None, option: str) -> tuple[int, ...] | None:
    if not text:
        return None
    try:
        return tuple(int(t) for t in text.split(",") if t.strip())
    except ValueError:
        raise ConfigError(f"{option} takes comma-separated integers, got {text!r}") from None


def _strs(values: list[str] | str | None) -> tuple[str, ...] | None:
    items = split_list(values)
    return tuple(items) if items else None


def _local(option: str) -> Any:
    return lambda text: local_path(text, option)


AUGMENT_OPTIONS = ConfigOptions(
    AugmentConfig,
    {
        "esc50": Flag("--esc50", parse=_local("--esc50")),
        "esc50_filter.categories": Flag("--esc50-categories", parse=_strs),
        "esc50_filter.targets": Flag(
            "--esc50-targets", parse=lambda text: _ints(text, "--esc50-targets")
        ),
        "esc50_filter.folds": Flag(
            "--esc50-folds", parse=lambda text: _ints(text, "--esc50-folds")
        ),
        "esc50_filter.esc10": Flag("--esc10/--no-esc10"),
        "robot_noise": Flag("--robot-noise", parse=_local("--robot-noise")),
        "mix.p_background": Flag("--p-background"),
        "mix.p_robot": Flag("--p-robot"),
        "mix.level": Flag("--level"),
        "mix.snr_db_min": Flag("--snr-db-min"),
        "mix.snr_db_max": Flag("--snr-db-max"),
        "level_reference": Flag("--level-reference"),
        "mix.clip": Flag("--clip"),
        "copies": Flag("--copies", "-k"),
        "seed": Flag("--seed"),
        # 0 is whole episodes; the library refuses < 0 and NaN
        "window_s": Flag("--window-s", type=float, parse=lambda s: None if s == 0 else s),
        "mix_channels": Flag(
            "--mix-channels", parse=lambda text: _ints(text, "--mix-channels") or (0,)
        ),
        "channel_mode": Flag("--noise-channels"),
        "trim_silence": Flag("--trim-silence/--no-trim-silence"),
        "baselines.mask_below_hz": Flag("--mask-below-hz"),
    },
    deferred=True,  # AugmentConfig checks that there is something to do: --noise-reduce too
)


@command(
    "augment",
    aliases={"prop_decrease": "--noise-reduce-prop"},
    examples=[
        "maniwav augment --esc50 ESC-50-master     # ./workspace, background noise",
        "maniwav augment ws --esc50 ESC-50-master --esc50-folds 1,2,3,4 -k 3 --seed 7",
        "maniwav augment ws --robot-noise bank/ --level snr --snr-db-min 5 -e 0 -e 2",
        "maniwav augment ws --mask-below-hz 500 --p-background 0 --p-robot 0",
    ],
)
def augment_command(
    workspace: str = workspace_argument("after maniwav split"),
    config: Builder = AUGMENT_OPTIONS,  # type: ignore[assignment]
    noise_reduce: bool = typer.Option(
        False,
        "--noise-reduce",
        help="Baseline: non-stationary spectral-gating noise reduction (noisereduce). Default off.",
    ),
    noise_reduce_prop: float = config_option(
        NoiseReduceConfig, "prop_decrease", "--noise-reduce-prop"
    ),
    episodes: list[str] | None = episodes_option("to augment"),
    cache_dir_arg: str | None = config_option(AugmentConfig, "cache_dir", "--cache-dir"),
    workers: int = workers_option(),
    force: bool = config_option(AugmentConfig, "force", "--force"),
    executor: str = executor_option("episode tasks"),
    scheduler: str | None = scheduler_option(),
) -> Done:
    """Overlay ESC-50 background noise and robot-motor noise on each episode's contact-mic
    audio and write K variants to WORKSPACE/augment/ (the originals are not touched), with a
    provenance table that rebuilds every sample exactly. The paper's baselines (noise
    masking, noise reduction) can be applied instead of or after the noise.
    """
    from maniwav_data.augment import augment_workspace

    from .paths import location

    run_on = executor_config(executor, workers, scheduler)
    reduce = NoiseReduceConfig(prop_decrease=noise_reduce_prop) if noise_reduce else None
    built: AugmentConfig = config(
        **{"baselines.noise_reduce": reduce},
        episodes=_strs(episodes),
        cache_dir=local_path(cache_dir_arg, "--cache-dir"),
        force=force,
    )
    # the summary lists the failures, so the bar does not print them as well
    with progress_bar("augment", show_messages=False) as progress:
        summary = augment_workspace(
            location(workspace),
            built,
            workers=workers or None,
            progress=progress,
            executor=run_on,
        )
    return _report_augment(summary, workspace)


def _report_augment(summary: Any, workspace: str) -> Done:
    """The summary of an ``AugmentSummary``; failed episodes make the run fail."""
    n = summary.windows * summary.copies
    result(
        f"{plural(summary.episodes, 'episode')} x {plural(summary.copies, 'copy')} "
        f"({summary.audio_s:.1f} s of audio, {plural(n, 'window')}) in {summary.out_dir}: "
        f"background noise in {summary.background_applied}, "
        f"robot noise in {summary.robot_applied}; {len(summary.failed)} failed"
    )
    for episode_id, reason in summary.failed:
        error(f"failed {episode_id}: {reason}")
    failure = None
    if summary.failed:
        failure = InputError(
            f"{plural(len(summary.failed), 'episode')} failed to augment (see above)", workspace
        )
    return Done(
        {
            "workspace": str(summary.workspace),
            "out_dir": str(summary.out_dir),
            "episodes": summary.episodes,
            "copies": summary.copies,
            "windows": summary.windows,
            "background_applied": summary.background_applied,
            "robot_applied": summary.robot_applied,
            "audio_s": summary.audio_s,
            "failed": [{"episode_id": e, "reason": why} for e, why in summary.failed],
        },
        failure,
    )


def _bank_channel(text: str) -> int | None:
    """``--channel``: one index, or ``mean`` (None: every channel averaged)."""
    if text.strip().lower() == "mean":
        return None
    parsed = _ints(text, "--channel")
    if not parsed or len(parsed) != 1:
        raise ConfigError(f"--channel takes one index or 'mean', got {text!r}")
    return parsed[0]


BANK_OPTIONS = ConfigOptions(
    RobotBankConfig,
    {
        "channel": Flag("--channel", parse=_bank_channel),
        "sample_rate_hz": Flag("--sample-rate-hz"),
        "segment_s": Flag("--segment-s"),
        "min_segment_s": Flag("--min-segment-s"),
        "force": Flag("--force"),
    },
)


@command(
    "build-noise-bank",
    examples=[
        "maniwav build-noise-bank robot-moving.mp4 -o bank/",
        "maniwav build-noise-bank runs/ -o bank/ --segment-s 4 --sample-rate-hz 48000",
    ],
)
def build_noise_bank_command(
    sources: list[Path] = typer.Argument(
        ...,
        metavar="SOURCE",
        help="Recordings of the robot moving: MP4/MOV, wav/flac/ogg/mp3, or folders of them.",
    ),
    output: Path = typer.Option(
        ..., "-o", "--output", help="Noise-bank folder to create (WAVs + bank.json)."
    ),
    config: RobotBankConfig = BANK_OPTIONS,  # type: ignore[assignment]
) -> Done:
    """Build a robot-noise bank for `maniwav augment --robot-noise` from recordings of the
    robot moving with the contact mic where it sits at deployment."""
    from maniwav_data.augment import build_robot_bank

    with progress_bar("noise bank") as progress:
        summary = build_robot_bank(list(sources), output, config, progress=progress)
    result(
        f"{plural(summary.clips, 'clip')} ({summary.duration_s:.1f} s) in {summary.out_dir}; "
        f"{plural(len(summary.failed), 'recording')} skipped"
    )
    for source, reason in summary.failed:
        log(f"  skipped {source}: {reason}")
    return Done(
        {
            "out_dir": str(summary.out_dir),
            "clips": summary.clips,
            "duration_s": summary.duration_s,
            "skipped": [{"source": str(src), "reason": why} for src, why in summary.failed],
        }
    )
