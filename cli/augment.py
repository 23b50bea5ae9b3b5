"""``maniwav augment`` and ``maniwav build-noise-bank``."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import typer

from maniwav_data.errors import ConfigError, InputError

from .app import Done, choice, command, episodes_option, split_list, workspace_argument
from .executor_options import (
    executor_config,
    executor_option,
    scheduler_option,
    workers_option,
)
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


@command(
    "augment",
    aliases={"prop_decrease": "--noise-reduce-prop", "channel_mode": "--noise-channels"},
    examples=[
        "maniwav augment --esc50 ESC-50-master     # ./workspace, background noise",
        "maniwav augment ws --esc50 ESC-50-master --esc50-folds 1,2,3,4 -k 3 --seed 7",
        "maniwav augment ws --robot-noise bank/ --level snr --snr-db-min 5 -e 0 -e 2",
        "maniwav augment ws --mask-below-hz 500 --p-background 0 --p-robot 0",
    ],
)
def augment_command(
    workspace: str = workspace_argument("after maniwav split"),
    esc50_arg: str | None = typer.Option(
        None,
        "--esc50",
        help="ESC-50 folder (audio/*.wav + meta/esc50.csv) for background noise. Default: none.",
    ),
    esc50_categories: str | None = typer.Option(
        None,
        "--esc50-categories",
        help="Comma-separated ESC-50 categories to use, e.g. dog,rain. Default: all.",
    ),
    esc50_targets: str | None = typer.Option(
        None, "--esc50-targets", help="Comma-separated ESC-50 target numbers (0-49). Default: all."
    ),
    esc50_folds: str | None = typer.Option(
        None,
        "--esc50-folds",
        help="Comma-separated ESC-50 folds (1-5), e.g. 1,2,3,4 to hold fold 5 out. Default: all.",
    ),
    esc10: bool | None = typer.Option(
        None,
        "--esc10/--no-esc10",
        help="Only the ESC-10 subset / only clips outside it. Default: both.",
    ),
    robot_noise_arg: str | None = typer.Option(
        None,
        "--robot-noise",
        help="Folder of robot-motor noise (wav/flac/ogg/mp3, searched recursively). Default: none.",
    ),
    p_background: float = typer.Option(
        0.5, "--p-background", help="Probability (0-1) of background noise per window. Default 0.5."
    ),
    p_robot: float = typer.Option(
        0.5, "--p-robot", help="Probability (0-1) of robot noise per window. Default 0.5."
    ),
    level: str = typer.Option(
        "same-scale",
        "--level",
        click_type=choice("same-scale", "snr"),
        help="Noise level: same-scale (RMS-matched, 0 dB SNR) or snr (drawn from the SNR range). Default same-scale.",
    ),
    snr_db_min: float = typer.Option(
        0.0, "--snr-db-min", help="Lowest SNR (dB) in --level snr. Default 0."
    ),
    snr_db_max: float = typer.Option(
        20.0, "--snr-db-max", help="Highest SNR (dB) in --level snr. Default 20."
    ),
    level_reference: str = typer.Option(
        "window",
        "--level-reference",
        click_type=choice("window", "episode", "dataset"),
        help="What the noise level is matched to: window, episode or dataset RMS. Default window.",
    ),
    clip: str = typer.Option(
        "scale",
        "--clip",
        click_type=choice("scale", "clip", "none"),
        help="Sums beyond full scale: scale the window down, clip hard, or none. Default scale.",
    ),
    copies: int = typer.Option(
        1, "--copies", "-k", help="Augmented variants per episode. Default 1."
    ),
    seed: int = typer.Option(
        0, "--seed", help="Seed (non-negative integer) of every draw. Default 0."
    ),
    window_s: float = typer.Option(
        2.0,
        "--window-s",
        help="Window length in seconds, each mixed independently; 0 = whole episodes. Default 2.0 s.",
    ),
    mix_channels: str = typer.Option(
        "0",
        "--mix-channels",
        help="Comma-separated workspace audio channels to mix (0 = contact mic). Default 0.",
    ),
    noise_channels: str = typer.Option(
        "mono",
        "--noise-channels",
        click_type=choice("mono", "keep"),
        help="Noise files as mono, or keep their channels (channel j gets j mod n). Default mono.",
    ),
    trim_silence: bool = typer.Option(
        True,
        "--trim-silence/--no-trim-silence",
        help="Trim digital silence at the ends of noise files. Default on.",
    ),
    mask_below_hz: float | None = typer.Option(
        None,
        "--mask-below-hz",
        help="Baseline: remove all content below this frequency (Hz; the paper used 500). Default off.",
    ),
    noise_reduce: bool = typer.Option(
        False,
        "--noise-reduce",
        help="Baseline: non-stationary spectral-gating noise reduction (noisereduce). Default off.",
    ),
    noise_reduce_prop: float = typer.Option(
        1.0,
        "--noise-reduce-prop",
        help="Proportion (0-1) of the noise removed by --noise-reduce. Default 1.0.",
    ),
    episodes: list[str] | None = episodes_option("to augment"),
    cache_dir_arg: str | None = typer.Option(
        None,
        "--cache-dir",
        help="Cache of decoded, resampled noise. Default $MANIWAV_CACHE_DIR or ~/.cache/maniwav-data.",
    ),
    workers: int = workers_option(),
    force: bool = typer.Option(
        False, "--force", help="Replace an existing WORKSPACE/augment/ folder."
    ),
    executor: str = executor_option("episode tasks"),
    scheduler: str | None = scheduler_option(),
) -> Done:
    """Overlay ESC-50 background noise and robot-motor noise on each episode's contact-mic
    audio and write K variants to WORKSPACE/augment/ (the originals are not touched), with a
    provenance table that rebuilds every sample exactly. The paper's baselines (noise
    masking, noise reduction) can be applied instead of or after the noise.
    """
    from maniwav_data.augment import (
        AugmentConfig,
        BaselineConfig,
        Esc50Filter,
        MixConfig,
        NoiseReduceConfig,
        augment_workspace,
    )

    from .paths import location

    esc50 = local_path(esc50_arg, "--esc50")
    robot_noise = local_path(robot_noise_arg, "--robot-noise")
    cache_dir = local_path(cache_dir_arg, "--cache-dir")
    config = AugmentConfig(
        esc50=esc50,
        esc50_filter=Esc50Filter(
            categories=_strs(esc50_categories),
            targets=_ints(esc50_targets, "--esc50-targets"),
            folds=_ints(esc50_folds, "--esc50-folds"),
            esc10=esc10,
        ),
        robot_noise=robot_noise,
        mix=MixConfig(
            p_background=p_background,
            p_robot=p_robot,
            level=level,  # type: ignore[arg-type]  # validated by MixConfig
            snr_db_min=snr_db_min,
            snr_db_max=snr_db_max,
            clip=clip,  # type: ignore[arg-type]
        ),
        baselines=BaselineConfig(
            mask_below_hz=mask_below_hz,
            noise_reduce=NoiseReduceConfig(prop_decrease=noise_reduce_prop)
            if noise_reduce
            else None,
        ),
        copies=copies,
        seed=seed,
        window_s=None if window_s == 0 else window_s,  # the library refuses < 0 and NaN
        mix_channels=_ints(mix_channels, "--mix-channels") or (0,),
        level_reference=level_reference,  # type: ignore[arg-type]
        channel_mode=noise_channels,  # type: ignore[arg-type]
        trim_silence=trim_silence,
        episodes=_strs(episodes),
        cache_dir=cache_dir,
        force=force,
    )
    run_on = executor_config(executor, workers, scheduler)
    ws = location(workspace)
    # the banks resolve their own folders for workers; this keeps the noise folders that
    # augment/ records absolute for a run on workers, as they were
    if run_on is not None:
        config = replace(
            config,
            esc50=esc50.resolve() if esc50 else None,
            robot_noise=robot_noise.resolve() if robot_noise else None,
        )
    # the summary lists the failures, so the bar does not print them as well
    with progress_bar("augment", show_messages=False) as progress:
        summary = augment_workspace(
            ws,
            config,
            workers=workers or None,
            progress=progress,
            executor=run_on,
        )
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
    channel: str = typer.Option(
        "0",
        "--channel",
        help="Audio channel to keep (0 = contact mic), or 'mean' to average all. Default 0.",
    ),
    sample_rate_hz: int | None = typer.Option(
        None,
        "--sample-rate-hz",
        help="Resample clips to this rate (Hz, soxr VHQ). Default: keep each file's rate.",
    ),
    segment_s: float | None = typer.Option(
        None,
        "--segment-s",
        help="Cut recordings into clips of this many seconds. Default: whole recordings.",
    ),
    min_segment_s: float = typer.Option(
        0.5, "--min-segment-s", help="Drop clips shorter than this (seconds). Default 0.5 s."
    ),
    force: bool = typer.Option(False, "--force", help="Replace an existing output folder."),
) -> Done:
    """Build a robot-noise bank for `maniwav augment --robot-noise` from recordings of the
    robot moving with the contact mic where it sits at deployment."""
    from maniwav_data.augment import build_robot_bank

    if channel.strip().lower() == "mean":
        ch: int | None = None
    else:
        parsed = _ints(channel, "--channel")
        if not parsed or len(parsed) != 1:
            raise ConfigError(f"--channel takes one index or 'mean', got {channel!r}")
        ch = parsed[0]
    with progress_bar("noise bank") as progress:
        summary = build_robot_bank(
            list(sources),
            output,
            channel=ch,
            sample_rate_hz=sample_rate_hz,
            segment_s=segment_s,
            min_segment_s=min_segment_s,
            force=force,
            progress=progress,
        )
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
