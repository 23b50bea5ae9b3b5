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

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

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


@dataclass(frozen=True)
class NoiseReduceConfig:
    """Parameters of ``noisereduce.reduce_noise`` (its defaults; non-stationary as in the paper).

    Attributes:
        stationary: stationary gating instead of the paper's non-stationary one.
        prop_decrease: how much of the noise to remove, 0..1.
        time_constant_s: the non-stationary noise floor's time constant.
        freq_mask_smooth_hz, time_mask_smooth_ms: smoothing of the gating mask.
        n_fft: STFT size in samples.
    """

    stationary: bool = False
    prop_decrease: float = 1.0
    time_constant_s: float = 2.0
    freq_mask_smooth_hz: float = 500.0
    time_mask_smooth_ms: float = 50.0
    n_fft: int = 1024

    def __post_init__(self) -> None:
        if not 0.0 <= self.prop_decrease <= 1.0:
            raise ConfigError(f"prop_decrease must be in [0, 1], got {self.prop_decrease}")
        if self.time_constant_s <= 0 or self.n_fft < 16:
            raise ConfigError("time_constant_s must be positive and n_fft at least 16")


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


@dataclass(frozen=True)
class BaselineConfig:
    """Which baselines to apply after mixing: noise reduction first, then masking.

    Attributes:
        mask_below_hz: cutoff of :func:`mask_below_hz`, ``None`` for no masking.
        noise_reduce: parameters of :func:`reduce_noise`, ``None`` for none.
    """

    mask_below_hz: float | None = None
    noise_reduce: NoiseReduceConfig | None = None

    @property
    def is_identity(self) -> bool:
        return self.mask_below_hz is None and self.noise_reduce is None

    def __call__(self, audio: np.ndarray, sample_rate_hz: int) -> np.ndarray:
        """Apply the configured baselines: ``(n,)``/``(n, c)`` in, float32 of that shape out."""
        out = np.asarray(audio, dtype=np.float32)
        if self.noise_reduce is not None:
            out = reduce_noise(out, sample_rate_hz, self.noise_reduce)
        if self.mask_below_hz is not None:
            out = mask_below_hz(out, sample_rate_hz, self.mask_below_hz)
        return out

    def describe(self) -> dict[str, Any]:
        return {
            "mask_below_hz": self.mask_below_hz,
            "noise_reduce": asdict(self.noise_reduce) if self.noise_reduce else None,
        }

    @classmethod
    def from_dict(cls, doc: dict[str, Any] | None) -> BaselineConfig:
        doc = doc or {}
        nr = doc.get("noise_reduce")
        return cls(
            mask_below_hz=doc.get("mask_below_hz"),
            noise_reduce=NoiseReduceConfig(**nr) if nr else None,
        )
