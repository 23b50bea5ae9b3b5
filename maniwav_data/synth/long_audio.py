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


def _burst(rate_hz: int, k: int, seed: int) -> np.ndarray:
    """Event ``k``: 10 ms of decaying noise, its own shape and level (``(n,)`` float64)."""
    rng = np.random.default_rng([seed, k])
    n = max(8, round(0.01 * rate_hz))
    decay = np.exp(-np.arange(n) / (0.002 * rate_hz))
    return rng.uniform(0.2, 0.8) * rng.standard_normal(n) * decay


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
    """Write a mono file of ``duration_s`` at ``rate_hz``: burst ``k`` at sample
    ``round(times_s[k] * rate_hz) + shift_samples`` (the same bursts for the same ``seed``),
    over Gaussian noise of RMS ``noise`` drawn from ``noise_seed`` (give the two files of a
    pair different ones: two recorders' own noise). Written in blocks of :data:`BLOCK`."""
    import soundfile as sf

    path = Path(path)
    n = round(duration_s * rate_hz)
    starts = np.round(np.asarray(times_s) * rate_hz).astype(np.int64) + shift_samples
    bursts = {k: _burst(rate_hz, k, seed) for k in range(len(starts))}
    rng = np.random.default_rng(noise_seed)
    with sf.SoundFile(str(path), "w", rate_hz, 1, subtype) as f:
        for b0 in range(0, n, BLOCK):
            b1 = min(n, b0 + BLOCK)
            x = rng.standard_normal(b1 - b0, dtype=np.float32) * np.float32(noise)
            first = int(np.searchsorted(starts, b0 - round(0.01 * rate_hz) - 8))
            for k in range(first, len(starts)):
                s = int(starts[k])
                if s >= b1:
                    break
                burst = bursts[k]
                lo, hi = max(s, b0), min(s + len(burst), b1)
                if hi > lo:
                    x[lo - b0 : hi - b0] += burst[lo - s : hi - s].astype(np.float32)
            f.write(x)
    return path
