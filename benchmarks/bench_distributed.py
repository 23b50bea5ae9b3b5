"""Sharded export throughput (umi-zarr or LeRobot) on a Dask LocalCluster of 1 vs 2 worker
processes.

Baseline (same run, same machine): the 1-worker cluster. Each worker gets one decode and
one encode thread (``decode_threads=1, encode_threads=1``), so the ratio measures scaling
across processes, not FFmpeg's or the JPEG XL encoder's own threads. The one-process
export (``export_workspace``) is timed too, to show what sharding plus assembly costs.

    python benchmarks/bench_distributed.py [--recordings 4] [--duration-s 4] [--format lerobot]
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import generated_recording


def build_workspace(root: Path, n_recordings: int, duration_s: float) -> Path:
    from maniwav_data.ingestion.run import ingest
    from maniwav_data.store.episodes import write_episodes
    from maniwav_data.store.workspace import Workspace
    from maniwav_data.synth.episodes import frame_range_episodes

    src = root / "src"
    src.mkdir(parents=True)
    for k in range(n_recordings):
        path = generated_recording(f"dist-{duration_s:g}s-{k}", duration_s=duration_s, seed=k)
        (src / f"clip{k}.mp4").symlink_to(path)
    ws_root = root / "ws"
    summary = ingest([src], ws_root, workers=1)
    assert not summary.failed, summary.failed
    ws = Workspace.open(ws_root)
    episodes, _ = frame_range_episodes(ws, lambda n: [(0, n // 2), (n // 2, n - 1)])
    write_episodes(ws.location, episodes)
    return ws_root


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--recordings", type=int, default=4)
    parser.add_argument("--duration-s", type=float, default=4.0)
    parser.add_argument("--format", choices=("umi-zarr", "lerobot"), default="umi-zarr")
    args = parser.parse_args()

    import distributed

    from maniwav_data.execution.executor import DaskExecutor
    from maniwav_data.export import ExportConfig, export_workspace
    from maniwav_data.export.sharded import export_sharded

    options = ExportConfig(encode_threads=1, decode_threads=1)
    root = Path(tempfile.mkdtemp(prefix="bench-dist-"))
    try:
        ws = build_workspace(root, args.recordings, args.duration_s)
        t0 = time.perf_counter()
        fmt = args.format
        ref = export_workspace(ws, fmt, root / "ref.out", config=options)
        one_process_s = time.perf_counter() - t0
        frames = ref.n_frames
        print(
            f"{fmt}: {frames} frames in {len(ref.episodes)} episodes, {args.recordings} recordings"
        )
        print(
            f"one-process export_workspace: {one_process_s:6.2f} s {frames / one_process_s:7.1f} frames/s"
        )
        rates: dict[int, float] = {}
        for n_workers in (1, 2):
            with (
                distributed.LocalCluster(
                    n_workers=n_workers,
                    threads_per_worker=1,
                    processes=True,
                    host="127.0.0.1",
                    dashboard_address=":0",
                ) as cluster,
                distributed.Client(cluster) as client,
            ):
                # warm the workers (imports) so start-up is not counted
                client.run(lambda: __import__("maniwav_data.export.sharded"))
                t0 = time.perf_counter()
                summary = export_sharded(
                    ws,
                    root / f"dask{n_workers}.out",
                    config=options,
                    executor=DaskExecutor(client=client),
                    format=fmt,
                )
                seconds = time.perf_counter() - t0
            rates[n_workers] = summary.n_frames / seconds
            print(
                f"dask, {n_workers} worker(s):          {seconds:6.2f} s {rates[n_workers]:7.1f} frames/s"
            )
        ratio = rates[2] / rates[1]
        print(f"throughput ratio 2 workers / 1 worker: {ratio:.2f}x (ideal 2.00x on 2 free cores)")
        print(f"sharded 1-worker vs one-process: {rates[1] * one_process_s / frames:.2f}x")
        # the machine is shared: a load above the core count makes the ratio meaningless
        load = os.getloadavg()[0]
        print(f"load average {load:.1f} on {os.cpu_count()} cores during the run")
        assert np.isfinite(ratio)
    finally:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
