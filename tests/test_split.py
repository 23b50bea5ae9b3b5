"""Episode splitting: every source on generated sessions with known boundaries."""

from __future__ import annotations

import pickle
import struct
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from maniwav_data import Workspace, ingest
from maniwav_data.errors import ConfigError, InputError, UnsafePickleError, WorkspaceError
from maniwav_data.split import SplitConfig, StillConfig, split_workspace
from maniwav_data.split.hilight import read_hilights_s
from maniwav_data.split.safe_pickle import load_pickle
from maniwav_data.synth import (
    RecordingSpec,
    hostile_pickle_marker,
    write_chaptered_recording,
    write_hostile_pickle,
    write_recording,
    write_umi_session,
)
from maniwav_data.synth.mp4edit import Box, patch_moov


def _app():
    from maniwav_cli.app import _register, app

    _register()
    return app


# ----------------------------------------------------------------------------- pickles


def test_a_hostile_pickle_is_refused_before_it_runs(tmp_path: Path):
    bad = tmp_path / "dataset_plan.pkl"
    write_hostile_pickle(bad)
    with pytest.raises(UnsafePickleError, match=r"os\.system|posix\.system"):
        load_pickle(bad)
    assert not hostile_pickle_marker(bad).exists()


def test_plain_containers_and_numpy_arrays_load_as_pickle_would(tmp_path: Path):
    plan = [
        {
            "episode_timestamps": np.arange(5, dtype=np.float64),
            "grippers": [{"tcp_pose": np.ones((5, 6)), "gripper_width": np.float32(0.5)}],
            "cameras": [{"video_path": "demo_x/raw_video.mp4", "video_start_end": (3, 8)}],
            "extra": {1, 2},
        }
    ]
    for protocol in (2, 4, 5):
        path = tmp_path / f"p{protocol}.pkl"
        path.write_bytes(pickle.dumps(plan, protocol=protocol))
        got = load_pickle(path)
        np.testing.assert_array_equal(got[0]["grippers"][0]["tcp_pose"], np.ones((5, 6)))
        assert got[0]["cameras"][0]["video_start_end"] == (3, 8) and got[0]["extra"] == {1, 2}
    (tmp_path / "junk.pkl").write_bytes(b"not a pickle")
    from maniwav_data.errors import InputError

    with pytest.raises(InputError, match="not a readable pickle"):
        load_pickle(tmp_path / "junk.pkl")


# ----------------------------------------------------------------------------- file and csv


@pytest.fixture(scope="module")
def plain(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, int]]:
    """A workspace with a 2-chapter recording and a single-file one."""
    root = tmp_path_factory.mktemp("plain")
    spec = RecordingSpec(duration_s=3.0, imu=False)
    chapters, whole = write_chaptered_recording(root / "src" / "cam", spec, 2)
    single = write_recording(root / "src" / "single.mp4", RecordingSpec(duration_s=1.5, seed=4))
    summary = ingest([root / "src"], root / "ws", workers=1)
    assert not summary.failed
    ws = Workspace.open(root / "ws")
    frames = {r.recording_id: r.n_frames for r in ws.recordings()}
    assert sorted(len(r.sources) for r in ws.recordings()) == [1, len(chapters)]
    assert sorted(frames.values()) == sorted([whole.n_frames, single.n_frames])
    return root / "ws", frames


def test_by_file_gives_one_episode_per_recording_with_chapters_joined(plain):
    ws, frames = plain
    summary = split_workspace(ws, "file")
    episodes = Workspace.open(ws).episodes()
    assert {e.recording_id: (e.start_frame, e.stop_frame) for e in episodes} == {
        rid: (0, n) for rid, n in frames.items()
    }
    w = Workspace.open(ws)
    for e in episodes:
        times = w.frame_times_s(e.recording_id)
        assert e.start_s == times[0]
        assert e.end_s == pytest.approx(times[-1] + 1001 / 60000)
        assert e.audio_start_sample == w.sample_index(e.recording_id, e.start_s)
        assert e.source == "file" and not e.has_poses
    assert Workspace.open(ws).split_summary()["episodes"] == len(frames) == len(summary.episodes)
    assert summary.total_duration_s == pytest.approx(sum(e.duration_s for e in episodes))


def test_by_csv_recovers_times_and_frames_exactly_and_drops_what_breaks_the_rules(
    plain, tmp_path: Path
):
    ws, frames = plain
    w = Workspace.open(ws)
    long_id = max(frames, key=frames.__getitem__)
    short_id = min(frames, key=frames.__getitem__)
    times = w.frame_times_s(long_id)
    csv = tmp_path / "cuts.csv"
    csv.write_text(
        "recording,start_s,end_s,start_frame,stop_frame,task\n"
        f"{long_id},{times[10]},{times[70]},,,wipe\n"  # times: frames 10..70
        f"{long_id},,,100,160,\n"  # frames
        f"{long_id},,,150,175,\n"  # overlaps the previous
        f"{long_id},,,170,180,\n"  # 10 frames: too short
        f"{short_id},,,0,{frames[short_id] + 5},\n"  # past the end
        f"{w.recording(short_id).sources[0].name},,,20,60,pour\n"  # by file name
    )
    summary = split_workspace(ws, "csv", SplitConfig(csv_path=csv))
    got = [(e.recording_id, e.start_frame, e.stop_frame, e.task) for e in summary.episodes]
    assert sorted(got) == sorted(
        [(long_id, 10, 70, "wipe"), (long_id, 100, 160, ""), (short_id, 20, 60, "pour")]
    )
    reasons = sorted(d["reason"] for d in Workspace.open(ws).split_summary()["dropped"])
    assert len(reasons) == 3
    assert any("overlaps" in r for r in reasons)
    assert any("shorter than the minimum 24" in r for r in reasons)
    assert any("not inside" in r for r in reasons)
    ids = [e.episode_id for e in Workspace.open(ws).episodes()]
    assert len(set(ids)) == len(ids)

    bad = tmp_path / "bad.csv"
    bad.write_text("recording,start\nx,1\n")
    with pytest.raises(ConfigError, match="start_s,end_s"):
        split_workspace(ws, "csv", SplitConfig(csv_path=bad))
    bad.write_text("recording,start_frame,stop_frame\nnobody,0,30\n")
    with pytest.raises(ConfigError, match="no recording 'nobody'"):
        split_workspace(ws, "csv", SplitConfig(csv_path=bad))


# ----------------------------------------------------------------------------- hilight


def _hmmt(ms: list[int]) -> Box:
    return Box(b"HMMT", struct.pack(f">I{len(ms)}I", len(ms), *ms))


def _gpmf_hlmt(ms: list[int]) -> Box:
    """A HERO6+ udta GPMF: a Highlights device whose entries are a time then MANL."""
    from maniwav_data.synth.gpmf_writer import klv, nest, string

    entries = []
    for m in ms:
        entries.append(klv("HLMT", "L", 4, 2, struct.pack(">II", m, 0)))
        entries.append(klv("TYPE", "F", 4, 1, b"MANL"))
    device = nest("DEVC", [klv("DVID", "F", 4, 1, b"HLMT"), string("DVNM", "Highlights"), *entries])
    return Box(b"GPMF", device)


def test_hilights_from_hmmt_and_gpmf_cut_and_pair_episodes_on_frames(tmp_path: Path):
    spec = RecordingSpec(duration_s=4.0, imu=False)
    a = write_recording(tmp_path / "src" / "a.mp4", spec)
    b = write_recording(
        tmp_path / "src" / "b.mp4", RecordingSpec(duration_s=4.0, imu=False, seed=2)
    )
    patch_moov(a.path, {}, [_hmmt([1001, 2503])])
    patch_moov(b.path, {}, [_gpmf_hlmt([500, 1500, 3000])])
    assert read_hilights_s(a.path) == [1.001, 2.503]
    assert read_hilights_s(b.path) == [0.5, 1.5, 3.0]
    ingest([tmp_path / "src"], tmp_path / "ws", workers=1)
    ws = Workspace.open(tmp_path / "ws")
    ids = {Path(r.sources[0]).stem: r.recording_id for r in ws.recordings()}

    def first_frame_at(rid: str, t: float) -> int:
        return int(np.searchsorted(ws.frame_times_s(rid), t - 1e-4))

    summary = split_workspace(tmp_path / "ws", "hilight")
    got = {(e.recording_id, e.start_frame, e.stop_frame) for e in summary.episodes}
    ra, rb = ids["a"], ids["b"]
    n = a.n_frames
    fa = [first_frame_at(ra, t) for t in (1.001, 2.503)]
    fb = [first_frame_at(rb, t) for t in (0.5, 1.5, 3.0)]
    assert got == {
        (ra, 0, fa[0]),
        (ra, fa[0], fa[1]),
        (ra, fa[1], n),
        (rb, 0, fb[0]),
        (rb, fb[0], fb[1]),
        (rb, fb[1], fb[2]),
        (rb, fb[2], n),
    }
    pairs = split_workspace(tmp_path / "ws", "hilight", SplitConfig(hilight_mode="pairs"))
    assert {(e.recording_id, e.start_frame, e.stop_frame) for e in pairs.episodes} == {
        (ra, fa[0], fa[1]),
        (rb, fb[0], fb[1]),
    }
    assert [d.reason for d in pairs.dropped] == ["HiLight without a closing tag (pairs mode)"]


# ----------------------------------------------------------------------------- imu-still


def test_imu_still_boundaries_are_recovered_within_a_tenth_of_a_second(tmp_path: Path):
    stills = ((1.2, 2.0), (3.3, 4.4))
    write_recording(
        tmp_path / "src" / "still.mp4",
        RecordingSpec(duration_s=6.0, still_intervals_s=stills, seed=3),
    )
    ingest([tmp_path / "src"], tmp_path / "ws", workers=1)
    summary = split_workspace(tmp_path / "ws", "imu-still")
    spans = [(e.start_s, e.end_s) for e in summary.episodes]
    expected = [(0.0, 1.2), (2.0, 3.3), (4.4, 6.0)]
    assert len(spans) == len(expected)
    for (a, b), (ea, eb) in zip(spans, expected, strict=True):
        assert abs(a - ea) <= 0.1 and abs(b - eb) <= 0.1
    # a longer required stillness than any interval: the recording is one episode
    one = split_workspace(
        tmp_path / "ws", "imu-still", SplitConfig(still=StillConfig(min_still_s=2.0))
    )
    (rec,) = Workspace.open(tmp_path / "ws").recordings()
    assert [(e.start_frame, e.stop_frame) for e in one.episodes] == [(0, rec.n_frames)]


# ----------------------------------------------------------------------------- umi-plan


@pytest.fixture(scope="module")
def umi(tmp_path_factory: pytest.TempPathFactory):
    root = tmp_path_factory.mktemp("umi")
    truth = write_umi_session(root / "session", n_demos=2, spec=RecordingSpec(duration_s=2.0))
    summary = ingest([root / "session"], root / "ws", workers=1)
    assert not summary.failed
    return root, truth


def test_a_umi_session_splits_into_the_plan_episodes_with_its_poses(umi):
    root, truth = umi
    summary = split_workspace(root / "ws", "umi-plan")
    assert summary.has_poses and len(summary.episodes) == len(truth.plan_episodes)
    ws = Workspace.open(root / "ws")
    by_path = {Path(r.sources[0]).resolve(): r.recording_id for r in ws.recordings()}
    poses = Workspace.open(root / "ws").poses()
    for plan_ep, demo in zip(truth.plan_episodes, truth.demos, strict=True):
        start, stop = plan_ep["cameras"][0]["video_start_end"]
        rid = by_path[demo.path.resolve()]
        ep = next(e for e in summary.episodes if e.recording_id == rid)
        assert (ep.start_frame, ep.stop_frame) == (start, stop)
        assert ep.start_s == demo.frame_time_s[start]
        p = poses[ep.episode_id]
        np.testing.assert_array_equal(p.pose, plan_ep["grippers"][0]["tcp_pose"])
        np.testing.assert_array_equal(p.gripper_width_m, plan_ep["grippers"][0]["gripper_width"])
        np.testing.assert_array_equal(p.demo_start_pose, plan_ep["grippers"][0]["demo_start_pose"])
        np.testing.assert_array_equal(p.frame_index, np.arange(start, stop))
    roles = {e.recording_id for e in summary.episodes}
    assert all(ws.recording(r).role == "demo" for r in roles)


def test_a_hostile_plan_is_refused_and_nothing_is_written(umi, tmp_path: Path):
    root, _truth = umi
    bad = tmp_path / "dataset_plan.pkl"
    write_hostile_pickle(bad)
    table = root / "ws" / "episodes.parquet"
    before = table.read_bytes() if table.exists() else None
    from maniwav_cli.app import main

    _app()
    code = main(["split", str(root / "ws"), "--by", "umi-plan", "--plan", str(bad)])
    assert code == UnsafePickleError.exit_code
    assert not hostile_pickle_marker(bad).exists()
    assert (table.read_bytes() if table.exists() else None) == before


def test_without_a_plan_the_camera_trajectories_and_tag_widths_are_used(tmp_path: Path):
    truth = write_umi_session(
        tmp_path / "session",
        n_demos=1,
        spec=RecordingSpec(duration_s=2.0),
        with_plan=False,
        processed=True,
    )
    ingest([tmp_path / "session"], tmp_path / "ws", workers=1)
    summary = split_workspace(tmp_path / "ws", "umi-plan")
    (ep,) = summary.episodes
    demo = truth.demos[0]
    from maniwav_data.synth.umi import SLAM_LOST_FRAMES, camera_trajectory, gripper_width

    assert (ep.start_frame, ep.stop_frame) == (SLAM_LOST_FRAMES, demo.n_frames)
    p = Workspace.open(tmp_path / "ws").poses()[ep.episode_id]
    pos, rv = camera_trajectory(demo.frame_time_s[ep.start_frame :], demo.spec.seed)
    np.testing.assert_allclose(p.pose[:, :3], pos, atol=1e-8)
    np.testing.assert_allclose(p.pose[:, 3:], rv, atol=1e-6)
    # UMI's width: the finger tags' x distance (width + 2 x 12 mm tag offset in this
    # generator) through gripper_range.json (min 10 mm -> 0, held at max 80 mm beyond it:
    # get_gripper_calibration_interpolator)
    width = gripper_width(demo.frame_time_s[ep.start_frame :], demo.spec.seed)
    np.testing.assert_allclose(
        p.gripper_width_m, np.clip(width + 0.024, 0.01, 0.08) - 0.01, atol=1e-9
    )
    [diag] = summary.gripper
    assert diag["width_source"] == "UMI tag_detection.pkl" and diag["frames_without_width"] == 0


def test_the_cli_splits_and_reports_and_bad_requests_fail(umi):
    root, truth = umi
    runner = CliRunner()
    result = runner.invoke(
        _app(), ["split", str(root / "ws"), "--by", "umi-plan", "--min-frames", "24"]
    )
    assert result.exit_code == 0, result.output
    assert len(Workspace.open(root / "ws").episodes()) == len(truth.plan_episodes)
    result = runner.invoke(_app(), ["split", str(root / "ws"), "--by", "frames"])
    assert result.exit_code == ConfigError.exit_code == 2  # refused while parsing: a choice
    with pytest.raises(WorkspaceError, match="no episodes"):
        split_workspace(root / "ws", "umi-plan", SplitConfig(min_frames=10_000))


def test_csv_implies_by_csv_and_another_by_is_an_error(tmp_path: Path, gopro_dir: Path):
    """`split ws --csv cuts.csv` without --by split by file and ignored the CSV."""
    from maniwav_cli.app import main

    ws = tmp_path / "ws"
    ingest([gopro_dir / "hero7.mp4"], ws, workers=1)
    rec = Workspace.open(ws).recordings()[0].recording_id
    cuts = tmp_path / "cuts.csv"
    cuts.write_text(f"recording,start_s,end_s\n{rec},1.0,4.0\n{rec},5.0,9.0\n")
    assert main(["split", str(ws), "--csv", str(cuts), "-q"]) == 0
    episodes = Workspace.open(ws).episodes()
    assert len(episodes) == 2 and {e.source for e in episodes} == {"csv"}
    before = (ws / "episodes.parquet").read_bytes()
    assert main(["split", str(ws), "--by", "file", "--csv", str(cuts), "-q"]) == 2
    assert (ws / "episodes.parquet").read_bytes() == before


def test_a_plan_with_all_nan_gripper_widths_is_refused_by_the_cli(umi, tmp_path: Path, capsys):
    root, truth = umi
    plan = [dict(ep) for ep in truth.plan_episodes]
    for ep in plan:
        ep["grippers"] = [
            {**g, "gripper_width": np.full_like(g["gripper_width"], np.nan)} for g in ep["grippers"]
        ]
    bad = tmp_path / "dataset_plan.pkl"
    bad.write_bytes(pickle.dumps(plan))
    table = root / "ws" / "episode_poses.parquet"
    before = table.read_bytes() if table.exists() else None
    from maniwav_cli.app import main

    _app()
    code = main(["split", str(root / "ws"), "--by", "umi-plan", "--plan", str(bad)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == InputError.exit_code != 0
    assert err[-1].endswith(
        f"{bad}: plan episode 0 gripper_width has non-finite values (inf or NaN)"
    ), err
    assert (table.read_bytes() if table.exists() else None) == before
