"""The sampler's index math against a plain loop transcription of ManiWAV's SequenceSampler.

The reference slices arrays; slicing an array whose value is its own frame index gives the
frame indices it reads, which is what these tests compare.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("torch")

from maniwav_data.errors import ConfigError, InputError
from maniwav_data.torch.sampler import (
    SamplerConfig,
    action_steps,
    build_sample_index,
    cut_window,
    episode_bounds,
    image_steps,
    lowdim_steps,
    val_mask,
)


def _reference(episode_ends, mask, h_obs, s_obs, h_act, s_act, action_padding):
    """ManiWAV's SequenceSampler (images, low-dim with latency 0, actions) as loops."""
    frames = np.arange(int(episode_ends[-1]))
    out = []
    for i in range(len(episode_ends)):
        if not mask[i]:
            continue
        start = 0 if i == 0 else int(episode_ends[i - 1])
        end = int(episode_ends[i])
        for cur in range(start, end):
            if not action_padding and end < cur + (h_act - 1) * s_act + 1:
                continue
            num_valid = min(h_obs, (cur - start) // s_obs + 1)
            slice_start = cur - (num_valid - 1) * s_obs
            img = frames[slice_start : cur + 1 : s_obs]
            if len(img) < h_obs:
                img = np.concatenate([np.repeat(img[:1], h_obs - len(img)), img])
            low = np.array([cur - k * s_obs for k in range(h_obs)])[::-1]
            low = np.clip(low, start, end - 1)
            slice_end = min(end, cur + (h_act - 1) * s_act + 1)
            act = frames[cur:slice_end:s_act]
            if len(act) < h_act:
                act = np.concatenate([act, np.repeat(act[-1:], h_act - len(act))])
            out.append((cur, start, end, img, low, act))
    return out


@pytest.mark.parametrize(
    ("h_obs", "s_obs", "h_act", "s_act", "padding"),
    [(2, 3, 16, 3, False), (2, 3, 16, 3, True), (3, 2, 5, 1, False), (4, 5, 8, 4, True)],
)
def test_indices_match_the_reference_loops(h_obs, s_obs, h_act, s_act, padding) -> None:
    # episodes shorter than the action horizon, of one frame, and long ones
    ends = np.cumsum([60, 7, 1, 120, 46])
    mask = np.array([True, True, True, False, True])
    cfg = SamplerConfig(
        obs_horizon=h_obs,
        obs_stride=s_obs,
        action_horizon=h_act,
        action_stride=s_act,
        action_padding=padding,
    )
    index = build_sample_index(ends, mask, cfg)
    ref = _reference(ends, mask, h_obs, s_obs, h_act, s_act, padding)
    assert len(index) == len(ref) > 0
    np.testing.assert_array_equal(index[:, :3], np.array([r[:3] for r in ref]))
    cur, start, end = index[:, 0], index[:, 1], index[:, 2]
    np.testing.assert_array_equal(image_steps(cur, start, h_obs, s_obs), [r[3] for r in ref])
    np.testing.assert_array_equal(lowdim_steps(cur, start, end, h_obs, s_obs), [r[4] for r in ref])
    np.testing.assert_array_equal(action_steps(cur, end, h_act, s_act), [r[5] for r in ref])
    # the episode column names each row's episode
    bounds = episode_bounds(ends)
    np.testing.assert_array_equal(bounds[index[:, 3], 0], start)


def test_defaults_are_maniwav_and_padding_differs_for_images_and_poses() -> None:
    cfg = SamplerConfig()
    assert (cfg.obs_horizon, cfg.obs_stride, cfg.action_horizon, cfg.action_stride) == (2, 3, 16, 3)
    assert cfg.audio_window_samples(48_000) == 96_000
    # one frame into an episode starting at 100: images repeat the current frame,
    # poses are clipped to the episode's first frame, as the reference does
    assert image_steps(101, 100, 2, 3).tolist() == [101, 101]
    assert lowdim_steps(101, 100, 200, 2, 3).tolist() == [100, 101]
    assert image_steps(106, 100, 3, 3).tolist() == [100, 103, 106]
    assert action_steps(190, 200, 5, 3).tolist() == [190, 193, 196, 199, 199]
    # without padding the last anchor of a 200-frame episode is 200 - 45 - 1
    index = build_sample_index(np.array([200]), None, cfg)
    assert index[-1, 0] == 200 - 15 * 3 - 1 and len(index) == 155


def test_audio_window_cut() -> None:
    # window [90, 110) over valid audio [100, 200): 10 zeros, then samples 100..109
    assert cut_window(90, 110, 100, 200) == ((100, 110), (10, 20))
    assert cut_window(150, 170, 100, 200) == ((150, 170), (0, 20))
    assert cut_window(190, 210, 100, 200) == ((190, 200), (0, 10))
    (lo, hi), _ = cut_window(0, 50, 100, 200)
    assert lo == hi  # entirely before the episode: nothing to read


def test_val_mask_is_the_reference_draw() -> None:
    for n, ratio, seed in [(20, 0.05, 42), (7, 0.3, 1), (2, 0.9, 0)]:
        mask = val_mask(n, ratio, seed)
        n_val = min(max(1, round(n * ratio)), n - 1)
        expected = np.zeros(n, bool)
        expected[np.random.default_rng(seed).choice(n, size=n_val, replace=False)] = True
        np.testing.assert_array_equal(mask, expected)
        assert 1 <= mask.sum() <= n - 1
    assert not val_mask(5, 0.0).any() and not val_mask(1, 0.5).any()


def test_bad_configuration_is_refused() -> None:
    with pytest.raises(ConfigError):
        SamplerConfig(obs_stride=0)
    with pytest.raises(ConfigError):
        SamplerConfig(audio_window_s=0)
    with pytest.raises(ConfigError):
        SamplerConfig(pose_repr="delta")
    with pytest.raises(ConfigError):
        val_mask(4, 1.0)
    with pytest.raises(ConfigError):
        build_sample_index(np.array([10, 20]), np.array([True]), SamplerConfig())
    with pytest.raises(InputError):
        episode_bounds(np.array([10, 5]))
