"""Deployment observation cost and memory: ``ObservationBuilder.observation()`` with ``ast``
features and two 224 px images, against the 100 ms of ManiWAV's 10 Hz control loop.

One process pinned to one core (``sched_setaffinity``), BLAS on one thread. Rows, each the
median CPU time (``time.process_time``) of ``--calls`` calls:

- ``observation``: one ``observation()`` on fed streams (window cut from the ring,
  the AST chain, images to tensors, poses);
- ``ready_time_s``: finding the newest complete frame (the control loop calls both);
- ``ast features only``: :func:`~maniwav_data.media.features.ast_features` on the same
  window: the floor any deployment of an AST policy pays;
- ``training sample``: ``ManiwavDataset.__getitem__`` of the same configuration (JPEG
  decoding included), the baseline measured in the same run;
- ``observation + noise reduction``: with ManiWAV's test-time noise reduction
  (``DatasetConfig.noise_reduction``, noisereduce non-stationary; 10 calls).

Memory: ``--minutes`` of simulated streams (59.94 fps 224 px frames, 48 kHz audio in
800-sample blocks, poses and widths at 100 Hz, one observation every 10 s), the process's
RSS printed along the way; it stays flat (the buffers are rings of fixed size, their pages
touched during the first seconds: the change is counted from the first minute).

    python benchmarks/bench_deploy.py [--calls 200] [--minutes 60]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import CACHE

BUDGET_MS = 100.0
GOAL_MS = 5.0


def _rss_mib() -> float:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def _cpu_ms(fn, calls: int) -> float:
    times = []
    for _ in range(calls):
        t0 = time.process_time()
        fn()
        times.append(time.process_time() - t0)
    return 1e3 * statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--calls", type=int, default=200)
    parser.add_argument("--minutes", type=float, default=60.0)
    args = parser.parse_args()

    os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)
    import torch

    torch.set_num_threads(1)
    from maniwav_data.deploy import ObservationBuilder
    from maniwav_data.deploy.replay import export_streams, replay
    from maniwav_data.media.features import ast_features
    from maniwav_data.torch import DatasetConfig, ManiwavDataset, NoiseReduction
    from maniwav_data.torch.demo import TrainingExportSpec, write_training_export
    from maniwav_data.torch.store import ExportReader

    root = CACHE / "deploy"
    export = root / "ws" / "export" / "dataset.zarr.zip"
    if not export.exists():
        write_training_export(root, TrainingExportSpec(n_demos=1, duration_s=4.0))
    config = DatasetConfig(audio_features="ast", overlap_decode=False)
    ds = ManiwavDataset(export, config)
    builder = ObservationBuilder.from_export(export, config, latency=ds.offset_s)
    with ExportReader(export) as reader:
        streams = export_streams(reader, 0)
        anchor = int(np.sum(ds.index[:, 3] == 0)) - 1
        for _ in replay(builder, streams, [anchor], np.random.default_rng(0)):
            pass
    t = float(streams.frame_time_s[anchor])
    obs = builder.observation(t)
    assert obs["camera0_rgb"].shape == (2, 3, 224, 224) and obs["mic_0"].shape == (200, 64)
    info = builder.describe(t)
    lo, hi = info.audio_window
    window = builder._audio.read(0, lo, hi)
    i = int(np.flatnonzero(ds.index[:, 0] == int(ds.index[0, 1]) + anchor)[0])

    rows = {
        "observation": _cpu_ms(lambda: builder.observation(t), args.calls),
        "ready_time_s": _cpu_ms(builder.ready_time_s, args.calls),
        "ast features only": _cpu_ms(lambda: ast_features(window, 48_000), args.calls),
        "training sample": _cpu_ms(lambda: ds[i], max(20, args.calls // 4)),
    }
    # ManiWAV's test-time noise reduction (noisereduce, non-stationary) on the same window
    nr_config = replace(config, noise_reduction=NoiseReduction())
    nr_builder = ObservationBuilder.from_export(export, nr_config, latency=ds.offset_s)
    with ExportReader(export) as reader:
        for _ in replay(nr_builder, export_streams(reader, 0), [anchor], np.random.default_rng(0)):
            pass
    rows["observation + noise reduction"] = _cpu_ms(lambda: nr_builder.observation(t), 10)
    print(f"CPU time per call, one core, median of {args.calls} calls:")
    for name, ms in rows.items():
        print(
            f"  {name:<30} {ms:7.2f} ms   {ms / BUDGET_MS:6.3f} of the 100 ms budget   "
            f"{ms / rows['training sample']:5.2f}x the training sample"
        )
    verdict = "under" if rows["observation"] < GOAL_MS else "over"
    print(f"  observation() is {verdict} the {GOAL_MS:.0f} ms goal")

    # ---- memory over simulated hours -------------------------------------------------------
    fps, rate = float(builder.spec.frame_rate), builder.spec.sample_rate_hz
    image = np.asarray(streams_frame(export), np.uint8)
    block = np.zeros(800, np.float32)
    builder.reset()
    t0 = 1000.0
    n_frames = int(args.minutes * 60 * fps)
    next_block, next_pose, next_obs = 0, 0, 10.0
    marks = [m for m in (1.0, 5.0, 15.0, 30.0) if m < args.minutes]
    rss_at: list[tuple[float, float]] = [(0.0, _rss_mib())]
    wall0 = time.perf_counter()
    for k in range(n_frames):
        t_frame = t0 + k / fps
        while t0 + next_pose / 100 <= t_frame + 0.2:
            tp = t0 + next_pose / 100
            builder.add_pose(tp, np.array([0.1, 0.0, 0.0, 0.0, 0.0, 0.1]))
            builder.add_gripper(tp, 0.05)
            next_pose += 1
        while t0 - 0.5 + (next_block + 1) * 800 / rate <= t_frame:
            builder.add_audio(t0 - 0.5 + next_block * 800 / rate, block)
            next_block += 1
        builder.add_frame(t_frame, image)
        if t_frame - t0 >= next_obs:
            builder.observation(builder.ready_time_s())
            next_obs += 10.0
        minutes = (k + 1) / fps / 60
        if marks and minutes >= marks[0]:
            rss_at.append((marks.pop(0), _rss_mib()))
    rss_at.append((args.minutes, _rss_mib()))
    wall = time.perf_counter() - wall0
    print(f"memory over {args.minutes:g} simulated minutes ({wall:.0f} s of feeding):")
    for minutes, rss in rss_at:
        print(
            f"  after {minutes:5.1f} min   RSS {rss:7.1f} MiB   {rss - rss_at[1][1]:+6.1f} MiB since 1 min"
        )


def streams_frame(export: Path) -> np.ndarray:
    from maniwav_data.torch.store import ExportReader

    with ExportReader(export) as reader:
        return reader.frames(np.array([0]))[0]


if __name__ == "__main__":
    main()
