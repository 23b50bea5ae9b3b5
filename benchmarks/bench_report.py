"""Report speed: seconds of ``maniwav report`` per minute of episode audio.

A generated 59.94 fps H.264 recording (2704x2028, 30 s; ``--quick``: 960x720, 12 s) is
ingested and cut into episodes of 5 s (``--quick``: 4 s). After one untimed warm-up
report (font cache, librosa start-up, the file in the page cache), timed in the same run:

1. ``build_report(config=ReportConfig(format="html"))`` in this process (figures, thumbnails, FLAC, pages);
2. the same with the default workers (one per core; the pool is used from 24 drawn
   episodes on, below that they are drawn in-process; ``--force-pool``: always);
3. ``build_report(config=ReportConfig(format="json"))`` (measurements and checks only);
4. baseline: what a script that dumps a PNG per frame must at least do, decode every frame
   of every episode (PyAV, threaded), plus the log-mel of its audio.

Printed: seconds per minute of episode audio for 1-3 and the baseline, and the ratio
report / baseline (below 1: the report costs less than looking at every frame once).

Run: ``python benchmarks/bench_report.py [--quick] [--force-pool]``.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import generated_recording


def _episodes(ws_root: Path, episode_s: float) -> float:
    """Write episodes of ``episode_s`` covering the recording; return their audio seconds."""
    from maniwav_data import Workspace
    from maniwav_data.store.episodes import Episode, write_episodes

    ws = Workspace.open(ws_root)
    episodes: list[Episode] = []
    for rec in ws.recordings():
        times = ws.frame_times_s(rec.recording_id)
        step = round(episode_s * float(rec.frame_rate))
        for k, start in enumerate(range(0, len(times) - step + 1, step)):
            stop = start + step
            t0, t1 = float(times[start]), float(times[stop - 1] + 1 / rec.frame_rate)
            a0, a1 = ws.sample_index(rec.recording_id, np.array([t0, t1]))
            episodes.append(
                Episode(f"{rec.recording_id}-e{k:03d}", len(episodes), rec.recording_id,
                        t0, t1, start, stop, int(a0), int(a1), "file")
            )  # fmt: skip
    write_episodes(ws.location, episodes)
    return sum(e.duration_s for e in episodes)


def _baseline(ws_root: Path) -> float:
    """Decode every frame of every episode and compute its log-mel; wall seconds."""
    from maniwav_data import Workspace
    from maniwav_data.media.features import log_mel
    from maniwav_data.media.frames import FrameRequest, iter_frames

    ws = Workspace.open(ws_root)
    t0 = time.perf_counter()
    for e in ws.episodes():
        rec = ws.recording(e.recording_id)
        pts, _ = ws.frame_pts(e.recording_id)
        for _ in iter_frames(rec, pts, e.start_frame, e.stop_frame, FrameRequest()):
            pass
        audio = ws.read_audio(e.recording_id, e.audio_start_sample, e.audio_stop_sample)
        log_mel(audio[:, 0], rec.sample_rate_hz)
    return time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="960x720, 12 s, 4 s episodes")
    parser.add_argument("--keep", type=Path, help="copy the HTML report here to look at it")
    parser.add_argument(
        "--force-pool",
        action="store_true",
        help="draw through the process pool in the default-workers run, however few episodes",
    )
    args = parser.parse_args()
    if args.force_pool:
        from maniwav_data.report import passes

        passes.POOL_MIN_TASKS = 0
    if args.quick:
        w, h, dur, ep_s = 960, 720, 12.0, 4.0
    else:
        w, h, dur, ep_s = 2704, 2028, 30.0, 5.0
    from maniwav_data import ingest
    from maniwav_data.media.features import log_mel
    from maniwav_data.report import ReportConfig, build_report
    from maniwav_data.synth import Tap

    taps = tuple(Tap(t + 0.9) for t in np.arange(0.0, dur - 2.0, 2.5))
    src = generated_recording(
        f"report-h264-{w}x{h}-{dur:.0f}s", duration_s=dur, width=w, height=h, taps=taps
    )
    work = Path(tempfile.mkdtemp(prefix="bench-report-"))
    try:
        ws = work / "ws"
        ingest([src], ws, workers=1)
        audio_s = _episodes(ws, ep_s)
        minutes = audio_s / 60.0
        log_mel(np.zeros(16_000, np.float32), 16_000)  # librosa's one-time start-up, not per report
        build_report(ws, work / "out", episodes=["0"], workers=1)  # warm-up, untimed

        rows = []
        for label, config, workers in [
            ("report html, in-process", ReportConfig(format="html"), 1),
            ("report html, default workers", ReportConfig(format="html"), None),
            ("report json (checks only)", ReportConfig(format="json"), 1),
        ]:
            t0 = time.perf_counter()
            summary = build_report(ws, work / "out", config, workers=workers)
            rows.append((label, time.perf_counter() - t0))
            assert summary.episode_audio_s > 0
        base_s = _baseline(ws)
        print(f"{len(list((work / 'ws').glob('recordings/*')))} recording, {w}x{h} 59.94 fps, "
              f"{audio_s:.1f} s of episode audio in {ep_s:.0f} s episodes")  # fmt: skip
        for label, secs in rows:
            print(f"  {label:28s} {secs:7.2f} s  = {secs / minutes:6.2f} s per minute of audio")
        print(
            f"  {'baseline: decode every frame':28s} {base_s:7.2f} s  = {base_s / minutes:6.2f} s per minute of audio"
        )
        html_s = min(secs for label, secs in rows if label.startswith("report html"))
        if args.keep:
            build_report(ws, args.keep, workers=None)
        print(f"ratio report html / baseline: {html_s / base_s:.3f}")
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
