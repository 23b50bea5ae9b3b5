"""Latency calibration speed: decoding only around taps versus looking at every frame.

A generated 59.94 fps H.264 recording (2704x2028, 20 s, 4 taps; ``--quick``: 960x720,
12 s, 3 taps) is ingested. Timed, in the same run:

1. ``calibrate_recording``: tap onsets in the audio, frames decoded only within
   ``--max-offset`` of each tap at 160 px wide, pairing and estimate; with the default
   ``--channel auto`` (both channels tried) and with ``--channel contact``;
2. baseline: what a motion-energy search over the whole video must at least do, decode
   every frame at the same 160 px width (PyAV through the same FFmpeg scale graph).

Printed: the wall times, the ratios calibration / baseline (below 1: calibrating costs
less than one look at every frame), the event detector's speed in seconds of audio per
second, and the estimate's error against the generated latency.

Run: ``python benchmarks/bench_calibrate.py [--quick]``.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import generated_recording

LATENCY_S = 0.06


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="960x720, 12 s, 3 taps")
    args = parser.parse_args()
    from maniwav_data import Workspace, ingest
    from maniwav_data.calibrate.latency import CalibrationConfig, detect_events
    from maniwav_data.calibrate.run import calibrate_recording
    from maniwav_data.media.frames import FrameRequest, iter_frames
    from maniwav_data.synth import Tap

    taps: tuple[Tap, ...]
    if args.quick:
        w, h, dur, taps = 960, 720, 12.0, (Tap(2.0), Tap(6.0), Tap(10.0))
    else:
        w, h, dur, taps = 2704, 2028, 20.0, (Tap(2.0), Tap(7.0), Tap(12.0), Tap(17.0))
    src = generated_recording(
        f"calibrate_{w}x{h}_{dur:g}s", width=w, height=h, duration_s=dur, taps=taps,
        audio_latency_s=LATENCY_S,
    )  # fmt: skip
    tmp = Path(tempfile.mkdtemp(prefix="bench-calibrate-"))
    try:
        ingest([src], tmp / "ws", workers=1)
        ws = Workspace.open(tmp / "ws")
        rec = ws.recordings()[0]
        config = CalibrationConfig()

        t0 = time.perf_counter()
        result = calibrate_recording(ws, rec.recording_id, config)
        t_cal = time.perf_counter() - t0
        t0 = time.perf_counter()
        calibrate_recording(ws, rec.recording_id, replace(config, channel=0))
        t_contact = time.perf_counter() - t0
        audio = ws.audio(rec.recording_id)[:, 0]
        t0 = time.perf_counter()
        detect_events(audio, rec.sample_rate_hz)
        t_detect = time.perf_counter() - t0

        pts, _ = ws.frame_pts(rec.recording_id)
        size = (config.visual.width, round(config.visual.width * rec.height / rec.width / 2) * 2)
        t0 = time.perf_counter()
        n = sum(1 for _ in iter_frames(rec, pts, 0, rec.n_frames, FrameRequest(size=size)))
        t_base = time.perf_counter() - t0
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    if result.estimate is None:
        raise SystemExit(f"calibration failed: {result.error}")
    err_ms = 1e3 * (result.estimate.offset_s - LATENCY_S)
    print(f"recording: {w}x{h}, {dur:g} s, {rec.n_frames} frames, {len(taps)} taps")
    print(f"calibrate_recording, auto:    {t_cal:6.2f} s  (offset error {err_ms:+.3f} ms)")
    print(f"calibrate_recording, contact: {t_contact:6.2f} s")
    print(f"baseline, decode all {n} frames: {t_base:6.2f} s")
    print(
        f"ratio calibration / baseline: auto {t_cal / t_base:.2f}, contact {t_contact / t_base:.2f}"
    )
    print(f"event detector: {dur / t_detect:.0f} s of audio per second")


if __name__ == "__main__":
    main()
