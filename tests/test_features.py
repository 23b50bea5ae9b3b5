"""The training audio features: shapes, scaling, and agreement with a plain numpy STFT."""

from __future__ import annotations

import numpy as np
import pytest
import soundfile as sf

from maniwav_data.errors import ConfigError
from maniwav_data.features import (
    DEFAULT_PARAMS,
    LogMelParams,
    frame_times_s,
    log_mel,
    mel_band_edges_hz,
    mel_power_db,
    resample_to_model_rate,
    scale_db,
    unscale_db,
)


def _tone(freq_hz: float, seconds: float, rate_hz: int, amp: float = 0.5) -> np.ndarray:
    t = np.arange(int(seconds * rate_hz)) / rate_hz
    return (amp * np.sin(2 * np.pi * freq_hz * t)).astype(np.float32)


def test_shape_dtype_and_range_follow_the_paper_parameters() -> None:
    audio = np.random.default_rng(0).uniform(-1, 1, 48_000 * 2).astype(np.float32)
    feats = log_mel(audio, 48_000)
    # 2 s at 16 kHz = 32000 samples; centred frames at hop 160 -> 1 + 32000 // 160
    assert feats.shape == (64, 201)
    assert feats.dtype == np.float32
    assert feats.min() >= -1.0 and feats.max() <= 1.0
    assert DEFAULT_PARAMS.n_mels == 64 and DEFAULT_PARAMS.hop_s == pytest.approx(0.01)


def test_digital_silence_maps_to_minus_one() -> None:
    feats = log_mel(np.zeros(48_000, np.float32), 48_000)
    assert np.all(feats == -1.0)
    assert log_mel(np.zeros(0, np.float32), 48_000).shape == (64, 1)


def test_tone_energy_lands_in_its_mel_band() -> None:
    freq = 1_000.0
    feats = log_mel(_tone(freq, 1.0, 48_000), 48_000)
    edges = mel_band_edges_hz()
    centres = edges[1:-1]
    loudest = int(np.argmax(feats[:, 20:-20].mean(axis=1)))
    assert abs(centres[loudest] - freq) < (edges[loudest + 2] - edges[loudest]) / 2
    # louder input -> larger feature, the fixed dB reference keeps loudness
    quiet = log_mel(_tone(freq, 1.0, 48_000, amp=0.05), 48_000)
    assert feats[loudest, 50] - quiet[loudest, 50] == pytest.approx(20 / 130 * 2, abs=0.01)


def test_matches_an_independent_numpy_stft() -> None:
    """Parameters (n_fft, win, hop, centring, dB reference) checked against plain numpy."""
    import librosa

    rng = np.random.default_rng(1)
    y = rng.normal(0, 0.1, 16_000).astype(np.float32)
    p = DEFAULT_PARAMS
    padded = np.pad(y, (p.n_fft // 2, p.n_fft // 2))
    window = 0.5 - 0.5 * np.cos(2 * np.pi * np.arange(p.n_fft) / p.n_fft)  # periodic Hann
    n_frames = 1 + len(y) // p.hop_length
    frames = np.stack(
        [padded[k * p.hop_length : k * p.hop_length + p.n_fft] for k in range(n_frames)]
    )
    power = np.abs(np.fft.rfft(frames * window, axis=1)) ** 2  # (n_frames, 201)
    fb = librosa.filters.mel(sr=16_000, n_fft=400, n_mels=64)  # (64, 201), Slaney
    db = 10 * np.log10(np.maximum(fb @ power.T, 1e-10))
    expected = np.clip((db + 100.0) / 130.0 * 2.0 - 1.0, -1, 1)
    got = log_mel(y, 16_000)
    assert got.shape == expected.shape
    np.testing.assert_allclose(got, expected, atol=2e-4)


def test_48k_input_is_resampled_like_16k_input() -> None:
    rng = np.random.default_rng(2)
    # band-limited noise (below 6 kHz) so resampling loses nothing the features see
    white = rng.normal(0, 0.2, 48_000).astype(np.float32)
    spec = np.fft.rfft(white)
    spec[np.fft.rfftfreq(len(white), 1 / 48_000) > 6_000] = 0
    band = np.fft.irfft(spec, len(white)).astype(np.float32)
    at_16k = band[::3].copy()  # exact decimation of a signal with no energy above 8 kHz
    a = log_mel(band, 48_000)
    b = log_mel(at_16k, 16_000)
    assert a.shape == b.shape
    assert np.median(np.abs(a[:, 5:-5] - b[:, 5:-5])) < 0.01
    assert len(resample_to_model_rate(band, 48_000)) == 16_000


def test_real_recording_features(gopro_dir) -> None:
    """A real clip's audio (decoded from the HERO7 fixture through ingest) is in range and
    varies: not clipped flat at either end."""
    import tempfile

    from maniwav_data import Workspace, ingest

    with tempfile.TemporaryDirectory() as tmp:
        ingest([gopro_dir / "hero7.mp4"], tmp, workers=1)
        ws = Workspace.open(tmp)
        rec = ws.recordings()[0]
        audio = ws.read_audio(rec.recording_id, 0, 3 * rec.sample_rate_hz)[:, 0]
    feats = log_mel(audio, rec.sample_rate_hz)
    assert feats.shape == (64, 1 + 48_000 // 160)
    assert -1.0 < np.median(feats) < 1.0
    assert feats.std() > 0.05
    assert (feats == 1.0).mean() < 0.001


def test_wav_round_trip_rate(tmp_path) -> None:
    """A 44.1 kHz file (the reference pipeline's wrong rate) still yields 10 ms frames."""
    tone = _tone(500.0, 1.0, 44_100)
    sf.write(tmp_path / "t.wav", tone, 44_100)
    data, rate = sf.read(tmp_path / "t.wav", dtype="float32")
    feats = log_mel(data, rate)
    assert feats.shape == (64, 101)
    assert frame_times_s(feats.shape[1])[-1] == pytest.approx(1.0)


def test_scale_round_trip_and_clipping() -> None:
    db = np.array([-200.0, -100.0, -35.0, 30.0, 99.0], np.float32)
    scaled = scale_db(db)
    np.testing.assert_allclose(scaled, [-1.0, -1.0, 0.0, 1.0, 1.0], atol=1e-6)
    np.testing.assert_allclose(unscale_db(scaled[1:4]), db[1:4], atol=1e-4)
    assert mel_power_db(_tone(1000, 0.5, 16_000, amp=1.0), 16_000).max() < DEFAULT_PARAMS.max_db


def test_bad_input_is_refused() -> None:
    with pytest.raises(ConfigError):
        log_mel(np.zeros((10, 2), np.float32), 48_000)
    with pytest.raises(ConfigError):
        log_mel(np.array([0.0, np.nan], np.float32), 48_000)
    with pytest.raises(ConfigError):
        log_mel(np.zeros(10, np.float32), 0)
    with pytest.raises(ConfigError):
        LogMelParams(win_length=500)
    with pytest.raises(ConfigError):
        LogMelParams(min_db=0.0, max_db=-10.0)
