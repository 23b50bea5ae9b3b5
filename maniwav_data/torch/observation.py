"""The per-sample computations of an observation, shared by training and deployment.

:class:`~maniwav_data.torch.dataset.ManiwavDataset` (a sample of an export) and
:class:`maniwav_data.deploy.ObservationBuilder` (an observation of live streams) both build
their ``obs`` dict with these functions, so the two cannot drift apart: where each frame's
audio starts (the export's block rule), the window around it, zero outside the episode,
test-time noise reduction, the audio features, the image tensor and the dict itself.
What differs is only where the samples and frames come from (the export's arrays, or ring
buffers of streams).

Pure numpy (and torch for the final tensors); no I/O, no PyAV, no librosa at import.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from maniwav_data.errors import ConfigError

from .sampler import cut_window

if TYPE_CHECKING:
    from maniwav_data.media.features import AstConfig, LogMelConfig

IMAGE_KEY = "camera0_rgb"
POS_KEY, ROT_KEY, GRIPPER_KEY = (
    "robot0_eef_pos",
    "robot0_eef_rot_axis_angle",
    "robot0_gripper_width",
)


def frame_audio_sample(
    frame_time_s: np.ndarray | float, offset_s: float, audio_start_s: float, sample_rate_hz: int
) -> np.ndarray:
    """The export's block rule: ``round((t + offset - audio_start_s) * rate)``, ``int64``.

    Args:
        frame_time_s: frame times on the video (camera) clock, any shape.
        offset_s: how much later the audio records an event than the video
            (``audio_video_offset_s``).
        audio_start_s: time of audio sample 0 on the same clock.
        sample_rate_hz: audio rate.

    Returns:
        the audio sample where each frame's audio starts (numpy's round, half to even, as
        the export's ``block_starts``).
    """
    t = np.asarray(frame_time_s, np.float64)
    return np.round((t + offset_s - audio_start_s) * sample_rate_hz).astype(np.int64)


def window_span(frame_sample: int, end_after_samples: int, window_samples: int) -> tuple[int, int]:
    """``(lo, hi)``: the ``window_samples`` samples ending ``end_after_samples`` after the
    current frame's audio sample."""
    hi = int(frame_sample) + int(end_after_samples)
    return hi - int(window_samples), hi


def window_valid(lo: int, hi: int, valid: tuple[int, int]) -> tuple[int, int]:
    """``(out_lo, out_hi)``: where window ``[lo, hi)`` holds audio of ``valid``."""
    return cut_window(lo, hi, *valid)[1]


def fill_window(
    lo: int,
    hi: int,
    valid: tuple[int, int],
    n_channels: int,
    read: Callable[[int, int, int], np.ndarray],
) -> np.ndarray:
    """``(hi - lo, n_channels) float32`` window ``[lo, hi)``, zero outside ``valid``.

    ``read(channel, r_lo, r_hi)`` returns samples ``[r_lo, r_hi)`` of a channel (only ever
    asked for a range inside ``valid``). Zero outside the episode's audio is training's
    rule (the reference pads missing blocks with zeros the same way); a reader that lacks
    samples inside ``valid`` must raise, never return zeros.
    """
    (r_lo, r_hi), (o_lo, o_hi) = cut_window(lo, hi, *valid)
    window = np.zeros((hi - lo, n_channels), np.float32)
    for c in range(n_channels):
        window[o_lo:o_hi, c] = read(c, r_lo, r_hi)
    return window


@dataclass(frozen=True)
class NoiseReduction:
    """Test-time noise reduction of the audio window (``noisereduce.reduce_noise``).

    The defaults are ManiWAV's deployment (``umi_env.py``: ``nr.reduce_noise(y=mic_0,
    sr=48000, thresh_n_mult_nonstationary=1, stationary=False)``, the rest noisereduce's
    defaults, pinned here so a later noisereduce cannot change them). It is applied to
    each channel of the window before features, the same call in training (with
    ``DatasetConfig.noise_reduction``) and at deployment.

    Attributes:
        stationary: noisereduce's stationary (True) or non-stationary (False) mode.
        prop_decrease: how much of the noise to remove (1.0: all).
        time_constant_s: non-stationary mode's noise estimate time constant.
        freq_mask_smooth_hz, time_mask_smooth_ms: smoothing of the mask.
        thresh_n_mult_nonstationary: non-stationary threshold (ManiWAV: 1).
        sigmoid_slope_nonstationary: slope of the non-stationary mask.
        n_std_thresh_stationary: stationary threshold in standard deviations.
        n_fft: STFT size.
    """

    stationary: bool = False
    prop_decrease: float = 1.0
    time_constant_s: float = 2.0
    freq_mask_smooth_hz: float = 500.0
    time_mask_smooth_ms: float = 50.0
    thresh_n_mult_nonstationary: float = 1.0
    sigmoid_slope_nonstationary: float = 10.0
    n_std_thresh_stationary: float = 1.5
    n_fft: int = 1024

    def __post_init__(self) -> None:
        if not 0.0 <= self.prop_decrease <= 1.0:
            raise ConfigError(f"prop_decrease must be in [0, 1], got {self.prop_decrease}")
        if self.n_fft < 16 or self.time_constant_s <= 0:
            raise ConfigError(
                f"invalid noise reduction: n_fft={self.n_fft} "
                f"time_constant_s={self.time_constant_s}"
            )

    def as_dict(self) -> dict[str, Any]:
        """The parameters, as recorded with a deployment's observations."""
        return asdict(self)


def reduce_noise(
    window: np.ndarray,
    sample_rate_hz: int,
    params: NoiseReduction,
    valid: tuple[int, int] | None = None,
) -> np.ndarray:
    """``(n, C) float32`` window -> the same with each channel noise-reduced.

    Only ``window[valid[0]:valid[1]]`` (the part with audio; None: all) is reduced: the
    zeros training pads a window with before its episode stay zeros. noisereduce's mask
    is 0/0 on digital silence (NaN); those samples are silence in, so they are 0 out.
    """
    import noisereduce  # only when asked for: it is not needed to train without it

    lo, hi = (0, len(window)) if valid is None else valid
    out = window.copy()
    if hi - lo < 2:
        return out
    for c in range(window.shape[1]):
        with np.errstate(invalid="ignore", divide="ignore"):
            reduced = noisereduce.reduce_noise(
                y=window[lo:hi, c],
                sr=sample_rate_hz,
                n_jobs=1,
                use_tqdm=False,
                **params.as_dict(),
            )
        out[lo:hi, c] = np.where(np.isfinite(reduced), reduced, 0.0)
    return out


def audio_features(
    window: np.ndarray,
    sample_rate_hz: int,
    kind: str,
    ast: AstConfig,
    log_mel: LogMelConfig,
    *,
    scale: bool = True,
) -> np.ndarray:
    """Features of a ``(n,)`` mono window: ``(200, 64)`` AST fbank, ``(n_mels, n_frames)``
    log-mel, or ``(n,)`` raw (``scale=False``: the AST fbank before its min-max scaling)."""
    from maniwav_data.media.features import ast_features
    from maniwav_data.media.features import log_mel as log_mel_features

    if kind == "raw":
        return np.asarray(window, np.float32)
    if kind == "ast":
        return ast_features(window, sample_rate_hz, ast, scale=scale)
    return log_mel_features(window, sample_rate_hz, log_mel)


def window_features(
    window: np.ndarray,
    sample_rate_hz: int,
    kind: str,
    ast: AstConfig,
    log_mel: LogMelConfig,
    noise_reduction: NoiseReduction | None = None,
    *,
    valid: tuple[int, int] | None = None,
    scale: bool = True,
) -> list[np.ndarray]:
    """The features of each channel of a ``(n, C)`` window (noise-reduced first when
    ``noise_reduction`` is given, over ``valid``, the window's samples that hold audio):
    one array per channel."""
    if noise_reduction is not None:
        window = reduce_noise(window, sample_rate_hz, noise_reduction, valid)
    return [
        audio_features(window[:, c], sample_rate_hz, kind, ast, log_mel, scale=scale)
        for c in range(window.shape[1])
    ]


def images_chw(frames: np.ndarray) -> np.ndarray:
    """``(To, S, S, 3) uint8`` -> ``(To, 3, S, S) float32`` in ``[0, 1]``."""
    rgb = np.empty((frames.shape[0], frames.shape[3], *frames.shape[1:3]), np.float32)
    # one pass: cast, scale and transpose together (the same float32 products as a
    # cast followed by ``*=``)
    np.multiply(frames.transpose(0, 3, 1, 2), np.float32(1.0 / 255.0), out=rgb)
    return rgb


def obs_dict(
    rgb: np.ndarray,
    eef_pos: np.ndarray,
    eef_rot: np.ndarray,
    gripper: np.ndarray,
    audio_keys: Sequence[str],
    audio: Sequence[np.ndarray],
) -> dict[str, torch.Tensor]:
    """The ``obs`` dict of one sample, as tensors sharing the arrays' memory."""
    obs: dict[str, torch.Tensor] = {
        IMAGE_KEY: torch.from_numpy(rgb),
        POS_KEY: torch.from_numpy(eef_pos),
        ROT_KEY: torch.from_numpy(eef_rot),
        GRIPPER_KEY: torch.from_numpy(gripper),
    }
    if len(audio_keys) != len(audio):
        raise ValueError(f"{len(audio_keys)} audio keys for {len(audio)} feature arrays")
    for k, key in enumerate(audio_keys):  # no zip(strict=): the adapter runs on Python 3.9
        obs[key] = torch.from_numpy(audio[k])
    return obs


def audio_keys_of(channel_names: Sequence[str], wanted: Sequence[str]) -> dict[str, str]:
    """``{channel name: "mic_<index in the export>"}`` of the wanted channels.

    Raises:
        ConfigError: a wanted channel the export does not have.
    """
    channels = tuple(channel_names)
    for name in wanted:
        if name not in channels:
            raise ConfigError(f"export has no audio channel {name!r} (it has {channels})")
    return {name: f"mic_{channels.index(name)}" for name in wanted}
