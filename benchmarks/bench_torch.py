"""Training loader throughput: ``maniwav_data.torch.ManiwavDataset`` against a naive loader.

The naive loader is what a first version of a ManiWAV data loader does on the same
umi-zarr export: open the store with zarr, read every array it needs *whole* on each call
(episode ends, poses, gripper widths, the per-frame audio index and the continuous audio)
and index it in numpy, read the two camera frames through zarr, and compute the log-mel
with librosa on every call (``librosa.resample`` + ``librosa.feature.melspectrogram``).
It returns the same sample (checked below before timing), so the ratio is the cost of the
same work done two ways.

Each configuration runs in a fresh process (``_common.run_child``) so its peak RSS is its
own; ``num_workers=2`` adds the workers' peak (largest child). Data: a generated UMI
session split by its plan (cached in ``benchmarks/.cache/torch``), or ``--export PATH``
(e.g. ``maniwav-demo/exports/dataset.zarr.zip``).

    python benchmarks/bench_torch.py [--export PATH] [--samples 96] [--batch 8]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import CACHE, run_child

NAIVE = r'''
import os
import numpy as np, torch, zarr, librosa
from scipy.spatial.transform import Rotation
from torch.utils.data import Dataset
import maniwav_data.export.umi_zarr  # registers the JPEG XL codec


def mat(pose):
    m = np.zeros((*pose.shape[:-1], 4, 4)); m[..., 3, 3] = 1
    m[..., :3, :3] = Rotation.from_rotvec(pose[..., 3:].reshape(-1, 3)).as_matrix().reshape(*pose.shape[:-1], 3, 3)
    m[..., :3, 3] = pose[..., :3]
    return m


class NaiveDataset(Dataset):
    """Whole-array reads per call, librosa per call (see the benchmark's docstring)."""

    def __init__(self, path, index):
        self.path, self.index, self.group, self.pid = path, index, None, None

    def __len__(self):
        return len(self.index)

    def __getitem__(self, i):
        # one store per process: a ZipStore inherited through fork shares its file
        # position with the other workers and reads fail their CRC check
        if self.group is None or self.pid != os.getpid():
            self.pid = os.getpid()
            store = zarr.storage.ZipStore(self.path, mode="r") if self.path.endswith(".zip") \
                else zarr.storage.LocalStore(self.path, read_only=True)
            self.group = zarr.open_group(store, mode="r", zarr_format=2)
        g = self.group
        cur, start, end, e = (int(x) for x in self.index[i])
        ends = g["meta/episode_ends"][:]
        pos = g["data/robot0_eef_pos"][:]
        rot = g["data/robot0_eef_rot_axis_angle"][:]
        grip = g["data/robot0_gripper_width"][:]
        afi = g["data/audio_frame_index"][:]
        audio = g["audio/contact"][:]
        aends = g["audio/episode_ends"][:]
        img_idx = [cur - 3, cur] if cur - 3 >= start else [cur, cur]
        low_idx = np.clip([cur - 3, cur], start, end - 1)
        act_idx = np.minimum(cur + 3 * np.arange(16), end - 1)
        rgb = np.stack([g["data/camera0_rgb"][k] for k in img_idx]).transpose(0, 3, 1, 2) / np.float32(255)
        pose = np.concatenate([pos, rot], 1)
        base = np.linalg.inv(mat(pose[cur]))
        obs, act = base @ mat(pose[low_idx]), base @ mat(pose[act_idx])
        hi = int(afi[cur]); lo = hi - 96000
        a_lo, a_hi = (int(aends[e - 1]) if e else 0), int(aends[e])
        window = np.zeros(96000, np.float32)
        r_lo, r_hi = max(lo, a_lo), max(min(hi, a_hi), max(lo, a_lo))
        window[r_lo - lo : r_hi - lo] = audio[r_lo:r_hi]
        y = librosa.resample(window, orig_sr=48000, target_sr=16000, res_type="soxr_hq")
        S = librosa.feature.melspectrogram(y=y, sr=16000, n_fft=400, win_length=400, hop_length=160,
                                           n_mels=64, center=True, pad_mode="constant", power=2.0)
        mel = np.clip((10 * np.log10(np.maximum(S, 1e-10)) + 100) / 130 * 2 - 1, -1, 1)
        d6 = lambda m: m[..., :2, :3].reshape(*m.shape[:-2], 6)
        return {"obs": {"camera0_rgb": torch.from_numpy(rgb.astype(np.float32)),
                        "robot0_eef_pos": torch.from_numpy(obs[:, :3, 3].astype(np.float32)),
                        "robot0_eef_rot_axis_angle": torch.from_numpy(d6(obs).astype(np.float32)),
                        "robot0_gripper_width": torch.from_numpy(grip[low_idx].astype(np.float32)),
                        "mic_0": torch.from_numpy(mel.astype(np.float32))},
                "action": torch.from_numpy(np.concatenate([act[:, :3, 3], d6(act), grip[act_idx]], 1).astype(np.float32))}
'''

RUN = r"""
import resource, time
import numpy as np, torch
from torch.utils.data import DataLoader, Subset
from maniwav_data.torch import ManiwavDataset
torch.set_num_threads(1)
def rss_mib():
    return int([l for l in open("/proc/self/status") if l.startswith("VmRSS")][0].split()[1]) / 1024
ours = ManiwavDataset(PATH)
picks = np.random.default_rng(0).choice(len(ours), size=min(N, len(ours)), replace=False).tolist()
ds = Subset(ours, picks) if KIND == "ours" else NaiveDataset(str(PATH), ours.index[picks])
if KIND == "naive-1-blas":
    from threadpoolctl import threadpool_limits
    threadpool_limits(1, user_api="blas")
if CHECK:  # both loaders build the same samples
    for j in range(3):
        a, b = ours[picks[j]], ds[j]
        torch.testing.assert_close(a["action"], b["action"], atol=1e-5, rtol=1e-5)
        for k in a["obs"]:
            torch.testing.assert_close(a["obs"][k], b["obs"][k], atol=1e-4, rtol=1e-4)
# warm up in the parent (lazy imports, librosa's first-call setup), which forked workers
# inherit; each pass starts at the loader's creation, so worker start-up is included
ds[len(ds) - 1]
base_mib = rss_mib()
walls = []
for _ in range(ROUNDS):
    loader = DataLoader(ds, batch_size=BATCH, num_workers=WORKERS)
    t0 = time.perf_counter()
    n = sum(len(b["action"]) for b in loader)
    walls.append(time.perf_counter() - t0)
RESULT = {"samples": n, "wall_s": min(walls), "base_mib": base_mib,
          "workers_peak_mib": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024}
"""


def default_export() -> Path:
    """A generated session split by its plan: 4 demos x 8 s (about 1900 frames)."""
    from maniwav_data.torch.demo import TrainingExportSpec, write_training_export

    root = CACHE / "torch"
    path = root / "ws" / "export" / "dataset.zarr.zip"
    if not path.exists():
        write_training_export(root, TrainingExportSpec(n_demos=4, duration_s=8.0))
    return path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--export", type=Path, default=None, help="umi-zarr export (default: generated)"
    )
    ap.add_argument("--samples", type=int, default=192, help="samples per pass (default 192)")
    ap.add_argument("--batch", type=int, default=8, help="batch size (default 8)")
    ap.add_argument("--rounds", type=int, default=3, help="timed passes, best kept (default 3)")
    args = ap.parse_args()
    path = (args.export or default_export()).resolve()
    print(
        f"export: {path} ({path.stat().st_size / 2**20:.1f} MiB)"
        if path.is_file()
        else f"export: {path}"
    )
    rates: dict[tuple[str, int], float] = {}
    kinds = ("naive", "naive-1-blas", "ours")
    for workers in (0, 2):
        for kind in kinds:
            code = NAIVE + f"PATH = {str(path)!r}\nN = {args.samples}\nBATCH = {args.batch}\n"
            code += f"KIND = {kind!r}\nWORKERS = {workers}\nCHECK = {workers == 0}\n"
            code += f"ROUNDS = {args.rounds}\n" + RUN
            _, peak_mib, res = run_child(code)
            rate = res["samples"] / res["wall_s"]
            rates[(kind, workers)] = rate
            print(
                f"{kind:>12}  num_workers={workers}: {rate:6.1f} samples/s "
                f"(best of {args.rounds} x {res['samples']}: {res['wall_s']:.2f} s)  "
                f"RSS {res['base_mib']:.0f} MiB after warm-up, peak {peak_mib:.0f} MiB"
                + (f", largest worker {res['workers_peak_mib']:.0f} MiB" if workers else ""),
                flush=True,
            )
    for workers in (0, 2):
        ours = rates[("ours", workers)]
        print(
            f"num_workers={workers}: ours / naive = {ours / rates[('naive', workers)]:.1f}x "
            f"(target >= 3x); ours / naive with 1 BLAS thread = "
            f"{ours / rates[('naive-1-blas', workers)]:.1f}x"
        )
    print(json.dumps({f"{k}_{w}": round(v, 1) for (k, w), v in rates.items()}))


if __name__ == "__main__":
    main()
