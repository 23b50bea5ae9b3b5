"""A drop-in for ManiWAV's ``UmiManiWAVDataset``: our export, read by our loader, named in
ManiWAV's own hydra config.

ManiWAV's ``train.py`` (``train_diffusion_unet_maniwav_workspace``) builds its dataset
with ``hydra.utils.instantiate(cfg.task.dataset)`` from ``task/umi_maniwav.yaml``. With::

    task.dataset._target_=maniwav_data.torch.maniwav_dropin.UmiManiwavDataset
    task.dataset_path=/path/to/dataset.zarr.zip

it gets this class with the arguments that file passes (``shape_meta``, ``dataset_path``,
``cache_dir``, ``pose_repr``, ``action_padding``, ``temporally_independent_normalization``,
``repeat_frame_prob``, ``seed``, ``val_ratio``). What its workspace needs of a dataset:

- it is a ``diffusion_policy.dataset.base_dataset.BaseDataset`` (when that module imports,
  i.e. inside ManiWAV's repository; the workspace asserts it);
- ``get_normalizer(output_dir=...)`` returns its ``LinearNormalizer`` and writes
  ``spec_stats.pkl`` (the unscaled AST fbank's ``min, max, mean, std`` per audio key) into
  ``output_dir``, as ManiWAV's does;
- ``get_validation_dataset()`` holds out the episodes ManiWAV's ``get_val_mask`` holds out.

Audio, per ``audio_features``:

- ``"raw"`` (default): ``mic_0`` is ``(horizon, block)`` float32, ``(120, 800)`` with
  ``umi_maniwav.yaml``'s ``shape: [800], horizon: 120``: the contiguous window of
  ``horizon * block`` samples ending ``block`` samples after the current frame's audio
  sample, where ManiWAV's last per-frame block ends. Its unchanged encoder flattens it to
  ``(B, 96000)`` and runs its resampler and ``ASTFeatureExtractor`` in its forward.
- ``"ast"``: ``mic_0`` is ``(200, 64)`` float32, ManiWAV's AST input already scaled to
  ``[-1, 1]``, computed in the loader; ``shape_meta`` says ``mic_0: {shape: [64], horizon:
  200}`` (time first, the layout its encoder's forward reshapes to) and the encoder is
  :class:`maniwav_data.torch.maniwav_encoder.PrecomputedAstObsEncoder`, ManiWAV's own with
  its feature chain replaced by the identity. The scaling range is the one ManiWAV's
  encoder uses: ``spec_stats.pkl`` of ``ast_stats_dir`` when that file exists (the
  encoder reads ``norm_spec.stats_dir`` the same way, once, when the model is built),
  else ``ast_spec_min``/``ast_spec_max`` (its config's -16.0 and 10.6).

Noise augmentation: the ``aug`` modules ``shape_meta`` lists for an audio key (ManiWAV's
``NoiseAug``/``RobotNoiseAug``, instantiated by hydra) are applied to the raw window of
training samples before features, as ManiWAV's ``__getitem__`` applies them (with their
own global random draws); validation samples are never augmented.

See docs/torch.md ("ManiWAV's train.py") for the overrides.
"""

from __future__ import annotations

import math
import pickle
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from maniwav_data.errors import ConfigError
from maniwav_data.media.features import AstConfig

from .dataset import GRIPPER_KEY, IMAGE_KEY, POS_KEY, ROT_KEY, DatasetConfig, ManiwavDataset
from .normalizer import Normalizer
from .sampler import SamplerConfig
from .store import ExportReader

try:  # inside ManiWAV's repository: its workspace asserts this base class
    from diffusion_policy.dataset.base_dataset import BaseDataset as _ManiwavBase
except ImportError:  # anywhere else the class is a plain torch Dataset
    _ManiwavBase = torch.utils.data.Dataset  # type: ignore[misc,assignment]

SPEC_STATS_FILE = "spec_stats.pkl"
MAX_SPEC_STATS_BYTES = 1 << 20
LOWDIM_KEYS = (POS_KEY, ROT_KEY, GRIPPER_KEY)
# ManiWAV's pose representations we compute; its "rel" and "delta" are not ours
POSE_REPRS = {"relative": "relative", "abs": "abs"}


def _plain(node: Any) -> Any:
    """A hydra/OmegaConf node as plain dicts and lists (leaving instantiated objects)."""
    try:
        from omegaconf import DictConfig, ListConfig, OmegaConf
    except ImportError:
        return node
    if isinstance(node, (DictConfig, ListConfig)):
        return OmegaConf.to_container(node, resolve=True)
    return node


def _attr(meta: Mapping[str, Any], key: str, name: str, default: Any = None) -> Any:
    value = meta.get(name, default)
    if value is None:
        raise ConfigError(f"shape_meta {key!r} has no {name!r}")
    return value


def _zero_latency(meta: Mapping[str, Any], key: str) -> None:
    steps = float(meta.get("latency_steps", 0) or 0)
    if not math.isclose(steps, 0.0, abs_tol=1e-9):
        raise ConfigError(
            f"shape_meta {key!r} has latency_steps {steps}: the drop-in reads the export's "
            "own alignment; give the latency at export time (maniwav export --latency)"
        )


class _StatsUnpickler(pickle.Unpickler):
    """Admits what a ``spec_stats.pkl`` holds (dicts of floats or numpy scalars) and refuses
    any other global before it is imported: a pickle from elsewhere could run code.
    (``maniwav_data.split.safe_pickle`` is the toolkit's general one; the adapter does not
    ship the split stage.)"""

    ALLOWED = frozenset(
        {
            ("numpy", "dtype"),
            ("numpy.core.multiarray", "scalar"),
            ("numpy._core.multiarray", "scalar"),
            ("builtins", "float"),
        }
    )

    def find_class(self, module: str, name: str) -> Any:
        if (module, name) not in self.ALLOWED:
            raise pickle.UnpicklingError(f"refused {module}.{name}: not a spec_stats value")
        return super().find_class(module, name)


def read_spec_stats(folder: str | Path) -> dict[str, dict[str, float]] | None:
    """``spec_stats.pkl`` of ``folder`` (ManiWAV's layout: ``{key: {min, max, mean,
    std}}``, numpy scalars or floats), or None when there is none.

    Raises:
        ConfigError: the file is not such a pickle (naming it).
    """
    path = Path(folder) / SPEC_STATS_FILE
    if not path.is_file():
        return None
    if path.stat().st_size > MAX_SPEC_STATS_BYTES:
        raise ConfigError(f"{path}: {path.stat().st_size} bytes, not a spec_stats file")
    try:
        with path.open("rb") as f:
            stats = _StatsUnpickler(f).load()
        return {
            str(key): {stat: float(values[stat]) for stat in ("min", "max", "mean", "std")}
            for key, values in stats.items()
        }
    except (pickle.UnpicklingError, EOFError, AttributeError, KeyError, TypeError) as err:
        raise ConfigError(f"{path}: not a spec_stats pickle ({err})") from err


def to_linear_normalizer(normalizer: Normalizer) -> Any:
    """Our :class:`Normalizer` as diffusion_policy's ``LinearNormalizer`` (its fields
    created with ``SingleFieldLinearNormalizer.create_manual``)."""
    from diffusion_policy.model.common.normalizer import (
        LinearNormalizer,
        SingleFieldLinearNormalizer,
    )

    out = LinearNormalizer()
    for key, f in normalizer.fields.items():
        out[key] = SingleFieldLinearNormalizer.create_manual(
            scale=f.scale, offset=f.offset, input_stats_dict=dict(f.stats)
        )
    return out


def _check_supported(
    temporally_independent_normalization: bool, repeat_frame_prob: float, audio_features: str
) -> None:
    """Refuse ManiWAV options the drop-in does not implement."""
    if temporally_independent_normalization:
        raise ConfigError("temporally_independent_normalization=True is not supported")
    if repeat_frame_prob:
        raise ConfigError(f"repeat_frame_prob={repeat_frame_prob} is not supported (only 0)")
    if audio_features not in ("raw", "ast"):
        raise ConfigError(f"audio_features must be 'raw' or 'ast', got {audio_features!r}")


def _obs_pose_repr(pose_repr: Mapping[str, str] | None) -> str:
    """``pose_repr``'s ``obs_pose_repr`` (ManiWAV's default ``rel`` when absent), checked."""
    repr_name = dict(_plain(pose_repr) or {}).get("obs_pose_repr", "rel")
    if repr_name not in POSE_REPRS:
        raise ConfigError(
            f"obs_pose_repr {repr_name!r} is not supported (one of {sorted(POSE_REPRS)}; "
            "'rel', ManiWAV's default without pose_repr, is its legacy translation-only "
            "form; umi_maniwav.yaml passes 'relative')"
        )
    return str(repr_name)


def _obs_keys(obs: Mapping[str, Any], image_hw: tuple[int, ...]) -> tuple[int, int, list[str]]:
    """``(horizon, down_sample_steps, audio keys)`` of ``shape_meta``'s ``obs``, checked
    against the export: one rgb key of its frames' size, the low-dim keys on the image's
    horizon and stride, no latency steps."""
    audio_keys = [k for k, a in obs.items() if a.get("type") == "audio"]
    rgb_keys = [k for k, a in obs.items() if a.get("type") == "rgb"]
    lowdim = [k for k, a in obs.items() if a.get("type", "low_dim") == "low_dim"]
    if rgb_keys != [IMAGE_KEY]:
        raise ConfigError(f"shape_meta must have one rgb key {IMAGE_KEY!r}, has {rgb_keys}")
    if sorted(lowdim) != sorted(LOWDIM_KEYS):
        raise ConfigError(f"shape_meta low_dim keys must be {list(LOWDIM_KEYS)}, got {lowdim}")
    if not audio_keys:
        raise ConfigError("shape_meta has no audio key (mic_<k>)")
    cam = obs[IMAGE_KEY]
    if tuple(cam.get("shape", ()))[1:] != tuple(image_hw):
        raise ConfigError(
            f"shape_meta {IMAGE_KEY} shape {cam.get('shape')} does not match the "
            f"export's frames {tuple(image_hw)}"
        )
    horizon = int(_attr(cam, IMAGE_KEY, "horizon"))
    stride = int(_attr(cam, IMAGE_KEY, "down_sample_steps"))
    for key in (IMAGE_KEY, *LOWDIM_KEYS, *audio_keys):
        _zero_latency(obs[key], key)
    for key in LOWDIM_KEYS:
        if (int(obs[key]["horizon"]), int(obs[key]["down_sample_steps"])) != (horizon, stride):
            raise ConfigError(
                f"shape_meta {key!r} horizon/down_sample_steps must equal {IMAGE_KEY}'s "
                f"({horizon}, {stride})"
            )
    return horizon, stride, audio_keys


@dataclass(frozen=True)
class _AudioKeys:
    """What ``shape_meta``'s audio keys ask for.

    Attributes:
        channel_names: the export channel of each key, in key order.
        layout: each key's sample layout, ``(horizon, shape[0])``.
        augs: each key's ``aug`` modules (keys without none left out).
    """

    channel_names: tuple[str, ...]
    layout: dict[str, tuple[int, int]]
    augs: dict[str, list[Any]]


def _audio_keys(
    obs: Mapping[str, Any], audio_keys: list[str], channels: Sequence[str], audio_features: str
) -> _AudioKeys:
    """Each ``mic_<k>`` key's channel, layout and augmentations, checked against the export's
    channels and the features' shape; every key must have the same layout."""
    names: list[str] = []
    layout: dict[str, tuple[int, int]] = {}
    augs: dict[str, list[Any]] = {}
    for key in audio_keys:
        a = obs[key]
        try:
            names.append(channels[int(key.rsplit("_", 1)[1])])
        except (IndexError, ValueError):
            raise ConfigError(
                f"audio key {key!r} names no channel of the export (mic_0 .. "
                f"mic_{len(channels) - 1}: {list(channels)})"
            ) from None
        shape = tuple(int(s) for s in a.get("shape", ()))
        a_h = int(a.get("horizon", 1))
        if audio_features == "raw" and len(shape) != 1:
            raise ConfigError(f"raw audio {key!r} needs a 1-D shape, got {list(shape)}")
        ast_layout = (AstConfig.max_length, AstConfig.num_mel_bins)
        if audio_features == "ast" and (a_h, *shape) != ast_layout:
            raise ConfigError(
                f"ast audio {key!r} needs shape_meta shape [{AstConfig.num_mel_bins}], "
                f"horizon {AstConfig.max_length} (got shape {list(shape)}, horizon {a_h})"
            )
        layout[key] = (a_h, shape[0])
        if a.get("aug"):
            augs[key] = list(a["aug"])
    if len(set(layout.values())) != 1:
        raise ConfigError("every audio key must have the same shape and horizon")
    return _AudioKeys(tuple(names), layout, augs)


def _audio_window(layout: tuple[int, int], audio_features: str, rate: int) -> tuple[int, int]:
    """``(window samples, block samples)`` of an audio key's ``(rows, cols)`` layout at
    ``rate``: raw blocks, or AST fbank frames of 10 ms."""
    rows, cols = layout
    if audio_features == "raw":
        return rows * cols, cols
    # the fbank's frames are 10 ms: 200 frames are ManiWAV's 2 s of 120 blocks
    return round(rows * AstConfig.hop_length * rate / AstConfig.sample_rate_hz), 800


class UmiManiwavDataset(ManiwavDataset, _ManiwavBase):  # type: ignore[misc,valid-type]
    """ManiWAV's ``UmiManiWAVDataset`` interface over a maniwav umi-zarr export.

    Args:
        shape_meta: ManiWAV's ``shape_meta`` (``obs``: ``camera0_rgb`` (rgb),
            ``robot0_eef_pos``, ``robot0_eef_rot_axis_angle``, ``robot0_gripper_width``
            (low_dim), ``mic_<k>`` (audio: channel ``k`` of the export); ``action``).
            Horizons and ``down_sample_steps`` set the sampler; every ``latency_steps`` must
            be 0 (the export carries the audio-video offset).
        dataset_path: the export (``.zarr.zip`` or ``.zarr`` folder).
        cache_dir: accepted and unused: the export is read lazily, never copied.
        pose_repr: ``{"obs_pose_repr": ...}``; ``relative`` or ``abs`` (ManiWAV applies
            its ``obs_pose_repr`` to the actions too, and so does this class).
        action_padding, seed, val_ratio: as ManiWAV's.
        temporally_independent_normalization, repeat_frame_prob: only ManiWAV's defaults
            (False, 0.0).
        audio_features: ``raw`` (``(horizon, block)`` blocks for ManiWAV's unchanged
            encoder) or ``ast`` (``(200, 64)`` features, for ``PrecomputedAstObsEncoder``).
        audio_end_after_frame_samples: where the window ends, in samples after the current
            frame's audio sample; None: ManiWAV's, one 800-sample block (``raw``: the
            block length of ``shape_meta``).
        ast_stats_dir: with ``ast``, a folder whose ``spec_stats.pkl`` sets the scaling
            range (ManiWAV's ``norm_spec.stats_dir``); used when the file exists.
        ast_spec_min, ast_spec_max: the range otherwise (ManiWAV's config defaults).
        overlap_decode, threads: :class:`DatasetConfig`'s (threads with ``num_workers=0``).
    """

    def __init__(
        self,
        shape_meta: Mapping[str, Any],
        dataset_path: str,
        cache_dir: str | None = None,
        pose_repr: Mapping[str, str] | None = None,
        action_padding: bool = False,
        temporally_independent_normalization: bool = False,
        repeat_frame_prob: float = 0.0,
        seed: int = 42,
        val_ratio: float = 0.0,
        audio_features: str = "raw",
        audio_end_after_frame_samples: int | None = None,
        ast_stats_dir: str | None = None,
        ast_spec_min: float = AstConfig.spec_min,
        ast_spec_max: float = AstConfig.spec_max,
        overlap_decode: bool = True,
        threads: int | None = None,
    ) -> None:
        del cache_dir  # nothing to cache: chunks are read on demand
        _check_supported(temporally_independent_normalization, repeat_frame_prob, audio_features)
        meta = _plain(shape_meta)
        obs = dict(_attr(meta, "shape_meta", "obs"))
        repr_name = _obs_pose_repr(pose_repr)
        with ExportReader(dataset_path) as reader:
            rate = reader.sample_rate_hz
            channels = reader.channel_names
            image_hw = reader.image_shape[:2]
        horizon, stride, audio_keys = _obs_keys(obs, tuple(image_hw))
        action = dict(_attr(meta, "shape_meta", "action"))
        _zero_latency(action, "action")
        audio = _audio_keys(obs, audio_keys, channels, audio_features)
        self.audio_layout: dict[str, tuple[int, ...]] = dict(audio.layout)
        window_samples, block = _audio_window(audio.layout[audio_keys[0]], audio_features, rate)
        end = block if audio_end_after_frame_samples is None else audio_end_after_frame_samples
        spec = (ast_spec_min, ast_spec_max)
        self.ast_stats_source = "given"
        if audio_features == "ast" and ast_stats_dir is not None:
            stats = read_spec_stats(ast_stats_dir)
            if stats is not None and audio_keys[0] in stats:
                spec = (stats[audio_keys[0]]["min"], stats[audio_keys[0]]["max"])
                self.ast_stats_source = str(Path(ast_stats_dir) / SPEC_STATS_FILE)
        config = DatasetConfig(
            sampler=SamplerConfig(
                obs_horizon=horizon,
                obs_stride=stride,
                action_horizon=int(_attr(action, "action", "horizon")),
                action_stride=int(_attr(action, "action", "down_sample_steps")),
                audio_window_s=window_samples / rate,
                audio_end_after_frame_s=end / rate,
                action_padding=bool(action_padding),
                pose_repr=POSE_REPRS[repr_name],
            ),
            audio_features=audio_features,
            audio_channels=audio.channel_names,
            ast=AstConfig(spec_min=float(spec[0]), spec_max=float(spec[1])),
            overlap_decode=overlap_decode,
            threads=threads,
            val_ratio=float(val_ratio),
            seed=int(seed),
        )
        super().__init__(dataset_path, config)
        if self.window_samples != window_samples or self.end_after_frame_samples != end:
            raise ConfigError(  # a rate at which the seconds do not round back to samples
                f"window of {window_samples} samples ending {end} after the frame cannot be "
                f"expressed at {rate} Hz"
            )
        self.shape_meta = meta
        self.audio_augs = audio.augs
        for key, modules in audio.augs.items():
            modules[0].key = key  # as ManiWAV's __init__ does (RobotNoiseAug asserts a key)

    def _mix(self, i: int, window: np.ndarray) -> tuple[np.ndarray, Any]:
        window, record = super()._mix(i, window)
        if self.split != "train" or not self.audio_augs:
            return window, record
        for c, key in enumerate(self.audio_keys.values()):
            for module in self.audio_augs.get(key, ()):
                window[:, c] = np.asarray(module(window[:, c]), np.float32).reshape(-1)
        return window, record

    def __getitems__(self, indices: list[int]) -> list[dict[str, Any]]:
        samples = super().__getitems__(indices)
        if self.config.audio_features == "raw":
            for sample in samples:
                for key in self.audio_keys.values():
                    sample["obs"][key] = sample["obs"][key].reshape(self.audio_layout[key])
        return samples

    def get_validation_dataset(self) -> UmiManiwavDataset:
        val = super().get_validation_dataset()
        assert isinstance(val, UmiManiwavDataset)
        return val

    def get_normalizer(self, output_dir: str | None = None, **kwargs: Any) -> Any:  # type: ignore[override]
        """ManiWAV's ``LinearNormalizer`` over the training split; with ``output_dir``,
        ``spec_stats.pkl`` is written there (ManiWAV's workspace passes its run folder).

        The statistics are ours (:meth:`ManiwavDataset.get_normalizer` with
        ``spec_stats=True``); the returned object is diffusion_policy's when importable,
        else our :class:`Normalizer`.
        """
        ours = super().get_normalizer(spec_stats=True)
        self.last_normalizer = ours
        if output_dir is not None:
            path = Path(output_dir) / SPEC_STATS_FILE
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(path.name + ".tmp")
            with tmp.open("wb") as f:
                pickle.dump(ours.spec_stats, f)
            tmp.replace(path)
        try:
            return to_linear_normalizer(ours)
        except ImportError:
            return ours
