"""The training audio features: shapes, scaling, and agreement with a plain numpy STFT."""

from __future__ import annotations

import numpy as np
import pytest
import soundfile as sf

from maniwav_data.errors import ConfigError
from maniwav_data.media.features import (
    DEFAULT_PARAMS,
    AstConfig,
    LogMelConfig,
    ast_features,
    frame_times_s,
    kaldi_fbank,
    log_mel,
    mel_band_edges_hz,
    mel_power_db,
    resample_to_model_rate,
    scale_db,
    sinc_resample,
    sinc_resample_kernel,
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
        LogMelConfig(win_length=500)
    with pytest.raises(ConfigError):
        LogMelConfig(min_db=0.0, max_db=-10.0)


# ---- ManiWAV's AST chain ---------------------------------------------------------------------


def _windows_16k() -> list[np.ndarray]:
    rng = np.random.default_rng(3)
    return [
        rng.normal(0, 0.1, 32_000).astype(np.float32),  # 2 s: 198 frames, padded to 200
        rng.normal(0, 1e-3, 20_000).astype(np.float32),  # short: 123 frames
        rng.normal(0, 0.5, 40_000).astype(np.float32),  # long: cut to 200 frames
        np.zeros(32_000, np.float32),  # silence: every band at the log floor
        _tone(1_000.0, 2.0, 16_000),
    ]


def test_kaldi_fbank_equals_ast_feature_extractor() -> None:
    """The fbank equals transformers' ASTFeatureExtractor (ManiWAV's settings) on the same
    16 kHz input, within 1e-5."""
    transformers = pytest.importorskip("transformers")
    extractor = transformers.ASTFeatureExtractor(
        num_mel_bins=64, max_length=200, do_normalize=False
    )
    for y in _windows_16k():
        expected = extractor(y, sampling_rate=16_000, return_tensors="np")["input_values"][0]
        got = kaldi_fbank(y)
        assert got.shape == expected.shape == (200, 64)
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-5)
    # a batch through the extractor, as ManiWAV's encoder calls it
    batch = np.stack([_windows_16k()[0], _windows_16k()[4]])
    expected = extractor(batch, sampling_rate=16_000, return_tensors="np")["input_values"]
    np.testing.assert_allclose(np.stack([kaldi_fbank(y) for y in batch]), expected, atol=1e-5)


def test_ast_features_scale_with_the_spectrogram_range() -> None:
    """ManiWAV's min-max scaling (its config defaults -16.0 and 10.6) on the fbank of the
    resampled window; the zero rows padding 198 frames to 200 are scaled too, as theirs."""
    y48 = np.random.default_rng(4).normal(0, 0.1, 96_000).astype(np.float32)
    fbank = kaldi_fbank(sinc_resample(y48, 48_000, 16_000))
    feats = ast_features(y48, 48_000)
    assert feats.shape == (200, 64) and feats.dtype == np.float32
    np.testing.assert_allclose(feats, (fbank + 16.0) / 26.6 * 2 - 1, atol=1e-6)
    np.testing.assert_allclose(feats[198:], 16.0 / 26.6 * 2 - 1, atol=1e-6)
    own = AstConfig(spec_min=float(fbank.min()), spec_max=float(fbank.max()))
    scaled = ast_features(y48, 48_000, own)
    assert scaled.min() == pytest.approx(-1.0) and scaled.max() == pytest.approx(1.0)
    np.testing.assert_array_equal(ast_features(y48, 48_000, scale=False), fbank)
    with pytest.raises(ConfigError):
        AstConfig(spec_min=1.0, spec_max=1.0)


def test_sinc_resampler_passes_the_band_and_keeps_torchaudio_lengths() -> None:
    """Resample(48000, 16000)'s length rule (ceil(n / 3)) and a 1 kHz tone through the
    windowed-sinc filter: the same tone at 16 kHz, away from the zero-padded edges."""
    tone = _tone(1_000.0, 1.0, 48_000)
    out = sinc_resample(tone, 48_000, 16_000)
    assert len(out) == 16_000 and out.dtype == np.float32
    np.testing.assert_allclose(out[100:-100], tone[::3][100:-100], atol=2e-3)
    assert [len(sinc_resample(np.ones(n, np.float32), 48_000, 16_000)) for n in (1, 2, 3, 4)] == [
        1,
        1,
        1,
        2,
    ]
    # a tone above the new Nyquist is removed, not aliased
    assert (
        np.abs(sinc_resample(_tone(10_000.0, 1.0, 48_000), 48_000, 16_000)[100:-100]).max() < 0.01
    )
    kernel, width = sinc_resample_kernel(48_000, 16_000)
    assert kernel.shape == (1, 2 * width + 3) and width == 19


MANIWAV_CHAIN = r"""
import sys
import numpy as np, torch, torchaudio
from transformers import ASTFeatureExtractor
windows = np.load(sys.argv[1])  # (B, 96000) float32 at 48 kHz
# maniwav_obs_encoder.py, audio_encoder_cfg.model_name == 'ast', norm_spec defaults
resample = torchaudio.transforms.Resample(orig_freq=48000, new_freq=16000)
extractor = ASTFeatureExtractor(num_mel_bins=64, max_length=200, do_normalize=False)
audio = resample(torch.from_numpy(windows))
resampled = audio.cpu().numpy()
audio = extractor(resampled, sampling_rate=16000)["input_values"]
audio = (np.array(audio) - (-16.0)) / (10.6 - (-16.0))
audio = audio * 2 - 1
np.savez(sys.argv[2], resampled=resampled, features=np.array(audio, np.float32))
"""


def _real_48k_windows(fixtures_dir) -> np.ndarray:
    """``(3, 96000)`` 2 s windows of the real 48 kHz contact recordings in the fixtures (taps,
    rubbing), laid end to end; one starts with 0.5 s of silence, as an episode start does."""
    clips = []
    for f in sorted((fixtures_dir / "noise" / "contact").glob("*.wav")):
        data, rate = sf.read(f, dtype="float32", always_2d=True)
        if rate == 48_000:
            clips.append(data[:, 0])
    stream = np.concatenate(clips)
    assert len(stream) >= 96_000, "the fixtures hold less than 2 s of 48 kHz contact audio"
    silent_start = np.concatenate([np.zeros(24_000, np.float32), stream[:72_000]])
    return np.stack([stream[:96_000], stream[-96_000:], silent_start]).astype(np.float32)


def test_ast_chain_equals_maniwavs_torchaudio_chain(fixtures_dir, tmp_path) -> None:
    """The whole chain (resampler included) against ManiWAV's own, run with its stack:
    torch 2.9.1 + torchaudio 2.9.1 + transformers 4.37.2 (torchaudio present, so the
    extractor takes its torchaudio Kaldi path) in the venv named by MANIWAV_MANIWAV_PYTHON.
    """
    import os
    import subprocess

    python = os.environ.get("MANIWAV_MANIWAV_PYTHON")
    if not python:
        pytest.skip(
            "set MANIWAV_MANIWAV_PYTHON to a venv with torch/torchaudio 2.9.1 and "
            "transformers 4.37.2 (docs/torch.md)"
        )
    windows = _real_48k_windows(fixtures_dir)
    np.save(tmp_path / "w.npy", windows)
    script = tmp_path / "chain.py"
    script.write_text(MANIWAV_CHAIN)
    subprocess.run(
        [python, str(script), str(tmp_path / "w.npy"), str(tmp_path / "out.npz")],
        check=True,
        capture_output=True,
        timeout=600,
    )
    ref = np.load(tmp_path / "out.npz")
    for k, w in enumerate(windows):
        np.testing.assert_allclose(
            sinc_resample(w, 48_000, 16_000), ref["resampled"][k], rtol=0, atol=1e-6
        )
        got = ast_features(w, 48_000)
        assert got.shape == ref["features"][k].shape == (200, 64)
        np.testing.assert_allclose(got, ref["features"][k], rtol=0, atol=1e-4)
