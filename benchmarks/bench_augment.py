"""Online noise-mixing throughput: maniwav's NoiseMixer vs audiomentations' AddBackgroundNoise.

Both mix background noise from the same folder (ESC-50 layout, 44.1 kHz clips) into 2 s
windows at 48 kHz, on one pinned core, in the same run, with the same SNR range and
p = 1 (every window gets noise, so both do the same work). Prints windows per second for
each and the ratio; the target is at least 3x. Also shows the paper's setting (background
and robot noise, each with p = 0.5) for reference.

    python benchmarks/bench_augment.py [--esc50 DIR] [--robot-noise DIR] [--seconds 6] [--rounds 6]
"""

# ruff: noqa: E402  (thread limits must be set before numpy is imported)
from __future__ import annotations

import os

# one core, one thread: set before numpy loads its BLAS
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse
import random
import statistics
import time
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np
from _common import FIXTURES

RATE = 48_000
WINDOW_S = 2.0


def _rate(fn: Callable[[int], object], seconds: float, start_index: int) -> float:
    """Windows per second of ``fn(i)`` over about ``seconds``."""
    done, t0 = 0, time.perf_counter()
    while True:
        for _ in range(8):
            fn(start_index + done)
            done += 1
        elapsed = time.perf_counter() - t0
        if elapsed >= seconds:
            return done / elapsed


def _interleaved(
    fns: dict[str, Callable[[int], object]], rounds: int, seconds: float
) -> dict[str, list[float]]:
    """Rates of each function in alternating rounds, so load from other processes on a
    shared machine falls on all of them alike."""
    for fn in fns.values():  # warm-up: first-call costs (file durations, caches)
        for i in range(3):
            fn(i)
    rates: dict[str, list[float]] = {name: [] for name in fns}
    for r in range(rounds):
        for name, fn in fns.items():
            rates[name].append(_rate(fn, seconds, r * 100_000))
    return rates


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--esc50", type=Path, default=FIXTURES / "noise" / "esc50-mini")
    parser.add_argument("--robot-noise", type=Path, default=FIXTURES / "noise" / "contact")
    parser.add_argument("--seconds", type=float, default=6.0, help="time per method (s)")
    parser.add_argument("--rounds", type=int, default=6, help="interleaved rounds")
    parser.add_argument("--core", type=int, default=0, help="CPU core to pin to")
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {args.core})

    from audiomentations import AddBackgroundNoise

    from maniwav_data.augment import MixConfig, NoiseMixer, load_esc50, load_folder_bank

    n = round(WINDOW_S * RATE)
    rng = np.random.default_rng(0)
    # contact-mic-like windows: decaying noise bursts on a quiet floor
    t = np.arange(n) / RATE
    windows = [
        (
            0.002 * rng.standard_normal(n)
            + 0.3 * rng.standard_normal(n) * np.exp(-8 * ((t + k * 0.37) % 0.5))
        ).astype(np.float32)
        for k in range(8)
    ]

    t0 = time.perf_counter()
    background = load_esc50(args.esc50, RATE)
    robot = load_folder_bank(args.robot_noise, RATE)
    load_s = time.perf_counter() - t0

    ours = NoiseMixer(
        MixConfig(
            p_background=1.0, p_robot=0.0, level="snr", snr_db_min=3.0, snr_db_max=30.0, clip="none"
        ),
        background,
        robot,
    )
    paper = NoiseMixer(MixConfig(p_background=0.5, p_robot=0.5), background, robot)
    random.seed(0)
    np.random.seed(0)
    theirs = AddBackgroundNoise(
        sounds_path=args.esc50 / "audio", min_snr_db=3.0, max_snr_db=30.0, p=1.0
    )

    def run_ours(i: int) -> object:
        return ours(windows[i % len(windows)], (0, 0, i))

    def run_paper(i: int) -> object:
        return paper(windows[i % len(windows)], (0, 0, i))

    def run_theirs(i: int) -> object:
        return theirs(samples=windows[i % len(windows)], sample_rate=RATE)

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # audiomentations warns on every resample
        rates = _interleaved(
            {"ours": run_ours, "theirs": run_theirs, "paper": run_paper},
            args.rounds,
            args.seconds / args.rounds,
        )
    med = {k: statistics.median(v) for k, v in rates.items()}
    best = {k: max(v) for k, v in rates.items()}

    print(f"noise folder: {args.esc50} ({len(background)} clips); 2 s windows at {RATE} Hz; 1 core")
    print(
        f"{args.rounds} interleaved rounds of {args.seconds / args.rounds:.2f} s each; median (best)"
    )
    print(f"maniwav bank load (decode + soxr resample, once): {load_s:.3f} s")
    print(
        f"maniwav NoiseMixer (background, p=1, SNR 3-30 dB):      "
        f"{med['ours']:8.1f} ({best['ours']:.1f}) windows/s"
    )
    print(
        f"audiomentations AddBackgroundNoise (p=1, SNR 3-30 dB):  "
        f"{med['theirs']:8.1f} ({best['theirs']:.1f}) windows/s"
    )
    print(
        f"maniwav NoiseMixer, paper setting (ESC-50 + robot, p=0.5 each): "
        f"{med['paper']:.1f} ({best['paper']:.1f}) windows/s"
    )
    ratio = med["ours"] / med["theirs"]
    ratios = [a / b for a, b in zip(rates["ours"], rates["theirs"], strict=True)]
    print(
        f"ratio ours/audiomentations: {ratio:.1f}x median, per round "
        f"{min(ratios):.1f}-{max(ratios):.1f}x (target >= 3x): {'PASS' if ratio >= 3 else 'FAIL'}"
    )


if __name__ == "__main__":
    main()
