"""Normalizer statistics as tensors, in the shape diffusion_policy's ``LinearNormalizer``
takes them.

Each field has ``scale`` and ``offset`` (``normalized = x * scale + offset``) and the
input statistics ``min, max, mean, std`` over every sample and time step. The choices are
the reference's (ManiWAV ``UmiManiWAVDataset.get_normalizer``):

- positions and gripper widths (observations and the action's position/gripper parts):
  *range* normalization of ``[min, max]`` to ``[-1, 1]``; a dimension whose range is below
  ``1e-7`` is only shifted so its constant value maps to 0;
- rotations (6D) and images: *identity* (already in ``[-1, 1]`` / ``[0, 1]``);
- audio: identity; the log-mel features are scaled to ``[-1, 1]`` by fixed constants
  (:mod:`maniwav_data.media.features`), the AST features by the spectrogram range in their
  parameters (``spec_stats`` holds the split's, as ManiWAV's ``spec_stats.pkl``), and raw
  audio is in ``[-1, 1]``.

To build diffusion_policy's normalizer::

    from diffusion_policy.model.common.normalizer import (
        LinearNormalizer, SingleFieldLinearNormalizer)
    ln = LinearNormalizer()
    for key, f in dataset.get_normalizer().fields.items():
        ln[key] = SingleFieldLinearNormalizer.create_manual(
            scale=f.scale, offset=f.offset, input_stats_dict=f.stats)
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field

import numpy as np
import torch

RANGE_EPS = 1e-7


class ScalarStats:
    """Streaming ``min, max, mean, std`` of every value of arrays of any shape (float64
    sums), as ManiWAV's ``spec_to_stats`` computes them over its whole cache at once."""

    def __init__(self) -> None:
        self.n = 0
        self.min, self.max, self.sum, self.sumsq = np.inf, -np.inf, 0.0, 0.0

    def add(self, x: np.ndarray) -> None:
        v = np.asarray(x, np.float64).reshape(-1)
        if not len(v):
            return
        self.n += len(v)
        self.min = min(self.min, float(v.min()))
        self.max = max(self.max, float(v.max()))
        self.sum += float(v.sum())
        self.sumsq += float(np.dot(v, v))

    def stats(self) -> dict[str, float]:
        if self.n == 0:
            raise ValueError("no values to compute statistics of")
        mean = self.sum / self.n
        return {
            "min": self.min,
            "max": self.max,
            "mean": mean,
            "std": float(np.sqrt(max(self.sumsq / self.n - mean * mean, 0.0))),
        }


class RunningStats:
    """Streaming ``min, max, mean, std`` over rows of width ``dim`` (float64 sums)."""

    def __init__(self, dim: int) -> None:
        self.n = 0
        self.min = np.full(dim, np.inf)
        self.max = np.full(dim, -np.inf)
        self.sum = np.zeros(dim)
        self.sumsq = np.zeros(dim)

    def add(self, x: np.ndarray) -> None:
        """Add ``(..., dim)`` values (all leading axes are pooled)."""
        rows = np.asarray(x, np.float64).reshape(-1, len(self.sum))
        if not len(rows):
            return
        self.n += len(rows)
        self.min = np.minimum(self.min, rows.min(axis=0))
        self.max = np.maximum(self.max, rows.max(axis=0))
        self.sum += rows.sum(axis=0)
        self.sumsq += (rows * rows).sum(axis=0)

    def stats(self) -> dict[str, np.ndarray]:
        if self.n == 0:
            raise ValueError("no values to compute statistics of")
        mean = self.sum / self.n
        var = np.maximum(self.sumsq / self.n - mean * mean, 0.0)
        return {"min": self.min, "max": self.max, "mean": mean, "std": np.sqrt(var)}


@dataclass(frozen=True)
class FieldNormalizer:
    """One field's affine map and input statistics (all ``(dim,) float32`` tensors)."""

    scale: torch.Tensor
    offset: torch.Tensor
    stats: dict[str, torch.Tensor]

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        """``x * scale + offset`` over the last axis (or over all, for a ``(1,)`` field)."""
        return x * self.scale.to(x) + self.offset.to(x)

    def unnormalize(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.offset.to(x)) / self.scale.to(x)


def _tensor(x: np.ndarray) -> torch.Tensor:
    return torch.as_tensor(np.asarray(x, np.float32))


def range_field(
    stats: Mapping[str, np.ndarray], lo: float = -1.0, hi: float = 1.0
) -> FieldNormalizer:
    """Map ``[min, max]`` to ``[lo, hi]``; a constant dimension is shifted to the middle."""
    x_min = np.asarray(stats["min"], np.float64)
    span = np.asarray(stats["max"], np.float64) - x_min
    flat = span < RANGE_EPS
    span = np.where(flat, hi - lo, span)
    scale = (hi - lo) / span
    offset = np.where(flat, (hi + lo) / 2 - x_min, lo - scale * x_min)
    return FieldNormalizer(
        _tensor(scale), _tensor(offset), {k: _tensor(v) for k, v in stats.items()}
    )


def identity_field(stats: Mapping[str, np.ndarray]) -> FieldNormalizer:
    dim = np.asarray(stats["min"]).shape
    return FieldNormalizer(
        _tensor(np.ones(dim)), _tensor(np.zeros(dim)), {k: _tensor(v) for k, v in stats.items()}
    )


def nominal_stats(lo: float, hi: float, dim: int = 1) -> dict[str, np.ndarray]:
    """Statistics of a field known to lie in ``[lo, hi]`` (images, scaled audio)."""
    return {
        "min": np.full(dim, lo),
        "max": np.full(dim, hi),
        "mean": np.full(dim, (lo + hi) / 2),
        "std": np.full(dim, (hi - lo) / np.sqrt(12.0)),
    }


def concat_fields(parts: list[FieldNormalizer]) -> FieldNormalizer:
    """Fields side by side along the last axis (the action's pos | rot6d | gripper)."""
    return FieldNormalizer(
        torch.cat([p.scale for p in parts]),
        torch.cat([p.offset for p in parts]),
        {k: torch.cat([p.stats[k] for p in parts]) for k in parts[0].stats},
    )


@dataclass(frozen=True)
class Normalizer:
    """Per-key normalizers: ``obs`` keys and ``action``.

    Attributes:
        fields: ``{key: FieldNormalizer}``.
        spec_stats: with ``audio_features="ast"``, ``{audio key: {"min", "max", "mean",
            "std"}}`` (floats) of the unscaled AST log fbank over the split's samples: the
            layout and content of ManiWAV's ``spec_stats.pkl`` (``pickle.dump`` it there;
            its encoder scales with ``min`` and ``max``). Empty otherwise.
    """

    fields: dict[str, FieldNormalizer]
    spec_stats: dict[str, dict[str, float]] = field(default_factory=dict)

    def __getitem__(self, key: str) -> FieldNormalizer:
        return self.fields[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self.fields)

    def keys(self) -> list[str]:
        return list(self.fields)

    def normalize(self, batch: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Normalize every key of ``batch`` that has a field (others pass through)."""
        return {k: self.fields[k].normalize(v) if k in self.fields else v for k, v in batch.items()}

    def unnormalize(self, batch: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        return {
            k: self.fields[k].unnormalize(v) if k in self.fields else v for k, v in batch.items()
        }

    def params_dict(self) -> dict[str, dict[str, object]]:
        """``{key: {"scale", "offset", "input_stats": {min, max, mean, std}}}``: the
        layout of diffusion_policy's ``LinearNormalizer.params_dict``."""
        return {
            k: {"scale": f.scale, "offset": f.offset, "input_stats": dict(f.stats)}
            for k, f in self.fields.items()
        }
