"""Training adapter: a torch ``Dataset`` over a umi-zarr export for ManiWAV-style policies.

An optional extra (``pip install -e '.[torch]'`` in the project folder, or the adapter alone
with ``pip install ./adapter``, into ManiWAV's or LeRobot's environment); nothing else in
``maniwav_data`` imports it, so the core package works without torch. Usage::

    from torch.utils.data import DataLoader
    from maniwav_data.torch import DatasetConfig, ManiwavDataset

    train = ManiwavDataset(
        "export/dataset.zarr.zip", DatasetConfig(audio_features="ast", val_ratio=0.1)
    )
    val = train.get_validation_dataset()
    normalizer = train.get_normalizer()
    loader = DataLoader(train, batch_size=32, shuffle=True, num_workers=2)
    for epoch in range(n_epochs):
        train.set_epoch(epoch)
        for batch in loader:
            batch["obs"]["camera0_rgb"], batch["action"], ...

See docs/torch.md.
"""

from __future__ import annotations

try:
    import torch as _torch  # noqa: F401
except ImportError as err:  # pragma: no cover - exercised only without the extra
    raise ImportError(
        "maniwav_data.torch needs PyTorch: pip install -e '.[torch]' in the maniwav-data folder "
        "(or pip install ./adapter there, for the adapter alone)"
    ) from err

from .dataset import AUDIO_FEATURES, DatasetConfig, ManiwavDataset, SampleInfo
from .normalizer import FieldNormalizer, Normalizer
from .observation import (
    NoiseReduction,
    audio_keys_of,
    fill_window,
    frame_audio_sample,
    images_chw,
    obs_dict,
    window_features,
    window_span,
    window_valid,
)
from .poses import assemble, mat_to_rot6d, pose_to_mat, relative_to, rot6d_to_mat
from .sampler import SamplerConfig, build_sample_index, image_steps, lowdim_steps, val_mask
from .store import DamagedExportError, ExportReader

__all__ = [
    "AUDIO_FEATURES",
    "DamagedExportError",
    "DatasetConfig",
    "ExportReader",
    "FieldNormalizer",
    "ManiwavDataset",
    "NoiseReduction",
    "Normalizer",
    "SampleInfo",
    "SamplerConfig",
    "assemble",
    "audio_keys_of",
    "build_sample_index",
    "fill_window",
    "frame_audio_sample",
    "image_steps",
    "images_chw",
    "lowdim_steps",
    "mat_to_rot6d",
    "obs_dict",
    "pose_to_mat",
    "relative_to",
    "rot6d_to_mat",
    "val_mask",
    "window_features",
    "window_span",
    "window_valid",
]
