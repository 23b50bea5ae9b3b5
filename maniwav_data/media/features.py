"""The training audio features: log-mel spectrograms of the contact mic, as ManiWAV uses.

This is *the* feature code: the torch adapter (training) and the report (figures) both
call :func:`log_mel`, so what a user looks at is exactly what the model sees.

Pipeline (the paper's parameters, ``LogMelConfig`` defaults):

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

import functools
import math
from dataclasses import dataclass

import numpy as np
import scipy.fft
import scipy.sparse

from maniwav_data.errors import ConfigError


@dataclass(frozen=True)
class LogMelConfig:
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


DEFAULT_PARAMS = LogMelConfig()


def _check_mono(audio: np.ndarray) -> np.ndarray:
    audio = np.asarray(audio)
    if audio.ndim != 1:
        raise ConfigError(f"log_mel expects mono audio of shape (n,), got {audio.shape}")
    audio = audio.astype(np.float32, copy=False)
    if not np.isfinite(audio).all():
        raise ConfigError("audio contains NaN or infinite samples")
    return audio


def resample_to_model_rate(
    audio: np.ndarray, sample_rate_hz: int, params: LogMelConfig = DEFAULT_PARAMS
) -> np.ndarray:
    """``(n,) float32`` audio at ``sample_rate_hz`` -> ``(m,) float32`` at the model rate (soxr)."""
    audio = _check_mono(audio)
    if sample_rate_hz <= 0:
        raise ConfigError(f"invalid sample rate {sample_rate_hz} Hz")
    if sample_rate_hz == params.sample_rate_hz or len(audio) == 0:
        return audio
    import soxr  # the log-mel's only; the AST chain and the training adapter need neither

    out = soxr.resample(
        audio, sample_rate_hz, params.sample_rate_hz, quality=params.resample_quality
    )
    return np.asarray(out, np.float32)


def mel_power_db(
    audio: np.ndarray, sample_rate_hz: int, params: LogMelConfig = DEFAULT_PARAMS
) -> np.ndarray:
    """Unscaled log-mel power: ``(n,) float32`` audio -> ``(n_mels, n_frames) float32`` in dB
    (re 1.0, floored at ``10 * log10(amin)``, not clipped to ``max_db``)."""
    y = resample_to_model_rate(audio, sample_rate_hz, params)
    if len(y) == 0:
        return np.full((params.n_mels, 1), 10.0 * np.log10(params.amin), np.float32)
    power = _mel_power(y, params)
    return (10.0 * np.log10(np.maximum(power, params.amin))).astype(np.float32)


@functools.lru_cache(maxsize=8)
def _stft_setup(params: LogMelConfig) -> tuple[np.ndarray, scipy.sparse.csr_matrix]:
    """``(n_fft,) float32`` window and ``(n_mels, 1 + n_fft // 2) float32`` sparse Slaney
    filterbank of ``params``, built once per process (rebuilding the filterbank on every
    call cost more than the transform itself)."""
    import librosa  # imported on use: the training adapter installs without it (ast, raw)

    window = librosa.filters.get_window("hann", params.win_length, fftbins=True)
    window = librosa.util.pad_center(window, size=params.n_fft).astype(np.float32)
    fb = librosa.filters.mel(
        sr=params.sample_rate_hz,
        n_fft=params.n_fft,
        n_mels=params.n_mels,
        fmin=params.f_min_hz,
        fmax=params.f_max_hz,
    ).astype(np.float32)
    window.setflags(write=False)
    # sparse: each bin lies in at most two triangles, so the dense product spends most of
    # its time on zeros (docs/performance.md, Training loader)
    return window, scipy.sparse.csr_matrix(fb)


def _mel_power(y: np.ndarray, params: LogMelConfig) -> np.ndarray:
    """``(n_mels, 1 + len(y) // hop) float32`` power mel spectrogram: what
    ``librosa.feature.melspectrogram(center=True, pad_mode="constant", window="hann")``
    computes, with the frames cut as a strided view and one batched ``rfft`` (librosa's
    per-call setup is most of its time on a 2 s window)."""
    window, fb = _stft_setup(params)
    half = params.n_fft // 2
    padded = np.pad(y, (half, half))
    frames = np.lib.stride_tricks.sliding_window_view(padded, params.n_fft)[:: params.hop_length]
    # scipy's pocketfft, not numpy's: several times faster on a freshly allocated block
    # (docs/performance.md, Training loader)
    spectrum = scipy.fft.rfft(frames * window, axis=1, overwrite_x=True)
    power = (spectrum.real**2 + spectrum.imag**2).astype(np.float32)
    return fb @ power.T


def scale_db(db: np.ndarray, params: LogMelConfig = DEFAULT_PARAMS) -> np.ndarray:
    """Map dB to the model's ``[-1, 1]``: ``min_db -> -1``, ``max_db -> +1``, linear, clipped."""
    span = params.max_db - params.min_db
    scaled = 2.0 * (np.clip(db, params.min_db, params.max_db) - params.min_db) / span - 1.0
    return scaled.astype(np.float32)


def unscale_db(scaled: np.ndarray, params: LogMelConfig = DEFAULT_PARAMS) -> np.ndarray:
    """Inverse of :func:`scale_db` (within the clipped range): ``[-1, 1]`` -> dB."""
    span = params.max_db - params.min_db
    return (np.asarray(scaled, np.float32) + 1.0) / 2.0 * span + params.min_db


def log_mel(
    audio: np.ndarray, sample_rate_hz: int, params: LogMelConfig = DEFAULT_PARAMS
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


def frame_times_s(n_frames: int, params: LogMelConfig = DEFAULT_PARAMS) -> np.ndarray:
    """``(n_frames,) float64`` centre time of each feature frame, from the clip's first sample."""
    return np.arange(n_frames, dtype=np.float64) * params.hop_s


def mel_band_edges_hz(params: LogMelConfig = DEFAULT_PARAMS) -> np.ndarray:
    """``(n_mels + 2,) float64`` mel filter corner frequencies, for axis labels."""
    import librosa

    f_max = params.f_max_hz if params.f_max_hz is not None else params.sample_rate_hz / 2
    return np.asarray(librosa.mel_frequencies(params.n_mels + 2, fmin=params.f_min_hz, fmax=f_max))


# ---- ManiWAV's model input: the AST chain ---------------------------------------------------


@dataclass(frozen=True)
class AstConfig:
    """ManiWAV's audio input to its AST encoder (``train_diffusion_unet_maniwav_workspace.yaml``,
    ``maniwav_obs_encoder.py`` in real-stanford/maniwav).

    The chain: ``torchaudio.transforms.Resample(48000, 16000)`` (windowed sinc, Hann,
    ``lowpass_filter_width = 6``, ``rolloff = 0.99``), then
    ``transformers.ASTFeatureExtractor(num_mel_bins=64, max_length=200, do_normalize=False)``
    (Kaldi fbank: per-frame DC removal, pre-emphasis 0.97, symmetric 400-sample Hann window
    in a 512-point FFT, hop 160, snip-edges framing, Kaldi mel scale 20 Hz to Nyquist,
    natural log floored at float32 epsilon, zero-padded or cut to ``max_length`` frames),
    then min-max scaling to ``[-1, 1]`` with the training set's spectrogram minimum and
    maximum (``spec_stats.pkl``; the config's defaults are ``-16.0`` and ``10.6``).

    Attributes:
        sample_rate_hz: rate of the fbank (the input is resampled to it).
        num_mel_bins: mel bands (ManiWAV: 64).
        max_length: frames the fbank is padded or cut to (ManiWAV: 200, 2 s).
        frame_length, hop_length, fft_length: Kaldi framing in samples at ``sample_rate_hz``.
        preemphasis: Kaldi's pre-emphasis coefficient.
        low_freq_hz: lowest mel band edge (Kaldi's default 20 Hz).
        spec_min, spec_max: the log-fbank range mapped to ``[-1, 1]`` (ManiWAV's defaults;
            ``ManiwavDataset.get_normalizer`` measures the training split's).
        lowpass_filter_width, rolloff: the resampler's (torchaudio's defaults).
    """

    sample_rate_hz: int = 16_000
    num_mel_bins: int = 64
    max_length: int = 200
    frame_length: int = 400
    hop_length: int = 160
    fft_length: int = 512
    preemphasis: float = 0.97
    low_freq_hz: float = 20.0
    spec_min: float = -16.0
    spec_max: float = 10.6
    lowpass_filter_width: int = 6
    rolloff: float = 0.99

    def __post_init__(self) -> None:
        if (
            self.frame_length > self.fft_length
            or self.hop_length <= 0
            or self.num_mel_bins <= 0
            or self.max_length <= 0
        ):
            raise ConfigError(
                f"invalid AST parameters: frame_length={self.frame_length} "
                f"fft_length={self.fft_length} hop_length={self.hop_length} "
                f"num_mel_bins={self.num_mel_bins} max_length={self.max_length}"
            )
        if not (math.isfinite(self.spec_min) and math.isfinite(self.spec_max)):
            raise ConfigError(f"spectrogram range must be finite: {self.spec_min}, {self.spec_max}")
        if not self.spec_max > self.spec_min:
            raise ConfigError(f"spec_max ({self.spec_max}) must exceed spec_min ({self.spec_min})")


DEFAULT_AST = AstConfig()
# the log floor of Kaldi's fbank and of ASTFeatureExtractor: float32 epsilon
_KALDI_LOG_FLOOR = float(np.finfo(np.float32).eps)


@functools.lru_cache(maxsize=8)
def sinc_resample_kernel(
    orig_hz: int, new_hz: int, lowpass_filter_width: int = 6, rolloff: float = 0.99
) -> tuple[np.ndarray, int]:
    """The polyphase kernel of ``torchaudio.transforms.Resample`` (``sinc_interp_hann``).

    A transcription of torchaudio's ``_get_sinc_resample_kernel``, computed in float64 and
    stored as float32 as torchaudio's transform does; built once per rate pair.

    Returns:
        ``((new, 2 * width + orig) float32, width)`` with ``orig``/``new`` the rates divided
        by their gcd: row ``p`` is the filter of output phase ``p``.
    """
    g = math.gcd(int(orig_hz), int(new_hz))
    orig, new = int(orig_hz) // g, int(new_hz) // g
    base = min(orig, new) * rolloff
    width = math.ceil(lowpass_filter_width * orig / base)
    idx = np.arange(-width, width + orig, dtype=np.float64) / orig
    t = (np.arange(0, -new, -1, dtype=np.float64)[:, None] / new + idx[None, :]) * base
    t = np.clip(t, -lowpass_filter_width, lowpass_filter_width)
    window = np.cos(t * math.pi / lowpass_filter_width / 2) ** 2
    t *= math.pi
    with np.errstate(invalid="ignore", divide="ignore"):
        kernel = np.where(t == 0, 1.0, np.sin(t) / np.where(t == 0, 1.0, t))
    kernel *= window * (base / orig)
    out = kernel.astype(np.float32)
    out.setflags(write=False)
    return out, width


@dataclass(frozen=True)
class _SincPlan:
    """``sinc_resample``'s kernel laid out for two matrix products per window.

    Torchaudio's strided conv1d computes output block ``j`` (``new`` samples, one per
    phase) from ``padded[orig * j : orig * j + taps]``. Viewing ``padded`` as rows of
    ``S = orig * group`` samples, the ``group`` blocks of row ``r`` read row ``r`` and the
    first ``taps - orig`` samples of row ``r + 1``: ``rows[:-1] @ top + rows[1:, :L] @
    bottom`` with banded matrices ``top (S, group * new)`` and ``bottom (L, group * new)``.
    Two contiguous products instead of the 14 narrow ones of a per-row-of-``orig`` loop
    (a third of its time); the result equals it to float64 rounding.
    """

    orig: int
    new: int
    width: int
    group: int
    top: np.ndarray
    bottom: np.ndarray


@functools.lru_cache(maxsize=8)
def _sinc_plan(orig_hz: int, new_hz: int, lowpass_filter_width: int, rolloff: float) -> _SincPlan:
    kernel, width = sinc_resample_kernel(orig_hz, new_hz, lowpass_filter_width, rolloff)
    g = math.gcd(int(orig_hz), int(new_hz))
    orig, new = int(orig_hz) // g, int(new_hz) // g
    taps = kernel.shape[1]
    spill = taps - orig  # samples a block reads past its own ``orig``: 2 * width
    group = max(1, -(-spill // orig))  # so that the spill stays within the next row
    row = orig * group
    band = np.zeros((row + spill, group * new), np.float64)
    k64 = kernel.astype(np.float64).T  # (taps, new)
    for b in range(group):
        band[orig * b : orig * b + taps, new * b : new * (b + 1)] = k64
    top, bottom = band[:row].copy(), band[row:].copy()
    top.setflags(write=False)
    bottom.setflags(write=False)
    return _SincPlan(orig, new, width, group, top, bottom)


def sinc_resample(
    audio: np.ndarray, orig_hz: int, new_hz: int, params: AstConfig = DEFAULT_AST
) -> np.ndarray:
    """``(n,) float32`` at ``orig_hz`` -> ``(ceil(n * new / orig),) float32`` at ``new_hz``,
    as ``torchaudio.transforms.Resample(orig_hz, new_hz)`` computes it: zero-pad ``width``
    before and ``width + orig`` after, correlate each output phase's kernel at stride
    ``orig``, interleave the phases, keep ``ceil(new * n / orig)`` samples (in float64;
    see :class:`_SincPlan` for how)."""
    audio = _check_mono(audio)
    if orig_hz <= 0 or new_hz <= 0:
        raise ConfigError(f"invalid sample rates {orig_hz} -> {new_hz} Hz")
    if orig_hz == new_hz:
        return audio
    plan = _sinc_plan(int(orig_hz), int(new_hz), params.lowpass_filter_width, params.rolloff)
    n = len(audio)
    n_blocks = n // plan.orig + 1  # torchaudio's (n + 2 width + orig - taps) // orig + 1
    row = plan.orig * plan.group
    n_rows = -(-n_blocks // plan.group)
    padded = np.empty((n_rows + 1) * row, np.float64)  # + 1 row: the last row's spill
    padded[: plan.width] = 0.0  # only the margins are zeroed: the audio overwrites the rest
    padded[plan.width : plan.width + n] = audio
    padded[plan.width + n :] = 0.0
    rows = padded.reshape(n_rows + 1, row)
    out = rows[:-1] @ plan.top
    out += rows[1:, : len(plan.bottom)] @ plan.bottom
    # each row of ``out`` is ``group`` blocks of ``new`` phases: torchaudio's interleaving
    return out.reshape(-1)[: math.ceil(plan.new * n / plan.orig)].astype(np.float32)


@functools.lru_cache(maxsize=8)
def kaldi_mel_filters(params: AstConfig = DEFAULT_AST) -> np.ndarray:
    """``(fft_length // 2 + 1, num_mel_bins) float64`` Kaldi mel filterbank, triangles in
    mel space (``1127 ln(1 + f / 700)``), ``low_freq_hz`` to Nyquist, the Nyquist bin zero:
    ``ASTFeatureExtractor``'s ``mel_filter_bank(..., mel_scale="kaldi",
    triangularize_in_mel_space=True)`` padded by one row, as it builds it."""
    n_bins = params.fft_length // 2

    def mel(f: np.ndarray | float) -> np.ndarray:
        return 1127.0 * np.log(1.0 + np.asarray(f, np.float64) / 700.0)

    edges = np.linspace(
        mel(params.low_freq_hz), mel(params.sample_rate_hz // 2), params.num_mel_bins + 2
    )
    bins = mel(params.sample_rate_hz / params.fft_length * np.arange(n_bins))
    slopes = edges[None, :] - bins[:, None]
    diff = np.diff(edges)
    down = -slopes[:, :-2] / diff[:-1]
    up = slopes[:, 2:] / diff[1:]
    filters = np.pad(np.maximum(0.0, np.minimum(down, up)), ((0, 1), (0, 0)))
    filters.setflags(write=False)
    return filters


@functools.lru_cache(maxsize=8)
def _symmetric_hann(n: int) -> np.ndarray:
    window = np.hanning(n)
    window.setflags(write=False)
    return window


@functools.lru_cache(maxsize=8)
def _kaldi_mel_sparse(params: AstConfig = DEFAULT_AST) -> scipy.sparse.csr_matrix:
    """:func:`kaldi_mel_filters` transposed, sparse: ``(num_mel_bins, fft_length // 2 + 1)``.
    Each FFT bin lies in at most two triangles, so the product reads about 2 of every 64
    weights the dense one multiplies (a quarter of the dense chain's time went to zeros)."""
    return scipy.sparse.csr_matrix(kaldi_mel_filters(params).T)


def kaldi_fbank(audio_16k: np.ndarray, params: AstConfig = DEFAULT_AST) -> np.ndarray:
    """``(n,) float32`` audio at ``params.sample_rate_hz`` -> ``(max_length, num_mel_bins)
    float32`` log mel filterbank: what ``ASTFeatureExtractor(num_mel_bins, max_length,
    do_normalize=False)`` returns for it (frames ``1 + (n - 400) // 160``, snip edges,
    zero rows appended up to ``max_length``, later frames cut)."""
    y = _check_mono(audio_16k).astype(np.float64)
    out = np.zeros((params.max_length, params.num_mel_bins), np.float32)
    if len(y) < params.frame_length:
        return out
    n_frames = min(1 + (len(y) - params.frame_length) // params.hop_length, params.max_length)
    frames = np.lib.stride_tricks.sliding_window_view(y, params.frame_length)[:: params.hop_length][
        :n_frames
    ]
    mean = frames.mean(axis=1, keepdims=True)  # (n_frames, 1): Kaldi's DC removal
    # Pre-emphasis after DC removal, (x[k] - m) - c (x[k - 1] - m) = (x[k] - c x[k - 1])
    # - (1 - c) m, taken once over the whole signal rather than per overlapping frame, and
    # written, windowed, straight into the zero-padded FFT input: three passes over the
    # frames instead of six, so the features cost little more than the FFT itself
    c = params.preemphasis
    diff = np.empty_like(y)
    diff[0] = 0.0
    np.multiply(y[:-1], -c, out=diff[1:])
    diff[1:] += y[1:]
    shifted = np.lib.stride_tricks.sliding_window_view(diff, params.frame_length)[
        :: params.hop_length
    ][:n_frames]
    padded = np.empty((n_frames, params.fft_length), np.float64)
    padded[:, params.frame_length :] = 0.0  # the FFT's zero padding; the frames fill the rest
    emphasised = padded[:, : params.frame_length]
    np.subtract(shifted[:, 1:], (1.0 - c) * mean, out=emphasised[:, 1:])
    emphasised[:, 0] = (frames[:, 0] - mean[:, 0]) * (1.0 - c)
    emphasised *= _symmetric_hann(params.frame_length)
    spectrum = scipy.fft.rfft(padded, axis=1, overwrite_x=True)
    # |X|^2 as re * re + im * im, squared in place over the interleaved float64 view: two
    # passes where ``real**2 + imag**2`` makes three strided ones
    parts = spectrum.view(np.float64)
    np.multiply(parts, parts, out=parts)
    power = parts[:, 0::2] + parts[:, 1::2]  # (n_frames, fft_length // 2 + 1)
    mel = _kaldi_mel_sparse(params) @ power.T  # (num_mel_bins, n_frames)
    np.log(np.maximum(_KALDI_LOG_FLOOR, mel.T), out=out[:n_frames], casting="same_kind")
    return out


def scale_spec(fbank: np.ndarray, params: AstConfig = DEFAULT_AST) -> np.ndarray:
    """ManiWAV's min-max scaling: ``(x - spec_min) / (spec_max - spec_min) * 2 - 1``
    (not clipped, as theirs is not)."""
    span = params.spec_max - params.spec_min
    return ((np.asarray(fbank, np.float32) - params.spec_min) / span * 2.0 - 1.0).astype(np.float32)


def ast_features(
    audio: np.ndarray, sample_rate_hz: int, params: AstConfig = DEFAULT_AST, *, scale: bool = True
) -> np.ndarray:
    """ManiWAV's model input for one window.

    Args:
        audio: ``(n,) float32`` mono samples (the contact mic; 96000 at 48 kHz for 2 s).
        sample_rate_hz: rate of ``audio`` (resampled to 16 kHz as torchaudio's Resample).
        params: the chain's parameters (:class:`AstConfig`, ManiWAV's defaults).
        scale: apply the ``[-1, 1]`` min-max scaling (False: the raw log fbank, what
            ``spec_stats.pkl``'s minimum and maximum are taken over).

    Returns:
        ``(max_length, num_mel_bins) float32`` (``(200, 64)``), time first as AST takes it.

    Raises:
        ConfigError: when ``audio`` is not 1-D, holds NaN/inf, or a rate is not positive.
    """
    y = sinc_resample(audio, sample_rate_hz, params.sample_rate_hz, params)
    fbank = kaldi_fbank(y, params)
    return scale_spec(fbank, params) if scale else fbank
