"""The paper's two alternatives to noise augmentation, as deterministic transforms.

- Noise masking: remove everything below 500 Hz (the UR5's control frequency), so robot
  motor noise, which sits there, never reaches the model (:func:`mask_below_hz`).
- Noise reduction: Sainburg's non-stationary spectral gating, the ``noisereduce`` package
  (:func:`reduce_noise`); the paper applied it at test time.

Both map ``(n,)`` or ``(n, channels)`` float audio to float32 of the same shape, use no
randomness and run per window, so ``augment`` and ``export`` can apply them to train a
policy for each ablation. :class:`BaselineConfig` bundles them as one callable.
"""

from __future__ import annotations

import numpy as np

from maniwav_data.config.augment import BaselineConfig, NoiseReduceConfig
from maniwav_data.errors import ConfigError, InputError

from .mixer import as_2d_float


def mask_below_hz(
    audio: np.ndarray,
    sample_rate_hz: int,
    cutoff_hz: float = 500.0,
    n_fft: int = 2048,
) -> np.ndarray:
    """Remove all content below ``cutoff_hz`` (DC included), each channel separately.

    The rows of a short-time spectrum (Hann window of ``n_fft`` samples, 75 % overlap)
    below the cutoff are set to zero and the signal is resynthesised by overlap-add: what
    masking the low rows of a spectrogram does. Above the cutoff the signal is kept (the
    analysis/synthesis pair reconstructs exactly); a hum below it leaks less than -90 dB
    past it. A single FFT over the window would instead leak a hum that is not periodic in
    the window all over the spectrum. The signal is taken as silent beyond its ends, so
    within about ``n_fft / 2`` samples of either end the result is only approximate
    (``augment`` therefore masks whole episodes, not windows).

    Args:
        audio: ``(n,)`` or ``(n, channels)`` float.
        sample_rate_hz: the audio's rate.
        cutoff_hz: frequencies strictly below this are removed (default 500 Hz).
        n_fft: STFT frame length in samples (bin width ``sample_rate_hz / n_fft``).

    Returns:
        float32 of the input's shape.
    """
    from scipy import signal  # scipy.signal is slow to import; only this baseline needs it

    if not 0.0 < cutoff_hz < sample_rate_hz / 2:
        raise ConfigError(
            f"mask cutoff must be between 0 and {sample_rate_hz / 2:g} Hz, got {cutoff_hz:g} Hz"
        )
    a = as_2d_float(audio)
    n = a.shape[0]
    if n == 0:
        return np.zeros(np.shape(audio), np.float32)
    nperseg = min(n_fft, n)
    kw = {"fs": sample_rate_hz, "window": "hann", "nperseg": nperseg, "noverlap": 3 * nperseg // 4}
    freqs_hz, _, spec = signal.stft(a.T.astype(np.float64), **kw)
    spec[:, freqs_hz < cutoff_hz, :] = 0.0
    _, y = signal.istft(spec, **kw)
    out = np.zeros((n, a.shape[1]), np.float32)
    m = min(n, y.shape[-1])
    out[:m] = y[:, :m].T
    return out[:, 0] if np.ndim(audio) == 1 else out


def reduce_noise(
    audio: np.ndarray, sample_rate_hz: int, config: NoiseReduceConfig | None = None
) -> np.ndarray:
    """Spectral-gating noise reduction (``noisereduce``), each channel separately.

    Args:
        audio: ``(n,)`` or ``(n, channels)`` float.

    Returns:
        float32 of the input's shape.
    """
    import noisereduce  # imported here: it pulls in joblib and tqdm, which most calls skip

    cfg = config or NoiseReduceConfig()
    a = as_2d_float(audio)
    if a.shape[0] < cfg.n_fft:
        raise InputError(
            f"noise reduction needs at least n_fft={cfg.n_fft} samples, got {a.shape[0]}"
        )
    try:
        out = noisereduce.reduce_noise(
            y=a.T.astype(np.float64),
            sr=sample_rate_hz,
            stationary=cfg.stationary,
            prop_decrease=cfg.prop_decrease,
            time_constant_s=cfg.time_constant_s,
            freq_mask_smooth_hz=cfg.freq_mask_smooth_hz,
            time_mask_smooth_ms=cfg.time_mask_smooth_ms,
            n_fft=cfg.n_fft,
            n_jobs=1,
        )
    except ValueError as err:  # its parameter checks (smoothing finer than one bin...)
        raise ConfigError(f"noise reduction: {err}") from err
    out = np.asarray(out, dtype=np.float32).reshape(a.shape[1], a.shape[0]).T
    out = np.ascontiguousarray(out)
    return out[:, 0] if np.ndim(audio) == 1 else out


def apply_baselines(config: BaselineConfig, audio: np.ndarray, sample_rate_hz: int) -> np.ndarray:
    """Apply ``config``'s baselines, noise reduction first, then masking: ``(n,)``/``(n, c)``
    in, float32 of that shape out."""
    out = np.asarray(audio, dtype=np.float32)
    if config.noise_reduce is not None:
        out = reduce_noise(out, sample_rate_hz, config.noise_reduce)
    if config.mask_below_hz is not None:
        out = mask_below_hz(out, sample_rate_hz, config.mask_below_hz)
    return out
