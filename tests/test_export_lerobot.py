"""``--format lerobot``: the LeRobot v3.0 layout checked file by file without lerobot, and
loaded with ``LeRobotDataset`` where lerobot is installed."""

from __future__ import annotations

import json
from fractions import Fraction
from pathlib import Path

import av
import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import soundfile as sf
from _export_support import (
    LATENCY_S,
    SPEC,
    Generated,
    expected_starts,
    make_workspace,
    psnr_db,
    reference_square,
    truth_audio,
)

from maniwav_data.export import ExportConfig, LeRobotConfig, export_workspace
from maniwav_data.export.common import square_request
from maniwav_data.export.lerobot import CAMERA_KEY, declared_audio_rate, stats_frame_indices
from maniwav_data.media.frames import iter_frames
from maniwav_data.store.schema import validate
from maniwav_data.synth import read_frame_index

DEFAULT_KEYS = ("timestamp", "frame_index", "episode_index", "index", "task_index")


@pytest.fixture(scope="module")
def gen(tmp_path_factory: pytest.TempPathFactory) -> Generated:
    return make_workspace(tmp_path_factory.mktemp("lerobot"))


@pytest.fixture(scope="module")
def dataset(gen: Generated) -> Path:
    out = gen.root.parent / "lerobot"
    export_workspace(gen.root, "lerobot", out, latency=LATENCY_S)
    return out


def _episodes(root: Path) -> pd.DataFrame:
    return pq.read_table(root / "meta/episodes/chunk-000/file-000.parquet").to_pandas()


def test_info_json_is_v3_with_integer_fps_and_the_features(gen: Generated, dataset: Path):
    info = json.loads((dataset / "meta/info.json").read_text())
    assert info["codebase_version"] == "v3.0"
    assert info["fps"] == 60 and isinstance(info["fps"], int)
    assert info["total_episodes"] == 2 and info["total_tasks"] == 1
    assert info["total_frames"] == sum(e.n_frames for e in gen.episodes)
    assert info["splits"] == {"train": "0:2"}
    assert info["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    assert info["video_path"] == (
        "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
    )
    assert info["audio_path"].startswith("audio/{audio_key}/chunk-{chunk_index:03d}/")
    features = info["features"]
    assert features["observation.state"] == {
        "dtype": "float32",
        "shape": [7],
        "names": ["x", "y", "z", "rx", "ry", "rz", "gripper_width_m"],
    }
    assert features["action"]["shape"] == [7]
    cam = features[CAMERA_KEY]
    assert cam["dtype"] == "video" and cam["shape"] == [224, 224, 3]
    assert cam["names"] == ["height", "width", "channels"]
    assert cam["info"]["video.fps"] == 60 and cam["info"]["video.codec"] == "h264"
    for key in DEFAULT_KEYS:
        assert features[key]["shape"] == [1]
    # lerobot 0.4.x knows no 'audio' dtype: by default audio is described beside features
    assert not any(f["dtype"] == "audio" for f in features.values())
    audio = info["maniwav"]["audio_features"]
    assert set(audio) == {"observation.audio.contact", "observation.audio.environment"}
    assert info["maniwav"]["audio_declared_sample_rate_hz"] == 48048
    validate(json.loads((dataset / "export_info.json").read_text()), "export")
    # no feature name may contain '/' (LeRobot rejects them)
    assert not [k for k in features if "/" in k]


def test_data_parquet_rows_timestamps_and_states(gen: Generated, dataset: Path):
    table = pq.read_table(dataset / "data/chunk-000/file-000.parquet")
    info = json.loads((dataset / "meta/info.json").read_text())
    assert set(table.column_names) == {
        k for k, f in info["features"].items() if f["dtype"] != "video"
    }
    assert table.schema.field("observation.state").type == pa.list_(pa.float32(), 7)
    assert table.schema.field("timestamp").type == pa.float32()
    for key in ("frame_index", "episode_index", "index", "task_index"):
        assert table.schema.field(key).type == pa.int64()
    df = table.to_pandas()
    np.testing.assert_array_equal(df["index"], np.arange(len(df)))
    base = 0
    for e, ep in enumerate(gen.episodes):
        rows = df[df["episode_index"] == e]
        assert len(rows) == ep.n_frames
        np.testing.assert_array_equal(rows["frame_index"], np.arange(ep.n_frames))
        np.testing.assert_array_equal(
            rows["timestamp"], (np.arange(ep.n_frames) / 60).astype(np.float32)
        )
        np.testing.assert_array_equal(
            rows["capture_time_s"], gen.truth.frame_time_s[ep.start_frame : ep.stop_frame]
        )
        p = gen.poses[ep.episode_id]
        state = np.stack(rows["observation.state"].to_numpy())
        want = np.column_stack([p.pose, p.gripper_width_m]).astype(np.float32)
        np.testing.assert_array_equal(state, want)
        action = np.stack(rows["action"].to_numpy())
        np.testing.assert_array_equal(action[:-1], want[1:])
        np.testing.assert_array_equal(action[-1], want[-1])
        base += ep.n_frames


def test_episodes_tasks_and_stats(gen: Generated, dataset: Path):
    eps = _episodes(dataset)
    assert list(eps["episode_index"]) == [0, 1]
    assert list(eps["length"]) == [e.n_frames for e in gen.episodes]
    assert list(eps["dataset_from_index"]) == [0, gen.episodes[0].n_frames]
    assert list(eps["dataset_to_index"]) == list(np.cumsum([e.n_frames for e in gen.episodes]))
    assert [list(t) for t in eps["tasks"]] == [["tap the mic"], ["tap the mic"]]
    for col in ("data/chunk_index", "data/file_index", "meta/episodes/chunk_index"):
        assert list(eps[col]) == [0, 0]
    frm = eps[f"videos/{CAMERA_KEY}/from_timestamp"].to_numpy()
    to = eps[f"videos/{CAMERA_KEY}/to_timestamp"].to_numpy()
    np.testing.assert_allclose(to - frm, [e.n_frames / 60 for e in gen.episodes])
    assert frm[0] == 0 and frm[1] == pytest.approx(to[0])
    tasks = pd.read_parquet(dataset / "meta/tasks.parquet")
    assert list(tasks.index) == ["tap the mic"] and list(tasks["task_index"]) == [0]
    stats = json.loads((dataset / "meta/stats.json").read_text())
    n = sum(e.n_frames for e in gen.episodes)
    states = np.concatenate(
        [
            np.column_stack([gen.poses[e.episode_id].pose, gen.poses[e.episode_id].gripper_width_m])
            for e in gen.episodes
        ]
    ).astype(np.float32)
    np.testing.assert_allclose(stats["observation.state"]["mean"], states.mean(0), rtol=1e-5)
    np.testing.assert_allclose(stats["observation.state"]["max"], states.max(0), rtol=1e-6)
    assert stats["observation.state"]["count"] == [n]
    cam = np.array(stats[CAMERA_KEY]["mean"])
    assert cam.shape == (3, 1, 1) and np.all((cam > 0) & (cam < 1))
    table = pq.read_table(dataset / "meta/episodes/chunk-000/file-000.parquet")
    assert np.array(table.column(f"stats/{CAMERA_KEY}/mean").to_pylist()[0]).shape == (3, 1, 1)


def test_x264_runs_one_thread_unless_asked():
    """One x264 thread by default (the same bytes on any number of cores); 0 is automatic."""
    from maniwav_data.errors import ConfigError

    assert ExportConfig().lerobot.x264_threads == 1
    ExportConfig(lerobot=LeRobotConfig(x264_threads=0)).check()
    with pytest.raises(ConfigError, match=r"lerobot\.x264_threads must be >= 0"):
        ExportConfig(lerobot=LeRobotConfig(x264_threads=-1)).check()


def test_lerobots_sample_of_frames():
    """LeRobot's ``sample_indices``: n ** 0.75 frames, 100 at least (all of fewer), evenly
    spaced; its docstring's table: 1000 -> 177, 2000 -> 299, 5000 -> 594."""
    assert [len(stats_frame_indices(n)) for n in (1, 60, 100, 500, 1000, 2000, 5000)] == [
        1, 60, 100, 105, 177, 299, 594,
    ]  # fmt: skip
    idx = stats_frame_indices(1798)
    assert len(idx) == 276 and idx[0] == 0 and idx[-1] == 1797
    assert np.all(np.diff(idx) > 0)


def test_image_stats_are_over_the_frames_lerobot_samples(gen: Generated, dataset: Path):
    """Per episode, ``stats/observation.images.camera0/*`` are the per-channel statistics of
    the frames LeRobot itself would sample (its ``count`` is their number), computed exactly
    over the pixels of those frames as the export made them."""
    from maniwav_data import Workspace

    ws = Workspace.open(gen.root)
    rec = ws.recordings()[0]
    pts, _ = ws.frame_pts(rec.recording_id)
    request = square_request(ExportConfig(), rec)
    table = pq.read_table(dataset / "meta/episodes/chunk-000/file-000.parquet")
    all_pixels = []
    for k, ep in enumerate(gen.episodes):
        picked = set((ep.start_frame + stats_frame_indices(ep.n_frames)).tolist())
        frames = (
            np.stack(
                [
                    rgb
                    for i, rgb in iter_frames(rec, pts, ep.start_frame, ep.stop_frame, request)
                    if i in picked
                ]
            ).astype(np.float64)
            / 255
        )
        pixels = frames.reshape(-1, 3)
        all_pixels.append(pixels)
        col = f"stats/{CAMERA_KEY}/"
        assert table.column(col + "count").to_pylist()[k] == [len(picked)]
        for stat, want in (
            ("mean", pixels.mean(0)),
            ("std", pixels.std(0)),
            ("min", pixels.min(0)),
            ("max", pixels.max(0)),
        ):
            got = np.array(table.column(col + stat).to_pylist()[k]).reshape(3)
            np.testing.assert_allclose(got, want, atol=1e-9, err_msg=stat)
    stats = json.loads((dataset / "meta/stats.json").read_text())[CAMERA_KEY]
    pooled = np.concatenate(all_pixels)
    np.testing.assert_allclose(np.array(stats["mean"]).reshape(3), pooled.mean(0), atol=1e-9)
    assert stats["count"] == [sum(len(stats_frame_indices(e.n_frames)) for e in gen.episodes)]


def test_video_frames_sit_at_frame_index_over_fps_and_are_the_generators(
    gen: Generated, dataset: Path
):
    eps = _episodes(dataset)
    path = dataset / f"videos/{CAMERA_KEY}/chunk-000/file-000.mp4"
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        assert stream.codec_context.name == "h264"
        frames = [
            (float(f.pts * f.time_base), f.to_ndarray(format="rgb24"))
            for f in container.decode(stream)
        ]
    times = np.array([t for t, _ in frames])
    np.testing.assert_allclose(times, np.arange(len(frames)) / 60, atol=1e-9)  # CFR
    assert len(frames) == sum(e.n_frames for e in gen.episodes)
    for e, ep in enumerate(gen.episodes):
        start = eps[f"videos/{CAMERA_KEY}/from_timestamp"][e]
        for k in (0, ep.n_frames // 3, ep.n_frames - 1):
            # LeRobot looks a frame up at from_timestamp + frame_index / fps (tolerance 1e-4 s)
            j = int(np.argmin(np.abs(times - (start + k / 60))))
            assert abs(times[j] - (start + k / 60)) < 1e-4
            img = frames[j][1]
            assert read_frame_index(img) == ep.start_frame + k
            assert psnr_db(img, reference_square(SPEC, ep.start_frame + k)) > 35


def test_audio_files_hold_the_recording_and_lerobot_time_finds_each_block(
    gen: Generated, dataset: Path
):
    eps = _episodes(dataset)
    df = pq.read_table(dataset / "data/chunk-000/file-000.parquet").to_pandas()
    declared = declared_audio_rate(48000, 60, Fraction(60000, 1001))
    assert declared == 48048
    for channel, name in enumerate(("contact", "environment")):
        key = f"observation.audio.{name}"
        samples, rate = sf.read(dataset / f"audio/{key}/chunk-000/file-000.wav", dtype="float32")
        assert rate == declared and samples.ndim == 1
        for e, ep in enumerate(gen.episodes):
            starts = expected_starts(gen, ep)
            first = round(eps[f"audio/{key}/from_timestamp"][e] * rate)
            rows = df[df["episode_index"] == e]
            index = rows["audio_sample_index"].to_numpy()
            # the per-frame index is the block rule, inside this episode's audio
            np.testing.assert_array_equal(index - first, starts - starts[0])
            for k in (0, 40, ep.n_frames - 1):
                block = samples[index[k] : index[k] + 800]
                want = truth_audio(gen, int(starts[k]), int(starts[k]) + 800)[:, channel]
                np.testing.assert_array_equal(block, want)
            # LeRobot time: from_timestamp + k / fps at the declared rate lands on block k
            looked_up = np.round(
                (eps[f"audio/{key}/from_timestamp"][e] + np.arange(ep.n_frames) / 60) * rate
            ).astype(int)
            assert np.abs(looked_up - index).max() <= 1


def test_audio_features_can_be_declared_for_lerobots_audio_branch(gen: Generated, tmp_path: Path):
    out = tmp_path / "branch"
    export_workspace(
        gen.root,
        "lerobot",
        out,
        episodes=["1"],
        config=ExportConfig(lerobot=LeRobotConfig(audio_in_features=True)),
    )
    info = json.loads((out / "meta/info.json").read_text())
    audio = {k: f for k, f in info["features"].items() if f["dtype"] == "audio"}
    assert set(audio) == {"observation.audio.contact", "observation.audio.environment"}
    assert audio["observation.audio.contact"]["info"]["audio.sample_rate"] == 48048
    assert info["total_episodes"] == 1


def test_loads_with_lerobot_dataset(gen: Generated, dataset: Path, tmp_path: Path):
    """Runs where lerobot 0.4.x is importable, or with MANIWAV_LEROBOT_PYTHON set to an
    interpreter that has it (lerobot needs its own torch; it is not a test dependency)."""
    import importlib.util
    import os
    import subprocess
    import sys

    python = os.environ.get("MANIWAV_LEROBOT_PYTHON")
    if python is None:
        if importlib.util.find_spec("lerobot") is None:
            pytest.skip("lerobot is not installed (set MANIWAV_LEROBOT_PYTHON to use another venv)")
        python = sys.executable
    n0 = gen.episodes[0].n_frames
    picks = [5, n0 + 30, n0 + gen.episodes[1].n_frames - 3]
    frames = tmp_path / "frames.npy"
    loader = Path(__file__).with_name("_lerobot_loader.py")
    proc = subprocess.run(
        [python, str(loader), str(dataset), ",".join(map(str, picks)), str(frames)],
        capture_output=True,
        text=True,
        timeout=600,
        env={**os.environ, "HF_HUB_OFFLINE": "1"},
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    assert report["len"] == n0 + gen.episodes[1].n_frames
    assert report["fps"] == 60 and report["episodes"] == 2
    images = np.load(frames)
    for pick, item, stack in zip(picks, report["items"], images, strict=True):
        ep = gen.episodes[0] if pick < n0 else gen.episodes[1]
        k = pick if pick < n0 else pick - n0
        assert item["frame_index"] == k and item["task"] == "tap the mic"
        # the frame history LeRobot decodes from the MP4 is frames k-2, k-1, k (clamped at 0)
        want = [ep.start_frame + max(0, k + d) for d in (-2, -1, 0)]
        assert [read_frame_index(img) for img in stack] == want
        assert psnr_db(stack[-1], reference_square(SPEC, ep.start_frame + k)) > 35
        p = gen.poses[ep.episode_id]
        state = np.concatenate([p.pose[k], [p.gripper_width_m[k]]]).astype(np.float32)
        np.testing.assert_allclose(item["state"], state, rtol=1e-6)
        pad = item["action_is_pad"]
        assert pad == [k + i >= ep.n_frames for i in range(16)]
