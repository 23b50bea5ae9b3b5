"""Train a tiny audio-visual policy for a few steps on the CPU: a check that the tensors flow.

Not a test of learning: a 20k-parameter model (a convolution on the camera frames, one on
the log-mel, an MLP on top of them and the poses), trained for a handful of steps on the
normalized 16 x 10 action. It exercises everything a policy package uses: the dataset,
its normalizer, the validation split, online noise augmentation, DataLoader workers.

    maniwav demo                                  # writes maniwav-demo/
    python examples/train_tiny.py                 # trains on maniwav-demo/workspace/export/dataset.zarr.zip
    python examples/train_tiny.py --export my.zarr.zip --noise maniwav-demo/noise --workers 2

Without ``--export`` and without a ``maniwav-demo`` folder, a small export is generated in a
temporary folder first (about half a minute).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import torch
from torch import nn
from torch.utils.data import DataLoader

from maniwav_data.torch import DatasetConfig, ManiwavDataset, Normalizer

DEMO_EXPORT = Path("maniwav-demo/workspace/export/dataset.zarr.zip")
LOWDIM = ("robot0_eef_pos", "robot0_eef_rot_axis_angle", "robot0_gripper_width")


class TinyPolicy(nn.Module):
    """Images (To, 3, S, S) + log-mel (64, T) + poses (To, 10) -> actions (Ta, 10)."""

    def __init__(self, obs_steps: int, action_steps: int, action_dim: int = 10) -> None:
        super().__init__()
        self.image = nn.Sequential(
            nn.Conv2d(3, 8, 8, stride=8), nn.ReLU(), nn.AdaptiveAvgPool2d(2), nn.Flatten()
        )
        self.audio = nn.Sequential(
            nn.Conv2d(1, 8, 4, stride=4), nn.ReLU(), nn.AdaptiveAvgPool2d(2), nn.Flatten()
        )
        features = obs_steps * 32 + 32 + obs_steps * 10
        self.head = nn.Sequential(
            nn.Linear(features, 64), nn.ReLU(), nn.Linear(64, action_steps * action_dim)
        )
        self.action_shape = (action_steps, action_dim)

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        rgb = obs["camera0_rgb"]  # (B, To, 3, S, S)
        b = rgb.shape[0]
        img = self.image(rgb.flatten(0, 1)).reshape(b, -1)
        aud = self.audio(obs["mic_0"].unsqueeze(1))
        low = torch.cat([obs[k] for k in LOWDIM], dim=-1).reshape(b, -1)
        return self.head(torch.cat([img, aud, low], dim=-1)).reshape(b, *self.action_shape)


def normalized(batch: dict, normalizer: Normalizer) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
    obs = normalizer.normalize(batch["obs"])
    return obs, normalizer["action"].normalize(batch["action"])


def build_mixer(noise: Path, sample_rate_hz: int):  # -> NoiseMixer
    """ESC-50-layout ``noise/esc50`` and robot-motor ``noise/robot`` (``maniwav demo``'s)."""
    from maniwav_data.augment import MixConfig, NoiseMixer, load_esc50, load_folder_bank

    return NoiseMixer(
        MixConfig(p_background=0.5, p_robot=0.5),
        load_esc50(noise / "esc50", sample_rate_hz),
        load_folder_bank(noise / "robot", sample_rate_hz),
    )


def main() -> None:
    ap = argparse.ArgumentParser(description="Train a tiny policy for a few steps (CPU).")
    ap.add_argument(
        "--export", type=Path, default=None, help="umi-zarr export (.zarr.zip or folder)"
    )
    ap.add_argument("--noise", type=Path, default=None, help="folder with esc50/ and robot/ noise")
    ap.add_argument("--steps", type=int, default=10, help="optimizer steps (default 10)")
    ap.add_argument("--batch", type=int, default=8, help="batch size (default 8)")
    ap.add_argument("--workers", type=int, default=2, help="DataLoader workers (default 2)")
    args = ap.parse_args()

    tmp = None
    path = args.export
    if path is None and DEMO_EXPORT.exists():
        path = DEMO_EXPORT
    if path is None:
        from maniwav_data.torch.demo import write_training_export

        tmp = tempfile.TemporaryDirectory(prefix="maniwav-train-")
        print("no --export and no maniwav-demo/: generating a small export ...", flush=True)
        path = write_training_export(tmp.name)
    noise = args.noise
    demo_root = path.parent.parent.parent  # maniwav-demo/workspace/export/dataset.zarr.zip
    if noise is None and (demo_root / "noise" / "esc50").is_dir():
        noise = demo_root / "noise"  # the demo's generated noise folders

    config = DatasetConfig(val_ratio=0.34, seed=42)
    probe = ManiwavDataset(path, config)
    mixer = build_mixer(noise, probe.sample_rate_hz) if noise is not None else None
    train = ManiwavDataset(path, config, mixer)
    val = train.get_validation_dataset()
    normalizer = train.get_normalizer()
    print(
        f"{path}: {len(train)} training and {len(val)} validation samples; "
        f"noise augmentation {'on (' + str(noise) + ')' if mixer else 'off'}"
    )

    torch.manual_seed(0)
    s = config.sampler
    model = TinyPolicy(s.obs_horizon, s.action_horizon)
    optim = torch.optim.Adam(model.parameters(), lr=1e-3)
    loader = DataLoader(
        train,
        batch_size=args.batch,
        shuffle=True,
        num_workers=args.workers,
        generator=torch.Generator().manual_seed(0),
        persistent_workers=args.workers > 0,
        drop_last=True,
    )
    t0 = time.perf_counter()
    step, epoch = 0, 0
    while step < args.steps:
        train.set_epoch(epoch)  # noise keys depend on (sample, epoch) only
        for batch in loader:
            if step == 0:
                shapes = {k: tuple(v.shape) for k, v in batch["obs"].items()}
                print(f"batch: obs {shapes}, action {tuple(batch['action'].shape)}")
            obs, target = normalized(batch, normalizer)
            loss = nn.functional.mse_loss(model(obs), target)
            optim.zero_grad()
            loss.backward()
            optim.step()
            step += 1
            print(f"step {step:3d}  epoch {epoch}  loss {loss.item():.4f}", flush=True)
            if step == args.steps:
                break
        epoch += 1
    with torch.no_grad():
        val_batch = next(iter(DataLoader(val, batch_size=args.batch)))
        obs, target = normalized(val_batch, normalizer)
        val_loss = nn.functional.mse_loss(model(obs), target).item()
    seconds = time.perf_counter() - t0
    print(f"validation loss {val_loss:.4f}; {step} steps in {seconds:.1f} s")
    if tmp is not None:
        tmp.cleanup()


if __name__ == "__main__":
    main()
