"""Hostile inputs for audio-to-audio alignment (``calibrate-latency --reference/--target``).

Each case is a pair of files and what a correct tool does with them: find the lag to the
sample (``"lag"``), refuse them with a clear error (``"refuse"``), or either
(``"lag-or-refuse"``, for inputs where a refusal is as honest as an answer: identical
taps at a steady rhythm). Silence, DC, clipping, NaN and infinite samples, one and fifty
taps, mismatched rates, empty, truncated and non-audio files. Deterministic: everything
comes from fixed seeds. Used by the tests and by ``benchmarks/bench_fuzz.py``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

RATE = 48000
SHIFT_S = 0.0123457  # the target hears everything this much later


@dataclass(frozen=True)
class AlignCase:
    """``reference`` / ``target``: CLI arguments (``FILE[:CHANNEL]``); ``lag_samples``: the
    true lag at the reference's rate when ``expect`` allows a lag; ``args``: more options."""

    name: str
    reference: str
    target: str
    expect: str  # "lag", "refuse" or "lag-or-refuse"
    lag_samples: int = 0
    args: tuple[str, ...] = ()


def _burst(rate: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    n = round(0.01 * rate)
    return 0.5 * rng.standard_normal(n) * np.exp(-np.arange(n) / (0.002 * rate))


def _taps(
    rate: int, duration_s: float, times_s: np.ndarray, shift_s: float, seed: int, same: bool
) -> np.ndarray:
    """Bursts at ``times_s + shift_s`` over a quiet noise bed of its own (``seed``)."""
    x = np.random.default_rng(1000 + seed).normal(0, 1e-3, round(duration_s * rate))
    for k, t in enumerate(times_s):
        b = _burst(rate, 7 if same else k)
        s = round((t + shift_s) * rate)
        x[s : s + len(b)] += b[: max(0, len(x) - s)]
    return x


def alignment_cases(folder: str | Path) -> list[AlignCase]:
    """Write the files of every case into ``folder`` and return the cases."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(26)
    times = np.sort(rng.uniform(0.5, 3.0, 6))
    ref_x = _taps(RATE, 4.0, times, 0.0, 1, False)
    tgt_x = _taps(RATE, 4.0, times, SHIFT_S, 2, False)
    ref = _wav(folder, "ref.wav", ref_x)
    tgt = _wav(folder, "tgt.wav", tgt_x)
    return [
        *_signal_cases(folder, ref, tgt, tgt_x),
        *_tap_count_cases(folder, rng),
        *_rate_cases(folder, times),
        *_channel_cases(folder, ref, tgt_x),
        *_damaged_file_cases(folder, ref, tgt),
        *_max_lag_cases(ref, tgt),
    ]


def _wav(folder: Path, name: str, x: np.ndarray, rate: int = RATE) -> str:
    import soundfile as sf

    path = folder / name
    sf.write(path, x, rate, subtype="FLOAT")
    return str(path)


def _signal_cases(folder: Path, ref: str, tgt: str, tgt_x: np.ndarray) -> list[AlignCase]:
    """The clean pair, and targets whose samples are silent, constant, clipped or not finite."""
    lag = round(SHIFT_S * RATE)
    cases = [AlignCase("clean pair", ref, tgt, "lag", lag)]
    silence = _wav(folder, "silence.wav", np.zeros(4 * RATE))
    cases.append(AlignCase("silent target", ref, silence, "refuse"))
    cases.append(
        AlignCase("DC target", ref, _wav(folder, "dc.wav", np.full(4 * RATE, 0.3)), "refuse")
    )
    clipped = _wav(folder, "clip.wav", np.clip(20 * tgt_x, -1, 1))
    cases.append(AlignCase("clipped target", ref, clipped, "lag", lag))
    for bad, value in (("nan", np.nan), ("inf", np.inf), ("-inf", -np.inf)):
        y = tgt_x.copy()
        y[RATE + 17] = value
        cases.append(AlignCase(f"{bad} in target", ref, _wav(folder, f"{bad}.wav", y), "refuse"))
        cases.append(AlignCase(f"{bad} in reference", _wav(folder, f"{bad}.wav", y), tgt, "refuse"))
    return cases


def _tap_count_cases(folder: Path, rng: np.random.Generator) -> list[AlignCase]:
    """One tap, fifty at random times, and fifty identical ones at a steady rhythm."""
    lag = round(SHIFT_S * RATE)
    one = np.array([1.7])
    fifty = np.sort(rng.uniform(0.5, 9.5, 50))
    steady = 0.5 + 0.18 * np.arange(50)
    return [
        AlignCase(
            "one tap",
            _wav(folder, "one_ref.wav", _taps(RATE, 4.0, one, 0.0, 3, False)),
            _wav(folder, "one_tgt.wav", _taps(RATE, 4.0, one, SHIFT_S, 4, False)),
            "lag",
            lag,
        ),
        AlignCase(
            "50 taps at random times",
            _wav(folder, "fifty_ref.wav", _taps(RATE, 10.0, fifty, 0.0, 5, False)),
            _wav(folder, "fifty_tgt.wav", _taps(RATE, 10.0, fifty, SHIFT_S, 6, False)),
            "lag",
            lag,
        ),
        AlignCase(
            "50 identical taps at a steady rhythm",
            _wav(folder, "steady_ref.wav", _taps(RATE, 10.0, steady, 0.0, 7, True)),
            _wav(folder, "steady_tgt.wav", _taps(RATE, 10.0, steady, SHIFT_S, 8, True)),
            "lag-or-refuse",
            lag,
            ("--max-lag", "1"),
        ),
    ]


def _rate_cases(folder: Path, times: np.ndarray) -> list[AlignCase]:
    """The same sounds heard at different rates: made at 96 kHz, resampled, each rate's own
    noise bed added."""
    import soxr

    hi_ref = _taps(96000, 4.0, times, 0.0, 9, False)
    hi_tgt = _taps(96000, 4.0, times, SHIFT_S, 10, False)
    cases = []
    for r_rate, t_rate in ((48000, 16000), (16000, 48000), (8000, 96000), (48000, 44100)):
        bed = np.random.default_rng(r_rate + t_rate)
        xa = soxr.resample(hi_ref, 96000, r_rate) + bed.normal(0, 1e-3, 4 * r_rate)
        xb = soxr.resample(hi_tgt, 96000, t_rate) + bed.normal(0, 1e-3, 4 * t_rate)
        a = _wav(folder, f"rate_ref_{r_rate}_{t_rate}.wav", xa, r_rate)
        b = _wav(folder, f"rate_tgt_{r_rate}_{t_rate}.wav", xb, t_rate)
        cases.append(
            AlignCase(
                f"reference {r_rate} Hz, target {t_rate} Hz", a, b, "lag", round(SHIFT_S * r_rate)
            )
        )
    return cases


def _channel_cases(folder: Path, ref: str, tgt_x: np.ndarray) -> list[AlignCase]:
    """Targets picked by channel: a silent one, one of six, and channels that do not exist."""
    lag = round(SHIFT_S * RATE)
    stereo = np.stack([tgt_x, np.zeros(len(tgt_x))], axis=1)
    st = _wav(folder, "stereo.wav", stereo)
    cases = [AlignCase("silent second channel", ref, f"{st}:1", "refuse")]
    six = np.zeros((len(tgt_x), 6))
    six[:, 4] = tgt_x
    six[:, 0] = np.random.default_rng(11).normal(0, 0.1, len(tgt_x))  # another sound
    cases.append(
        AlignCase("channel 4 of six", ref, f"{_wav(folder, 'six.wav', six)}:4", "lag", lag)
    )
    cases.append(AlignCase("channel that does not exist", ref, f"{st}:5", "refuse"))
    cases.append(AlignCase("channel -1", ref, f"{st}:-1", "refuse"))
    cases.append(AlignCase("channel abc", ref, f"{st}:abc", "refuse"))
    return cases


def _damaged_file_cases(folder: Path, ref: str, tgt: str) -> list[AlignCase]:
    """Empty, truncated, missing and non-audio files, a folder, and a one-sample file."""
    lag = round(SHIFT_S * RATE)
    empty = folder / "empty.wav"
    empty.write_bytes(b"")
    cases = [
        AlignCase("empty target", ref, str(empty), "refuse"),
        AlignCase("empty reference", str(empty), tgt, "refuse"),
    ]
    whole = Path(tgt).read_bytes()
    header_only = folder / "header_only.wav"
    header_only.write_bytes(whole[:44])
    cases.append(AlignCase("header without samples", ref, str(header_only), "refuse"))
    cut_header = folder / "cut_header.wav"
    cut_header.write_bytes(whole[:30])
    cases.append(AlignCase("header cut short", ref, str(cut_header), "refuse"))
    half = folder / "half.wav"
    half.write_bytes(whole[: len(whole) // 2])
    cases.append(AlignCase("target truncated to half", ref, str(half), "lag-or-refuse", lag))
    text = folder / "notes.wav"
    text.write_text("not audio at all\n")
    cases.append(AlignCase("text named .wav", ref, str(text), "refuse"))
    noise_bytes = folder / "random.flac"
    noise_bytes.write_bytes(np.random.default_rng(4).bytes(20000))
    cases.append(AlignCase("random bytes named .flac", str(noise_bytes), tgt, "refuse"))
    cases.append(AlignCase("missing target", ref, str(folder / "missing.wav"), "refuse"))
    cases.append(AlignCase("folder as target", ref, str(folder), "refuse"))
    one_sample = _wav(folder, "one_sample.wav", np.array([0.5]))
    cases.append(AlignCase("one-sample target", ref, one_sample, "refuse"))
    return cases


def _max_lag_cases(ref: str, tgt: str) -> list[AlignCase]:
    """``--max-lag`` bounds below the true shift (0, 1 ms, and 10 ms against 12.3 ms)."""
    lag = round(SHIFT_S * RATE)
    return [
        AlignCase("max lag 0", ref, tgt, "refuse", args=("--max-lag", "0")),
        AlignCase("max lag 1 ms", ref, tgt, "refuse", args=("--max-lag", "0.001")),
        AlignCase("shift beyond max lag", ref, tgt, "lag-or-refuse", lag, ("--max-lag", "0.01")),
    ]
