"""What every export shares: the block rule, the plan, atomic output, augmented variants."""

from __future__ import annotations

import json
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
import zarr
from _export_support import Generated, expected_starts, make_workspace, plan_of, truth_audio

import maniwav_data.export.common as common
from maniwav_data.errors import ConfigError, ExportError, WorkspaceError
from maniwav_data.export import (
    ExportConfig,
    McapConfig,
    block_starts,
    cut_blocks,
    export_workspace,
)
from maniwav_data.export.common import AudioCursor
from maniwav_data.progress import ProgressEvent


@pytest.fixture(scope="module")
def gen(tmp_path_factory: pytest.TempPathFactory) -> Generated:
    return make_workspace(tmp_path_factory.mktemp("common"), frames=((6, 60), (120, 180)))


def test_block_starts_follow_each_frames_time_for_an_hour_at_59_94_fps():
    n = 60 * 60 * 60  # one hour of frames
    fps = Fraction(60000, 1001)
    t = np.arange(n) * float(1 / fps)
    offset, audio_start = 0.23, -0.0123
    starts = block_starts(t, offset, audio_start, 48000)
    exact = [
        round((Fraction(k) / fps + Fraction(offset) - Fraction(audio_start)) * 48000)
        for k in range(0, n, 997)
    ]
    np.testing.assert_array_equal(starts[::997], exact)
    # a fixed 800-sample stride would be 3.6 s (172800 samples) off after an hour
    span = starts[-1] - starts[0]
    assert abs(span - (n - 1) * 48000 / fps) <= 1
    assert span - (n - 1) * 800 > 172_000


def test_cut_blocks_zero_fills_outside_the_segment():
    segment = np.arange(20, dtype=np.float32).reshape(10, 2)  # samples 100..109
    blocks = cut_blocks(segment, 100, np.array([98, 104, 108]), 4)
    np.testing.assert_array_equal(blocks[0, :, 0], [0, 0, 0, 2])
    np.testing.assert_array_equal(blocks[1, :, 1], [9, 11, 13, 15])
    np.testing.assert_array_equal(blocks[2, :, 0], [16, 18, 0, 0])


def test_cut_blocks_matches_sample_by_sample_reads_anywhere():
    rng = np.random.default_rng(3)
    segment = rng.normal(size=(500, 3)).astype(np.float32)  # samples 1000..1499
    starts = np.concatenate([rng.integers(900, 1600, 60), [880, 1500, 1000, 1436]])
    blocks = cut_blocks(segment, 1000, starts, 64)
    assert blocks.shape == (64, 64, 3) and blocks.dtype == np.float32
    for block, start in zip(blocks, starts, strict=True):
        for k in range(64):
            j = start + k - 1000
            want = segment[j] if 0 <= j < 500 else np.zeros(3, np.float32)
            np.testing.assert_array_equal(block[k], want)


def test_audio_cursor_reads_what_direct_reads_return():
    audio = np.random.default_rng(0).normal(size=(5000, 2)).astype(np.float32)
    calls = []

    def direct(a: int, b: int) -> np.ndarray:
        out = np.zeros((b - a, 2), np.float32)
        lo, hi = max(0, a), min(len(audio), b)
        if hi > lo:
            out[lo - a : hi - a] = audio[lo:hi]
        return out

    def read(a: int, b: int) -> np.ndarray:
        calls.append((a, b))
        return direct(a, b)

    cursor = AudioCursor(read, window_samples=1000)
    requests = range(-300, 5200, 137)
    for a in requests:
        np.testing.assert_array_equal(cursor.read(a, a + 400), direct(a, a + 400))
    assert len(calls) <= len(requests) // 3  # windows are reused, not re-read per request


def test_plan_applies_the_workspace_calibration_and_selects_episodes(gen: Generated):
    calibration = {
        "format_version": 1,
        "kind": "maniwav-calibration",
        "audio_video_offset_s": 0.05,
        "image_latency_s": 0.17,
        "audio_latency_s": 0.22,
    }
    path = gen.root / "calibration.json"
    path.write_text(json.dumps(calibration))
    try:
        plan = plan_of(gen.root, "parquet", gen.root.parent / "x", episodes=["1"])
    finally:
        path.unlink()
    assert plan.offset_s == 0.05 and plan.offset_source == str(path)
    assert [e.episode.episode_id for e in plan.episodes] == [gen.episodes[1].episode_id]
    np.testing.assert_array_equal(
        plan.episodes[0].block_start_sample, expected_starts(gen, gen.episodes[1], 0.05)
    )
    assert plan_of(gen.root, "parquet", gen.root.parent / "x").offset_source == "none"


def test_plan_errors_name_the_problem(gen: Generated, tmp_path: Path):
    with pytest.raises(ConfigError, match="unknown export format"):
        plan_of(gen.root, "hdf5")
    with pytest.raises(WorkspaceError, match="no such episode"):
        plan_of(gen.root, "parquet", tmp_path / "x", episodes=["nope"])
    with pytest.raises(ConfigError, match="neither seconds nor a calibration file"):
        plan_of(gen.root, "parquet", tmp_path / "x", latency="missing.json")
    with pytest.raises(ConfigError, match="samples_per_block"):
        plan_of(gen.root, "parquet", tmp_path / "x", options=ExportConfig(samples_per_block=0))
    with pytest.raises(ConfigError, match="even"):
        plan_of(gen.root, "lerobot", tmp_path / "x", options=ExportConfig(image_size=225))
    with pytest.raises(ConfigError, match=r"mcap\.video"):
        plan_of(
            gen.root, "mcap", tmp_path / "x", options=ExportConfig(mcap=McapConfig(video="av1"))
        )
    (tmp_path / "exists").mkdir()
    with pytest.raises(ExportError, match="--force") as err:
        plan_of(gen.root, "parquet", tmp_path / "exists")
    assert err.value.path == str(tmp_path / "exists")
    with pytest.raises(WorkspaceError, match="not a workspace"):
        plan_of(tmp_path, "parquet")
    # bad options are reported before the workspace is looked at (a usage error, exit 2)
    with pytest.raises(ConfigError, match="unknown export format"):
        export_workspace(tmp_path / "nowhere", "hdf5")
    with pytest.raises(ConfigError, match="samples_per_block"):
        export_workspace(
            tmp_path / "nowhere", "umi-zarr", workers=2, config=ExportConfig(samples_per_block=0)
        )


def test_the_stores_readers_and_the_plan_take_a_folder_or_the_opened_workspace(gen: Generated):
    """The stages hand the opened workspace (or its Location) down; a script may still
    call the readers with the folder, as the docs of earlier versions did."""
    from maniwav_data import Workspace
    from maniwav_data.export import ExportRequest, build_plan
    from maniwav_data.store.episodes import read_episodes, read_poses
    from maniwav_data.store.offset import resolve_offset_s

    ws = Workspace.open(gen.root)
    assert read_episodes(gen.root) == read_episodes(str(gen.root)) == ws.episodes()
    assert read_poses(gen.root).keys() == ws.poses().keys()
    assert resolve_offset_s(None, gen.root) == ws.latency_offset() == (0.0, "none")
    request = ExportRequest("parquet", gen.root.parent / "x")
    assert build_plan(gen.root, request).n_frames == build_plan(ws, request).n_frames


def test_a_shard_task_refuses_a_workspace_re_ingested_since_the_export_began(
    gen: Generated, tmp_path: Path
):
    """The shard task gets the manifest the export began with; an ingest since then (the
    manifest rewritten) fails it instead of pairing that manifest with rebuilt arrays."""
    import shutil

    from maniwav_data import Workspace
    from maniwav_data.export import ExportRequest
    from maniwav_data.export.common import shard_groups
    from maniwav_data.export.sharded import _shard_plan, export_shard, group_fingerprint
    from maniwav_data.store.location import Location

    root = tmp_path / "ws"
    shutil.copytree(gen.root, root)
    ws = Workspace.open(root)
    request = ExportRequest("umi-zarr", tmp_path / "out.zarr")
    plan = _shard_plan(ws, request)
    _, indices = shard_groups(plan)[0]
    printed = group_fingerprint(plan, indices)
    Workspace.write_manifest(root, {**ws.manifest, "updated_utc": "2027-01-01T00:00:00+00:00"})
    with pytest.raises(ExportError, match="re-ingested while exporting"):
        export_shard(ws, request, 0, Location(tmp_path / "out.zarr.shards"), printed)
    assert not (tmp_path / "out.zarr.shards").exists()


@pytest.mark.parametrize("fmt", ["umi-zarr", "lerobot", "mcap", "parquet"])
def test_an_interrupted_export_leaves_nothing_that_looks_finished(
    gen: Generated, tmp_path: Path, fmt: str
):
    out = tmp_path / ("out.zarr.zip" if fmt == "umi-zarr" else "out")

    def stop(event: ProgressEvent) -> None:
        if event.done > 0:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        export_workspace(gen.root, fmt, out, progress=stop)
    assert list(tmp_path.iterdir()) == []
    # an existing export survives an interrupted --force replacement
    export_workspace(gen.root, fmt, out, episodes=["0"])
    before = sorted(p.name for p in out.parent.iterdir())
    with pytest.raises(KeyboardInterrupt):
        export_workspace(gen.root, fmt, out, progress=stop, force=True)
    assert sorted(p.name for p in out.parent.iterdir()) == before


def test_frames_are_decoded_once_and_augmented_variants_carry_their_own_audio(
    gen: Generated, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, fixtures_dir: Path
):
    augment = pytest.importorskip("maniwav_data.augment")
    noise = fixtures_dir / "noise" / "contact"
    if not noise.is_dir():
        pytest.skip(f"noise fixtures not found at {noise}")
    augment.augment_workspace(
        gen.root,
        augment.AugmentConfig(
            robot_noise=noise,
            copies=2,
            mix=augment.MixConfig(p_background=0.0, p_robot=1.0),
            cache_dir=tmp_path / "cache",
            force=True,
        ),
        workers=1,
    )
    decoded: list[int] = []
    real = common.iter_frames

    def counting(*args, **kwargs):
        for item in real(*args, **kwargs):
            decoded.append(item[0])
            yield item

    monkeypatch.setattr(common, "iter_frames", counting)
    out = tmp_path / "aug.zarr"
    summary = export_workspace(gen.root, "umi-zarr", out, latency=0.05, include_augmented=True)
    originals = [e.episode_id for e in gen.episodes]
    assert summary.episodes == (
        originals[0],
        f"{originals[0]}+aug00",
        f"{originals[0]}+aug01",
        originals[1],
        f"{originals[1]}+aug00",
        f"{originals[1]}+aug01",
    )
    assert sorted(decoded) == sorted(
        i for e in gen.episodes for i in range(e.start_frame, e.stop_frame)
    )

    root = zarr.open_group(out, mode="r")
    ends = root["meta/episode_ends"][:]
    n0 = gen.episodes[0].n_frames
    assert list(ends[:3]) == [n0, 2 * n0, 3 * n0]
    cam = root["data/camera0_rgb"]
    np.testing.assert_array_equal(cam[5], cam[n0 + 5])  # a variant shows its original's frames
    variants = [v for v in augment.read_augmented(gen.root) if v.episode_id == originals[0]]
    starts = expected_starts(gen, gen.episodes[0], 0.05)
    mic0 = root["data/mic_0"]
    for v in variants:
        mixed = v.load()  # the episode's audio range with the variant's contact channel
        base = (1 + v.copy_index) * n0
        k = 20
        s = int(starts[k])
        np.testing.assert_array_equal(
            mic0[base + k], mixed[s - v.audio_start_sample : s - v.audio_start_sample + 800, 0]
        )
        assert not np.array_equal(mic0[base + k], truth_audio(gen, s, s + 800)[:, 0])
    # the environment channel was not mixed: it is the original's
    np.testing.assert_array_equal(root["data/mic_1"][n0 + 20], root["data/mic_1"][20])


def test_chapters_b_frames_dropped_frames_and_mono_audio(tmp_path: Path):
    """An episode across a GoPro chapter join, with B-frames, dropped frames and a mono mic."""
    from maniwav_data import Workspace, ingest
    from maniwav_data.export.parquet_tables import read_tables
    from maniwav_data.store.episodes import Episode, write_episodes
    from maniwav_data.synth import RecordingSpec, read_frame_index, write_chaptered_recording

    spec = RecordingSpec(
        duration_s=3.0,
        audio_channels=1,
        b_frames=2,
        audio_codec="pcm_s16le",
        audio_offset_s=-0.02,
        defects={"dropped_frames"},
        seed=5,
    )
    _, truth = write_chaptered_recording(tmp_path / "src", spec, 2)
    ingest([tmp_path / "src"], tmp_path / "ws", workers=1)
    ws = Workspace.open(tmp_path / "ws")
    rec = ws.recordings()[0]
    assert len(rec.sources) == 2
    a, b = 20, rec.n_frames - 6  # crosses the join at truth.chapters[0].n_frames
    assert a < truth.chapters[0].n_frames < b
    t = ws.frame_times_s(rec.recording_id)
    write_episodes(
        ws.location,
        [
            Episode(
                f"{rec.recording_id}-e000",
                0,
                rec.recording_id,
                float(t[a]),
                float(t[b - 1] + 1001 / 60000),
                a,
                b,
                0,
                0,
                "file",
            )
        ],
    )
    summary = export_workspace(tmp_path / "ws", "umi-zarr", tmp_path / "c.zarr.zip", latency=0.01)
    assert any("mono" in w for w in summary.warnings)
    root = zarr.open_group(zarr.storage.ZipStore(tmp_path / "c.zarr.zip", mode="r"), mode="r")
    assert "mic_1" not in root["data"] and list(root["audio"].array_keys()) == [
        "contact",
        "episode_ends",
    ]
    cam, mic0 = root["data/camera0_rgb"], root["data/mic_0"]
    for k in range(0, b - a, 9):
        assert read_frame_index(cam[k]) == truth.frame_numbers[a + k]
        s = round((truth.frame_time_s[a + k] + 0.01 - truth.audio_start_s) * 48000)
        np.testing.assert_array_equal(mic0[k], truth_audio_of(truth, s, s + 800))
    export_workspace(tmp_path / "ws", "parquet", tmp_path / "tables")
    frames, episodes = read_tables(tmp_path / "tables")
    dropped = np.flatnonzero(np.diff(truth.frame_numbers) > 1) + 1  # positions after a gap
    want = sorted(int(i) - a for i in dropped if a < i < b)
    assert list(np.flatnonzero(frames["qa_frame_gap"])) == want and want
    assert episodes["n_frame_gaps"][0] == len(want)
    assert frames["environment_peak"].isna().all()


def truth_audio_of(truth, start: int, stop: int) -> np.ndarray:
    clean = truth.audio_clean[:, 0]
    out = np.zeros(stop - start, np.float32)
    lo, hi = max(0, start), min(len(clean), stop)
    out[lo - start : hi - start] = clean[lo:hi]
    return out


def test_a_source_that_became_unreadable_fails_with_its_path_and_leaves_no_output(
    tmp_path: Path,
):
    from maniwav_data.errors import MediaError

    small = make_workspace(tmp_path, frames=((0, 30),), with_poses=False)
    source = small.truth.path
    data = source.read_bytes()
    source.write_bytes(data[: len(data) // 3])  # truncated after ingest (an SD card read error)
    out = tmp_path / "broken.zarr.zip"
    with pytest.raises(MediaError) as err:
        export_workspace(small.root, "umi-zarr", out)
    assert err.value.path == str(source)
    assert not out.exists() and not list(tmp_path.glob(".broken*"))


def test_skipping_the_loop_filter_changes_frames_only_below_visibility(tmp_path: Path):
    """``decode_skip_loop_filter``: on a deblocked stream (the generator's x265 keeps its
    in-loop deblocking at ``ultrafast``; its x264 turns it off) skipping it changes the
    224 px frames, stays >= 40 dB from the exact decode and keeps the frame numbers; the
    automatic default decodes this 640x480 source exactly (its centre square is 2.1x the
    image size, below the 4x at which skipping is chosen), and would skip it for 2.7K."""
    from maniwav_data.export.common import iter_frame_batches, square_request
    from maniwav_data.synth import RecordingSpec, read_frame_index

    spec = RecordingSpec(duration_s=1.5, width=640, height=480, video_codec="hevc", seed=4)
    gen = make_workspace(tmp_path, spec, frames=((0, 90),), with_poses=False)
    plan = plan_of(gen.root, "umi-zarr", tmp_path / "unused.zarr.zip")
    assert plan.options.decode_skip_loop_filter is None
    ep = plan.episodes[0]
    assert not plan.options.skips_loop_filter(ep.recording.width, ep.recording.height)
    assert ExportConfig().skips_loop_filter(2704, 2028)  # a GoPro 2.7K frame to 224 px

    def frames(options: ExportConfig) -> np.ndarray:
        request = square_request(options, ep.recording)
        batches = iter_frame_batches(plan.workspace, ep, request, 32)
        return np.concatenate([b for _, b in batches])

    fast = frames(ExportConfig(decode_skip_loop_filter=True))
    exact = frames(ExportConfig(decode_skip_loop_filter=False))
    np.testing.assert_array_equal(frames(ExportConfig()), exact)
    assert fast.shape == exact.shape == (90, 224, 224, 3)
    mse = np.mean((fast.astype(np.float64) - exact.astype(np.float64)) ** 2, axis=(1, 2, 3))
    assert mse.max() > 0  # the option reached the decoder
    assert 10 * np.log10(255.0**2 / mse.max()) >= 40.0
    assert [read_frame_index(f) for f in fast] == list(gen.truth.frame_numbers[:90])


@pytest.mark.parametrize("latency", [100.0, -3.0, 1e9])
def test_an_offset_that_moves_an_episode_off_its_audio_is_refused(
    gen: Generated, tmp_path: Path, latency: float
) -> None:
    """Zero-filling is for a few samples at a recording's ends: an offset that puts a whole
    episode's window outside the audio would export silence (it exited 0 before)."""
    out = tmp_path / "out"
    with pytest.raises(ConfigError, match=rf"with --latency {latency} episode .* lies outside"):
        export_workspace(gen.root, "parquet", out, latency=latency)
    assert not out.exists()
