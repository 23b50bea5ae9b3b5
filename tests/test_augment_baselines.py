"""The paper's baselines on real recordings: noise masking below 500 Hz and noisereduce."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from maniwav_data.augment import (
    BaselineConfig,
    NoiseReduceConfig,
    apply_baselines,
    mask_below_hz,
    reduce_noise,
)
from maniwav_data.errors import ConfigError, InputError

RATE = 48_000


@pytest.fixture(scope="module")
def tap(fixtures_dir: Path) -> np.ndarray:
    x, rate = sf.read(fixtures_dir / "noise" / "contact" / "tap.wav", dtype="float32")
    assert rate == RATE
    return x


def test_masking_removes_a_hum_below_the_cutoff_and_keeps_content_above_it(tap: np.ndarray):
    n = 2 * RATE
    t = np.arange(n) / RATE
    hum = 0.2 * np.sin(2 * np.pi * 120 * t + 0.7)  # motor-like, not periodic in the window
    high = 0.3 * np.sin(2 * np.pi * 2000 * t + 0.3) + 0.1 * np.sin(2 * np.pi * 7100 * t)
    contact = np.resize(tap, n)
    x = (hum + high + contact).astype(np.float32)
    y = mask_below_hz(x, RATE, 500.0)
    assert y.dtype == np.float32 and y.shape == x.shape
    inner = slice(2048, n - 2048)  # the STFT treats the signal as silent beyond its ends
    # masking is linear: the hum goes (below -90 dB), the tones above 500 Hz stay exactly
    np.testing.assert_allclose(mask_below_hz(hum.astype(np.float32), RATE)[inner], 0, atol=1e-5)
    np.testing.assert_allclose(
        mask_below_hz(high.astype(np.float32), RATE)[inner], high[inner], atol=1e-5
    )
    np.testing.assert_allclose(
        y[inner], (high + mask_below_hz(contact.astype(np.float32), RATE))[inner], atol=2e-5
    )
    # on the real tap most energy is below 500 Hz: the mask takes it, the rest is kept
    spec_in = np.abs(np.fft.rfft(contact[inner]))
    spec_out = np.abs(np.fft.rfft(mask_below_hz(contact.astype(np.float32), RATE)[inner]))
    f = np.fft.rfftfreq(len(spec_in) * 2 - 2, 1.0 / RATE)[: len(spec_in)]
    assert spec_out[f < 300].sum() < 0.02 * spec_in[f < 300].sum()
    band = (f > 1000) & (f < 20000)
    assert abs(spec_out[band].sum() / spec_in[band].sum() - 1) < 0.02
    # near the ends (where the signal is taken as continuing in silence) the error stays
    # a fraction of the signal
    assert np.max(np.abs(y - (high + mask_below_hz(contact.astype(np.float32), RATE)))) < (
        0.2 * np.max(np.abs(x))
    )


def test_masking_works_per_channel(tap: np.ndarray):
    stereo = np.stack([tap, tap[::-1]], axis=1)
    y = mask_below_hz(stereo, RATE, 500.0)
    np.testing.assert_allclose(y[:, 0], mask_below_hz(tap, RATE, 500.0), atol=1e-6)
    np.testing.assert_allclose(y[:, 1], mask_below_hz(tap[::-1].copy(), RATE, 500.0), atol=1e-6)
    with pytest.raises(ConfigError, match="between 0 and 24000"):
        mask_below_hz(tap, RATE, 30_000.0)


def test_noise_reduction_suppresses_stationary_noise_between_taps(tap: np.ndarray):
    # taps once a second on a steady hiss: the gaps hold only noise
    n = 3 * RATE
    signal = np.zeros(n, np.float32)
    for start in (RATE // 4, RATE + RATE // 4, 2 * RATE + RATE // 4):
        seg = tap[: min(len(tap), n - start)]
        signal[start : start + len(seg)] += seg
    hiss = 0.01 * np.random.default_rng(0).standard_normal(n).astype(np.float32)
    noisy = signal + hiss
    out = reduce_noise(noisy, RATE)
    assert out.dtype == np.float32 and out.shape == noisy.shape
    quiet = np.abs(signal) < 1e-4

    def db(x: np.ndarray) -> float:
        return 10 * np.log10(np.mean(x.astype(np.float64) ** 2))

    assert db(out[quiet]) < db(noisy[quiet]) - 6.0  # the hiss between taps is cut by > 6 dB
    assert reduce_noise(noisy, RATE).tobytes() == out.tobytes()  # deterministic
    two = reduce_noise(np.stack([noisy, noisy], axis=1), RATE)
    assert two.shape == (n, 2) and two[:, 0].tobytes() == out.tobytes()
    with pytest.raises(InputError, match="n_fft"):
        reduce_noise(noisy[:100], RATE)


def test_baseline_config_applies_noise_reduction_then_masking(tap: np.ndarray):
    x = np.resize(tap, RATE).astype(np.float32)
    cfg = BaselineConfig(mask_below_hz=500.0, noise_reduce=NoiseReduceConfig(prop_decrease=0.5))
    expected = mask_below_hz(reduce_noise(x, RATE, cfg.noise_reduce), RATE, 500.0)
    assert apply_baselines(cfg, x, RATE).tobytes() == expected.tobytes()
    assert BaselineConfig.from_dict(cfg.describe()) == cfg
    assert BaselineConfig().is_identity and not cfg.is_identity
    with pytest.raises(ConfigError):
        NoiseReduceConfig(prop_decrease=2.0)
