"""LeRobot with audio: the per-frame block feature of the LeRobot export
(``--lerobot-audio-blocks``) and :class:`LeRobotAudioWindows`.

The reference is the umi-zarr export of the same workspace with the same offset: its
``data/mic_0`` blocks and :class:`ManiwavDataset`'s windows and features for the same
frames. With ``MANIWAV_LEROBOT_PYTHON`` (a venv with lerobot 0.4.x and the adapter's
dependencies, docs/torch.md) the real ``LeRobotDataset`` loads and windows the feature,
the wrapper runs over it, and ``lerobot-train`` trains on the export.
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

torch = pytest.importorskip("torch")

from maniwav_data.export import ExportConfig, LeRobotConfig, export_workspace  # noqa: E402
from maniwav_data.export.common import BLOCK_RULE  # noqa: E402
from maniwav_data.torch import DatasetConfig, ManiwavDataset, SamplerConfig  # noqa: E402
from maniwav_data.torch.demo import TrainingExportSpec, write_training_export  # noqa: E402
from maniwav_data.torch.lerobot_audio import LeRobotAudioWindows  # noqa: E402
from maniwav_data.torch.store import ExportReader  # noqa: E402

KEY = "observation.audio.mic_0"
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def exports(tmp_path_factory) -> tuple[Path, Path]:
    """(umi-zarr, lerobot with blocks) of one workspace, the same 60 ms offset."""
    root = tmp_path_factory.mktemp("lerobot_audio")
    spec = TrainingExportSpec(n_demos=3, duration_s=4.0)
    zarr = write_training_export(root, spec)
    lerobot = root / "ws" / "export" / "lerobot"
    export_workspace(
        root / "ws",
        "lerobot",
        lerobot,
        latency=spec.latency_s,
        config=ExportConfig(lerobot=LeRobotConfig(audio_blocks=True)),
    )
    return zarr, lerobot


def _by_frame(zarr: Path, **kwargs) -> tuple[ManiwavDataset, dict[int, int]]:
    """A dataset with a sample at every frame (action padding) and ``{frame: sample}``."""
    sampler = SamplerConfig(action_padding=True, audio_end_after_frame_s=1 / 60)
    ds = ManiwavDataset(zarr, DatasetConfig(sampler=sampler, **kwargs))
    return ds, {int(c): i for i, c in enumerate(ds.index[:, 0])}


def _picks(zarr: Path) -> list[int]:
    with ExportReader(zarr) as r:
        ends = r.episode_ends
    # near an episode start (window mostly before it), inside each episode, the last frame
    return [5, 150, int(ends[0]) + 130, int(ends[1]) + 10, int(ends[-1]) - 1]


def test_blocks_are_the_block_rules_blocks(exports: tuple[Path, Path]) -> None:
    zarr, lerobot = exports
    info = json.loads((lerobot / "meta/info.json").read_text())
    assert info["features"][KEY] == {"dtype": "float32", "shape": [800], "names": None}
    assert info["features"]["observation.audio.mic_1"]["shape"] == [800]
    blocks = info["maniwav"]["audio_blocks"]
    assert blocks["samples_per_block"] == 800 and blocks["block_rule"] == BLOCK_RULE
    assert blocks["features"] == {KEY: "contact", "observation.audio.mic_1": "environment"}
    assert blocks["audio_video_offset_s"] == pytest.approx(0.06)
    stats = json.loads((lerobot / "meta/stats.json").read_text())
    assert len(stats[KEY]["min"]) == 800 and stats[KEY]["count"] == [info["total_frames"]]
    table = pq.read_table(lerobot / "data/chunk-000/file-000.parquet")
    with ExportReader(zarr) as r:
        for k in (0, 1):
            ours = np.stack(
                table.column(f"observation.audio.mic_{k}").to_numpy(zero_copy_only=False)
            )
            np.testing.assert_array_equal(ours, r.array(f"data/mic_{k}").read_all())
        # and each block is the continuous audio at the frame's block start
        idx = np.asarray(r.rows("audio_frame_index"))
        for g in (3, 400, len(idx) - 1):
            np.testing.assert_array_equal(ours[g], r.audio("environment", idx[g], idx[g] + 800))


def test_the_sharded_export_writes_the_same_files(exports: tuple[Path, Path]) -> None:
    """Shards on worker processes, then the same assembly: file for file the same."""
    _, lerobot = exports
    sharded = lerobot.with_name("lerobot-sharded")
    export_workspace(
        lerobot.parents[1],
        "lerobot",
        sharded,
        latency=0.06,
        config=ExportConfig(lerobot=LeRobotConfig(audio_blocks=True)),
        workers=2,
    )
    for rel in ("data/chunk-000/file-000.parquet", "meta/info.json", "meta/stats.json"):
        assert (sharded / rel).read_bytes() == (lerobot / rel).read_bytes(), rel


@pytest.mark.parametrize("features", ["raw", "ast", "log_mel"])
def test_the_wrapper_gives_maniwav_datasets_window(
    exports: tuple[Path, Path], features: str
) -> None:
    """The wrapper's window (read from the export's WAVs) is ManiwavDataset's for the same
    frame, zero-padded the same way, and so are its features."""

    class Items:  # what the wrapper reads of a LeRobotDataset item: its global index
        root = exports[1]

        def __len__(self) -> int:
            return 10**6

        def __getitem__(self, i: int) -> dict:
            return {"index": torch.tensor(i)}

    zarr, _ = exports
    ds, sample_of = _by_frame(zarr, audio_features=features)
    wrapped = LeRobotAudioWindows(Items(), audio_features=features, audio_end_after_frame_s=1 / 60)
    for g in _picks(zarr):
        item = wrapped[g]
        np.testing.assert_array_equal(
            item["observation.audio.contact"].numpy(), ds[sample_of[g]]["obs"]["mic_0"].numpy()
        )
        lo, hi = ds.describe(sample_of[g]).audio_window
        valid = ds.describe(sample_of[g]).audio_valid
        assert bool(item["observation.audio.contact_is_pad"]) == (lo < valid[0] or hi > valid[1])
    assert bool(wrapped[5]["observation.audio.contact_is_pad"])  # 2 s before frame 5


def test_the_wrapper_refuses_what_the_export_lacks(exports: tuple[Path, Path], tmp_path) -> None:
    from maniwav_data.errors import ConfigError, ExportError

    class Items:
        root = exports[1]

    with pytest.raises(ConfigError, match="no audio channel 'wrist'"):
        LeRobotAudioWindows(Items(), channels=("wrist",))
    with pytest.raises(ConfigError, match="audio_features"):
        LeRobotAudioWindows(Items(), audio_features="mfcc")
    with pytest.raises(ExportError, match="not a LeRobot export"):
        LeRobotAudioWindows(Items(), root=tmp_path)


# ---- the real LeRobot -------------------------------------------------------------------


def _lerobot_python() -> str:
    python = os.environ.get("MANIWAV_LEROBOT_PYTHON")
    if not python:
        pytest.skip("set MANIWAV_LEROBOT_PYTHON to a lerobot 0.4.x venv (docs/torch.md)")
    return python


@pytest.fixture(scope="module")
def adapter_path(tmp_path_factory) -> Path:
    """The adapter installed without dependencies into a folder (the venv has them)."""
    python = _lerobot_python()
    src = tmp_path_factory.mktemp("adapter-src")
    ignore = shutil.ignore_patterns("__pycache__", "build", "*.egg-info")
    for folder in ("adapter", "maniwav_data", "schemas"):
        shutil.copytree(ROOT / folder, src / folder, ignore=ignore)
    target = tmp_path_factory.mktemp("adapter-target")
    out = subprocess.run(
        [
            python,
            "-m",
            "pip",
            "install",
            "-q",
            "--no-deps",
            "--target",
            str(target),
            str(src / "adapter"),
        ],
        capture_output=True,
        text=True,
        check=False,
        env={**os.environ, "PIP_CONSTRAINT": ""},
    )
    assert out.returncode == 0, out.stderr[-3000:]
    return target


def test_lerobot_dataset_windows_the_blocks_and_the_wrapper_runs_over_it(
    exports: tuple[Path, Path], adapter_path: Path, tmp_path: Path
) -> None:
    """LeRobotDataset with delta_timestamps over the block feature gives ManiWAV's
    (120, 800) blocks ``mic_0[c - 119 : c + 1]`` (its own sampler's, clamped at the
    episode start with an is-pad mask); the wrapper over that LeRobotDataset gives
    ManiwavDataset's contiguous window and AST features; the last block is the window's
    last 800 samples."""
    python = _lerobot_python()
    zarr, lerobot = exports
    picks = _picks(zarr)
    loader = Path(__file__).with_name("_lerobot_audio_loader.py")
    proc = subprocess.run(
        [python, str(loader), str(lerobot), ",".join(map(str, picks)), str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
        cwd=tmp_path,
        env={**os.environ, "HF_HUB_OFFLINE": "1", "PYTHONPATH": str(adapter_path)},
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    raw, sample_of = _by_frame(zarr, audio_features="raw")
    ast, _ = _by_frame(zarr, audio_features="ast")
    with ExportReader(zarr) as r:
        mic_0 = r.array("data/mic_0").read_all()
        ends = r.episode_ends
    for g, entry in zip(picks, report["items"], strict=True):
        assert entry["index"] == g and entry["blocks_shape"] == [120, 800]
        start = int(ends[ends <= g][-1]) if np.any(ends <= g) else 0
        frames = np.clip(np.arange(g - 119, g + 1), start, None)
        blocks = np.load(tmp_path / f"blocks{g}.npy")
        np.testing.assert_array_equal(blocks, mic_0[frames])
        np.testing.assert_array_equal(
            np.load(tmp_path / f"pad{g}.npy"), np.arange(g - 119, g + 1) < start
        )
        window = raw[sample_of[g]]["obs"]["mic_0"].numpy()
        np.testing.assert_array_equal(np.load(tmp_path / f"window{g}.npy"), window)
        np.testing.assert_array_equal(blocks[-1], window[-800:])
        np.testing.assert_allclose(
            np.load(tmp_path / f"ast{g}.npy"), ast[sample_of[g]]["obs"]["mic_0"].numpy(), atol=1e-5
        )


# small enough for a few CPU steps; no pretrained weights (nothing to download offline)
POLICY_ARGS = {
    "diffusion": ["--policy.down_dims=[64,128,256]"],
    "act": ["--policy.pretrained_backbone_weights=null", "--policy.dim_model=128"],
}


@pytest.mark.slow
@pytest.mark.parametrize("policy", sorted(POLICY_ARGS))
def test_lerobot_train_runs_on_the_export_with_audio_blocks(
    exports: tuple[Path, Path], tmp_path: Path, policy: str
) -> None:
    """lerobot-train (diffusion and act, 3 CPU steps) on the export with the block
    feature: it is a plain float32 observation, which LeRobot windows and normalises like
    a state."""
    python = Path(_lerobot_python())
    train = python.with_name("lerobot-train")
    if not train.exists():
        pytest.skip(f"no lerobot-train beside {python}")
    _, lerobot = exports
    proc = subprocess.run(
        [
            str(train),
            "--dataset.repo_id=local/maniwav",
            f"--dataset.root={lerobot}",
            "--dataset.video_backend=pyav",
            f"--policy.type={policy}",
            "--policy.device=cpu",
            "--policy.push_to_hub=false",
            *POLICY_ARGS[policy],
            "--steps=3",
            "--batch_size=2",
            "--num_workers=0",
            "--log_freq=1",
            "--eval_freq=0",
            "--save_checkpoint=false",
            "--wandb.enable=false",
            f"--output_dir={tmp_path / 'out'}",
        ],
        capture_output=True,
        text=True,
        timeout=900,
        check=False,
        cwd=tmp_path,
        env={**os.environ, "HF_HUB_OFFLINE": "1"},
    )
    assert proc.returncode == 0, proc.stderr[-4000:]
    losses = [
        float(x) for x in re.findall(r"step:\d+ .*?loss:([-\d.e]+)", proc.stdout + proc.stderr)
    ]
    assert len(losses) == 3 and all(math.isfinite(x) for x in losses)
