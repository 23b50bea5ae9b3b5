"""The training audio features: log-mel spectrograms of the contact mic, as ManiWAV uses.

This is *the* feature code: the torch adapter (training) and the report (figures) both
call :func:`log_mel`, so what a user looks at is exactly what the model sees.

Pipeline (the paper's parameters, ``LogMelParams`` defaults):

1. resample to 16 kHz with soxr (``HQ``; skipped when the input already is 16 kHz);
2. power mel spectrogram with librosa: ``n_fft = win_length = 400`` (25 ms), ``hop = 160``
   (10 ms), Hann window, centred frames (frame ``k`` is centred on sample ``k * hop``, so
   ``n_frames = 1 + n_samples_16k // hop``), 64 Slaney-normalised mel bands 0-8 kHz;
3. ``10 * log10(max(power, 1e-10))`` in dB relative to 1.0 (a fixed reference, never the
   clip's own maximum, so that loudness survives and every window is scaled the same);
4. clip to ``[min_db, max_db] = [-100, +30] dB`` and map linearly to ``[-1, 1]``.

Why these constants: with this filterbank full-scale white noise sits near 0 dB, a
full-scale sine or square wave peaks at +22 to +25 dB, so +30 dB is above anything a
signal within [-1, 1] produces in practice; -100 dB is the ``1e-10`` floor, which is where
digital silence lands (it maps to exactly -1).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import librosa
import numpy as np
import soxr

from .errors import ConfigError


@dataclass(frozen=True)
class LogMelParams:
    """Parameters of the model's audio features (defaults: the ManiWAV paper).

    Attributes:
        sample_rate_hz: the rate features are computed at (input is resampled to it).
        n_fft: FFT size in samples at ``sample_rate_hz``.
        win_length: analysis window in samples (Hann).
        hop_length: frame step in samples (160 = 10 ms at 16 kHz).
        n_mels: mel bands.
        f_min_hz, f_max_hz: band edges of the filterbank (``f_max_hz`` None = Nyquist).
        amin: power floor before the log (``1e-10`` = -100 dB).
        min_db, max_db: the dB range mapped to ``[-1, 1]``; values outside are clipped.
        resample_quality: soxr quality (``"HQ"``).
    """

    sample_rate_hz: int = 16_000
    n_fft: int = 400
    win_length: int = 400
    hop_length: int = 160
    n_mels: int = 64
    f_min_hz: float = 0.0
    f_max_hz: float | None = None
    amin: float = 1e-10
    min_db: float = -100.0
    max_db: float = 30.0
    resample_quality: str = "HQ"

    def __post_init__(self) -> None:
        if self.win_length > self.n_fft or self.hop_length <= 0 or self.n_mels <= 0:
            raise ConfigError(
                f"invalid log-mel parameters: n_fft={self.n_fft} win_length={self.win_length} "
                f"hop_length={self.hop_length} n_mels={self.n_mels}"
            )
        if not self.max_db > self.min_db:
            raise ConfigError(f"max_db ({self.max_db}) must exceed min_db ({self.min_db})")

    @property
    def hop_s(self) -> float:
        """Seconds between frames (0.01 s)."""
        return self.hop_length / self.sample_rate_hz

    def n_frames(self, n_samples_model_rate: int) -> int:
        """Frames of a clip of ``n_samples_model_rate`` samples at ``sample_rate_hz``."""
        return 1 + n_samples_model_rate // self.hop_length


DEFAULT_PARAMS = LogMelParams()


def _check_mono(audio: np.ndarray) -> np.ndarray:
    audio = np.asarray(audio)
    if audio.ndim != 1:
        raise ConfigError(f"log_mel expects mono audio of shape (n,), got {audio.shape}")
    audio = audio.astype(np.float32, copy=False)
    if not np.isfinite(audio).all():
        raise ConfigError("audio contains NaN or infinite samples")
    return audio


def resample_to_model_rate(
    audio: np.ndarray, sample_rate_hz: int, params: LogMelParams = DEFAULT_PARAMS
) -> np.ndarray:
    """``(n,) float32`` audio at ``sample_rate_hz`` -> ``(m,) float32`` at the model rate (soxr)."""
    audio = _check_mono(audio)
    if sample_rate_hz <= 0:
        raise ConfigError(f"invalid sample rate {sample_rate_hz} Hz")
    if sample_rate_hz == params.sample_rate_hz or len(audio) == 0:
        return audio
    out = soxr.resample(
        audio, sample_rate_hz, params.sample_rate_hz, quality=params.resample_quality
    )
    return np.asarray(out, np.float32)


def mel_power_db(
    audio: np.ndarray, sample_rate_hz: int, params: LogMelParams = DEFAULT_PARAMS
) -> np.ndarray:
    """Unscaled log-mel power: ``(n,) float32`` audio -> ``(n_mels, n_frames) float32`` in dB
    (re 1.0, floored at ``10 * log10(amin)``, not clipped to ``max_db``)."""
    y = resample_to_model_rate(audio, sample_rate_hz, params)
    if len(y) == 0:
        return np.full((params.n_mels, 1), 10.0 * np.log10(params.amin), np.float32)
    with warnings.catch_warnings():
        # librosa warns when a clip is shorter than n_fft; centred zero padding is exactly
        # what a short window should get, so the warning says nothing here
        warnings.simplefilter("ignore", UserWarning)
        power = _mel_power(y, params)
    return (10.0 * np.log10(np.maximum(power, params.amin))).astype(np.float32)


def _mel_power(y: np.ndarray, params: LogMelParams) -> np.ndarray:
    return librosa.feature.melspectrogram(  # type: ignore[no-any-return]
        y=y,
        sr=params.sample_rate_hz,
        n_fft=params.n_fft,
        win_length=params.win_length,
        hop_length=params.hop_length,
        window="hann",
        center=True,
        pad_mode="constant",
        power=2.0,
        n_mels=params.n_mels,
        fmin=params.f_min_hz,
        fmax=params.f_max_hz,
    )


def scale_db(db: np.ndarray, params: LogMelParams = DEFAULT_PARAMS) -> np.ndarray:
    """Map dB to the model's ``[-1, 1]``: ``min_db -> -1``, ``max_db -> +1``, linear, clipped."""
    span = params.max_db - params.min_db
    scaled = 2.0 * (np.clip(db, params.min_db, params.max_db) - params.min_db) / span - 1.0
    return scaled.astype(np.float32)


def unscale_db(scaled: np.ndarray, params: LogMelParams = DEFAULT_PARAMS) -> np.ndarray:
    """Inverse of :func:`scale_db` (within the clipped range): ``[-1, 1]`` -> dB."""
    span = params.max_db - params.min_db
    return (np.asarray(scaled, np.float32) + 1.0) / 2.0 * span + params.min_db


def log_mel(
    audio: np.ndarray, sample_rate_hz: int, params: LogMelParams = DEFAULT_PARAMS
) -> np.ndarray:
    """The model's audio features.

    Args:
        audio: ``(n,) float32`` mono samples in [-1, 1] (the contact mic, channel 0).
        sample_rate_hz: rate of ``audio`` (48 kHz from the GoPro; any rate is resampled).
        params: feature parameters; the defaults are the paper's.

    Returns:
        ``(n_mels, n_frames) float32`` in ``[-1, 1]``, ``n_frames = 1 + m // hop_length``
        where ``m`` is the length after resampling; frame ``k`` is centred at
        ``k * params.hop_s`` seconds after the first sample.

    Raises:
        ConfigError: when ``audio`` is not 1-D, holds NaN/inf, or the rate is not positive.
    """
    return scale_db(mel_power_db(audio, sample_rate_hz, params), params)


def frame_times_s(n_frames: int, params: LogMelParams = DEFAULT_PARAMS) -> np.ndarray:
    """``(n_frames,) float64`` centre time of each feature frame, from the clip's first sample."""
    return np.arange(n_frames, dtype=np.float64) * params.hop_s


def mel_band_edges_hz(params: LogMelParams = DEFAULT_PARAMS) -> np.ndarray:
    """``(n_mels + 2,) float64`` mel filter corner frequencies, for axis labels."""
    f_max = params.f_max_hz if params.f_max_hz is not None else params.sample_rate_hz / 2
    return np.asarray(librosa.mel_frequencies(params.n_mels + 2, fmin=params.f_min_hz, fmax=f_max))
