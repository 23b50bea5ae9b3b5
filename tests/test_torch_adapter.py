"""The training adapter as its own distribution (adapter/pyproject.toml), and in ManiWAV's
environment.

Here: the distribution ships every module importing and using the adapter loads (and
none of the toolkit's heavy stack is loaded); the shipped modules parse as Python 3.9.

With ``MANIWAV_MANIWAV39_PYTHON`` naming a venv of ManiWAV's pinned stack (docs/torch.md,
"Installing into ManiWAV's or LeRobot's environment"): ``pip install`` of the adapter
would change no installed package, the adapter installed there reads the same samples as
here, and with ``MANIWAV_MANIWAV_SRC`` naming a checkout of real-stanford/maniwav,
ManiWAV's own ``train.py`` runs CPU steps on the drop-in in raw and ast modes.
"""

from __future__ import annotations

import ast
import json
import math
import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
ADAPTER = ROOT / "adapter"
POSE_REPR = {"obs_pose_repr": "relative", "action_pose_repr": "relative"}
HEAVY = ("av", "librosa", "matplotlib", "cv2", "mcap", "typer", "pandas", "pyarrow", "soxr")


def shipped_modules() -> set[str]:
    """Module names the adapter's wheel holds (packages' modules and py-modules)."""
    conf = tomllib.loads((ADAPTER / "pyproject.toml").read_text())["tool"]["setuptools"]
    dirs = conf["package-dir"]
    names = {m.removesuffix(".__init__") for m in conf.get("py-modules", [])}
    for package in conf["packages"]:
        base = dirs.get(package)
        if base is None:  # a subpackage of a mapped one
            parent, _, leaf = package.rpartition(".")
            base = f"{dirs[parent]}/{leaf}"
        folder = (ADAPTER / base).resolve()
        names.add(package)
        names |= {f"{package}.{p.stem}" for p in folder.glob("*.py") if p.stem != "__init__"}
    return names


def test_the_adapter_ships_every_module_it_loads(tmp_path: Path) -> None:
    """Import the adapter's modules and build samples of every kind with the drop-in and
    the LeRobot wrapper's code path: every maniwav_data module loaded is in the wheel, and
    no heavy dependency of the toolkit is imported."""
    pytest.importorskip("torch")
    from maniwav_data.torch.demo import TrainingExportSpec, write_training_export

    export = write_training_export(tmp_path, TrainingExportSpec(n_demos=2, duration_s=2.5))
    meta = {
        "obs": {
            "camera0_rgb": {
                "shape": [3, 224, 224],
                "horizon": 2,
                "down_sample_steps": 3,
                "type": "rgb",
            },
            "mic_0": {"shape": [800], "horizon": 120, "down_sample_steps": 1, "type": "audio"},
            **{
                key: {"shape": [dim], "horizon": 2, "down_sample_steps": 3, "type": "low_dim"}
                for key, dim in (
                    ("robot0_eef_pos", 3),
                    ("robot0_eef_rot_axis_angle", 6),
                    ("robot0_gripper_width", 1),
                )
            },
        },
        "action": {"shape": [10], "horizon": 16, "down_sample_steps": 3},
    }
    code = (
        "import sys, tempfile\n"
        f"REPR = {POSE_REPR!r}\n"
        "import maniwav_data.torch as mt\n"
        "from maniwav_data.torch import maniwav_dropin, lerobot_audio\n"
        f"path, meta = {str(export)!r}, {meta!r}\n"
        "for kind in ('ast', 'raw'):\n"
        "    ds = mt.ManiwavDataset(path, mt.DatasetConfig(audio_features=kind))\n"
        "    ds[len(ds) - 1]; ds.get_normalizer()\n"
        "d = maniwav_dropin.UmiManiwavDataset(meta, path, pose_repr=REPR, val_ratio=0.5)\n"
        "d[0]; d.get_validation_dataset()[0]; d.get_normalizer(output_dir=tempfile.mkdtemp())\n"
        "loaded = sorted(m for m in sys.modules if m.split('.')[0] == 'maniwav_data')\n"
        f"heavy = sorted(m for m in {HEAVY!r} if m in sys.modules)\n"
        "print(repr((loaded, heavy)))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert out.returncode == 0, out.stderr[-3000:]
    loaded, heavy = ast.literal_eval(out.stdout.strip().splitlines()[-1])
    assert heavy == []
    missing = set(loaded) - shipped_modules()
    assert not missing, f"adapter/pyproject.toml does not ship {sorted(missing)}"


def test_the_shipped_modules_parse_as_python_3_9() -> None:
    """ast's grammar of 3.9 (the run-time check is the ManiWAV venv test below)."""
    for name in sorted(shipped_modules()):
        rel = name.replace(".", "/")
        path = ROOT / f"{rel}.py"
        if not path.exists():
            path = ROOT / rel / "__init__.py"
        if name.startswith("maniwav_data.schemas"):
            path = ROOT / "schemas" / "__init__.py"
        ast.parse(path.read_text(), str(path), feature_version=(3, 9))


# ---- ManiWAV's environment -------------------------------------------------------------


def _maniwav_python() -> str:
    python = os.environ.get("MANIWAV_MANIWAV39_PYTHON")
    if not python:
        pytest.skip("set MANIWAV_MANIWAV39_PYTHON to a venv of ManiWAV's stack (docs/torch.md)")
    return python


def _pip(python: str, *args: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PIP_CONSTRAINT": "", "PIP_DISABLE_PIP_VERSION_CHECK": "1"}
    return subprocess.run(
        [python, "-m", "pip", *args],
        capture_output=True,
        text=True,
        check=False,
        env=env,
        timeout=600,
    )


@pytest.fixture(scope="module")
def adapter_target(tmp_path_factory) -> tuple[str, Path]:
    """The adapter installed (no dependencies: the dry run shows none are needed) into a
    folder put on ``PYTHONPATH``, so the venv itself is never changed."""
    python = _maniwav_python()
    target = tmp_path_factory.mktemp("adapter-target")
    # built from a copy of what the wheel is made of (pip's in-tree build writes build/
    # and egg-info beside the sources)
    src = tmp_path_factory.mktemp("adapter-src")
    ignore = shutil.ignore_patterns("__pycache__", "build", "*.egg-info")
    for folder in ("adapter", "maniwav_data", "schemas"):
        shutil.copytree(ROOT / folder, src / folder, ignore=ignore)
    out = _pip(python, "install", "-q", "--no-deps", "--target", str(target), str(src / "adapter"))
    assert out.returncode == 0, out.stderr[-3000:]
    return python, target


def test_installing_the_adapter_changes_nothing_in_maniwavs_stack(tmp_path: Path) -> None:
    python = _maniwav_python()
    report = tmp_path / "report.json"
    out = _pip(python, "install", "--dry-run", "--report", str(report), "-q", str(ADAPTER))
    assert out.returncode == 0, out.stderr[-3000:]
    installs = [
        (i["metadata"]["name"], i["metadata"]["version"])
        for i in json.loads(report.read_text())["install"]
    ]
    assert installs == [("maniwav-data-torch", "0.1.0")]
    versions = subprocess.run(
        [
            python,
            "-c",
            "import sys, torch, numpy, zarr; print(sys.version_info[:2], torch.__version__, numpy.__version__, zarr.__version__)",
        ],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert versions.startswith("(3, 9)")


@pytest.fixture(scope="module")
def export(tmp_path_factory) -> Path:
    pytest.importorskip("torch")
    from maniwav_data.torch.demo import TrainingExportSpec, write_training_export

    root = tmp_path_factory.mktemp("maniwav39_export")
    return write_training_export(root, TrainingExportSpec(n_demos=3, duration_s=4.0))


def test_the_adapter_on_python_3_9_reads_the_same_samples(
    adapter_target: tuple[str, Path], export: Path, tmp_path: Path
) -> None:
    """ManiwavDataset (ast) and the drop-in (raw blocks) on ManiWAV's stack (Python 3.9,
    numpy 1.24, torch 2.1, numcodecs 0.11, imagecodecs 2023.9.18) equal ours here."""
    from maniwav_data.torch import DatasetConfig, ManiwavDataset
    from maniwav_data.torch.maniwav_dropin import UmiManiwavDataset

    python, target = adapter_target
    picks = [0, 57, 200]
    code = (
        "import sys, numpy as np\n"
        "import maniwav_data.torch as mt\n"
        "from maniwav_data.torch.maniwav_dropin import UmiManiwavDataset\n"
        f"path, picks, out, meta = {str(export)!r}, {picks!r}, {str(tmp_path)!r}, {SHAPE_META!r}\n"
        "ds = mt.ManiwavDataset(path, mt.DatasetConfig(audio_features='ast'))\n"
        f"d = UmiManiwavDataset(meta, path, pose_repr={POSE_REPR!r})\n"
        "for i in picks:\n"
        "    np.save(f'{out}/ast{i}.npy', ds[i]['obs']['mic_0'].numpy())\n"
        "    s = d[i]\n"
        "    np.save(f'{out}/raw{i}.npy', s['obs']['mic_0'].numpy())\n"
        "    np.save(f'{out}/img{i}.npy', s['obs']['camera0_rgb'].numpy())\n"
        "    np.save(f'{out}/act{i}.npy', s['action'].numpy())\n"
        "print(sys.version_info[:2])\n"
    )
    env = {**os.environ, "PYTHONPATH": str(target)}
    # run outside the project folder: `python -c` puts the working folder first on sys.path
    out = subprocess.run(
        [python, "-c", code], capture_output=True, text=True, check=False, env=env, cwd=tmp_path
    )
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.strip() == "(3, 9)"
    ours = ManiwavDataset(export, DatasetConfig(audio_features="ast"))
    drop = UmiManiwavDataset(SHAPE_META, str(export), pose_repr=POSE_REPR)
    for i in picks:
        np.testing.assert_allclose(
            np.load(tmp_path / f"ast{i}.npy"), ours[i]["obs"]["mic_0"].numpy(), atol=1e-6
        )
        s = drop[i]
        np.testing.assert_array_equal(np.load(tmp_path / f"raw{i}.npy"), s["obs"]["mic_0"].numpy())
        np.testing.assert_array_equal(
            np.load(tmp_path / f"img{i}.npy"), s["obs"]["camera0_rgb"].numpy()
        )
        np.testing.assert_allclose(
            np.load(tmp_path / f"act{i}.npy"), s["action"].numpy(), atol=1e-6
        )


# ManiWAV's task/umi_maniwav.yaml shape_meta with dataset_frequeny 0 (latency steps 0) and
# without the noise augmentation entries; the train.py test below uses the file itself
SHAPE_META = {
    "obs": {
        "camera0_rgb": {
            "shape": [3, 224, 224],
            "horizon": 2,
            "latency_steps": 0,
            "down_sample_steps": 3,
            "type": "rgb",
        },
        "mic_0": {
            "shape": [800],
            "horizon": 120,
            "latency_steps": 0,
            "down_sample_steps": 1,
            "type": "audio",
        },
        "robot0_eef_pos": {
            "shape": [3],
            "horizon": 2,
            "latency_steps": 0.0,
            "down_sample_steps": 3,
            "type": "low_dim",
        },
        "robot0_eef_rot_axis_angle": {
            "raw_shape": [3],
            "shape": [6],
            "horizon": 2,
            "latency_steps": 0.0,
            "down_sample_steps": 3,
            "type": "low_dim",
            "rotation_rep": "rotation_6d",
        },
        "robot0_gripper_width": {
            "shape": [1],
            "horizon": 2,
            "latency_steps": 0.0,
            "down_sample_steps": 3,
            "type": "low_dim",
        },
    },
    "action": {
        "shape": [10],
        "horizon": 16,
        "latency_steps": 0,
        "down_sample_steps": 3,
        "rotation_rep": "rotation_6d",
    },
}

# the overrides docs/torch.md gives, plus what makes a few CPU steps small: a ResNet-18
# backbone without pretrained weights, a smaller U-Net, no EMA, batch 2, no workers, no
# checkpoints, no wandb
TRAIN_OVERRIDES = [
    "task.dataset._target_=maniwav_data.torch.maniwav_dropin.UmiManiwavDataset",
    "~task.shape_meta.obs.mic_0.aug",
    "task.dataset.shape_meta=${task.shape_meta}",
    "policy.obs_encoder.vision_encoder_cfg.model_name=resnet18",
    "policy.obs_encoder.vision_encoder_cfg.pretrained=False",
    "policy.obs_encoder.vision_encoder_cfg.feature_aggregation=avg",
    "policy.down_dims=[64,128,256]",
    "training.device=cpu",
    "training.num_epochs=1",
    "training.max_train_steps=3",
    "training.max_val_steps=1",
    "training.use_ema=False",
    "training.rollout_every=100",
    "training.checkpoint_every=100",
    "training.sample_every=100",
    "training.lr_warmup_steps=1",
    "checkpoint.topk.k=0",
    "checkpoint.save_last_ckpt=False",
    "logging.mode=disabled",
    *(
        f"{loader}.{key}"
        for loader in ("dataloader", "val_dataloader")
        for key in ("batch_size=2", "num_workers=0", "persistent_workers=False", "pin_memory=False")
    ),
]
AST_OVERRIDES = [
    "+task.dataset.audio_features=ast",
    "task.audio_obs_horizon=200",
    "task.shape_meta.obs.mic_0.shape=[64]",
    "policy.obs_encoder._target_=maniwav_data.torch.maniwav_encoder.PrecomputedAstObsEncoder",
    "+task.dataset.ast_stats_dir=${multi_run.run_dir}",
]


def _train(
    python: str, target: Path, src: Path, export: Path, out: Path, extra: list[str]
) -> list[dict]:
    cmd = [
        python,
        "train.py",
        "--config-name=train_diffusion_unet_maniwav_workspace",
        f"task.dataset_path={export}",
        f"hydra.run.dir={out}",
        f"multi_run.run_dir={out}",
        *TRAIN_OVERRIDES,
        *extra,
    ]
    env = {**os.environ, "PYTHONPATH": str(target), "WANDB_MODE": "disabled", "HF_HUB_OFFLINE": "1"}
    proc = subprocess.run(
        cmd, cwd=src, capture_output=True, text=True, check=False, env=env, timeout=900
    )
    assert proc.returncode == 0, proc.stderr[-4000:]
    return [json.loads(line) for line in (out / "logs.json.txt").read_text().splitlines()]


@pytest.mark.slow
def test_maniwavs_train_py_runs_on_the_drop_in(
    adapter_target: tuple[str, Path], export: Path, tmp_path: Path
) -> None:
    """ManiWAV's own train.py (train_diffusion_unet_maniwav_workspace, its workspace,
    policy and encoder, unchanged) trains 3 CPU steps on our export through the drop-in,
    with raw audio (its encoder computes the AST input) and with our ast features
    (PrecomputedAstObsEncoder). Same seed, same batches: the losses agree, because the
    features ours computes are the ones its forward computes."""
    src = os.environ.get("MANIWAV_MANIWAV_SRC")
    if not src:
        pytest.skip("set MANIWAV_MANIWAV_SRC to a checkout of real-stanford/maniwav")
    python, target = adapter_target
    raw = _train(python, target, Path(src), export, tmp_path / "raw", [])
    feat = _train(python, target, Path(src), export, tmp_path / "ast", AST_OVERRIDES)
    for logs in (raw, feat):
        steps = [r for r in logs if "train_loss" in r]
        assert len(steps) >= 3 and all(math.isfinite(r["train_loss"]) for r in steps)
    for out in ("raw", "ast"):
        stats = (tmp_path / out / "spec_stats.pkl").read_bytes()
        assert stats  # written by get_normalizer(output_dir=...) before the first step
    np.testing.assert_allclose(
        [r["train_loss"] for r in raw[:3]], [r["train_loss"] for r in feat[:3]], rtol=1e-4
    )


def test_maniwavs_task_config_instantiates_the_drop_in_with_its_noise_modules(
    adapter_target: tuple[str, Path], export: Path, fixtures_dir: Path, tmp_path: Path
) -> None:
    """hydra.utils.instantiate of ManiWAV's task/umi_maniwav.yaml ``dataset`` node, only
    ``_target_`` and the paths changed, noise augmentation on: the drop-in gets ManiWAV's
    NoiseAug and RobotNoiseAug (instantiated by hydra inside shape_meta), applies them to
    training samples, none to validation samples, and pickles (DataLoader workers)."""
    src = os.environ.get("MANIWAV_MANIWAV_SRC")
    if not src:
        pytest.skip("set MANIWAV_MANIWAV_SRC to a checkout of real-stanford/maniwav")
    python, target = adapter_target
    clips = sorted((fixtures_dir / "noise" / "esc50-mini" / "audio").glob("*.wav"))
    code = f"""
import pickle, sys
import hydra, numpy as np
from omegaconf import OmegaConf
sys.path.insert(0, {src!r})
OmegaConf.register_new_resolver("eval", eval, replace=True)
task = OmegaConf.load({src!r} + "/diffusion_policy/config/task/umi_maniwav.yaml")
task.dataset_path = {str(export)!r}
task.dataset._target_ = "maniwav_data.torch.maniwav_dropin.UmiManiwavDataset"
aug = task.dataset.shape_meta.obs.mic_0.aug
aug[0].noise_folder_path, aug[0].p = {str(clips[0].parent)!r}, 1.0
aug[1].noise_path, aug[1].p = {str(clips[0])!r}, 1.0  # 5 s, longer than the 2 s window
cfg = OmegaConf.create({{"task": task}})
OmegaConf.resolve(cfg)
ds = hydra.utils.instantiate(cfg.task.dataset)
from diffusion_policy.dataset.base_dataset import BaseDataset
from maniwav_data.torch import DatasetConfig, ManiwavDataset, SamplerConfig
clean = ManiwavDataset(
    {str(export)!r},
    DatasetConfig(audio_features="raw", sampler=SamplerConfig(audio_end_after_frame_s=1 / 60),
                  val_ratio=0.05),
)
import random
random.seed(0); np.random.seed(0)  # the noise modules draw from the global generators
noisy = float((ds[10]["obs"]["mic_0"].reshape(-1) - clean[10]["obs"]["mic_0"]).abs().max())
val, clean_val = ds.get_validation_dataset(), clean.get_validation_dataset()
same = bool((val[0]["obs"]["mic_0"].reshape(-1) == clean_val[0]["obs"]["mic_0"]).all())
pickle.loads(pickle.dumps(ds))[0]
print(repr((isinstance(ds, BaseDataset), [type(m).__name__ for m in ds.audio_augs["mic_0"]],
            noisy > 0.0, same)))
"""
    env = {**os.environ, "PYTHONPATH": str(target)}
    out = subprocess.run(
        [python, "-c", code], capture_output=True, text=True, check=False, env=env, cwd=tmp_path
    )
    assert out.returncode == 0, out.stderr[-3000:]
    result = ast.literal_eval(out.stdout.strip().splitlines()[-1])
    assert result == (True, ["NoiseAug", "RobotNoiseAug"], True, True)
