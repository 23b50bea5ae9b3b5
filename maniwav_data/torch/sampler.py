"""Which frames and audio samples one training sample reads: the sampler's index math.

Pure numpy, no torch, no I/O: everything here maps frame indices of a umi-zarr export
(``meta/episode_ends``) to the frame indices and audio sample ranges a sample is built
from, following UMI's and ManiWAV's ``SequenceSampler`` so a policy trained on our
loader sees what it would see through theirs:

- a sample is anchored at a *current* frame ``c`` of episode ``[start, end)``;
- without ``action_padding`` (the reference default) only frames whose whole action
  horizon fits in the episode are anchors: ``c + (H_a - 1) * stride_a < end``;
- image steps are ``c - (k - 1) * stride, ..., c`` limited to frames inside the episode,
  and the missing leading steps repeat the *earliest valid image step* (the reference's
  ``np.repeat(output[:1], ...)``);
- low-dim steps (poses, gripper) are ``c - (k - 1) * stride, ..., c`` *clipped* to
  ``[start, end - 1]``, so near the start they repeat the episode's first frame (the
  reference's ``np.clip``). Images and poses therefore pad differently, exactly as the
  reference does;
- action steps are ``c, c + stride, ...`` up to the episode end, the missing trailing
  steps repeating the last one;
- the audio window is the ``n`` samples ending ``d = audio_end_after_frame_s`` after the
  current frame's audio sample ``a_c`` (``[a_c + d - n, a_c + d)``; ``d = 0`` by default),
  zero-filled where it reaches outside the episode's audio (the reference zero-pads
  missing audio blocks the same way). ManiWAV's window of 120 per-frame blocks
  ``mic_0[c - 119 : c + 1]`` ends at the end of frame ``c``'s block, 800 samples after
  ``a_c`` at 48 kHz: ``d = 1/60`` s reproduces its end (``1001/60000`` s, one frame
  period, does not: that is 800.8 samples, rounded to 801).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from maniwav_data.errors import ConfigError, InputError

POSE_REPRS = ("relative", "abs")


@dataclass(frozen=True)
class SamplerConfig:
    """Horizons and strides of one sample (defaults: ManiWAV, ANCHORS section 2).

    Attributes:
        obs_horizon: observation steps ``To`` of images, poses and gripper width.
        obs_stride: frames between observation steps (3: about 20 Hz from 59.94 fps).
        action_horizon: action steps.
        action_stride: frames between action steps.
        audio_window_s: seconds of audio in the window.
        audio_end_after_frame_s: where the window ends, in seconds after the current
            frame's audio sample (rounded to samples). 0: the window is the audio before
            the frame; ``1 / 60`` (800 samples at 48 kHz): it ends where ManiWAV's
            ends, at the end of the frame's 800-sample block.
        action_padding: keep anchors whose action horizon runs past the episode end
            (padded by repeating the last step); off (the reference) drops them.
        pose_repr: ``relative`` (poses in the frame of the current pose,
            ``inv(T_current) @ T``, ManiWAV's setting) or ``abs`` (world poses).
    """

    obs_horizon: int = 2
    obs_stride: int = 3
    action_horizon: int = 16
    action_stride: int = 3
    audio_window_s: float = 2.0
    audio_end_after_frame_s: float = 0.0
    action_padding: bool = False
    pose_repr: str = "relative"

    def __post_init__(self) -> None:
        for name in ("obs_horizon", "obs_stride", "action_horizon", "action_stride"):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or value < 1:
                raise ConfigError(f"{name} must be a positive integer, got {value!r}")
        if not self.audio_window_s > 0:
            raise ConfigError(f"audio_window_s must be positive, got {self.audio_window_s}")
        if not np.isfinite(self.audio_end_after_frame_s) or not (
            -self.audio_window_s <= self.audio_end_after_frame_s <= 60.0
        ):
            raise ConfigError(
                "audio_end_after_frame_s must be finite, at most 60 s and not before the "
                f"window's start, got {self.audio_end_after_frame_s}"
            )
        if self.pose_repr not in POSE_REPRS:
            raise ConfigError(f"pose_repr must be one of {POSE_REPRS}, got {self.pose_repr!r}")

    def audio_window_samples(self, sample_rate_hz: int) -> int:
        """Length of the audio window in samples at ``sample_rate_hz`` (96000 at 48 kHz)."""
        return round(self.audio_window_s * sample_rate_hz)

    def audio_end_samples(self, sample_rate_hz: int) -> int:
        """Samples from the current frame's audio sample to the window's end (800 for
        ``1 / 60`` s at 48 kHz)."""
        return round(self.audio_end_after_frame_s * sample_rate_hz)


def episode_bounds(episode_ends: np.ndarray) -> np.ndarray:
    """``(E, 2) int64`` ``[start, end)`` frame range of each episode from cumulative ends.

    Raises:
        InputError: when the ends are not non-decreasing non-negative integers.
    """
    ends = np.asarray(episode_ends, np.int64).reshape(-1)
    starts = np.concatenate([[0], ends[:-1]]).astype(np.int64)
    if len(ends) and (ends[0] < 0 or np.any(ends < starts)):
        raise InputError(f"meta/episode_ends is not non-decreasing: {ends[:8].tolist()} ...")
    return np.stack([starts, ends], axis=1)


def build_sample_index(
    episode_ends: np.ndarray, episode_mask: np.ndarray | None, config: SamplerConfig
) -> np.ndarray:
    """The anchors of every sample.

    Args:
        episode_ends: ``(E,) int64`` cumulative frame counts (``meta/episode_ends``).
        episode_mask: ``(E,) bool`` episodes to draw from (None: all).
        config: horizons and strides.

    Returns:
        ``(n_samples, 4) int64`` rows ``(current_frame, episode_start, episode_end,
        episode_number)``, in episode and frame order.
    """
    bounds = episode_bounds(episode_ends)
    mask = np.ones(len(bounds), bool) if episode_mask is None else np.asarray(episode_mask, bool)
    if mask.shape != (len(bounds),):
        raise ConfigError(f"episode mask has shape {mask.shape}, expected ({len(bounds)},)")
    reach = 0 if config.action_padding else (config.action_horizon - 1) * config.action_stride
    rows = []
    for e, (start, end) in enumerate(bounds):
        if not mask[e]:
            continue
        current = np.arange(start, max(start, end - reach), dtype=np.int64)
        if len(current):
            rows.append(
                np.stack(
                    [
                        current,
                        np.full_like(current, start),
                        np.full_like(current, end),
                        np.full_like(current, e),
                    ],
                    axis=1,
                )
            )
    return np.concatenate(rows) if rows else np.zeros((0, 4), np.int64)


def image_steps(
    current: np.ndarray | int, start: np.ndarray | int, horizon: int, stride: int
) -> np.ndarray:
    """Frames of the image observation: ``(..., horizon) int64`` for ``current`` and
    ``start`` of shape ``(...)``; the missing leading steps repeat the earliest valid step
    (the reference's padding)."""
    cur = np.asarray(current, np.int64)[..., None]
    n_valid = np.minimum(horizon, (cur - np.asarray(start, np.int64)[..., None]) // stride + 1)
    first = cur - (n_valid - 1) * stride
    k = np.arange(horizon, dtype=np.int64)
    return first + stride * np.maximum(k - (horizon - n_valid), 0)


def lowdim_steps(
    current: np.ndarray | int,
    start: np.ndarray | int,
    end: np.ndarray | int,
    horizon: int,
    stride: int,
) -> np.ndarray:
    """Frames of the pose/gripper observation, ``(..., horizon) int64``, clipped to the
    episode ``[start, end)``."""
    cur = np.asarray(current, np.int64)[..., None]
    steps = cur - stride * np.arange(horizon - 1, -1, -1, dtype=np.int64)
    lo = np.asarray(start, np.int64)[..., None]
    hi = np.asarray(end, np.int64)[..., None] - 1
    return np.clip(steps, lo, hi)


def action_steps(
    current: np.ndarray | int, end: np.ndarray | int, horizon: int, stride: int
) -> np.ndarray:
    """Frames of the action sequence, ``(..., horizon) int64``; steps past the episode end
    repeat the last step inside it (the reference's ``action_padding``)."""
    cur = np.asarray(current, np.int64)[..., None]
    steps = cur + stride * np.arange(horizon, dtype=np.int64)
    last_inside = cur + ((np.asarray(end, np.int64)[..., None] - 1 - cur) // stride) * stride
    return np.minimum(steps, last_inside)


def audio_window(end_sample: int, n_samples: int) -> tuple[int, int]:
    """``(lo, hi)``: the ``n_samples`` samples ``[end_sample - n_samples, end_sample)``."""
    return end_sample - n_samples, end_sample


def cut_window(
    lo: int, hi: int, valid_lo: int, valid_hi: int
) -> tuple[tuple[int, int], tuple[int, int]]:
    """Where the valid part of window ``[lo, hi)`` lies.

    Returns:
        ``((read_lo, read_hi), (out_lo, out_hi))``: read samples ``[read_lo, read_hi)``
        (inside ``[valid_lo, valid_hi)``) and place them at ``[out_lo, out_hi)`` of a
        zero-filled window of ``hi - lo`` samples. An empty read has ``read_lo == read_hi``.
    """
    read_lo = min(max(lo, valid_lo), valid_hi)
    read_hi = max(min(hi, valid_hi), read_lo)
    return (read_lo, read_hi), (read_lo - lo, read_hi - lo)


def val_mask(n_episodes: int, val_ratio: float, seed: int = 0) -> np.ndarray:
    """``(n_episodes,) bool`` episodes held out for validation.

    The same draw as UMI's/ManiWAV's ``get_val_mask`` (so a seed selects the same
    episodes there and here): at least one validation and one training episode when
    ``val_ratio > 0`` and there are two or more episodes.
    """
    if not 0.0 <= val_ratio < 1.0:
        raise ConfigError(f"val_ratio must be in [0, 1), got {val_ratio}")
    mask = np.zeros(n_episodes, dtype=bool)
    if val_ratio <= 0 or n_episodes < 2:
        return mask
    n_val = min(max(1, round(n_episodes * val_ratio)), n_episodes - 1)
    rng = np.random.default_rng(seed=seed)
    mask[rng.choice(n_episodes, size=n_val, replace=False)] = True
    return mask
