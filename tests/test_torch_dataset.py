"""The training Dataset on a real export of generated recordings.

Expected values are computed from the workspace the export was made from (its episodes,
poses parquet, frame times and audio), not from the export's own index arrays: frame
indices, relative poses, audio sample ranges and features are checked independently.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from scipy.spatial.transform import Rotation  # noqa: E402
from torch.utils.data import DataLoader, Subset  # noqa: E402

from maniwav_data.errors import ConfigError, ExportError, InputError, SchemaError  # noqa: E402
from maniwav_data.export import export_workspace  # noqa: E402
from maniwav_data.store.episodes import write_episodes  # noqa: E402
from maniwav_data.store.workspace import Workspace  # noqa: E402
from maniwav_data.synth import read_frame_index  # noqa: E402
from maniwav_data.torch import DatasetConfig, ManiwavDataset, SamplerConfig  # noqa: E402
from maniwav_data.torch.demo import TrainingExportSpec, write_training_export  # noqa: E402
from maniwav_data.torch.store import ExportReader  # noqa: E402

LATENCY_S = 0.05
RATE = 48_000


@pytest.fixture(scope="module")
def export(tmp_path_factory) -> Path:
    """A UMI session split by its plan (3 episodes with poses), one offline-augmented copy
    of each episode, exported with a 50 ms audio-video offset."""
    root = tmp_path_factory.mktemp("torch_export")
    return write_training_export(root, TrainingExportSpec(latency_s=LATENCY_S, augmented_copies=1))


@pytest.fixture(scope="module")
def ws(export: Path) -> Workspace:
    return Workspace.open(export.parents[1])


@pytest.fixture(scope="module")
def dataset(export: Path) -> ManiwavDataset:
    return ManiwavDataset(export)


class Truth:
    """What each export frame is, from the workspace: recording, recording frame, pose,
    audio. The export is only asked which episodes (and variants) it holds, in which order.
    """

    def __init__(self, ws: Workspace, export: Path) -> None:
        self.ws = ws
        by_id = {ep.episode_id: ep for ep in ws.episodes()}
        self.poses = ws.poses()
        self.variants = {(v.episode_id, f"aug{v.copy_index:02d}"): v for v in ws.augmented()}
        with ExportReader(export) as reader:
            listed = reader.info["episodes"]
        self.episodes = [by_id[e["episode_id"]] for e in listed]
        self.variant = [e["variant"] for e in listed]
        self.rec, self.frame, self.episode = [], [], []
        for k, ep in enumerate(self.episodes):
            for f in range(ep.start_frame, ep.stop_frame):
                self.rec.append(ep.recording_id)
                self.frame.append(f)
                self.episode.append(k)
        self.ends = np.cumsum([ep.n_frames for ep in self.episodes])

    def start(self, g: int) -> int:
        k = self.episode[g]
        return int(self.ends[k - 1]) if k else 0

    def block_start(self, g: int, offset_s: float) -> int:
        """Recording sample of export frame ``g``'s audio (the block rule, recomputed)."""
        rec = self.ws.recording(self.rec[g])
        t = self.ws.frame_times_s(rec.recording_id)[self.frame[g]]
        return int(np.round((t + offset_s - rec.audio_start_s) * rec.sample_rate_hz))

    def contact(self, k: int, lo: int, hi: int) -> np.ndarray:
        """Contact-mic samples ``[lo, hi)`` of episode ``k``'s recording: the original, or
        for a variant its mixed audio where the augment stage wrote it."""
        audio = self.ws.read_audio(self.episodes[k].recording_id, lo, hi)[:, 0].copy()
        if self.variant[k] is not None:
            v = self.variants[(self.episodes[k].episode_id, self.variant[k])]
            a, b = max(lo, v.audio_start_sample), min(hi, v.audio_stop_sample)
            audio[a - lo : b - lo] = v.load_mixed()[
                a - v.audio_start_sample : b - v.audio_start_sample, 0
            ]
        return audio

    def window(self, g: int, n: int, offset_s: float, valid: tuple[int, int]) -> np.ndarray:
        """The ``n`` contact samples before frame ``g``'s sample, zero outside ``valid``
        (recording samples of the episode's exported audio)."""
        s = self.block_start(g, offset_s)
        audio = self.contact(self.episode[g], s - n, s)
        r = np.arange(s - n, s)
        audio[(r < valid[0]) | (r >= valid[1])] = 0.0
        return audio

    def episode_audio(self, k: int) -> tuple[int, int]:
        """Recording samples the export holds for episode ``k``: from its first block to its
        end (or last block end), recomputed from the workspace."""
        ep = self.episodes[k]
        first = int(self.ends[k - 1]) if k else 0
        rec = self.ws.recording(ep.recording_id)
        lo = self.block_start(first, LATENCY_S)
        end = int(np.round((ep.end_s + LATENCY_S - rec.audio_start_s) * rec.sample_rate_hz))
        last = self.block_start(int(self.ends[k]) - 1, LATENCY_S) + 800
        return lo, max(end, last)

    def pose(self, g: int) -> tuple[np.ndarray, float]:
        ep = self.episodes[self.episode[g]]
        p = self.poses[ep.episode_id]
        row = self.frame[g] - ep.start_frame
        assert p.frame_index[row] == self.frame[g]
        return np.array(p.pose[row], np.float64), float(p.gripper_width_m[row])


@pytest.fixture(scope="module")
def truth(ws: Workspace, export: Path) -> Truth:
    return Truth(ws, export)


def test_sample_structure(dataset: ManiwavDataset) -> None:
    sample = dataset[0]
    obs = sample["obs"]
    assert set(obs) == {
        "camera0_rgb",
        "robot0_eef_pos",
        "robot0_eef_rot_axis_angle",
        "robot0_gripper_width",
        "mic_0",
    }
    assert obs["camera0_rgb"].shape == (2, 3, 224, 224)
    assert obs["camera0_rgb"].dtype == torch.float32
    assert float(obs["camera0_rgb"].min()) >= 0.0 and float(obs["camera0_rgb"].max()) <= 1.0
    assert obs["robot0_eef_pos"].shape == (2, 3)
    assert obs["robot0_eef_rot_axis_angle"].shape == (2, 6)
    assert obs["robot0_gripper_width"].shape == (2, 1)
    assert obs["mic_0"].shape == (64, 201)
    assert sample["action"].shape == (16, 10) and sample["action"].dtype == torch.float32
    # batches collate with the default collate function
    batch = next(iter(DataLoader(dataset, batch_size=4)))
    assert batch["obs"]["camera0_rgb"].shape == (4, 2, 3, 224, 224)
    assert batch["action"].shape == (4, 16, 10)


def test_sample_count_follows_the_action_horizon(dataset: ManiwavDataset, truth: Truth) -> None:
    # without action padding an episode of n frames gives n - 15 * 3 anchors
    expected = sum(max(0, ep.n_frames - 45) for ep in truth.episodes)
    assert len(dataset) == expected
    padded = ManiwavDataset(dataset.path, DatasetConfig(sampler=SamplerConfig(action_padding=True)))
    assert len(padded) == int(truth.ends[-1])


def test_images_are_the_frames_of_the_sampled_steps(dataset: ManiwavDataset, truth: Truth) -> None:
    for i in [0, 1, 2, 3, 4, 50, len(dataset) - 1]:
        info = dataset.describe(i)
        g, ep = info.current_frame, truth.episodes[info.episode]
        start = int(truth.ends[info.episode - 1]) if info.episode else 0
        # images: previous step 3 frames back, or the current frame repeated at the start
        expected = [g - 3, g] if g - 3 >= start else [g, g]
        assert info.image_frames.tolist() == expected
        rgb = dataset[i]["obs"]["camera0_rgb"].numpy()
        for step, frame in enumerate(expected):
            image = np.round(rgb[step].transpose(1, 2, 0) * 255).astype(np.uint8)
            # the barcode burnt into each generated frame names its recording frame
            assert read_frame_index(image) == truth.frame[frame]
            assert truth.rec[frame] == ep.recording_id


def _rel(base: np.ndarray, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position and 6D rotation of ``pose`` in the frame of ``base`` (plain scipy)."""
    rb, rp = Rotation.from_rotvec(base[3:]), Rotation.from_rotvec(pose[3:])
    pos = rb.inv().apply(pose[:3] - base[:3])
    mat = (rb.inv() * rp).as_matrix()
    return pos, mat[:2].reshape(6)


def test_poses_and_actions_are_relative_to_the_current_pose(
    dataset: ManiwavDataset, truth: Truth
) -> None:
    for i in [0, 1, 7, 60, len(dataset) - 1]:
        sample = dataset[i]
        g = dataset.describe(i).current_frame
        start = int(truth.ends[truth.episode[g] - 1]) if truth.episode[g] else 0
        base, _ = truth.pose(g)
        obs_frames = [max(g - 3, start), g]
        for step, f in enumerate(obs_frames):
            pose, width = truth.pose(f)
            pos, rot6 = _rel(base, pose)
            np.testing.assert_allclose(sample["obs"]["robot0_eef_pos"][step], pos, atol=1e-5)
            np.testing.assert_allclose(
                sample["obs"]["robot0_eef_rot_axis_angle"][step], rot6, atol=1e-5
            )
            np.testing.assert_allclose(
                sample["obs"]["robot0_gripper_width"][step], [width], atol=1e-6
            )
        for step in range(16):
            pose, width = truth.pose(g + 3 * step)
            pos, rot6 = _rel(base, pose)
            np.testing.assert_allclose(sample["action"][step, :3], pos, atol=1e-5)
            np.testing.assert_allclose(sample["action"][step, 3:9], rot6, atol=1e-5)
            np.testing.assert_allclose(sample["action"][step, 9], width, atol=1e-6)
    absolute = ManiwavDataset(dataset.path, DatasetConfig(sampler=SamplerConfig(pose_repr="abs")))
    g = absolute.describe(5).current_frame
    pose, _ = truth.pose(g)
    np.testing.assert_allclose(absolute[5]["obs"]["robot0_eef_pos"][-1], pose[:3], atol=1e-6)


def test_raw_audio_window_is_the_two_seconds_before_the_frame(export: Path, truth: Truth) -> None:
    raw = ManiwavDataset(export, DatasetConfig(audio_features="raw"))
    assert raw.offset_s == LATENCY_S and raw.window_samples == 2 * RATE
    for i in [0, 3, 40, 90, len(raw) - 1]:
        info = raw.describe(i)
        g, k = info.current_frame, info.episode
        got = raw[i]["obs"]["mic_0"].numpy()
        expected = truth.window(g, 2 * RATE, LATENCY_S, truth.episode_audio(k))
        assert got.shape == (2 * RATE,)
        np.testing.assert_array_equal(got, expected)
        # the window's span in the continuous audio, relative to the episode's audio start
        ep_lo, _ = truth.episode_audio(k)
        assert info.audio_window[1] - info.audio_valid[0] == truth.block_start(g, LATENCY_S) - ep_lo
        n_zero = max(0, info.audio_valid[0] - info.audio_window[0])
        assert not got[:n_zero].any()
        if n_zero < len(got):
            assert got[n_zero:].any()  # the recordings have noise and taps, never silence
    # the first anchor's window ends where its episode's audio starts: all zeros; three
    # frames later the last 3 frames of audio (3 * 800.8 samples) are there
    assert raw.describe(0).audio_window[1] == raw.describe(0).audio_valid[0]
    assert not raw[0]["obs"]["mic_0"].numpy().any()
    info = raw.describe(3)
    assert info.audio_window[1] - info.audio_valid[0] in (2402, 2403)


def test_another_offset_is_applied_from_the_frame_times(export: Path, truth: Truth) -> None:
    same = ManiwavDataset(export, DatasetConfig(audio_video_offset_s=LATENCY_S))
    default = ManiwavDataset(export)
    np.testing.assert_array_equal(same.audio_start_index, default.audio_start_index)
    for offset in (0.0, 0.1234):
        shifted = ManiwavDataset(
            export, DatasetConfig(audio_features="raw", audio_video_offset_s=offset)
        )
        for i in [0, 50, len(shifted) - 1]:
            info = shifted.describe(i)
            got = shifted[i]["obs"]["mic_0"].numpy()
            expected = truth.window(
                info.current_frame, 2 * RATE, offset, truth.episode_audio(info.episode)
            )
            np.testing.assert_array_equal(got, expected)


def test_offset_from_a_calibration_file(export: Path, tmp_path: Path) -> None:
    cal = tmp_path / "calibration.json"
    cal.write_text(
        json.dumps(
            {
                "format_version": 1,
                "kind": "maniwav-calibration",
                "audio_video_offset_s": 0.08,
                "image_latency_s": 0.17,
                "audio_latency_s": 0.25,
            }
        )
    )
    by_file = ManiwavDataset(export, DatasetConfig(audio_video_offset_s=cal))
    by_value = ManiwavDataset(export, DatasetConfig(audio_video_offset_s=0.08))
    assert by_file.offset_s == 0.08 and by_file.offset_source == str(cal)
    np.testing.assert_array_equal(by_file.audio_start_index, by_value.audio_start_index)
    # 30 ms later than the export's offset: 1440 samples at 48 kHz
    diff = by_file.audio_start_index - ManiwavDataset(export).audio_start_index
    assert set(np.unique(diff)) <= {1439, 1440, 1441}


def _librosa_log_mel(window: np.ndarray) -> np.ndarray:
    import librosa
    import soxr

    y = soxr.resample(window, RATE, 16_000, quality="HQ").astype(np.float32)
    power = librosa.feature.melspectrogram(
        y=y,
        sr=16_000,
        n_fft=400,
        win_length=400,
        hop_length=160,
        n_mels=64,
        center=True,
        pad_mode="constant",
        power=2.0,
    )
    db = 10 * np.log10(np.maximum(power, 1e-10))
    return np.clip((db + 100.0) / 130.0 * 2.0 - 1.0, -1.0, 1.0)


def test_log_mel_equals_librosa_on_the_same_window(export: Path, dataset: ManiwavDataset) -> None:
    raw = ManiwavDataset(export, DatasetConfig(audio_features="raw"))
    for i in [3, 60, len(dataset) - 1]:
        window = raw[i]["obs"]["mic_0"].numpy()
        got = dataset[i]["obs"]["mic_0"].numpy()
        np.testing.assert_allclose(got, _librosa_log_mel(window), atol=1e-4)
        assert got.std() > 0.01


def test_log_mel_equals_torchaudio_on_the_same_window(
    export: Path, dataset: ManiwavDataset
) -> None:
    torchaudio = pytest.importorskip("torchaudio")
    import soxr

    raw = ManiwavDataset(export, DatasetConfig(audio_features="raw"))
    mel = torchaudio.transforms.MelSpectrogram(
        sample_rate=16_000,
        n_fft=400,
        win_length=400,
        hop_length=160,
        n_mels=64,
        center=True,
        pad_mode="constant",
        power=2.0,
        norm="slaney",
        mel_scale="slaney",
    )
    for i in [3, 60, len(dataset) - 1]:
        window = raw[i]["obs"]["mic_0"].numpy()
        y = torch.from_numpy(soxr.resample(window, RATE, 16_000, quality="HQ").astype(np.float32))
        db = 10 * torch.log10(torch.clamp(mel(y), min=1e-10))
        expected = torch.clamp((db + 100.0) / 130.0 * 2.0 - 1.0, -1.0, 1.0).numpy()
        np.testing.assert_allclose(dataset[i]["obs"]["mic_0"].numpy(), expected, atol=1e-4)


def test_validation_split_is_by_episode(export: Path, truth: Truth) -> None:
    train = ManiwavDataset(export, DatasetConfig(val_ratio=0.25, seed=3))
    val = train.get_validation_dataset()
    held = {val.describe(i).episode for i in range(len(val))}
    used = {train.describe(i).episode for i in range(len(train))}
    assert held and used and not held & used
    # the reference's draw over the 3 source episodes; an augmented copy stays with its
    # original, so no validation audio was mixed from a training episode
    ids = list(dict.fromkeys(ep.episode_id for ep in truth.episodes))
    chosen = np.random.default_rng(3).choice(len(ids), size=1, replace=False)
    expected = {k for k, ep in enumerate(truth.episodes) if ids.index(ep.episode_id) in chosen}
    assert held == expected and len(held) == 2
    assert {truth.variant[k] for k in held} == {None, "aug00"}
    assert len(train) + len(val) == len(ManiwavDataset(export))
    # the same seed selects the same episodes; validation samples are built the same way
    again = ManiwavDataset(export, DatasetConfig(val_ratio=0.25, seed=3)).get_validation_dataset()
    np.testing.assert_array_equal(again.index, val.index)
    torch.testing.assert_close(val[0]["action"], again[0]["action"])


def test_normalizer_statistics_over_all_samples(dataset: ManiwavDataset, truth: Truth) -> None:
    normalizer = dataset.get_normalizer()
    actions, positions, widths = [], [], []
    for i in range(len(dataset)):
        info = dataset.describe(i)
        base, _ = truth.pose(info.current_frame)
        for f in info.action_frames:
            pose, width = truth.pose(int(f))
            actions.append(np.concatenate([*_rel(base, pose), [width]]))
        for f in info.lowdim_frames:
            pose, width = truth.pose(int(f))
            positions.append(_rel(base, pose)[0])
            widths.append(width)
    actions_arr = np.array(actions)
    a = normalizer["action"]
    np.testing.assert_allclose(a.stats["min"], actions_arr.min(0), atol=1e-5)
    np.testing.assert_allclose(a.stats["max"], actions_arr.max(0), atol=1e-5)
    np.testing.assert_allclose(a.stats["mean"], actions_arr.mean(0), atol=1e-5)
    np.testing.assert_allclose(a.stats["std"], actions_arr.std(0), atol=1e-4)
    # range fields map min -> -1 and max -> +1; rotation 6D is left as it is
    lo = a.normalize(torch.as_tensor(actions_arr.min(0), dtype=torch.float32))
    hi = a.normalize(torch.as_tensor(actions_arr.max(0), dtype=torch.float32))
    np.testing.assert_allclose(lo[[0, 1, 2, 9]], -1.0, atol=1e-4)
    np.testing.assert_allclose(hi[[0, 1, 2, 9]], 1.0, atol=1e-4)
    torch.testing.assert_close(a.scale[3:9], torch.ones(6))
    pos = normalizer["robot0_eef_pos"]
    np.testing.assert_allclose(pos.stats["max"], np.array(positions).max(0), atol=1e-5)
    np.testing.assert_allclose(
        normalizer["robot0_gripper_width"].stats["min"], [min(widths)], atol=1e-6
    )
    x = dataset[3]["action"]
    torch.testing.assert_close(a.unnormalize(a.normalize(x)), x, atol=1e-5, rtol=1e-5)
    assert set(normalizer.params_dict()) == {
        "action",
        "robot0_eef_pos",
        "robot0_eef_rot_axis_angle",
        "robot0_gripper_width",
        "camera0_rgb",
        "mic_0",
    }


def _batches(dataset, workers: int, indices: list[int], **kwargs) -> list[dict]:
    loader = DataLoader(Subset(dataset, indices), batch_size=4, num_workers=workers, **kwargs)
    return list(loader)


def _assert_same(a: list[dict], b: list[dict]) -> None:
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        torch.testing.assert_close(x["action"], y["action"], rtol=0, atol=0)
        for key in x["obs"]:
            torch.testing.assert_close(x["obs"][key], y["obs"][key], rtol=0, atol=0)


@pytest.mark.parametrize(("zip_store", "context"), [(True, "fork"), (False, "forkserver")])
def test_worker_processes_read_the_same_samples(
    export: Path, zip_store: bool, context: str, tmp_path: Path
) -> None:
    path = export
    if not zip_store:
        path = tmp_path / "dataset.zarr"
        export_workspace(export.parents[1], "umi-zarr", path, latency=LATENCY_S)
    ds = ManiwavDataset(path)
    ds[0]  # the parent opens its store first: workers must not reuse its handle
    indices = list(range(0, len(ds), max(1, len(ds) // 12)))[:12]
    _assert_same(
        _batches(ds, 0, indices), _batches(ds, 2, indices, multiprocessing_context=context)
    )


@pytest.fixture(scope="module")
def mixer(fixtures_dir: Path):
    from maniwav_data.augment import MixConfig, NoiseMixer, load_esc50, load_folder_bank

    noise = fixtures_dir / "noise"
    return NoiseMixer(
        MixConfig(p_background=1.0, p_robot=0.5),
        load_esc50(noise / "esc50-mini", RATE),
        load_folder_bank(noise / "contact", RATE),
    )


def test_noise_mixing_is_keyed_by_sample_and_epoch(export: Path, mixer) -> None:
    clean = ManiwavDataset(export, DatasetConfig(audio_features="raw", val_ratio=0.25))
    noisy = ManiwavDataset(export, DatasetConfig(audio_features="raw", val_ratio=0.25), mixer)
    i = 10
    info = noisy.describe(i)
    assert info.mix is not None and info.mix.background.applied
    assert info.mix.key is not None and info.mix.key.copy_index == 0
    assert (info.mix.key.episode_index, info.mix.key.window_index) == (
        info.episode,
        info.current_frame,
    )
    window = clean[i]["obs"]["mic_0"].numpy()
    mixed = noisy[i]["obs"]["mic_0"].numpy()
    assert np.abs(mixed - window).max() > 1e-3
    np.testing.assert_array_equal(mixed, mixer.rebuild(window, info.mix))
    # the same sample in another epoch gets other noise; epoch 0 again gets the same
    noisy.set_epoch(1)
    assert np.abs(noisy[i]["obs"]["mic_0"].numpy() - mixed).max() > 1e-3
    noisy.set_epoch(0)
    np.testing.assert_array_equal(noisy[i]["obs"]["mic_0"].numpy(), mixed)
    # validation samples are not augmented
    val_clean, val_noisy = clean.get_validation_dataset(), noisy.get_validation_dataset()
    np.testing.assert_array_equal(val_noisy[0]["obs"]["mic_0"], val_clean[0]["obs"]["mic_0"])
    assert val_noisy.describe(0).mix is None


def test_noise_mixing_does_not_depend_on_workers(export: Path, mixer) -> None:
    ds = ManiwavDataset(export, DatasetConfig(audio_features="raw"), mixer)
    indices = [0, 5, 17, 33, 48, 70, 91, 120]
    ds.set_epoch(2)
    _assert_same(_batches(ds, 0, indices), _batches(ds, 2, indices))
    # persistent workers see set_epoch through shared memory
    loader = DataLoader(Subset(ds, indices), batch_size=8, num_workers=2, persistent_workers=True)
    ds.set_epoch(3)
    epoch3 = next(iter(loader))["obs"]["mic_0"]
    ds.set_epoch(4)
    epoch4 = next(iter(loader))["obs"]["mic_0"]
    ds.set_epoch(3)
    np.testing.assert_array_equal(epoch3.numpy(), next(iter(loader))["obs"]["mic_0"].numpy())
    assert (epoch3 - epoch4).abs().amax() > 1e-3


def test_a_batch_holds_exactly_the_single_samples(export: Path, mixer) -> None:
    """``__getitems__`` (what DataLoader calls) computes the poses over the whole batch and
    the images and audio in threads: each sample equals ``ds[i]`` bit for bit, with the
    threads on or off, features on and noise mixed in, in any order and with repeats."""
    indices = [0, 91, 5, 120, 5, 48, len(ManiwavDataset(export)) - 1]
    for features in ("ast", "log_mel"):
        threaded = ManiwavDataset(export, DatasetConfig(audio_features=features), mixer)
        serial = ManiwavDataset(
            export, DatasetConfig(audio_features=features, overlap_decode=False), mixer
        )
        threaded.set_epoch(1)
        serial.set_epoch(1)
        batch = threaded.__getitems__(indices)
        assert len(batch) == len(indices)
        for got, i in zip(batch, indices, strict=True):
            for ds in (threaded, serial):
                one = ds[i]
                assert torch.equal(got["action"], one["action"])
                assert got["obs"].keys() == one["obs"].keys()
                for key, value in one["obs"].items():
                    assert got["obs"][key].dtype == value.dtype == torch.float32
                    assert torch.equal(got["obs"][key], value), (features, i, key)
        assert threaded.__getitems__([]) == []
        with pytest.raises(IndexError):
            threaded.__getitems__([0, len(threaded)])


def test_bad_inputs_are_refused(export: Path, tmp_path: Path) -> None:
    with pytest.raises(InputError):
        ManiwavDataset(tmp_path / "missing.zarr.zip")
    (tmp_path / "not_a_store").mkdir()
    with pytest.raises(InputError):
        ManiwavDataset(tmp_path / "not_a_store")
    (tmp_path / "bad.zarr.zip").write_bytes(b"not a zip")
    with pytest.raises(InputError):
        ManiwavDataset(tmp_path / "bad.zarr.zip")
    import zarr

    plain = zarr.open_group(tmp_path / "plain.zarr", mode="w", zarr_format=2)
    plain.create_array("x", shape=(3,), dtype="f4")
    with pytest.raises(SchemaError):
        ManiwavDataset(tmp_path / "plain.zarr")
    with pytest.raises(ConfigError):
        ManiwavDataset(export, DatasetConfig(audio_channels=("left",)))
    with pytest.raises(ConfigError):
        DatasetConfig(audio_features="mfcc")
    with pytest.raises(IndexError):
        ManiwavDataset(export)[10_000]


def test_an_export_without_poses_is_refused(export: Path, tmp_path: Path) -> None:
    ws_copy = tmp_path / "ws"
    shutil.copytree(export.parents[1], ws_copy, ignore=shutil.ignore_patterns("export"))
    copied = Workspace.open(ws_copy)
    write_episodes(copied.location, copied.episodes(), None)
    out = export_workspace(ws_copy, "umi-zarr", tmp_path / "noposes.zarr").output
    with pytest.raises(ExportError, match="no poses"):
        ManiwavDataset(out)


def test_the_training_example_runs(export: Path) -> None:
    """examples/train_tiny.py: a few optimizer steps on the export, tensors through a model."""
    import subprocess
    import sys

    script = Path(__file__).resolve().parents[1] / "examples" / "train_tiny.py"
    out = subprocess.run(
        [sys.executable, str(script), "--export", str(export), "--steps", "2", "--workers", "0"],
        capture_output=True,
        text=True,
        check=False,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert "action (8, 16, 10)" in out.stdout
    losses = [
        float(line.split()[-1]) for line in out.stdout.splitlines() if line.startswith("step")
    ]
    assert len(losses) == 2 and all(np.isfinite(losses))
    assert "validation loss" in out.stdout


def _maniwav_audio(mic_0: np.ndarray, cur: int, start: int, horizon: int = 120) -> np.ndarray:
    """ManiWAV's SequenceSampler for an audio key (down_sample_steps 1, latency 0): the
    blocks ``mic_0[c - 119 : c + 1]``, zero blocks in front near the episode start."""
    num_valid = min(horizon, (cur - start) // 1 + 1)
    slice_start = cur - (num_valid - 1) * 1
    output = mic_0[slice_start : cur + 1 : 1]
    if output.shape[0] < horizon:
        padding = np.zeros((horizon - output.shape[0], output.shape[1]))
        output = np.concatenate([padding, output], axis=0)
    return output


def test_window_end_option_reproduces_maniwavs_window_end(export: Path) -> None:
    """``audio_end_after_frame_s=1/60`` ends the window where ManiWAV's 120 blocks end (the
    end of the current frame's 800-sample block); one frame period (1001/60000 s) does
    not; the default ends it at the frame's audio sample."""
    with ExportReader(export) as reader:
        mic_0 = reader.array("data/mic_0").read_all()
        afi = reader.array("data/audio_frame_index").read_all()
    ours = ManiwavDataset(
        export,
        DatasetConfig(audio_features="raw", sampler=SamplerConfig(audio_end_after_frame_s=1 / 60)),
    )
    period = ManiwavDataset(
        export,
        DatasetConfig(
            audio_features="raw", sampler=SamplerConfig(audio_end_after_frame_s=1001 / 60000)
        ),
    )
    default = ManiwavDataset(export, DatasetConfig(audio_features="raw"))
    assert ours.end_after_frame_samples == 800 and period.end_after_frame_samples == 801
    checked = 0
    full = np.flatnonzero(ours.index[:, 0] - ours.index[:, 1] >= 119)  # 120 whole blocks
    for i in full[::4].tolist():
        info = ours.describe(i)
        start = int(ours.index[i, 1])
        theirs = _maniwav_audio(mic_0, info.current_frame, start).reshape(-1)
        window = ours[i]["obs"]["mic_0"].numpy()
        assert window.shape == (96_000,)
        np.testing.assert_array_equal(window[-800:], theirs[-800:])  # the same last block
        assert info.audio_window[1] == default.describe(i).audio_window[1] + 800
        assert not np.array_equal(period[i]["obs"]["mic_0"].numpy()[-800:], theirs[-800:])
        # ManiWAV's 120 blocks sit 800 or 801 samples apart (59.94 fps): each block inside
        # our contiguous window is found at its own place in it, and between them lie
        # about 95 samples that ManiWAV's window skips
        cur = info.current_frame
        blocks = np.arange(cur - 119, cur + 1)
        offsets = afi[blocks] - (afi[cur] + 800 - 96_000)
        for b, o in zip(blocks, offsets, strict=True):
            if o >= 0:
                np.testing.assert_array_equal(window[o : o + 800], mic_0[b])
        assert 94 <= int(np.sum(np.diff(afi[blocks]) - 800)) <= 96
        checked += 1
    assert checked >= 3
    with pytest.raises(ConfigError):
        SamplerConfig(audio_end_after_frame_s=float("nan"))


def test_ast_features_are_maniwavs_model_input(export: Path) -> None:
    """``audio_features="ast"``: (B, 200, 64) batches, equal to the AST chain on the raw
    window, scaled with the spectrogram range in the config."""
    from maniwav_data.media.features import AstConfig, ast_features

    ast = ManiwavDataset(export, DatasetConfig(audio_features="ast"))
    raw = ManiwavDataset(export, DatasetConfig(audio_features="raw"))
    batch = next(iter(DataLoader(Subset(ast, [0, 60, 120, 200]), batch_size=4)))
    assert batch["obs"]["mic_0"].shape == (4, 200, 64)
    assert batch["obs"]["mic_0"].dtype == torch.float32
    for j, i in enumerate([0, 60, 120, 200]):
        expected = ast_features(raw[i]["obs"]["mic_0"].numpy(), RATE)
        np.testing.assert_array_equal(batch["obs"]["mic_0"][j].numpy(), expected)
    own = ManiwavDataset(
        export, DatasetConfig(audio_features="ast", ast=AstConfig(spec_min=-20.0, spec_max=5.0))
    )
    fbank = ast_features(raw[60]["obs"]["mic_0"].numpy(), RATE, scale=False)
    np.testing.assert_allclose(
        own[60]["obs"]["mic_0"].numpy(), (fbank + 20) / 25 * 2 - 1, atol=1e-6
    )


def test_spec_stats_are_maniwavs_over_the_training_split(export: Path) -> None:
    """``get_normalizer().spec_stats`` is what ManiWAV's ``spec_to_stats`` gives over the
    fbank of every training sample (here: all samples gathered, then reduced at once)."""
    from maniwav_data.media.features import ast_features

    ds = ManiwavDataset(export, DatasetConfig(audio_features="ast", val_ratio=0.3))
    raw = ManiwavDataset(export, DatasetConfig(audio_features="raw", val_ratio=0.3))
    stats = ds.get_normalizer().spec_stats
    assert list(stats) == ["mic_0"]
    cache = np.stack(
        [ast_features(raw[i]["obs"]["mic_0"].numpy(), RATE, scale=False) for i in range(len(raw))]
    )
    assert len(cache) == len(ds) < len(ManiwavDataset(export))
    expected = {
        "min": np.min(cache),
        "max": np.max(cache),
        "mean": np.mean(cache),
        "std": np.std(cache),
    }
    for k, v in expected.items():
        assert stats["mic_0"][k] == pytest.approx(float(v), rel=1e-5, abs=1e-5), k
    assert ManiwavDataset(export).get_normalizer().spec_stats == {}
