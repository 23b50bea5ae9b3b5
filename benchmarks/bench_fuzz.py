"""Fuzz at scale: many seeded mutations of a small recording through the ingest task.

Prints the outcomes (failed / flagged / ok), every contract violation (an internal error,
or an ``ok`` that lost frames or samples; see maniwav_data.synth.broken.fuzz_case), and
the time per damaged case as a ratio to ingesting the undamaged file in the same run
(a damaged file must not cost much more than a whole one). Exits 1 on any violation.

Run: ``python benchmarks/bench_fuzz.py [--cases N] [--seed S]`` (default 2000 cases).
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
    args = parser.parse_args()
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


if __name__ == "__main__":
    sys.exit(main())
