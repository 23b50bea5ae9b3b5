"""Long audio files made cheaply: a quiet noise bed with short bursts at irregular times.

For alignment tests and benchmarks on hours-long recordings: two files hearing the same
bursts, the second ``shift_samples`` later, are written block by block with soundfile, so
making a two-hour pair holds one block in memory, not the files.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

BLOCK = 1 << 20


def event_times_s(duration_s: float, mean_gap_s: float, rng: np.random.Generator) -> np.ndarray:
    """Irregular event times in ``[0.5, duration_s - 0.5)``: gaps uniform in
    ``[0.3, 1.7] * mean_gap_s`` (no period for a correlation to confuse)."""
    gaps = rng.uniform(0.3, 1.7, int(duration_s / mean_gap_s) + 2) * mean_gap_s
    t = 0.5 + np.cumsum(gaps)
    return t[t < duration_s - 0.5]


BURST_S = 0.01


def _burst(k: int, seed: int, t_s: np.ndarray) -> np.ndarray:
    """Event ``k`` at times ``t_s`` (seconds from its onset, ``(n,)``): eight partials of
    200 Hz-7 kHz under a 0.3 ms attack and a 3 ms decay, a function of time, so files at
    any rate from 16 kHz hold the same sound, to a fraction of a sample."""
    rng = np.random.default_rng([seed, k])
    freqs = rng.uniform(200.0, 7000.0, 8)
    phases = rng.uniform(0.0, 2 * np.pi, 8)
    level = rng.uniform(0.2, 0.8) / 8
    env = (1.0 - np.exp(-t_s / 3e-4)) * np.exp(-t_s / 3e-3)
    wave = np.sin(2 * np.pi * freqs[:, None] * t_s[None, :] + phases[:, None]).sum(axis=0)
    return level * env * wave


def write_events_wav(
    path: str | Path,
    duration_s: float,
    rate_hz: int,
    times_s: np.ndarray,
    shift_samples: int = 0,
    noise: float = 1e-3,
    seed: int = 0,
    noise_seed: int = 1,
    subtype: str = "PCM_16",
) -> Path:
    """Write a mono file of ``duration_s`` at ``rate_hz``: burst ``k`` starting at
    ``times_s[k] * rate_hz + shift_samples`` samples (fractional starts are exact; the same
    bursts for the same ``seed``),
    over Gaussian noise of RMS ``noise`` drawn from ``noise_seed`` (give the two files of a
    pair different ones: two recorders' own noise). Written in blocks of :data:`BLOCK`."""
    import soundfile as sf

    path = Path(path)
    n = round(duration_s * rate_hz)
    onsets = np.asarray(times_s, np.float64) + shift_samples / rate_hz
    firsts = np.ceil(onsets * rate_hz).astype(np.int64)  # first sample at or after each onset
    length = int(np.ceil(BURST_S * rate_hz)) + 1
    rng = np.random.default_rng(noise_seed)
    with sf.SoundFile(str(path), "w", rate_hz, 1, subtype) as f:
        for b0 in range(0, n, BLOCK):
            b1 = min(n, b0 + BLOCK)
            x = rng.standard_normal(b1 - b0, dtype=np.float32) * np.float32(noise)
            for k in range(int(np.searchsorted(firsts, b0 - length)), len(firsts)):
                s = int(firsts[k])
                if s >= b1:
                    break
                lo, hi = max(s, b0), min(s + length, b1)
                if hi > lo:
                    t = np.arange(lo, hi) / rate_hz - onsets[k]
                    x[lo - b0 : hi - b0] += _burst(k, seed, t).astype(np.float32)
            f.write(x)
    return path
