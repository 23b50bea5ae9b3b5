"""Audio-to-audio alignment of long files: peak memory and time against file length.

Pairs of generated mono 48 kHz PCM-16 recordings (a quiet noise bed with 10 ms bursts at
irregular times, written in blocks; the target shifted by a known number of samples) of
10 min, 1 h and 2 h (``--quick``: 2 and 10 min). Each alignment runs in a process of its
own, which reports its peak resident memory (``ru_maxrss``, imports included) and time:

1. ``default``: ``align_files`` with the default search (a 60 s window, lags of 5 s: one
   full-rate search of the window and the range);
2. ``command``: the same through ``maniwav calibrate-latency --reference --target`` (in
   process: the command's imports and its JSON summary too);
3. ``whole``: lags up to the file's length (the envelope pass over the whole target,
   then the full-rate pass near its peak);
4. ``baseline`` (the shortest pair only; at 2 h it needs 5.5 GB): the naive way,
   both files decoded whole as float64, then the same default search.

Printed per length: MB and seconds of each, the lag error in samples, the ratios to the
shortest length (memory flat, time at most linear) and to the baseline.

``--sensitivity``: instead, how weak events may be. Real impulses of the fixtures (claps,
snaps, knocks, slaps) at irregular times over real ESC-50 ambience, 5 min at 44.1 kHz; the
second mic hears the impulses 53 s later, low-passed at 4 kHz (zero phase) at half the
level, over an ambience of its own (other clips). Event peaks 20, 14, 10 and 6 dB over the
ambience's RMS, two seeds each, aligned with lags up to 150 s (coarse+fine) and with a 30 s
window and lags up to 60 s (direct): each found to the sample, refused, or WRONG.

``--chance``: windows whose lag is not among those searched (the target 30 s later,
lags up to 20 s; 40 generated 2 min pairs at 16 kHz, bursts 0.5-4 s apart, windows of 3, 10
or 30 s) and windows of a 20 min pair 48.6 s apart (two whose lag is not searched, four
whose lag is); each found, refused, or answered wrong (WRONG), with the peak ratios.

Run: ``python benchmarks/bench_align.py [--quick] [--keep DIR] [--sensitivity] [--chance]``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

RATE = 48000
SHIFT = 123_457  # 2.57 s


def _child(mode: str, ref: str, tgt: str, max_lag_s: float) -> None:
    import resource

    import numpy as np

    from maniwav_data.calibrate.align import (
        AlignConfig,
        ChannelRef,
        align_files,
        gcc_phat,
        read_audio_file,
    )

    t0 = time.perf_counter()
    if mode == "baseline":
        a, rate = read_audio_file(ref)
        b, _ = read_audio_file(tgt)
        max_lag = round(5.0 * rate)
        n = 60 * rate
        tw = np.zeros(n + 2 * max_lag)
        tw[max_lag:] = b[: n + max_lag, 0]
        lag = gcc_phat(a[:n, 0], tw, rate, 2 * max_lag, min_lag_samples=0).lag_samples - max_lag
    elif mode == "command":  # the same default search as `maniwav calibrate-latency` runs it
        import io
        from contextlib import redirect_stdout

        from maniwav_cli.app import main

        argv = ["calibrate-latency", "--reference", ref, "--target", tgt, "--json", "-q"]
        with tempfile.TemporaryDirectory() as tmp, redirect_stdout(io.StringIO()) as out:
            code = main([*argv, "-o", str(Path(tmp) / "alignment.json")])
        if code != 0:
            raise SystemExit(f"the command failed: {out.getvalue()}")
        lag = json.loads(out.getvalue())["result"]["lag_samples"]
    else:
        options = AlignConfig(max_lag_s=max_lag_s) if mode == "whole" else AlignConfig()
        lag = align_files(ChannelRef(ref, 0), ChannelRef(tgt, 0), options).result.lag_samples
    seconds = time.perf_counter() - t0
    rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps({"seconds": seconds, "rss_mb": rss_mb, "lag": lag}))


def _run(mode: str, ref: Path, tgt: Path, max_lag_s: float) -> dict[str, float]:
    out = subprocess.run(
        [sys.executable, __file__, "--child", mode, str(ref), str(tgt), str(max_lag_s)],
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])  # type: ignore[no-any-return]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="2 and 10 min")
    parser.add_argument("--keep", type=Path, help="write (and reuse) the pairs here")
    parser.add_argument("--sensitivity", action="store_true", help="weak real events instead")
    parser.add_argument("--chance", action="store_true", help="lags not searched instead")
    parser.add_argument("--child", nargs=4, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        mode, ref, tgt, lag = args.child
        _child(mode, ref, tgt, float(lag))
        return
    if args.sensitivity:
        sensitivity()
        return
    if args.chance:
        chance()
        return
    import numpy as np

    from maniwav_data.synth.long_audio import event_times_s, write_events_wav

    minutes = [2, 10] if args.quick else [10, 60, 120]
    folder = args.keep or Path(tempfile.mkdtemp(prefix="bench-align-"))
    folder.mkdir(parents=True, exist_ok=True)
    rows: list[tuple[int, dict[str, dict[str, float]]]] = []
    try:
        for m in minutes:
            ref, tgt = folder / f"ref_{m}min.wav", folder / f"tgt_{m}min.wav"
            if not (ref.exists() and tgt.exists()):
                t0 = time.perf_counter()
                times = event_times_s(m * 60, 2.0, np.random.default_rng(28))
                write_events_wav(ref, m * 60, RATE, times, noise_seed=1)
                write_events_wav(tgt, m * 60, RATE, times, SHIFT, noise_seed=2)
                print(
                    f"wrote the {m} min pair in {time.perf_counter() - t0:.1f} s", file=sys.stderr
                )
            row: dict[str, dict[str, float]] = {}
            for mode in ("default", "command", "whole") + (
                ("baseline",) if m == minutes[0] else ()
            ):
                r = _run(mode, ref, tgt, m * 60.0)
                row[mode] = r
                print(
                    f"{m:4d} min {mode:8s}: {r['rss_mb']:7.0f} MB {r['seconds']:7.2f} s  "
                    f"lag error {r['lag'] - SHIFT:+.3f} samples",
                    file=sys.stderr,
                )
            rows.append((m, row))
    finally:
        if args.keep is None:
            shutil.rmtree(folder, ignore_errors=True)
    m0, first = rows[0]
    base = first["baseline"]
    print(f"pairs of mono {RATE} Hz PCM-16 files, target {SHIFT} samples later")
    print(
        "length  | default MB  s      | command MB  s      | whole-length MB  s  "
        "| ratios to the shortest: MB, s"
    )
    d0, w0 = first["default"], first["whole"]
    for m, row in rows:
        d, c, w = row["default"], row["command"], row["whole"]
        print(
            f"{m:4d} min | {d['rss_mb']:6.0f} {d['seconds']:7.2f} | "
            f"{c['rss_mb']:6.0f} {c['seconds']:7.2f} | "
            f"{w['rss_mb']:6.0f} {w['seconds']:7.2f} | default {d['rss_mb'] / d0['rss_mb']:.2f} "
            f"{d['seconds'] / d0['seconds']:.2f}; whole {w['rss_mb'] / w0['rss_mb']:.2f} "
            f"{w['seconds'] / w0['seconds']:.2f} (length x{m / m0:g})"
        )
        for mode in ("default", "command", "whole"):
            if abs(row[mode]["lag"] - SHIFT) > 1:
                raise SystemExit(f"{m} min {mode}: lag {row[mode]['lag']} != {SHIFT}")
    print(
        f"baseline at {m0} min (whole files as float64): {base['rss_mb']:.0f} MB "
        f"{base['seconds']:.2f} s; default / baseline: memory {d0['rss_mb'] / base['rss_mb']:.2f}, "
        f"time {d0['seconds'] / base['seconds']:.2f}"
    )


def _ambience(clips: list, rng, n: int, rate: int):  # type: ignore[no-untyped-def]
    import numpy as np

    parts, m = [], 0
    while m < n:
        c = clips[int(rng.integers(len(clips)))]
        length = int(rng.uniform(0.5, 2.0) * rate)
        a = int(rng.integers(0, len(c) - length))
        parts.append(c[a : a + length] * rng.uniform(0.5, 2.0))
        m += length
    x = np.concatenate(parts)[:n]
    return x * (0.01 / np.sqrt(np.mean(x**2)))


def sensitivity() -> None:
    import numpy as np
    import scipy.signal
    import soundfile as sf
    from _common import FIXTURES

    from maniwav_data.calibrate.align import AlignConfig, ChannelRef, align_files
    from maniwav_data.errors import ManiwavError

    fixtures = FIXTURES
    rate, shift, n = 44100, 2_345_678, 5 * 60 * 44100
    impulses = [
        sf.read(p, dtype="float32")[0] for p in sorted((fixtures / "impulses").glob("*.wav"))
    ]
    clips = [
        sf.read(p, dtype="float32")[0]
        for p in sorted((fixtures / "noise" / "esc50-mini" / "audio").glob("*.wav"))
    ]
    sos = scipy.signal.butter(4, 4000, fs=rate, output="sos")
    folder = Path(tempfile.mkdtemp(prefix="bench-align-sensitivity-"))
    searches = {
        "coarse+fine (lags to 150 s)": AlignConfig(max_lag_s=150.0),
        "direct (30 s, lags to 60 s)": AlignConfig(duration_s=30.0, max_lag_s=60.0),
    }
    try:
        for peak in (0.1, 0.05, 0.03, 0.02):
            for seed in (5, 6):
                rng = np.random.default_rng(seed)
                events = np.zeros(n + shift)
                t = 1.0
                while t < (n + shift) / rate - 1.0:
                    x = impulses[int(rng.integers(len(impulses)))]
                    s = round(t * rate)
                    events[s : s + len(x)] += peak * x / np.abs(x).max()
                    t += rng.uniform(1.5, 6.0)
                heard = 0.5 * scipy.signal.sosfiltfilt(sos, events)[:n]
                heard += 0.5 * _ambience(clips[5:], rng, n, rate)
                ref = events[shift:] + _ambience(clips[:5], rng, n, rate)
                sf.write(folder / "camera.wav", ref, rate, subtype="PCM_16")
                sf.write(folder / "recorder.wav", heard, rate, subtype="PCM_16")
                cells = []
                for name, options in searches.items():
                    try:
                        al = align_files(
                            ChannelRef(str(folder / "camera.wav"), 0),
                            ChannelRef(str(folder / "recorder.wav"), 0),
                            options,
                        )
                        err = al.result.lag_samples - shift
                        cells.append(
                            f"{name}: {'found' if abs(err) <= 1 else 'WRONG'} ({err:+.2f})"
                        )
                    except ManiwavError:
                        cells.append(f"{name}: refused")
                db = 20 * np.log10(peak / 0.01)
                print(f"events {db:4.1f} dB over the ambience, seed {seed}: " + "; ".join(cells))
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def chance() -> None:
    import numpy as np

    from maniwav_data.calibrate import align
    from maniwav_data.errors import ManiwavError
    from maniwav_data.synth.long_audio import event_times_s, write_events_wav

    ratios: list[float] = []
    real_check = align._check_peak

    def spy(ratio: float, *rest: object) -> None:
        ratios.append(ratio)
        real_check(ratio, *rest)  # type: ignore[arg-type]

    align._check_peak = spy  # type: ignore[assignment]
    folder = Path(tempfile.mkdtemp(prefix="bench-align-chance-"))
    try:
        refused, answered, seen = 0, 0, []
        for seed in range(40):
            rng = np.random.default_rng(seed)
            times = event_times_s(120, float(rng.uniform(0.5, 4.0)), rng)
            a = write_events_wav(folder / "a.wav", 120, 16000, times, 0, noise_seed=1, seed=seed)
            b = write_events_wav(
                folder / "b.wav", 120, 16000, times, 480000, noise_seed=2, seed=seed
            )
            options = align.AlignConfig(max_lag_s=20.0, duration_s=float(rng.choice([3, 10, 30])))
            ratios.clear()
            try:
                align.align_files(align.ChannelRef(str(b), 0), align.ChannelRef(str(a), 0), options)
                answered += 1
            except ManiwavError:
                refused += 1
            seen.append(ratios[0])
        print(
            f"2 min pairs, lag not searched: {refused} refused, {answered} answered (WRONG); "
            f"peak ratios {min(seen):.2f}-{max(seen):.2f}"
        )
        times = event_times_s(20 * 60, 2.0, np.random.default_rng(28))
        ref = write_events_wav(folder / "ref.wav", 1200, 16000, times, noise_seed=1)
        tgt = write_events_wav(folder / "tgt.wav", 1200, 16000, times, -777_777, noise_seed=2)
        for lag, dur, start in (
            (40, 200, 0),
            (50, 10, 0),
            (60, 60, 0),
            (100, 30, 300),
            (60, 5, 300),
            (300, 5, 300),
        ):
            ratios.clear()
            options = align.AlignConfig(max_lag_s=lag, duration_s=dur, start_s=start)
            try:
                r = align.align_files(
                    align.ChannelRef(str(ref), 0), align.ChannelRef(str(tgt), 0), options
                ).result
                verdict = "found" if abs(r.lag_samples + 777_777) <= 1 else "WRONG"
                verdict += f" (peak ratio {r.peak_ratio:.2f}, peak {r.peak:.4f})"
            except ManiwavError:
                verdict = f"refused (peak ratio {ratios[0]:.2f})" if ratios else "refused"
            print(f"20 min pair, window {start}+{dur} s, lags to {lag} s: {verdict}")
    finally:
        align._check_peak = real_check  # type: ignore[assignment]
        shutil.rmtree(folder, ignore_errors=True)


if __name__ == "__main__":
    main()
