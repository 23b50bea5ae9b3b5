"""The settings of ``maniwav augment``: the noise mix (:class:`MixConfig`), the paper's
baselines (:class:`BaselineConfig`, :class:`NoiseReduceConfig`), which ESC-50 clips
(:class:`Esc50FilterConfig`) and a run (:class:`AugmentConfig`); and of ``maniwav
build-noise-bank`` (:class:`RobotBankConfig`).

A field the command line sets is declared with :func:`~maniwav_data.config.setting` and
carries its help there; the docstrings describe the others."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal, get_args

from maniwav_data.errors import ConfigError

from . import setting

LevelMode = Literal["same-scale", "snr"]
ClipMode = Literal["scale", "clip", "none"]
ChannelMode = Literal["mono", "keep"]
LevelReference = Literal["window", "episode", "dataset"]
# 10 ms: shorter windows are no audio horizon, and their count would grow past all use
MIN_WINDOW_S = 0.01


@dataclass(frozen=True)
class MixConfig:
    """How noise is mixed. ``clip="scale"`` scales the window so its peak is 1.0, which
    keeps the SNR; ``"none"`` leaves floats beyond 1.0."""

    p_background: float = setting(0.5, "Probability (0-1) of background noise per window.")
    p_robot: float = setting(0.5, "Probability (0-1) of robot noise per window.")
    level: LevelMode = setting(
        "same-scale",
        "Noise level: same-scale (RMS-matched, 0 dB SNR) or snr (drawn from the SNR range).",
        choices=get_args(LevelMode),
    )
    snr_db_min: float = setting(0.0, "Lowest SNR (dB) in --level snr.")
    snr_db_max: float = setting(20.0, "Highest SNR (dB) in --level snr.")
    clip: ClipMode = setting(
        "scale",
        "Sums beyond full scale: scale the window down, clip hard, or none.",
        choices=get_args(ClipMode),
    )

    def __post_init__(self) -> None:
        for name in ("p_background", "p_robot"):
            p = getattr(self, name)
            if not 0.0 <= p <= 1.0:
                raise ConfigError(f"{name} must be in [0, 1], got {p}")
        if self.level not in get_args(LevelMode):
            raise ConfigError(f"level must be 'same-scale' or 'snr', got {self.level!r}")
        if self.clip not in get_args(ClipMode):
            raise ConfigError(f"clip must be 'scale', 'clip' or 'none', got {self.clip!r}")
        if not (math.isfinite(self.snr_db_min) and math.isfinite(self.snr_db_max)):
            raise ConfigError("SNR limits must be finite")
        if self.snr_db_min > self.snr_db_max:
            raise ConfigError(
                f"snr_db_min ({self.snr_db_min}) is greater than snr_db_max ({self.snr_db_max})"
            )

    def snr_range_db(self) -> tuple[float, float]:
        """The SNR range actually drawn from: ``(0, 0)`` in ``same-scale`` mode."""
        return (0.0, 0.0) if self.level == "same-scale" else (self.snr_db_min, self.snr_db_max)

    def p(self, source: str) -> float:
        return float(getattr(self, f"p_{source}"))


@dataclass(frozen=True)
class NoiseReduceConfig:
    """Parameters of ``noisereduce.reduce_noise`` (its defaults; non-stationary as in the paper).

    Attributes:
        stationary: stationary gating instead of the paper's non-stationary one.
        time_constant_s: the non-stationary noise floor's time constant.
        freq_mask_smooth_hz, time_mask_smooth_ms: smoothing of the gating mask.
        n_fft: STFT size in samples.
    """

    stationary: bool = False
    prop_decrease: float = setting(1.0, "Proportion (0-1) of the noise removed by --noise-reduce.")
    time_constant_s: float = 2.0
    freq_mask_smooth_hz: float = 500.0
    time_mask_smooth_ms: float = 50.0
    n_fft: int = 1024

    def __post_init__(self) -> None:
        if not 0.0 <= self.prop_decrease <= 1.0:
            raise ConfigError(f"prop_decrease must be in [0, 1], got {self.prop_decrease}")
        if self.time_constant_s <= 0 or self.n_fft < 16:
            raise ConfigError("time_constant_s must be positive and n_fft at least 16")


@dataclass(frozen=True)
class BaselineConfig:
    """Which baselines to apply after mixing: noise reduction first, then masking.

    Attributes:
        noise_reduce: parameters of ``augment.baselines.reduce_noise``, ``None`` for none.
    """

    mask_below_hz: float | None = setting(
        None,
        "Baseline: remove all content below this frequency (Hz; the paper used 500). Default off.",
    )
    noise_reduce: NoiseReduceConfig | None = None

    @property
    def is_identity(self) -> bool:
        return self.mask_below_hz is None and self.noise_reduce is None

    def describe(self) -> dict[str, Any]:
        return {
            "mask_below_hz": self.mask_below_hz,
            "noise_reduce": asdict(self.noise_reduce) if self.noise_reduce else None,
        }

    @classmethod
    def from_dict(cls, doc: dict[str, Any] | None) -> BaselineConfig:
        doc = doc or {}
        nr = doc.get("noise_reduce")
        return cls(
            mask_below_hz=doc.get("mask_below_hz"),
            noise_reduce=NoiseReduceConfig(**nr) if nr else None,
        )


@dataclass(frozen=True)
class Esc50FilterConfig:
    """Which ESC-50 clips to use; ``None`` (or empty) means no restriction on that field."""

    categories: tuple[str, ...] | None = setting(
        None, "Comma-separated ESC-50 categories to use, e.g. dog,rain. Default: all."
    )
    targets: tuple[int, ...] | None = setting(
        None, "Comma-separated ESC-50 target numbers (0-49). Default: all."
    )
    folds: tuple[int, ...] | None = setting(
        None,
        "Comma-separated ESC-50 folds (1-5), e.g. 1,2,3,4 to hold fold 5 out. Default: all.",
    )
    esc10: bool | None = setting(
        None, "Only the ESC-10 subset / only clips outside it. Default: both."
    )

    def as_dict(self) -> dict[str, Any]:
        return {
            "categories": list(self.categories) if self.categories else None,
            "targets": list(self.targets) if self.targets else None,
            "folds": list(self.folds) if self.folds else None,
            "esc10": self.esc10,
        }


@dataclass(frozen=True)
class AugmentConfig:
    """Options of :func:`maniwav_data.augment.augment_workspace`.

    Attributes:
        esc50_filter: categories, targets, folds, ESC-10 subset to keep.
        mix: probabilities, level mode, clipping.
        baselines: masking / noise reduction applied after mixing.
        seed: the run's seed (first element of every window key).
        window_s: ``None`` for whole episodes (the CLI's 0).
        episodes: episode ids or indices to augment (all when ``None``).
        cache_dir: default ``maniwav_data.augment.noise_bank.default_cache_dir()``.
    """

    esc50: Path | None = setting(
        None, "ESC-50 folder (audio/*.wav + meta/esc50.csv) for background noise. Default: none."
    )
    esc50_filter: Esc50FilterConfig = field(default_factory=Esc50FilterConfig)
    robot_noise: Path | None = setting(
        None,
        "Folder of robot-motor noise (wav/flac/ogg/mp3, searched recursively). Default: none.",
    )
    mix: MixConfig = field(default_factory=MixConfig)
    baselines: BaselineConfig = field(default_factory=BaselineConfig)
    copies: int = setting(1, "Augmented variants per episode.")
    seed: int = setting(0, "Seed (non-negative integer) of every draw.")
    window_s: float | None = setting(
        2.0, "Window length in seconds, each mixed independently; 0 = whole episodes."
    )
    mix_channels: tuple[int, ...] = setting(
        (0,), "Comma-separated workspace audio channels to mix (0 = contact mic)."
    )
    level_reference: LevelReference = setting(
        "window",
        "What the noise level is matched to: window, episode or dataset RMS.",
        choices=get_args(LevelReference),
    )
    channel_mode: ChannelMode = setting(
        "mono",
        "Noise files as mono, or keep their channels (channel j gets j mod n).",
        choices=get_args(ChannelMode),
    )
    trim_silence: bool = setting(True, "Trim digital silence at the ends of noise files.")
    episodes: tuple[str, ...] | None = None
    cache_dir: Path | None = setting(
        None,
        "Cache of decoded, resampled noise. Default $MANIWAV_CACHE_DIR or ~/.cache/maniwav-data.",
    )
    force: bool = setting(False, "Replace an existing WORKSPACE/augment/ folder.")

    def __post_init__(self) -> None:
        if self.copies < 1:
            raise ConfigError(f"copies must be at least 1, got {self.copies}")
        if self.seed < 0:
            raise ConfigError(f"seed must be non-negative, got {self.seed}")
        if self.window_s is not None and not (
            self.window_s >= MIN_WINDOW_S and math.isfinite(self.window_s)
        ):  # NaN fails both comparisons; a 1 ns window would make a window per sample
            raise ConfigError(
                f"window length must be a finite number of seconds, at least {MIN_WINDOW_S} s"
                f" (0 for whole episodes), got {self.window_s}"
            )
        if not self.mix_channels or min(self.mix_channels) < 0:
            raise ConfigError(f"mix channels must be non-negative indices, got {self.mix_channels}")
        if len(set(self.mix_channels)) != len(self.mix_channels):
            raise ConfigError(f"mix channels repeat: {self.mix_channels}")
        if self.level_reference not in get_args(LevelReference):
            raise ConfigError(f"unknown level reference {self.level_reference!r}")
        if self.esc50 is None and self.robot_noise is None and self.baselines.is_identity:
            raise ConfigError(
                "nothing to do: give an ESC-50 folder, a robot-noise folder, or a baseline"
            )

    def describe(self) -> dict[str, Any]:
        """JSON-ready form (stored in ``augment.json`` and the provenance metadata)."""
        return {
            "esc50": str(self.esc50) if self.esc50 else None,
            "esc50_filter": self.esc50_filter.as_dict(),
            "robot_noise": str(self.robot_noise) if self.robot_noise else None,
            "mix": asdict(self.mix),
            "baselines": self.baselines.describe(),
            "copies": self.copies,
            "seed": self.seed,
            "window_s": self.window_s,
            "mix_channels": list(self.mix_channels),
            "level_reference": self.level_reference,
            "channel_mode": self.channel_mode,
            "trim_silence": self.trim_silence,
        }


@dataclass(frozen=True)
class RobotBankConfig:
    """Options of :func:`maniwav_data.augment.build_robot_bank`.

    Attributes:
        channel: ``None`` averages all channels (the CLI's ``mean``).
    """

    channel: int | None = setting(
        0, "Audio channel to keep (0 = contact mic), or 'mean' to average all. Default 0."
    )
    sample_rate_hz: int | None = setting(
        None, "Resample clips to this rate (Hz, soxr VHQ). Default: keep each file's rate."
    )
    segment_s: float | None = setting(
        None, "Cut recordings into clips of this many seconds. Default: whole recordings."
    )
    min_segment_s: float = setting(0.5, "Drop clips shorter than this (seconds). Default 0.5 s.")
    force: bool = setting(False, "Replace an existing output folder.")

    def __post_init__(self) -> None:
        if self.segment_s is not None and self.segment_s <= 0:
            raise ConfigError(f"segment length must be positive, got {self.segment_s} s")
        if self.channel is not None and self.channel < 0:
            raise ConfigError(f"channel must be a non-negative index, got {self.channel}")
