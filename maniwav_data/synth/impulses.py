"""Real recorded sounds placed at known samples over ambient audio (calibration corpora).

A calibration corpus needs real impulsive sounds (claps, knocks, taps) and real friction at
known positions in real background noise, at a chosen envelope SNR, with the truth of
where each event starts. The pieces, all plain functions of arrays:

* :func:`load_mono`: the first channel of a WAV (or any file soundfile reads) at a rate.
* :func:`true_onset`: where a clean recording's event starts, defined on the clean signal
  without noise: the first sample of its dominant transient reaching 10 % of that
  transient's early peak (the dominant transient is the first 1 ms block within 10 dB of
  the loudest one in the 100 ms before it; a weaker precursor, such as the slide before a finger snap, is not the
  event, and cannot be seen at 20 dB SNR anyway).
* :func:`event_excerpt`: a recording cut around its loudest event with short fades, so a
  file holding several taps contributes one event at a known sample.
* :func:`envelope_snr_db` / :func:`place`: the level of an event over a bed (peak 2 ms RMS
  envelope of the event over the median 2 ms RMS envelope of the bed), and clips added
  to a bed, each scaled to a given SNR.
* :func:`motor_noise`: generated motor hum (harmonics of a shaft rate plus pink noise).

:func:`maniwav_data.synth.recording.write_recording_with_audio` puts such audio into a
59.94 fps MP4 with the finger touching the mic at each event.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import soundfile as sf

_BLOCK_S = 0.001
_DOMINANT_DB = 10.0
_TRUTH_FRACTION = 0.1


def load_mono(path: str | Path, rate_hz: int) -> np.ndarray:
    """``(n,)`` float64: the first channel of ``path``, resampled to ``rate_hz`` (soxr)."""
    x, rate = sf.read(path, dtype="float64", always_2d=True)
    x = x[:, 0]
    if rate != rate_hz:
        import soxr

        x = soxr.resample(x, rate, rate_hz, quality="VHQ")
    return np.asarray(x, np.float64)


def _blocks_db(x: np.ndarray, hop: int) -> np.ndarray:
    n = len(x) // hop
    e = np.sqrt(np.mean(x[: n * hop].reshape(n, hop) ** 2, axis=1))
    return 20 * np.log10(np.maximum(e, 1e-12))


def true_onset(x: np.ndarray, rate_hz: int) -> int:
    """The onset sample of the event in a clean ``(n,)`` recording (module docstring)."""
    hop = max(1, round(_BLOCK_S * rate_hz))
    env = _blocks_db(x, hop)
    top = int(np.argmax(env))
    # the dominant transient: the first block within 10 dB of the loudest in the 100 ms
    # before it (the detector's min_gap: a clap's reflections are part of it)
    first = max(0, top - round(0.1 / _BLOCK_S))
    d = first + int(np.argmax(env[first : top + 1] >= env[top] - _DOMINANT_DB))
    lo = max(0, (d - 1) * hop)
    seg = np.abs(x[lo : (d + 2) * hop])
    return lo + int(np.argmax(seg >= _TRUTH_FRACTION * seg.max()))


def _fade(x: np.ndarray, n_in: int, n_out: int) -> np.ndarray:
    y = x.copy()
    if n_in > 1:
        y[:n_in] *= 0.5 - 0.5 * np.cos(np.pi * np.arange(n_in) / n_in)
    if n_out > 1:
        y[len(y) - n_out :] *= 0.5 + 0.5 * np.cos(np.pi * np.arange(n_out) / n_out)
    return y


def event_excerpt(
    x: np.ndarray, rate_hz: int, before_s: float = 0.05, after_s: float = 0.2
) -> tuple[np.ndarray, int]:
    """``(excerpt, onset within it)``: ``x`` from ``before_s`` before its event's onset to
    ``after_s`` after, with 10 ms fades (none at the start when the file starts with the
    transient itself)."""
    onset = true_onset(x, rate_hz)
    lo = max(0, onset - round(before_s * rate_hz))
    hi = min(len(x), onset + round(after_s * rate_hz))
    fade = round(0.01 * rate_hz)
    lead = onset - lo
    return _fade(x[lo:hi], fade if lead > 2 * fade else 0, fade), lead


def sustained_excerpt(x: np.ndarray, rate_hz: int, max_s: float) -> np.ndarray:
    """``x`` cut to at most ``max_s`` around its loudest part, with 10 ms fades (for
    friction and rubbing, which have no onset)."""
    n = min(len(x), round(max_s * rate_hz))
    centre = int(np.argmax(np.abs(x)))
    lo = int(np.clip(centre - n // 2, 0, len(x) - n))
    fade = round(0.01 * rate_hz)
    return _fade(x[lo : lo + n], fade, fade)


def envelope_snr_db(event: np.ndarray, bed: np.ndarray, rate_hz: int) -> float:
    """Peak 2 ms RMS envelope of ``event`` over the median 2 ms RMS envelope of ``bed``."""
    hop = max(1, round(0.002 * rate_hz))
    return float(np.max(_blocks_db(event, hop)) - np.median(_blocks_db(bed, hop)))


def place(
    bed: np.ndarray, clips: list[tuple[int, np.ndarray]], rate_hz: int, snr_db: float
) -> tuple[np.ndarray, list[np.ndarray]]:
    """``bed`` with every ``(start sample, clip)`` added in, each clip scaled to lie
    ``snr_db`` over the bed (:func:`envelope_snr_db`); returns the sum and the scaled clips."""
    out = np.asarray(bed, np.float64).copy()
    scaled = []
    for start, clip in clips:
        c = clip * 10 ** ((snr_db - envelope_snr_db(clip, bed, rate_hz)) / 20)
        m = min(len(c), len(out) - start)
        out[start : start + m] += c[:m]
        scaled.append(c)
    return out, scaled


def motor_noise(rng: np.random.Generator, n: int, rate_hz: int) -> np.ndarray:
    """``(n,)`` motor hum: five harmonics of a random 80-160 Hz shaft rate, slowly
    wandering in speed (+-3 %), plus pink noise; RMS about 0.05."""
    t = np.arange(n) / rate_hz
    f0 = rng.uniform(80.0, 160.0)
    wander = 1.0 + 0.03 * np.sin(2 * np.pi * rng.uniform(0.1, 0.4) * t + rng.uniform(0, 6.3))
    phase = 2 * np.pi * np.cumsum(f0 * wander) / rate_hz
    hum = sum(np.sin(h * phase + rng.uniform(0, 2 * np.pi)) / h for h in range(1, 6))
    spectrum = np.fft.rfft(rng.standard_normal(n))
    f = np.fft.rfftfreq(n, 1 / rate_hz)
    pink = np.fft.irfft(spectrum / np.sqrt(np.maximum(f, 20.0)), n)
    pink /= max(float(np.std(pink)), 1e-12)
    return 0.05 * hum + 0.02 * pink
