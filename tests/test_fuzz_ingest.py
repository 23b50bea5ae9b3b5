"""Fuzz: a few hundred seeded mutations of a small recording, none an internal error,
none a silent ``ok`` for a file that lost frames or samples.

Each case is a damaged copy (cut, bit flips in the index or the media data, a faststart
copy cut short, a zeroed run; maniwav_data.synth.broken.mutate) given to the per-recording
ingest task (fuzz_case). An ``ok`` record must hold every frame and sample of the original,
all present in the damaged file as FFmpeg reads it packet by packet (media_present). Video
bytes are not decoded at ingest (it reads only the index), so a flipped bit inside a frame
that is present is found by the stages that decode it, not here.
benchmarks/bench_fuzz.py runs the same loop with more cases.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from maniwav_data.synth.broken import fuzz_case, media_present, mutate
from maniwav_data.synth.recording import write_recording
from maniwav_data.synth.spec import RecordingSpec

CASES = int(os.environ.get("MANIWAV_FUZZ_CASES", "200"))


@pytest.fixture(scope="module")
def base(tmp_path_factory: pytest.TempPathFactory) -> tuple[bytes, int, int]:
    """A 1 s 64x48 recording with telemetry: its bytes, frames and samples."""
    path = tmp_path_factory.mktemp("fuzz") / "base.mp4"
    write_recording(path, RecordingSpec(duration_s=1.0, width=64, height=48, seed=3))
    present = media_present(path)
    assert present is not None
    return path.read_bytes(), *present


def test_the_undamaged_base_is_ok(base, tmp_path: Path):
    data, frames, samples = base
    assert (frames, samples) == (60, 48128)
    assert fuzz_case(data, frames, samples, tmp_path, "base") == ("ok", "")


def test_seeded_mutations_are_never_an_internal_error_or_a_silent_ok(base, tmp_path: Path):
    data, frames, samples = base
    rng = np.random.default_rng(13)
    outcomes: dict[str, int] = {}
    problems = []
    for i in range(CASES):
        damaged, kind = mutate(data, rng)
        outcome, problem = fuzz_case(damaged, frames, samples, tmp_path, f"case{i:04d}-{kind}")
        outcomes[outcome] = outcomes.get(outcome, 0) + 1
        if problem:
            problems.append(problem)
        (tmp_path / f"case{i:04d}-{kind}.mp4").unlink()
        shutil.rmtree(tmp_path / "ws", ignore_errors=True)
    assert problems == []
    # the mix is real: some damage is harmless (a flip in unused bytes), most is not
    assert outcomes.get("failed", 0) > CASES // 4, outcomes
