"""Training loader throughput: ``ManiwavDataset`` against ManiWAV's own loader and against
the previous version of ours, on the same export, the same random samples, one process.

- ``maniwav``: a transcription of ManiWAV's ``UmiManiWAVDataset`` (real-stanford/maniwav,
  ``diffusion_policy/dataset/umi_maniwav_dataset.py`` with ``cache_dir=None``): the whole
  export copied into memory (``ReplayBuffer.copy_from_store`` into a ``MemoryStore``), its
  ``SequenceSampler`` (low-dim arrays loaded whole, images and the per-frame ``mic_0``
  blocks decoded per sample, ``interp1d``/``Slerp`` on the poses) and its ``__getitem__``
  (relative poses, rotation 6D). Its samples carry raw audio, ``(120, 800)``: ManiWAV
  computes the AST features later, in the model's forward on the main process, so this
  row does *less* work per sample than ours with features on. Chunks are read from the
  in-memory dict the way zarr 2 reads them, without zarr 3's per-call event-loop round
  trip, which would slow their loader down below what it runs at with its zarr 2.
- ``maniwav+ast`` (only with ``MANIWAV_MANIWAV_PYTHON``, a venv with ManiWAV's stack:
  torch 2.9.1, torchaudio 2.9.1, transformers 4.37.2, imagecodecs, scipy; or the venv of
  ManiWAV's own pins, docs/torch.md, with torch 2.1.2 on Python 3.9): the same loader
  plus, per batch, the AST chain its encoder runs in ``forward`` (torchaudio's Resample,
  ``ASTFeatureExtractor``, min-max): ManiWAV's cost of a batch with features on.
- ``previous``: our ``maniwav_data`` package at the merge base with ``main`` (``git
  archive`` into ``benchmarks/.cache/torch/previous-<rev>``), its default ``log_mel``.
- ``ours <features>``: this tree, ``audio_features`` ``ast`` (ManiWAV's model input),
  ``log_mel`` and ``raw``.
- ``dropin ast``: this tree's ManiWAV drop-in (``UmiManiwavDataset`` with ManiWAV's
  ``umi_maniwav.yaml`` shape_meta in ast mode, ``mic_0`` ``(200, 64)``): what ManiWAV's
  ``train.py`` gets per sample from it, the same tensor ``maniwav+ast`` ends with.

Before timing, ours and ManiWAV's are checked to build the same images, poses and actions
for a few samples, and ManiWAV's last audio block to equal the end of our window with
``audio_end_after_frame_s=1/60``. Each row runs in a fresh process (``_common.run_child``):
``num_workers=0``, batch 8, the best of ``--rounds`` passes over ``--samples`` random
samples (seed 0), wall time and the process's CPU time (all its threads) per sample; the
rounds are interleaved (each loader once per round), so a drifting
load on a shared machine touches every loader alike. RSS is the process's after warm-up and its peak (``VmHWM``); ManiWAV's
grows with the export (it holds all of it), ours does not.

    python benchmarks/bench_torch.py [--export PATH | --camera-codec jpeg|jpegxl] [--samples 200]
        [--rounds 2] [--previous REV]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import CACHE, run_child

ROOT = Path(__file__).resolve().parents[1]
MANIWAV = r'''
import json, os, random, sys, zipfile
import numpy as np, torch
import scipy.interpolate as si
import scipy.spatial.transform as st
from threadpoolctl import threadpool_limits


class MemArray:
    """A zarr v2 array in a dict of stored chunks, read as zarr 2 reads one: a slice decodes
    every chunk holding a selected row (JPEG or JPEG XL through imagecodecs, as UMI's codecs) and
    copies the rows out. zarr 2 itself is not used: zarr 3's per-call event-loop round trip
    (1-5 ms) would slow ManiWAV's loader down below what it runs at with its zarr 2."""

    def __init__(self, store, name):
        meta = json.loads(store[f"{name}/.zarray"])
        self.store, self.name = store, name
        self.shape, self.chunks = tuple(meta["shape"]), tuple(meta["chunks"])
        self.dtype = np.dtype(meta["dtype"])
        comp = meta.get("compressor")
        self.jxl = bool(comp) and comp["id"] == "imagecodecs_jpegxl"
        self.jpeg = bool(comp) and comp["id"] == "imagecodecs_jpeg"
        if comp and not (self.jxl or self.jpeg):
            import numcodecs
            self.codec = numcodecs.get_codec(comp)
        else:
            self.codec = None

    def __len__(self):
        return self.shape[0]

    def _chunk(self, c):
        raw = self.store[f"{self.name}/" + ".".join([str(c)] + ["0"] * (len(self.shape) - 1))]
        if self.jxl:
            import imagecodecs
            arr = imagecodecs.jpegxl_decode(raw, numthreads=1)
        elif self.jpeg:  # UMI's Jpeg class: one jpeg_decode call, no tables or header
            import imagecodecs
            arr = imagecodecs.jpeg_decode(raw)
        elif self.codec is not None:
            arr = np.frombuffer(self.codec.decode(raw), self.dtype)
        else:
            arr = np.frombuffer(raw, self.dtype)
        return arr.reshape(self.chunks)

    def __getitem__(self, sl):
        if isinstance(sl, tuple):
            return self[sl[0]][(slice(None), *sl[1:])]
        if not isinstance(sl, slice):
            sl = slice(int(sl), int(sl) + 1)
            return self[sl][0]
        rows = np.arange(*sl.indices(self.shape[0]))
        out = np.empty((len(rows), *self.shape[1:]), self.dtype)
        ch = self.chunks[0]
        for c in np.unique(rows // ch):
            sel = np.flatnonzero(rows // ch == c)
            out[sel] = self._chunk(int(c))[rows[sel] - c * ch]
        return out


def copy_from_store(path):
    """ReplayBuffer.copy_from_store(zip_store, zarr.MemoryStore()): every key's bytes in
    memory (chunks stay compressed)."""
    store = {}
    if os.path.isfile(path):
        with zipfile.ZipFile(path) as zf:
            for info in zf.infolist():
                store[info.filename] = zf.read(info)
    else:
        for root, _, files in os.walk(path):
            for f in files:
                full = os.path.join(root, f)
                with open(full, "rb") as fh:
                    store[os.path.relpath(full, path)] = fh.read()
    return store


class ReplayBuffer:
    def __init__(self, store):
        self.store = store
        self.episode_ends = MemArray(store, "meta/episode_ends")

    def __getitem__(self, key):
        return MemArray(self.store, f"data/{key}")


# ---- diffusion_policy/common/sampler.py (SequenceSampler), umi/common/pose_util.py --------

class SequenceSampler:
    def __init__(self, replay_buffer, rgb_keys, lowdim_keys, audio_keys, key_horizon,
                 key_latency_steps, key_down_sample_steps, episode_mask=None,
                 action_padding=False):
        episode_ends = replay_buffer.episode_ends[:]
        gripper_width = replay_buffer["robot0_gripper_width"][:, 0]
        gripper_width_threshold = 0.08
        indices = list()
        for i in range(len(episode_ends)):
            before_first_grasp = True
            if episode_mask is not None and not episode_mask[i]:
                continue
            start_idx = 0 if i == 0 else episode_ends[i - 1]
            end_idx = episode_ends[i]
            for current_idx in range(start_idx, end_idx):
                if not action_padding and end_idx < current_idx + (key_horizon["action"] - 1) * key_down_sample_steps["action"] + 1:
                    continue
                if gripper_width[current_idx] < gripper_width_threshold:
                    before_first_grasp = False
                indices.append((current_idx, start_idx, end_idx, before_first_grasp))
        self.replay_buffer = dict()
        self.num_robot = 0
        for key in lowdim_keys:
            if key.endswith("eef_pos"):
                self.num_robot += 1
            self.replay_buffer[key] = replay_buffer[key][:]
        for key in rgb_keys + audio_keys:
            self.replay_buffer[key] = replay_buffer[key]
        actions = list()
        for robot_idx in range(self.num_robot):
            for cat in ["eef_pos", "eef_rot_axis_angle", "gripper_width"]:
                key = f"robot{robot_idx}_{cat}"
                if key in self.replay_buffer:
                    actions.append(self.replay_buffer[key])
        self.replay_buffer["action"] = np.concatenate(actions, axis=-1)
        self.action_padding = action_padding
        self.indices = indices
        self.rgb_keys, self.audio_keys, self.lowdim_keys = rgb_keys, audio_keys, lowdim_keys
        self.key_horizon = key_horizon
        self.key_latency_steps = key_latency_steps
        self.key_down_sample_steps = key_down_sample_steps

    def __len__(self):
        return len(self.indices)

    def sample_sequence(self, idx):
        current_idx, start_idx, end_idx, before_first_grasp = self.indices[idx]
        result = dict()
        for key in self.rgb_keys + self.lowdim_keys + self.audio_keys:
            input_arr = self.replay_buffer[key]
            this_horizon = self.key_horizon[key]
            this_latency_steps = self.key_latency_steps[key]
            this_downsample_steps = self.key_down_sample_steps[key]
            if key in self.rgb_keys:
                num_valid = min(this_horizon, (current_idx - start_idx) // this_downsample_steps + 1)
                slice_start = current_idx - (num_valid - 1) * this_downsample_steps
                output = input_arr[slice_start: current_idx + 1: this_downsample_steps]
                if output.shape[0] < this_horizon:
                    padding = np.repeat(output[:1], this_horizon - output.shape[0], axis=0)
                    output = np.concatenate([padding, output], axis=0)
            elif key in self.audio_keys:
                num_valid = min(this_horizon, (current_idx - start_idx) // this_downsample_steps + 1)
                slice_start = current_idx - (num_valid - 1) * this_downsample_steps
                output = input_arr[slice_start: current_idx + 1: this_downsample_steps]
                if output.shape[0] < this_horizon:
                    padding = np.zeros((this_horizon - output.shape[0], output.shape[1]))
                    output = np.concatenate([padding, output], axis=0)
            else:
                idx_with_latency = np.array(
                    [current_idx - idx * this_downsample_steps + this_latency_steps for idx in range(this_horizon)],
                    dtype=np.float32)
                idx_with_latency = idx_with_latency[::-1]
                idx_with_latency = np.clip(idx_with_latency, start_idx, end_idx - 1)
                interpolation_start = max(int(idx_with_latency[0]) - 5, start_idx)
                interpolation_end = min(int(idx_with_latency[-1]) + 2 + 5, end_idx)
                if "rot" in key:
                    slerp = st.Slerp(
                        times=np.arange(interpolation_start, interpolation_end),
                        rotations=st.Rotation.from_rotvec(input_arr[interpolation_start: interpolation_end]))
                    output = st.Rotation.as_rotvec(slerp(idx_with_latency))
                else:
                    interp = si.interp1d(
                        x=np.arange(interpolation_start, interpolation_end),
                        y=input_arr[interpolation_start: interpolation_end],
                        axis=0, assume_sorted=True)
                    output = interp(idx_with_latency)
            result[key] = output
        input_arr = self.replay_buffer["action"]
        action_horizon = self.key_horizon["action"]
        action_down_sample_steps = self.key_down_sample_steps["action"]
        slice_end = min(end_idx, current_idx + (action_horizon - 1) * action_down_sample_steps + 1)
        result["action"] = input_arr[current_idx: slice_end: action_down_sample_steps]
        return result


def pose_to_mat(pose):
    pos, rotvec = pose[..., :3], pose[..., 3:]
    shape = pos.shape[:-1]
    mat = np.zeros(shape + (4, 4), dtype=pos.dtype)
    mat[..., :3, :3] = st.Rotation.from_rotvec(rotvec.reshape(-1, 3)).as_matrix().reshape(shape + (3, 3))
    mat[..., :3, 3] = pos
    mat[..., 3, 3] = 1
    return mat


def mat_to_pose10d(mat):
    pos = mat[..., :3, 3]
    rotmat = mat[..., :3, :3]
    d6 = rotmat[..., :2, :].copy().reshape(rotmat.shape[:-2] + (6,))
    return np.concatenate([pos, d6], axis=-1)


class UmiManiWAVDataset(torch.utils.data.Dataset):
    """UmiManiWAVDataset (cache_dir None: the export copied into memory), shape_meta of
    umi_maniwav.yaml: camera0_rgb (2, stride 3), mic_0 (120 blocks of 800, stride 1),
    robot0_* (2, stride 3, latency 0), action (16, stride 3); no noise augmentation."""

    def __init__(self, path):
        self.replay_buffer = ReplayBuffer(copy_from_store(path))
        self.rgb_keys, self.audio_keys = ["camera0_rgb"], ["mic_0"]
        self.lowdim_keys = ["robot0_eef_pos", "robot0_eef_rot_axis_angle", "robot0_gripper_width"]
        key_horizon = {"camera0_rgb": 2, "mic_0": 120, "action": 16}
        key_down = {"camera0_rgb": 3, "mic_0": 1, "action": 3}
        for k in self.lowdim_keys:
            key_horizon[k], key_down[k] = 2, 3
        latency = {k: 0 for k in key_horizon}
        self.sampler = SequenceSampler(self.replay_buffer, self.rgb_keys, self.lowdim_keys,
                                       self.audio_keys, key_horizon, latency, key_down)
        self.num_robot = 1
        self.threadpool_limits_is_applied = False

    def __len__(self):
        return len(self.sampler)

    def __getitem__(self, idx):
        if not self.threadpool_limits_is_applied:
            threadpool_limits(1)
            self.threadpool_limits_is_applied = True
        data = self.sampler.sample_sequence(idx)
        obs_dict = dict()
        for key in self.rgb_keys:
            obs_dict[key] = np.moveaxis(data[key], -1, 1).astype(np.float32) / 255.
            del data[key]
        for key in self.lowdim_keys:
            obs_dict[key] = data[key].astype(np.float32)
            del data[key]
        for key in self.audio_keys:
            obs_dict[key] = data[key].astype(np.float32)
            del data[key]
        actions = list()
        for robot_id in range(self.num_robot):
            pose_mat = pose_to_mat(np.concatenate([
                obs_dict[f"robot{robot_id}_eef_pos"], obs_dict[f"robot{robot_id}_eef_rot_axis_angle"]], axis=-1))
            action_mat = pose_to_mat(data["action"][..., 7 * robot_id: 7 * robot_id + 6])
            obs_pose_mat = np.linalg.inv(pose_mat[-1]) @ pose_mat      # convert_pose_mat_rep 'relative'
            action_pose_mat = np.linalg.inv(pose_mat[-1]) @ action_mat
            obs_pose = mat_to_pose10d(obs_pose_mat)
            action_pose = mat_to_pose10d(action_pose_mat)
            obs_dict[f"robot{robot_id}_eef_pos"] = obs_pose[:, :3]
            obs_dict[f"robot{robot_id}_eef_rot_axis_angle"] = obs_pose[:, 3:]
            action_gripper = data["action"][..., 7 * robot_id + 6: 7 * robot_id + 7]
            actions.append(np.concatenate([action_pose, action_gripper], axis=-1))
        data["action"] = np.concatenate(actions)
        return {"obs": {k: torch.from_numpy(v) for k, v in obs_dict.items()},
                "action": torch.from_numpy(data["action"].astype(np.float32))}
'''

MANIWAV_FORWARD = r"""
import torchaudio
from transformers import ASTFeatureExtractor
_resample = torchaudio.transforms.Resample(orig_freq=48000, new_freq=16000)
_extractor = ASTFeatureExtractor(num_mel_bins=64, max_length=200, do_normalize=False)


def maniwav_audio_forward(audio):
    # ManiWAVObsEncoder.forward, audio_encoder_cfg.model_name == 'ast', norm_spec defaults
    B, T = audio.shape[:2]
    audio = audio.reshape(B, audio.shape[-1] * T)
    audio = _resample(audio)
    audio = _extractor(audio.cpu().numpy(), sampling_rate=16000)["input_values"]
    audio = (np.array(audio) - (-16.0)) / (10.6 - (-16.0))
    audio = audio * 2 - 1
    return torch.tensor(np.array(audio))
"""

RUN = r"""
import resource, time
import numpy as np, torch
from torch.utils.data import DataLoader, Subset
if BASELINE:
    sys.path.insert(0, BASELINE)  # the previous maniwav_data, ahead of this tree
if KIND != "maniwav+ast":
    from maniwav_data.torch import DatasetConfig, ManiwavDataset, SamplerConfig
    torch.set_num_threads(1)
def rss_mib():
    return int([l for l in open("/proc/self/status") if l.startswith("VmRSS")][0].split()[1]) / 1024
t_open = time.perf_counter()
if KIND.startswith("maniwav"):
    ds_all = UmiManiWAVDataset(PATH)
    n_all = len(ds_all)
elif KIND == "dropin":
    from maniwav_data.torch.maniwav_dropin import UmiManiwavDataset
    ds_all = UmiManiwavDataset(DROPIN_META, PATH, pose_repr={"obs_pose_repr": "relative"},
                               audio_features=FEATURES)
    n_all = len(ds_all)
elif KIND == "previous":
    # a tree from before the JPEG camera codec reads it through imagecodecs' own numcodecs
    # class (registered under the same id; the newest tree decodes it directly)
    import imagecodecs.numcodecs
    imagecodecs.numcodecs.register_codecs(verbose=False)
    ds_all = ManiwavDataset(PATH)
    n_all = len(ds_all)
else:
    ds_all = ManiwavDataset(PATH, DatasetConfig(audio_features=FEATURES))
    n_all = len(ds_all)
open_s = time.perf_counter() - t_open
picks = np.random.default_rng(0).choice(n_all, size=min(N, n_all), replace=False).tolist()
ds = Subset(ds_all, picks)
if CHECK:  # ManiWAV's and our loader build the same sample
    ours = ManiwavDataset(PATH, DatasetConfig(
        audio_features="raw", sampler=SamplerConfig(audio_end_after_frame_s=1 / 60)))
    assert len(ours) == n_all and ours.index[:, 0].tolist() == [r[0] for r in ds_all.sampler.indices]
    for j in range(4):
        a, b = ours[picks[j]], ds[j]
        torch.testing.assert_close(a["action"], b["action"], atol=1e-5, rtol=1e-5)
        for k in ("camera0_rgb", "robot0_eef_pos", "robot0_eef_rot_axis_angle", "robot0_gripper_width"):
            torch.testing.assert_close(a["obs"][k], b["obs"][k], atol=1e-5, rtol=1e-5)
        cur, start = ours.index[picks[j], :2]
        if cur - start >= 119:  # a whole 2 s inside the episode: the same last block
            torch.testing.assert_close(a["obs"]["mic_0"][-800:], b["obs"]["mic_0"][-1], rtol=0, atol=0)
ds[len(ds) - 1]  # warm up (lazy imports, first-call setup)
base_mib = rss_mib()
walls, cpus = [], []
for _ in range(ROUNDS):
    loader = DataLoader(ds, batch_size=BATCH, num_workers=0)
    c0 = time.process_time()
    t0 = time.perf_counter()
    n = 0
    for b in loader:
        if KIND == "maniwav+ast":  # the features ManiWAV computes in its model's forward
            b["obs"]["mic_0"] = maniwav_audio_forward(b["obs"]["mic_0"])
        n += len(b["action"])
        shape = tuple(b["obs"]["mic_0"].shape)
    walls.append(time.perf_counter() - t0)
    cpus.append(time.process_time() - c0)  # every thread of the process: our pool's too
RESULT = {"samples": n, "wall_s": min(walls), "cpu_s": min(cpus), "base_mib": base_mib,
          "open_s": open_s, "audio_shape": shape}
"""


# ManiWAV's task/umi_maniwav.yaml shape_meta (dataset_frequeny 0: latency steps 0), mic_0
# as the drop-in's ast mode has it
_LOWDIM = {"horizon": 2, "latency_steps": 0, "down_sample_steps": 3, "type": "low_dim"}
DROPIN_META = {
    "obs": {
        "camera0_rgb": {
            "shape": [3, 224, 224],
            "horizon": 2,
            "latency_steps": 0,
            "down_sample_steps": 3,
            "type": "rgb",
        },
        "mic_0": {
            "shape": [64],
            "horizon": 200,
            "latency_steps": 0,
            "down_sample_steps": 1,
            "type": "audio",
        },
        "robot0_eef_pos": {"shape": [3], **_LOWDIM},
        "robot0_eef_rot_axis_angle": {"shape": [6], **_LOWDIM},
        "robot0_gripper_width": {"shape": [1], **_LOWDIM},
    },
    "action": {"shape": [10], "horizon": 16, "latency_steps": 0, "down_sample_steps": 3},
}


def default_export(camera_codec: str) -> Path:
    """A generated session split by its plan: 4 demos x 8 s (about 1900 frames), exported
    afresh with ``camera_codec`` (the workspace is generated once and kept; the export is
    always rewritten, so it is never one an older tree wrote)."""
    from maniwav_data.export import ExportConfig, UmiZarrConfig, export_workspace
    from maniwav_data.torch.demo import TrainingExportSpec, write_training_export

    root = CACHE / "torch"
    spec = TrainingExportSpec(n_demos=4, duration_s=8.0)
    if not (root / "ws" / "episodes.parquet").exists():
        write_training_export(root, spec)
    path = root / "ws" / "export" / f"dataset-{camera_codec}.zarr.zip"
    export_workspace(
        root / "ws",
        "umi-zarr",
        path,
        latency=spec.latency_s,
        require_poses=True,
        force=True,
        config=ExportConfig(umi_zarr=UmiZarrConfig(camera_codec=camera_codec)),
    )
    return path


def previous_tree(rev: str | None) -> tuple[str, Path]:
    """Our package at ``rev`` (default: the merge base with ``main``), unpacked once."""
    if rev is None:
        rev = subprocess.run(
            ["git", "-C", str(ROOT), "merge-base", "HEAD", "main"],
            check=True,
            capture_output=True,
            text=True,
        ).stdout.strip()
    rev = rev[:12]
    out = CACHE / "torch" / f"previous-{rev}"
    if not (out / "maniwav_data").exists():
        out.mkdir(parents=True, exist_ok=True)
        archive = subprocess.run(
            ["git", "-C", str(ROOT), "archive", rev, "maniwav_data", "schemas"],
            check=True,
            capture_output=True,
        ).stdout
        subprocess.run(["tar", "-x", "-C", str(out)], input=archive, check=True)
        # schemas/ is installed as maniwav_data.schemas
        schemas = out / "maniwav_data" / "schemas"
        if not schemas.exists():
            (out / "schemas").rename(schemas)
    return rev, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--export", type=Path, default=None, help="umi-zarr export (default: generated)"
    )
    ap.add_argument(
        "--camera-codec",
        default="jpeg",
        choices=("jpeg", "jpegxl"),
        help="camera0_rgb codec of the generated export (default jpeg, the export's default)",
    )
    ap.add_argument("--samples", type=int, default=200, help="samples per pass (default 200)")
    ap.add_argument("--batch", type=int, default=8, help="batch size (default 8)")
    ap.add_argument("--rounds", type=int, default=2, help="timed passes, best kept (default 2)")
    ap.add_argument(
        "--previous",
        default=None,
        help="git revision of 'previous' (default: merge base with main)",
    )
    args = ap.parse_args()
    path = (args.export or default_export(args.camera_codec)).resolve()
    print(
        f"export: {path} ({path.stat().st_size / 2**20:.1f} MiB)"
        if path.is_file()
        else f"export: {path}"
    )
    rev, tree = previous_tree(args.previous)
    rows = [
        ("maniwav", "raw (120, 800) blocks", None),
        ("previous", f"log_mel @ {rev}", str(tree)),
        ("ours", "ast", None),
        ("ours", "log_mel", None),
        ("ours", "raw", None),
        ("dropin", "ast", None),
    ]
    maniwav_python = os.environ.get("MANIWAV_MANIWAV_PYTHON")
    if maniwav_python:  # ManiWAV's loader with its own feature chain, on its own stack
        rows.insert(1, ("maniwav+ast", "its forward's AST chain", None))
    rates: dict[str, float] = {}
    cpu_per_sample_ms: dict[str, float] = {}
    # rounds outside, loaders inside: on a shared machine the load drifts over minutes, so
    # every loader gets a pass in each stretch of time and keeps its best
    for _ in range(args.rounds):
        for kind, features, baseline in rows:
            name = kind if kind not in ("ours", "dropin") else f"{kind} {features}"
            code = "import sys\n" + MANIWAV + f"PATH = {str(path)!r}\nN = {args.samples}\n"
            if kind == "maniwav+ast":
                code += MANIWAV_FORWARD
            code += f"BATCH = {args.batch}\nKIND = {kind!r}\nFEATURES = {features!r}\n"
            code += f"BASELINE = {baseline!r}\nCHECK = {kind == 'maniwav' and not rates}\n"
            code += f"ROUNDS = 1\nDROPIN_META = {DROPIN_META!r}\n"
            own = sys.executable
            if kind == "maniwav+ast":
                # needs torch 2.9.1 + torchaudio + transformers 4.37.2 + imagecodecs + scipy
                sys.executable = str(maniwav_python)
            try:
                _, peak_mib, res = run_child(code + RUN)
            except subprocess.CalledProcessError as err:
                sys.exit(f"{kind} {features}: the child failed:\n{err.stderr}")
            finally:
                sys.executable = own
            rate = res["samples"] / res["wall_s"]
            cpu_ms = res["cpu_s"] / res["samples"] * 1e3
            print(
                f"{name:>14}: {rate:6.1f} samples/s, CPU {cpu_ms:5.2f} ms/sample "
                f"({res['samples']} in {res['wall_s']:.2f} s; "
                f"audio {tuple(res['audio_shape'])}; opened in {res['open_s']:.2f} s)  RSS "
                f"{res['base_mib']:.0f} MiB after warm-up, peak {peak_mib:.0f} MiB",
                flush=True,
            )
            rates[name] = max(rate, rates.get(name, 0.0))
            cpu_per_sample_ms[name] = min(cpu_ms, cpu_per_sample_ms.get(name, float("inf")))
    print(f"best of {args.rounds} rounds:")
    for name, rate in rates.items():
        print(f"{name:>14}: {rate:6.1f} samples/s, CPU {cpu_per_sample_ms[name]:5.2f} ms/sample")
    m = rates["maniwav"]
    for feats in ("ast", "log_mel"):
        print(f"ours {feats} / maniwav = {rates[f'ours {feats}'] / m:.2f}x (target >= 2x)")
    if "maniwav+ast" in rates:
        for name in ("ours ast", "dropin ast"):
            print(
                f"{name} / maniwav with its forward's AST chain = "
                f"{rates[name] / rates['maniwav+ast']:.2f}x (target >= 2x)"
            )
    print(f"ours log_mel / previous log_mel = {rates['ours log_mel'] / rates['previous']:.2f}x")
    print(json.dumps({k: round(v, 1) for k, v in rates.items()}))


if __name__ == "__main__":
    main()
