"""Fuzz at scale: many seeded mutations of a small recording through the ingest task.

Prints the outcomes (failed / flagged / ok), every contract violation (an internal error,
or an ``ok`` that lost frames or samples; see maniwav_data.synth.broken.fuzz_case), and
the time per damaged case as a ratio to ingesting the undamaged file in the same run
(a damaged file must not cost much more than a whole one). Exits 1 on any violation.

Run: ``python benchmarks/bench_fuzz.py [--cases N] [--seed S]`` (default 2000 cases).

``--classes`` runs the hostile-input classes of maniwav_data/synth/hostile.py instead
(odd files given as .MP4, kill -9 of every export format and a re-run, 0- and 1-frame
episodes in every format, cut/flipped/replaced chunks re-zipped into the torch loader, a
full disk for every writer: that one needs root to mount a tmpfs) and prints, per class,
the cases, how many were refused and ok, the contract violations and the peak memory of
the worst input. Exits 1 on any violation.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from maniwav_data.synth.broken import fuzz_case, media_present, mutate
from maniwav_data.synth.recording import write_recording
from maniwav_data.synth.spec import RecordingSpec


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=2000)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--classes", action="store_true", help="run the hostile classes")
    args = parser.parse_args()
    if args.classes:
        return classes()
    folder = Path(tempfile.mkdtemp(prefix="bench-fuzz-"))
    try:
        base = folder / "base.mp4"
        write_recording(base, RecordingSpec(duration_s=1.0, width=64, height=48, seed=3))
        present = media_present(base)
        assert present is not None
        frames, samples = present
        data = base.read_bytes()
        t0 = time.perf_counter()
        for k in range(5):
            fuzz_case(data, frames, samples, folder, f"whole{k}")
            shutil.rmtree(folder / "ws", ignore_errors=True)
        whole_s = (time.perf_counter() - t0) / 5
        rng = np.random.default_rng(args.seed)
        outcomes: dict[str, int] = {}
        problems = []
        worst = 0.0
        t0 = time.perf_counter()
        for i in range(args.cases):
            damaged, kind = mutate(data, rng)
            t = time.perf_counter()
            outcome, problem = fuzz_case(damaged, frames, samples, folder, f"case{i:05d}-{kind}")
            worst = max(worst, time.perf_counter() - t)
            outcomes[outcome] = outcomes.get(outcome, 0) + 1
            if problem:
                problems.append(problem)
            (folder / f"case{i:05d}-{kind}.mp4").unlink()
            shutil.rmtree(folder / "ws", ignore_errors=True)
        per_case_s = (time.perf_counter() - t0) / args.cases
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    print(f"cases: {args.cases} (seed {args.seed}); outcomes: {outcomes}")
    print(f"undamaged ingest: {whole_s * 1000:.1f} ms")
    print(f"damaged case: {per_case_s * 1000:.1f} ms mean, ratio {per_case_s / whole_s:.2f}")
    print(f"slowest damaged case: ratio {worst / whole_s:.2f}")
    for problem in problems:
        print(f"VIOLATION {problem}")
    return 1 if problems else 0


def classes() -> int:
    """Every hostile class on one generated workspace (1- and 2-frame episodes)."""
    import dataclasses

    from maniwav_data import Workspace, ingest
    from maniwav_data.augment import AugmentConfig, augment_workspace
    from maniwav_data.export import export_workspace
    from maniwav_data.split import split_workspace
    from maniwav_data.store.episodes import write_episodes
    from maniwav_data.synth import hostile
    from maniwav_data.synth.noise import write_esc50_like

    folder = Path(tempfile.mkdtemp(prefix="bench-classes-"))
    cases: list[hostile.Case] = []
    try:
        src = folder / "src" / "GX010001.MP4"
        write_recording(src, RecordingSpec(duration_s=2.0, width=160, height=120, seed=3))
        ws = folder / "ws"
        ingest([src.parent], ws, workers=1)
        split_workspace(ws, "file")
        base = Workspace.open(ws)
        (whole,) = base.episodes()
        times = base.frame_times_s(whole.recording_id)
        tiny = [
            dataclasses.replace(
                whole,
                episode_id=f"{whole.episode_id}-{a}",
                episode_index=k,
                start_frame=a,
                stop_frame=b,
                start_s=float(times[a]),
                end_s=float(times[b - 1] + (times[1] - times[0])),
                audio_start_sample=int(base.sample_index(whole.recording_id, float(times[a]))),
                audio_stop_sample=int(base.sample_index(whole.recording_id, float(times[b]))),
            )
            for k, (a, b) in enumerate(((6, 7), (20, 22)))
        ]
        write_episodes(base.location, tiny, None)
        esc50 = write_esc50_like(folder / "esc50", clips_per_class=1)
        cases += hostile.odd_sources(folder / "odd", src)
        cases += hostile.killed_exports(ws, folder / "killed")
        one = folder / "one"
        shutil.copytree(ws, one)
        augment_workspace(
            one, AugmentConfig(esc50=esc50, copies=2, cache_dir=folder / "cache"), workers=1
        )
        zero = folder / "zero"
        shutil.copytree(ws, zero)
        empty = dataclasses.replace(
            tiny[0], episode_id="empty", episode_index=2, start_frame=30, stop_frame=30
        )
        write_episodes(Workspace.open(zero).location, [*tiny, empty], None)
        cases += hostile.tiny_episodes(one, zero, folder / "tiny")
        export = folder / "dataset.zarr"
        export_workspace(ws, "umi-zarr", export, latency=0.0)
        cases += hostile.damaged_training_exports(export, folder / "damaged", max_keys=40)
        with hostile.small_fs(folder / "fs") as fs:
            if fs is None:
                print("full_disk: skipped (needs root to mount a tmpfs)")
            else:
                left = (0.05, 0.2, 0.4, 0.6, 0.8)
                cases += hostile.full_disk(ws, fs, esc50, folder / "cache", left)
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    print(f"{'class':26} {'cases':>5} {'refused':>7} {'ok':>4} {'violations':>10} {'peak MiB':>8}")
    for name, row in hostile.counts(cases).items():
        print(
            f"{name:26} {row['cases']:5d} {row['refused']:7d} {row['ok']:4d} "
            f"{row['violations']:10d} {row['peak_mib']:8.0f}"
        )
    bad = [c for c in cases if c.violation]
    for c in bad:
        print(f"VIOLATION {c.cls} {c.name}: {c.violation}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
