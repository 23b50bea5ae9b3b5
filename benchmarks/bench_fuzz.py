"""Fuzz at scale: many seeded mutations of a small recording through the ingest task.

Prints the outcomes (failed / flagged / ok), every contract violation (an internal error,
or an ``ok`` that lost frames or samples; see maniwav_data.synth.broken.fuzz_case), and
the time per damaged case as a ratio to ingesting the undamaged file in the same run
(a damaged file must not cost much more than a whole one). Exits 1 on any violation.

Class ``calibration inputs`` (:func:`calibration_inputs`): the generated hostile pairs of
maniwav_data.synth.hostile_audio through ``maniwav calibrate-latency --reference/--target``,
each in a process of its own: a lag to the sample or a one-line error (exit 2 or 5),
never an internal error (70), a hang (60 s) or a wrong lag; peak memory per case.

Run: ``python benchmarks/bench_fuzz.py [--cases N] [--seed S] [--only-calibration]``
(default 2000 cases).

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
    parser.add_argument("--only-calibration", action="store_true", help="only that class")
    parser.add_argument("--classes", action="store_true", help="run the hostile classes")
    args = parser.parse_args()
    if args.classes:
        return classes()
    calibration_problems = calibration_inputs()
    if args.only_calibration:
        return 1 if calibration_problems else 0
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
    return 1 if problems or calibration_problems else 0


# --- class: hostile calibration inputs (--reference/--target) ---------------------------

_CALIBRATION_CHILD = (
    "import atexit, resource, sys\n"
    "atexit.register(lambda: print(f'RSS_MB {resource.getrusage(resource.RUSAGE_SELF)"
    ".ru_maxrss / 1024:.0f}', file=sys.stderr))\n"
    "from maniwav_cli.app import main\n"
    "sys.exit(main(sys.argv[1:]))\n"
)


def calibration_inputs(timeout_s: float = 60.0) -> list[str]:
    """Run every hostile alignment case; print the counts; return the violations."""
    import json
    import subprocess

    from maniwav_data.synth.hostile_audio import alignment_cases

    folder = Path(tempfile.mkdtemp(prefix="bench-fuzz-calibration-"))
    counts = {"lag": 0, "refused": 0, "internal": 0, "hang": 0, "wrong": 0}
    problems: list[str] = []
    worst_mb = 0.0
    try:
        cases = alignment_cases(folder)
        for case in cases:
            out = folder / "alignment.json"
            out.unlink(missing_ok=True)
            argv = ["calibrate-latency", "--reference", case.reference, "--target", case.target]
            argv += [*case.args, "-o", str(out)]
            try:
                run = subprocess.run(
                    [sys.executable, "-c", _CALIBRATION_CHILD, *argv],
                    capture_output=True, text=True, timeout=timeout_s,
                )  # fmt: skip
            except subprocess.TimeoutExpired:
                counts["hang"] += 1
                problems.append(f"calibration {case.name}: no answer in {timeout_s:g} s")
                continue
            rss = [line for line in run.stderr.splitlines() if line.startswith("RSS_MB ")]
            worst_mb = max(worst_mb, float(rss[-1].split()[1]) if rss else 0.0)
            errors = [line for line in run.stderr.splitlines() if line.startswith("ERROR")]
            if run.returncode == 0:
                lag = json.loads(out.read_text())["lag_samples"]
                if case.expect == "refuse" or abs(lag - case.lag_samples) > 1:
                    counts["wrong"] += 1
                    problems.append(f"calibration {case.name}: lag {lag}, {case.expect} expected")
                else:
                    counts["lag"] += 1
            elif run.returncode in (2, 5) and len(errors) == 1 and case.expect != "lag":
                counts["refused"] += 1
            else:
                counts["internal" if run.returncode == 70 else "wrong"] += 1
                problems.append(f"calibration {case.name}: exit {run.returncode}: {errors}")
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    print(f"class calibration inputs: {len(cases)} cases; {counts}; peak {worst_mb:.0f} MB a case")
    for problem in problems:
        print(f"VIOLATION {problem}")
    return problems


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
