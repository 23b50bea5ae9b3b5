"""Noise folders for the demo and tests that must not depend on downloaded data sets.

:func:`write_esc50_like` writes a folder laid out exactly like ESC-50 (``audio/`` with
``{fold}-{src_file}-{take}-{target}.wav`` clips of 5 s, 44.1 kHz, mono, 16-bit, plus
``meta/esc50.csv`` with ESC-50's columns); :func:`write_robot_noise` writes recordings
of a motor-like hum (a fundamental, its harmonics, and broadband noise) at 48 kHz.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import soundfile as sf

ESC50_RATE_HZ = 44_100
ESC50_CLIP_S = 5.0
# (category, ESC-50 target, in ESC-10): a few of ESC-50's real classes
_CLASSES = (("dog", 0, True), ("rain", 10, True), ("footsteps", 25, False), ("engine", 44, False))


def _colored_noise(rng: np.random.Generator, n: int, exponent: float) -> np.ndarray:
    """Noise with a power spectrum ~ 1/f**exponent, unit RMS."""
    spectrum = np.fft.rfft(rng.standard_normal(n))
    freqs = np.maximum(np.fft.rfftfreq(n), 1.0 / n)
    x = np.fft.irfft(spectrum / freqs ** (exponent / 2), n)
    return (x / (np.sqrt(np.mean(x**2)) + 1e-12)).astype(np.float32)


def write_esc50_like(root: Path, clips_per_class: int = 2, seed: int = 0) -> Path:
    """Write an ESC-50-layout folder of generated clips; return ``root``."""
    rng = np.random.default_rng(seed)
    (root / "audio").mkdir(parents=True, exist_ok=True)
    (root / "meta").mkdir(parents=True, exist_ok=True)
    n = round(ESC50_RATE_HZ * ESC50_CLIP_S)
    rows = []
    for k, (category, target, esc10) in enumerate(_CLASSES):
        for j in range(clips_per_class):
            fold = 1 + (k * clips_per_class + j) % 5
            src = 100000 + 10 * k + j
            name = f"{fold}-{src}-A-{target}.wav"
            x = 0.1 * _colored_noise(rng, n, exponent=float(k % 3))
            # bursts give the clips the on/off texture of real events
            envelope = np.repeat(rng.uniform(0.2, 1.0, size=50), n // 50 + 1)[:n]
            sf.write(root / "audio" / name, x * envelope, ESC50_RATE_HZ, subtype="PCM_16")
            rows.append([name, fold, target, category, esc10, src, "A"])
    with (root / "meta" / "esc50.csv").open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["filename", "fold", "target", "category", "esc10", "src_file", "take"])
        writer.writerows(rows)
    return root


def write_robot_noise(root: Path, n_files: int = 3, duration_s: float = 3.0, seed: int = 0) -> Path:
    """Write ``n_files`` motor-hum recordings (48 kHz mono WAV) into ``root``; return it."""
    rng = np.random.default_rng(seed)
    root.mkdir(parents=True, exist_ok=True)
    rate = 48_000
    t = np.arange(round(duration_s * rate)) / rate
    for i in range(n_files):
        f0 = rng.uniform(80.0, 160.0)
        hum = sum(
            np.sin(2 * np.pi * f0 * h * t + rng.uniform(0, 2 * np.pi)) / h for h in range(1, 6)
        )
        x = 0.05 * hum + 0.02 * _colored_noise(rng, len(t), exponent=1.0)
        sf.write(root / f"robot_motion_{i:02d}.wav", x.astype(np.float32), rate, subtype="PCM_16")
    return root
