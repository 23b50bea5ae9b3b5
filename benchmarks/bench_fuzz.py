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
    args = parser.parse_args()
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


if __name__ == "__main__":
    sys.exit(main())
