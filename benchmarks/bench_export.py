"""Benchmark of ``maniwav export --format umi-zarr`` on a generated 2.7K 59.94 fps recording.

Speed: export frames per second (decode, centre crop, area resize to 224, JPEG XL, audio
blocks, write) against ``ffmpeg -i FILE -vf scale=224:224 -f null -`` on the same file in
the same run (target: at least 0.8x). The ffmpeg CLI is installed with
``apt-get install -y ffmpeg`` when missing; if that is impossible the baseline is PyAV
decode + scale to 224x224, and the output says so. Runs alternate (baseline, export, ...)
and the best of each is kept, so a busy machine penalises both alike; CPU time per frame is
printed as well, which load affects less.

Memory: peak resident memory of exports of 1 and of 4 episodes of ``--memory-episode-s``
seconds (default 60) each, every export in its own process (target: below 1.5 GB and not
growing with the number of episodes).

    python benchmarks/bench_export.py [--seconds 10] [--repeat 2] [--memory-episode-s 60]
                                      [--skip-memory] [--workdir /tmp/maniwav-bench-export]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path

import av

from maniwav_data import Workspace, ingest
from maniwav_data.episodes import Episode, write_episodes
from maniwav_data.export import ExportOptions, export_workspace
from maniwav_data.synth import RecordingSpec, write_recording

WIDTH, HEIGHT = 2704, 2028


def _recording(folder: Path, seconds: float) -> Path:
    """A generated 2.7K 59.94 fps H.264 recording (kept between runs)."""
    path = folder / f"src-{seconds:g}s" / "GX010001.MP4"
    marker = path.with_suffix(".json")
    spec = RecordingSpec(duration_s=seconds, width=WIDTH, height=HEIGHT, seed=1)
    if not (path.exists() and marker.exists()):
        t0 = time.perf_counter()
        write_recording(path, spec)
        marker.write_text(json.dumps({"seconds": seconds, "width": WIDTH, "height": HEIGHT}))
        print(f"generated {path} ({spec.n_frames} frames) in {time.perf_counter() - t0:.0f} s")
    return path


def _workspace(folder: Path, source: Path, n_episodes: int) -> Path:
    """Ingest ``source`` and write ``n_episodes`` episodes, each over the whole recording."""
    root = folder / f"ws-{source.parent.name}-{n_episodes}ep"
    if not (root / "episodes.parquet").exists():
        ingest([source.parent], root, workers=1)
        ws = Workspace.open(root)
        rec = ws.recordings()[0]
        times = ws.frame_times_s(rec.recording_id)
        end = float(times[-1] + 1 / rec.frame_rate)
        episodes = [
            Episode(
                episode_id=f"{rec.recording_id}-e{i:03d}",
                episode_index=i,
                recording_id=rec.recording_id,
                start_s=float(times[0]),
                end_s=end,
                start_frame=0,
                stop_frame=rec.n_frames,
                audio_start_sample=0,
                audio_stop_sample=rec.n_samples,
                source="file",
            )
            for i in range(n_episodes)
        ]
        write_episodes(root, episodes)
    return root


def _ensure_ffmpeg() -> str | None:
    exe = shutil.which("ffmpeg")
    if exe is None and shutil.which("apt-get") and os.geteuid() == 0:
        print("ffmpeg CLI missing: apt-get install -y ffmpeg")
        subprocess.run(["apt-get", "install", "-y", "ffmpeg"], capture_output=True, check=False)
        exe = shutil.which("ffmpeg")
    return exe


def _children_cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _self_cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _baseline(source: Path, n_frames: int, ffmpeg: str | None) -> tuple[float, float]:
    """``(frames/s, CPU ms/frame)`` of the baseline decode + scale to 224x224."""
    t0, c0 = time.perf_counter(), (_children_cpu_s() if ffmpeg else _self_cpu_s())
    if ffmpeg:
        cmd = [ffmpeg, "-v", "error", "-i", str(source), "-vf", "scale=224:224", "-f", "null", "-"]
        subprocess.run(cmd, check=True)
        cpu = _children_cpu_s() - c0
    else:
        with av.open(str(source)) as container:
            stream = container.streams.video[0]
            stream.thread_type = "AUTO"
            for frame in container.decode(stream):
                frame.to_ndarray(width=224, height=224, format="rgb24")
        cpu = _self_cpu_s() - c0
    return n_frames / (time.perf_counter() - t0), cpu / n_frames * 1000


def _export(root: Path, out: Path, effort: int) -> tuple[float, float, int]:
    c0 = _self_cpu_s()
    options = ExportOptions(jpegxl_effort=effort)
    summary = export_workspace(root, "umi-zarr", out, force=True, options=options)
    return summary.frames_per_s, (_self_cpu_s() - c0) / summary.n_frames * 1000, summary.n_frames


def _peak_rss_mb(root: Path, out: Path) -> tuple[float, float]:
    """``(peak RSS MB, seconds)`` of one export in a fresh process.

    The child reports its own ``VmHWM``: the ``ru_maxrss`` of a child includes the parent's
    resident size at fork, which Linux keeps across ``exec``.
    """
    code = (
        "import sys; from maniwav_data.export import ExportOptions, export_workspace; "
        "export_workspace(sys.argv[1], 'umi-zarr', sys.argv[2], force=True); "
        "print([l for l in open('/proc/self/status') if l.startswith('VmHWM')][0].split()[1])"
    )
    t0 = time.perf_counter()
    done = subprocess.run(
        [sys.executable, "-c", code, str(root), str(out)], capture_output=True, text=True
    )
    if done.returncode != 0:
        raise SystemExit(f"export subprocess failed: {done.stderr.strip()[-500:]}")
    return int(done.stdout.strip().splitlines()[-1]) / 1024, time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="speed clip length (s)")
    parser.add_argument("--repeat", type=int, default=2, help="runs of each side (best kept)")
    parser.add_argument("--memory-episode-s", type=float, default=60.0, help="episode length (s)")
    parser.add_argument(
        "--jpegxl-effort", type=int, default=ExportOptions().jpegxl_effort, help="JPEG XL effort"
    )
    parser.add_argument("--skip-memory", action="store_true", help="only the speed benchmark")
    parser.add_argument("--workdir", type=Path, default=Path("/tmp/maniwav-bench-export"))
    args = parser.parse_args()
    work = args.workdir
    work.mkdir(parents=True, exist_ok=True)

    source = _recording(work, args.seconds)
    root = _workspace(work, source, 1)
    n_frames = Workspace.open(root).recordings()[0].n_frames
    ffmpeg = _ensure_ffmpeg()
    label = "ffmpeg -vf scale=224:224 -f null" if ffmpeg else "PyAV decode + scale (no ffmpeg CLI)"
    base, ours = [], []
    for _ in range(max(1, args.repeat)):
        base.append(_baseline(source, n_frames, ffmpeg))
        ours.append(_export(root, work / "speed.zarr.zip", args.jpegxl_effort)[:2])
    best_base = max(base)
    best_ours = max(ours)
    print(
        f"{WIDTH}x{HEIGHT} 59.94 fps H.264, {n_frames} frames, {os.cpu_count()} CPUs, "
        f"load {os.getloadavg()[0]:.1f}"
    )
    print(f"baseline ({label}): {best_base[0]:.1f} frames/s, {best_base[1]:.1f} CPU ms/frame")
    print(
        f"umi-zarr export (JPEG XL effort {args.jpegxl_effort}): {best_ours[0]:.1f} frames/s, {best_ours[1]:.1f} CPU ms/frame"
    )
    ratio = best_ours[0] / best_base[0]
    print(
        f"ratio export/baseline: {ratio:.2f} (target >= 0.80: {'met' if ratio >= 0.8 else 'NOT met'}); "
        f"CPU-time ratio {best_base[1] / best_ours[1]:.2f}"
    )

    if args.skip_memory:
        return
    long_source = _recording(work, args.memory_episode_s)
    peaks = []
    for n in (1, 4):
        ws_root = _workspace(work, long_source, n)
        peak, seconds = _peak_rss_mb(ws_root, work / f"memory-{n}.zarr.zip")
        frames = n * Workspace.open(ws_root).recordings()[0].n_frames
        peaks.append(peak)
        print(
            f"peak RSS, {n} episode(s) of {args.memory_episode_s:g} s ({frames} frames): "
            f"{peak:.0f} MB ({frames / seconds:.1f} frames/s)"
        )
    growth = peaks[1] - peaks[0]
    print(
        f"memory target (< 1536 MB, not growing): {'met' if max(peaks) < 1536 and growth < 100 else 'NOT met'}"
        f" (4 vs 1 episode: {growth:+.0f} MB)"
    )


if __name__ == "__main__":
    main()
