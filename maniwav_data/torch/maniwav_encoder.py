"""ManiWAV's observation encoder fed AST features computed in the loader.

ManiWAV's ``ManiWAVObsEncoder.forward`` runs, for an audio key with the ``ast`` model::

    audio.reshape(B, D * T) -> transforms[0] (Resample 48k -> 16k)
      -> ASTFeatureExtractor(...)['input_values'] -> min-max scaling (norm_spec)
      -> transforms[1:] -> ASTModel

:class:`PrecomputedAstObsEncoder` is that class with the first three steps made the
identity: the resampler is replaced by ``nn.Identity``, the extractor by a reshape of the
flattened ``(B, 200 * 64)`` batch back to ``(B, 200, 64)``, and ``norm_spec.is_norm`` is
off (the loader scaled the features already). Everything else (the AST model, fusion,
``mask_robot``, the dummy batch ``output_shape`` builds from ``shape_meta``) is ManiWAV's
code, unchanged. With ``shape_meta`` ``mic_0: {shape: [64], horizon: 200}`` the batch is
``(B, 200, 64)``, what :class:`maniwav_data.torch.maniwav_dropin.UmiManiwavDataset` yields
with ``audio_features="ast"``.

This module imports ManiWAV's ``diffusion_policy`` package: it exists only inside its
repository (``python train.py`` run from its root). Name it in the config with
``policy.obs_encoder._target_=maniwav_data.torch.maniwav_encoder.PrecomputedAstObsEncoder``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from diffusion_policy.model.vision.maniwav_obs_encoder import ManiWAVObsEncoder
from torch import nn


class _FeaturesAsIs:
    """Stands in for ``ASTFeatureExtractor``: ``(B, T * F)`` -> ``{"input_values": (B, T,
    F)}``, the loader's features unchanged."""

    def __init__(self, max_length: int, num_mel_bins: int) -> None:
        self.max_length = max_length
        self.num_mel_bins = num_mel_bins

    def __call__(self, batch: Any, sampling_rate: int | None = None) -> dict[str, np.ndarray]:
        x = np.asarray(batch, np.float32)
        return {"input_values": x.reshape(len(x), self.max_length, self.num_mel_bins)}


class PrecomputedAstObsEncoder(ManiWAVObsEncoder):  # type: ignore[misc]
    """``ManiWAVObsEncoder`` whose AST branch takes ``(B, max_length, num_mel_bins)``
    features as they come (same arguments as ManiWAV's)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        cfg = self.audio_encoder_cfg
        if cfg.model_name != "ast":
            raise ValueError(
                f"PrecomputedAstObsEncoder needs model_name 'ast', got {cfg.model_name!r}"
            )
        self.ast_feature_extractor = _FeaturesAsIs(int(cfg.max_length), int(cfg.num_mel_bins))
        cfg.norm_spec.is_norm = False
        for key in self.audio_keys:
            transforms = self.key_transform_map[key]
            if isinstance(transforms, nn.Sequential) and len(transforms):
                transforms[0] = nn.Identity()
            else:  # no transforms configured: forward indexes [0] and [1:]
                self.key_transform_map[key] = nn.Sequential(nn.Identity())
