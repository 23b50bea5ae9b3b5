"""Every Python example in docs/ runs as a plain script file, as a user pastes it: no
``if __name__ == "__main__":`` guard, process pools included (issue 15: the spawn pool
re-ran such scripts and every task failed).

The examples run in doc order in one folder that holds what their prose assumes:
``./gopro`` (generated GoPro recordings with taps and still intervals), a workspace
``ws`` that already holds a UMI session with demos ``cam-a`` and ``cam-b`` (the alignment
example's),
``ESC-50-master`` and ``robot-noise`` (the real noise fixtures). Examples that need a
service we do not have here (object storage, a Dask scheduler at tcp://head) are listed
with the reason, so a new example cannot be skipped silently.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import os
import re
import subprocess
import sys
from datetime import timedelta
from pathlib import Path

import numpy as np
import pytest

from maniwav_data import Workspace, ingest
from maniwav_data.synth import RecordingSpec, Tap, write_recording
from maniwav_data.synth.spec import DEFAULT_CREATION_TIME

PROJECT_ROOT = Path(__file__).resolve().parents[1]
DOCS = PROJECT_ROOT / "docs"
ORDER = (
    "ingest.md",
    "workspace.md",
    "calibrate-latency.md",
    "split.md",
    "augment.md",
    "export.md",
    "report.md",
    "scale-out.md",
    "torch.md",
    "demo.md",
    "architecture.md",
)
NEEDS_A_SERVICE = re.compile(r"s3://|gs://|tcp://")
# variables the prose around a fragment defines ("`window` is `(n,)` float at the
# banks' rate"); given to the fragment as a preamble
CONTEXT = {
    "window": (
        "import numpy as np\n"
        "window = np.random.default_rng(1).standard_normal(96_000).astype(np.float32) * 0.1\n"
        "seed, episode_index, window_index, epoch = 0, 0, 0, 0\n"
        "rng = np.random.default_rng(2)\n"
    ),
    "audio": (
        "import numpy as np\n"
        "audio = np.random.default_rng(1).standard_normal(48_000).astype(np.float32) * 0.1\n"
    ),
}
SPEC = RecordingSpec(
    duration_s=9.0,
    still_intervals_s=((0.0, 1.3), (4.2, 5.4)),
    taps=(Tap(1.8, 0.6), Tap(2.7, 0.5), Tap(3.6, 0.7), Tap(6.2, 0.6), Tap(7.4, 0.5)),
    audio_latency_s=0.05,
    seed=5,
)


def examples() -> list[tuple[str, int, str]]:
    """``(doc name, index in the doc, code)`` of every ```python block, in run order."""
    names = [n for n in ORDER if (DOCS / n).exists()]
    names += sorted(p.name for p in DOCS.glob("*.md") if p.name not in names)
    found = []
    for name in names:
        blocks = re.findall(r"```python\n(.*?)```", (DOCS / name).read_text(), re.S)
        found += [(name, i, code) for i, code in enumerate(blocks)]
    return found


# fragments of a longer program, shown to explain one call
SKETCHES: dict[tuple[str, int], str] = {}


def _needs(name: str, index: int, code: str) -> str | None:
    """Why an example cannot run here, or None."""
    if (name, index) in SKETCHES:
        return SKETCHES[name, index]
    if NEEDS_A_SERVICE.search(code):
        return "needs object storage or a Dask scheduler"
    for module in re.findall(r"^\s*(?:from|import) (\w+)", code, re.M):
        if importlib.util.find_spec(module) is None:
            return f"{module} is not installed"
    return None


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory, fixtures_dir: Path) -> Path:
    root = tmp_path_factory.mktemp("docs")

    # each file recorded a minute after the one before: the same bytes would be one
    # recording (ingest knows recordings by content)
    def at(k: int) -> RecordingSpec:
        return dataclasses.replace(SPEC, creation_time=DEFAULT_CREATION_TIME + timedelta(minutes=k))

    for k, name in enumerate(("GX010001.MP4", "GX010002.MP4")):
        write_recording(root / "gopro" / name, at(k))
    # a UMI session (its recordings are role "demo", as workspace.md's example reads)
    for k, name in enumerate(("a.MP4", "b.MP4")):
        write_recording(root / "cam" / "raw_videos" / name, at(k + 2))
    write_recording(root / "cam" / "raw_videos" / "mapping.MP4", RecordingSpec(duration_s=2.0))
    assert not ingest([root / "cam"], root / "ws", workers=1).failed
    # calibrate-latency.md's plain-file alignment: a real clip, and the same sound 0.25 s
    # later on an external recorder
    import soundfile as sf

    clip, rate = sf.read(fixtures_dir / "impulses" / "HandClap-Med.wav", dtype="float32")
    clip = clip if clip.ndim == 1 else clip[:, 0]
    ambient = np.random.default_rng(3).standard_normal(3 * rate).astype(np.float32) * 1e-3
    camera = ambient.copy()
    camera[rate // 2 : rate // 2 + len(clip)] += clip
    sf.write(root / "camera.wav", camera, rate)
    sf.write(root / "recorder.flac", np.concatenate([ambient[: rate // 4], camera]), rate)
    (root / "ESC-50-master").symlink_to(fixtures_dir / "noise" / "esc50-mini")
    (root / "robot-noise").symlink_to(fixtures_dir / "noise" / "contact")
    # build_robot_bank's example writes robot-noise/: it runs in a folder of its own
    (root / "bank").mkdir()
    (root / "bank" / "robot-runs").symlink_to(fixtures_dir / "noise" / "contact")
    return root


def test_every_python_example_in_the_docs_runs_as_a_plain_script(folder: Path):
    ran, skipped = [], []
    env = {**os.environ, "HOME": str(folder / "home"), "MANIWAV_CACHE_DIR": str(folder / "cache")}
    for name, index, code in examples():
        why = _needs(name, index, code)
        if why is not None:
            skipped.append((name, index, why))
            continue
        preamble = "".join(text for var, text in CONTEXT.items() if _uses_undefined(code, var))
        script = folder / f"example_{name.removesuffix('.md')}_{index}.py"
        script.write_text(preamble + code)  # as pasted: no __main__ guard
        cwd = folder / "bank" if "build_robot_bank(" in code else folder
        proc = subprocess.run(
            [sys.executable, str(script)],
            cwd=cwd,
            env=env,
            capture_output=True,
            text=True,
            timeout=900,
        )
        assert proc.returncode == 0, f"{name} example {index}:\n{code}\n{proc.stderr[-3000:]}"
        assert "worker failed" not in proc.stdout + proc.stderr
        ran.append((name, index))

    # what the examples were to produce is there
    ws = Workspace.open(folder / "ws")
    ids = sorted(r.recording_id for r in ws.recordings())
    assert ids == ["cam-a", "cam-b", "cam-mapping", "gopro-GX010001", "gopro-GX010002"]
    assert all(r["status"] == "ok" for r in ws.manifest["recordings"])
    for made in (
        "calibration.json",
        "alignment.json",
        "episodes.parquet",
        "augment/provenance.parquet",
        "export/dataset.zarr.zip",
        "report/index.html",
    ):
        assert (folder / "ws" / made).exists(), made
    assert (folder / "bank" / "robot-noise" / "bank.json").is_file()
    assert ("ingest.md", 0) in ran and ("augment.md", 0) in ran  # the pooled ones
    assert not (folder / "~").exists()  # cache_dir="~/.cache/..." means the home folder
    assert all(why for *_, why in skipped) and len(ran) >= 10, (ran, skipped)


def _uses_undefined(code: str, var: str) -> bool:
    """Whether ``code`` reads ``var`` without assigning it first."""
    uses = re.search(rf"\b{var}\b", code)
    assigns = re.search(rf"^\s*{var}\s*=", code, re.M)
    return bool(uses) and not (assigns and assigns.start() < uses.start())
