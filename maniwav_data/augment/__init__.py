"""Noise augmentation (ESC-50 and robot-motor noise) and the paper's baselines.

Online: build banks once and call the mixer per sample::

    from maniwav_data.augment import load_esc50, load_folder_bank, MixConfig, NoiseMixer

    mixer = NoiseMixer(MixConfig(), load_esc50(esc50_dir, 48_000), load_folder_bank(robot_dir, 48_000))
    mixed, record = mixer(window, (seed, episode_index, window_index))

Offline: :func:`augment_workspace` writes variants to ``WORKSPACE/augment/``;
:func:`read_augmented` lists them for export and training; :func:`rebuild_variant`
re-creates one from provenance alone. See docs/augment.md.
"""

from .baselines import (
    BaselineConfig,
    NoiseReduceConfig,
    apply_baselines,
    mask_below_hz,
    reduce_noise,
)
from .mixer import MixConfig, MixKey, MixRecord, NoiseMixer, SourceDraw, rebuild, rms
from .noise_bank import (
    Esc50FilterConfig,
    NoiseBank,
    NoiseClip,
    default_cache_dir,
    load_esc50,
    load_folder_bank,
)
from .offline import AugmentConfig, AugmentSummary, augment_episode, augment_workspace
from .provenance import PROVENANCE_COLUMNS, read_provenance, run_provenance
from .robot_bank import RobotBankConfig, RobotBankSummary, build_robot_bank
from .variants import AugmentedVariant, read_augmented, read_run, rebuild_variant

__all__ = [
    "PROVENANCE_COLUMNS",
    "AugmentConfig",
    "AugmentSummary",
    "AugmentedVariant",
    "BaselineConfig",
    "Esc50FilterConfig",
    "MixConfig",
    "MixKey",
    "MixRecord",
    "NoiseBank",
    "NoiseClip",
    "NoiseMixer",
    "NoiseReduceConfig",
    "RobotBankConfig",
    "RobotBankSummary",
    "SourceDraw",
    "apply_baselines",
    "augment_episode",
    "augment_workspace",
    "build_robot_bank",
    "default_cache_dir",
    "load_esc50",
    "load_folder_bank",
    "mask_below_hz",
    "read_augmented",
    "read_provenance",
    "read_run",
    "rebuild",
    "rebuild_variant",
    "reduce_noise",
    "rms",
    "run_provenance",
]
