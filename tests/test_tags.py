"""Finger-tag detection, UMI's fisheye model and the gripper width (issue 17).

The acceptance clip is a GoPro-like recording whose two finger tags are rendered through
UMI's fisheye model at known 3D positions (the gripper opens and closes; some frames have
motion blur, some a partly covered tag); it goes through ingest and ``detect_tags`` like
any recording. A small resolution keeps it fast; ``benchmarks/bench_tags.py`` runs 2.7K.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from maniwav_data.errors import CalibrationError, InputError, SchemaError, WorkspaceError
from maniwav_data.ingestion.run import ingest
from maniwav_data.split import SplitConfig
from maniwav_data.store.workspace import Workspace
from maniwav_data.synth.spec import RecordingSpec
from maniwav_data.synth.tags import TagRenderer, write_tag_recording
from maniwav_data.synth.umi import write_umi_session
from maniwav_data.tags.config import TagConfig, marker_sizes
from maniwav_data.tags.detect import TagDetector, TagPose, from_poses
from maniwav_data.tags.fisheye import parse_umi_intrinsics, umi_gopro_intrinsics
from maniwav_data.tags.gripper_range import calibrate_gripper_range, range_rel
from maniwav_data.tags.run import DetectConfig, detect_tags
from maniwav_data.tags.store import base_meta, decode, encode, read_tags, tags_rel
from maniwav_data.tags.width import calibrated_widths, gripper_width_m, identify_gripper

UMI_REF = Path(__file__).resolve().parents[1].parent / "shared" / "reference" / "umi"
W, H = 1352, 1014  # half of UMI's 2704x2028: the tags are ~80-110 px wide
BLURRED = (8, 9, 40, 41)
OCCLUDED = {20: (0,), 21: (1,), 30: (0, 1), 31: (0, 1)}


# ---- UMI's code path, transcribed (umi/common/cv_util.py, interpolation_util.py,
# scripts/calibrate_gripper_range.py, scripts_slam_pipeline/06_generate_dataset_plan.py)
def umi_get_gripper_width(tag_dict, left_id, right_id, nominal_z=0.072, z_tolerance=0.008):
    zmax = nominal_z + z_tolerance
    zmin = nominal_z - z_tolerance

    left_x = None
    if left_id in tag_dict:
        tvec = tag_dict[left_id]["tvec"]
        # check if depth is reasonable (to filter outliers)
        if zmin < tvec[-1] < zmax:
            left_x = tvec[0]

    right_x = None
    if right_id in tag_dict:
        tvec = tag_dict[right_id]["tvec"]
        if zmin < tvec[-1] < zmax:
            right_x = tvec[0]

    width = None
    if (left_x is not None) and (right_x is not None):
        width = right_x - left_x
    elif left_x is not None:
        width = abs(left_x) * 2
    elif right_x is not None:
        width = abs(right_x) * 2
    return width


def umi_get_interp1d(t, x):
    import scipy.interpolate as si

    return si.interp1d(t, x, axis=0, bounds_error=False, fill_value=(x[0], x[-1]))


def umi_get_gripper_calibration_interpolator(aruco_measured_width, aruco_actual_width):
    aruco_measured_width = np.array(aruco_measured_width)
    aruco_actual_width = np.array(aruco_actual_width)
    assert len(aruco_measured_width) == len(aruco_actual_width)
    assert len(aruco_actual_width) >= 2
    aruco_min_width = np.min(aruco_actual_width)
    gripper_actual_width = aruco_actual_width - aruco_min_width
    return umi_get_interp1d(aruco_measured_width, gripper_actual_width)


def umi_calibrate_gripper_range(tag_detection_results, tag_det_threshold=0.8, nominal_z=0.072):
    import collections

    n_frames = len(tag_detection_results)
    tag_counts = collections.defaultdict(lambda: 0)
    for frame in tag_detection_results:
        for key in frame["tag_dict"]:
            tag_counts[key] += 1
    tag_stats = collections.defaultdict(lambda: 0.0)
    for k, v in tag_counts.items():
        tag_stats[k] = v / n_frames
    max_tag_id = np.max(list(tag_stats.keys()))
    tag_per_gripper = 6
    max_gripper_id = max_tag_id // tag_per_gripper
    gripper_prob_map = {}
    for gripper_id in range(max_gripper_id + 1):
        left_id = gripper_id * tag_per_gripper
        right_id = left_id + 1
        gripper_prob = min(tag_stats[left_id], tag_stats[right_id])
        if gripper_prob <= 0:
            continue
        gripper_prob_map[gripper_id] = gripper_prob
    gripper_probs = sorted(gripper_prob_map.items(), key=lambda x: x[1])
    gripper_id, gripper_prob = gripper_probs[-1]
    assert gripper_prob >= tag_det_threshold
    left_id = gripper_id * tag_per_gripper
    right_id = left_id + 1
    gripper_widths = []
    for dt in tag_detection_results:
        width = umi_get_gripper_width(dt["tag_dict"], left_id, right_id, nominal_z=nominal_z)
        if width is None:
            width = float("Nan")
        gripper_widths.append(width)
    gripper_widths = np.array(gripper_widths)
    return {
        "gripper_id": gripper_id,
        "left_finger_tag_id": left_id,
        "right_finger_tag_id": right_id,
        "max_width": np.nanmax(gripper_widths),
        "min_width": np.nanmin(gripper_widths),
    }


def umi_plan_widths(tag_detection_results, left_id, right_id, cal, nominal_z=0.072):
    gripper_cal_interp = umi_get_gripper_calibration_interpolator(
        [cal["min_width"], cal["max_width"]], [cal["min_width"], cal["max_width"]]
    )
    video_timestamps = np.array([x["time"] for x in tag_detection_results])
    gripper_timestamps, gripper_widths = [], []
    for td in tag_detection_results:
        width = umi_get_gripper_width(
            td["tag_dict"], left_id=left_id, right_id=right_id, nominal_z=nominal_z
        )
        if width is not None:
            gripper_timestamps.append(td["time"])
            gripper_widths.append(gripper_cal_interp(width))
    gripper_interp = umi_get_interp1d(gripper_timestamps, gripper_widths)
    return gripper_interp(video_timestamps)


# ---- the acceptance clips: a processed UMI session whose demo and gripper calibration
# videos show rendered finger tags (UMI's tag_detection.pkl and gripper_range.json removed),
# ingested and detected once
@pytest.fixture(scope="module")
def tag_ws(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, object, object]:
    root = tmp_path_factory.mktemp("tags")
    spec = RecordingSpec(duration_s=0.8, width=W, height=H, taps=(), video_crf=14, seed=3)
    session = write_umi_session(
        root / "session", n_demos=1, spec=spec, with_plan=False, processed=True
    )
    demo, cal = session.demos[0], session.gripper_calibration
    truth = write_tag_recording(demo.path, demo.spec, BLURRED, OCCLUDED, period_s=0.8)
    cal_truth = write_tag_recording(cal.path, cal.spec, period_s=0.8)
    for path in (
        demo.path.parent / "tag_detection.pkl",
        cal.path.parent / "tag_detection.pkl",
        cal.path.parent / "gripper_range.json",
    ):
        path.unlink()
    ws = root / "ws"
    ingest([root / "session"], ws, workers=1)
    results = detect_tags(
        ws, recordings=[_rid(ws, "demo"), _rid(ws, "gripper_calibration")], workers=1
    )
    assert [r.error for r in results] == ["", ""]
    return ws, truth, cal_truth


def _rid(ws_root: Path, role: str) -> str:
    [rec] = Workspace.open(ws_root).recordings(role)
    return rec.recording_id


def _only(ws_root: Path) -> str:
    return _rid(ws_root, "demo")


def test_bundled_camera_and_tags_are_umis() -> None:
    if not UMI_REF.is_dir():
        pytest.skip("UMI reference files not found")
    ref = parse_umi_intrinsics(json.loads((UMI_REF / "gopro_intrinsics_2_7k.json").read_text()))
    ours = umi_gopro_intrinsics()
    assert (ours.width, ours.height) == (2704, 2028)
    np.testing.assert_array_equal(ours.K, ref.K)
    np.testing.assert_array_equal(ours.D, ref.D)
    yaml = pytest.importorskip("yaml")
    cfg = yaml.safe_load((UMI_REF / "aruco_config.yaml").read_text())
    assert cfg["aruco_dict"]["predefined"] == TagConfig().dictionary
    sizes = cfg["marker_size_map"]
    expected = {i: float(sizes.get(i, sizes["default"])) for i in range(50)}
    assert marker_sizes() == expected


def test_intrinsics_at_another_resolution_is_umis_conversion() -> None:
    intr = umi_gopro_intrinsics()
    half = intr.at_resolution(1352, 1014)
    # UMI: f and the principal point scale with the height, centred in width
    assert half.K[0, 0] == pytest.approx(intr.K[0, 0] / 2)
    assert half.K[0, 2] == pytest.approx((intr.K[0, 2] - 1352) / 2 + 676)
    # a point projects where the full-size projection lands, halved
    pt = np.array([[0.03, 0.04, 0.0]])
    full = intr.project(pt, np.zeros(3), np.array([0.0, 0.0, 0.072]))
    small = half.project(pt, np.zeros(3), np.array([0.0, 0.0, 0.072]))
    np.testing.assert_allclose(small, full / 2, atol=0.5)
    # rays invert the projection
    ray = intr.rays(full)
    np.testing.assert_allclose(ray[0], [0.03 / 0.072, 0.04 / 0.072], atol=1e-6)


def test_widths_within_1mm_where_both_tags_are_seen(tag_ws) -> None:
    ws_root, truth, _ = tag_ws
    rid = _only(ws_root)
    [summary] = detect_tags(ws_root, recordings=[rid], workers=1)
    assert summary.skipped and summary.error == "" and summary.gripper_id == 0
    det, meta = read_tags(Workspace.open(ws_root), rid)
    track = gripper_width_m(det, 0, 1)
    both = track.n_tags == 2
    err_mm = np.abs(track.width_m[both] - truth.width_m[both]) * 1000
    print(
        f"width error over {both.sum()} frames: max {err_mm.max():.3f} mm, mean {err_mm.mean():.3f} mm"
    )
    assert err_mm.max() <= 1.0
    # the gripper really opens and closes over the clip
    assert np.ptp(truth.width_m[both]) > 0.05
    # blurred frames are still measured, within the same bound
    assert both[list(BLURRED)].all()
    # a partly covered tag is not detected: its frame is reported, not invented
    assert track.n_tags[20] == 1 and track.n_tags[21] == 1
    assert np.isnan(track.width_m[[30, 31]]).all()
    assert (~both).sum() == 4
    assert meta["gripper"]["frames_without_width"] == 2
    assert meta["gripper"]["frames_with_both_tags"] == det.n_frames - 4
    # every other frame has both tags
    clean = np.ones(det.n_frames, bool)
    clean[[20, 21, 30, 31]] = False
    assert both[clean].all()
    # timestamps are the container's
    np.testing.assert_array_equal(det.time_s, Workspace.open(ws_root).frame_times_s(rid))


def test_half_scale_detection_trades_accuracy_for_speed(tag_ws, tmp_path: Path) -> None:
    ws_root, truth, _ = tag_ws
    import shutil

    ws2 = tmp_path / "ws"
    shutil.copytree(ws_root, ws2, symlinks=True)
    opts = DetectConfig(scale=0.5, force=True)
    [summary] = detect_tags(ws2, recordings=[_only(ws2)], config=opts, workers=1)
    det, _ = read_tags(Workspace.open(ws2), summary.recording_id)
    assert (det.intrinsics.width, det.intrinsics.height) == (676, 508)  # even sizes
    track = gripper_width_m(det, 0, 1)
    both = track.n_tags == 2
    assert both.sum() >= det.n_frames - 10
    assert np.abs(track.width_m[both] - truth.width_m[both]).max() <= 0.003


def test_same_widths_as_umis_code_from_the_same_detections(tag_ws) -> None:
    ws_root, _truth, _ = tag_ws
    rid = _only(ws_root)
    det, _ = read_tags(Workspace.open(ws_root), rid)
    umi = det.to_umi()
    ours = gripper_width_m(det, 0, 1).width_m
    theirs = np.array([umi_get_gripper_width(d["tag_dict"], 0, 1) or np.nan for d in umi], float)
    np.testing.assert_array_equal(ours, theirs)
    # gripper range: UMI's calibrate_gripper_range.py on the same detections
    cal = umi_calibrate_gripper_range(umi)
    rng = calibrate_gripper_range(det)
    assert (rng.gripper_id, rng.left_finger_tag_id, rng.right_finger_tag_id) == (0, 0, 1)
    assert rng.min_width == cal["min_width"] and rng.max_width == cal["max_width"]
    # the plan step's widths (calibrated, interpolated over frames without one)
    plan = umi_plan_widths(umi, 0, 1, cal)
    mine = calibrated_widths(det.time_s, ours, rng.min_width, rng.max_width, det.time_s)
    np.testing.assert_allclose(mine, plan, rtol=0, atol=1e-12)


def test_misdetections_off_the_nominal_depth_are_dropped_as_umi_does() -> None:
    intr = umi_gopro_intrinsics()
    z = np.zeros(3)
    poses = {
        0: {0: TagPose(z, np.array([-0.02, 0.04, 0.072]), np.zeros((4, 2))),
            1: TagPose(z, np.array([0.03, 0.04, 0.09]), np.zeros((4, 2)))},  # too deep
        1: {1: TagPose(z, np.array([0.025, 0.04, 0.07]), np.zeros((4, 2)))},
        2: {},
    }  # fmt: skip
    det = from_poses(poses, np.array([0.0, 0.1, 0.2]), intr, TagConfig())
    track = gripper_width_m(det, 0, 1)
    np.testing.assert_allclose(track.width_m[:2], [0.04, 0.05])
    assert np.isnan(track.width_m[2])
    umi = det.to_umi()
    theirs = [umi_get_gripper_width(d["tag_dict"], 0, 1) for d in umi]
    assert theirs[:2] == pytest.approx([0.04, 0.05]) and theirs[2] is None
    who, why = identify_gripper(det)
    assert who is None and "gripper 0" in why  # tag 0 in 1 of 3 frames < 80%
    with pytest.raises(CalibrationError, match="gripper 0"):
        calibrate_gripper_range(det)


def test_detections_roundtrip_and_damage_is_an_error(tag_ws) -> None:
    ws_root, _, _ = tag_ws
    ws = Workspace.open(ws_root)
    rid = _only(ws_root)
    det, meta = read_tags(ws, rid)
    again, meta2 = decode(encode(det, meta), "x.npz")
    assert meta2 == meta
    np.testing.assert_array_equal(again.tvec, det.tvec)
    np.testing.assert_array_equal(again.detected, det.detected)
    data = (Path(ws_root) / tags_rel(rid)).read_bytes()
    with pytest.raises(SchemaError, match=r"x\.npz"):
        decode(data[: len(data) // 2], "x.npz")
    bad = dict(
        base_meta(det, rid), gripper={"gripper_id": None, "reason": ""}, n_frames=det.n_frames + 1
    )
    with pytest.raises(SchemaError):
        decode(encode(det, bad), "y.npz")


def test_mirrors_are_masked_like_umi() -> None:
    """A tag inside UMI's mirror polygon is a reflection: not detected unless unmasked."""
    spec = RecordingSpec(duration_s=0.1, width=W, height=H, taps=())
    renderer = TagRenderer(spec)
    img = renderer.render(0)
    intr = renderer.intrinsics
    from maniwav_data.tags.detect import mirror_polygons

    poly = mirror_polygons(W, H)[0]
    # paste the frame's right tag into the left mirror region
    import cv2

    tags = TagDetector(TagConfig(), intr, mask_mirrors=False).detect(img)
    x0, y0 = np.floor(tags[1].corners.min(axis=0)).astype(int) - 6
    x1, y1 = np.ceil(tags[1].corners.max(axis=0)).astype(int) + 6
    patch = img[y0:y1, x0:x1].copy()
    cx, cy = poly.mean(axis=0).astype(int)
    mirrored = img.copy()
    mirrored[cy : cy + patch.shape[0], cx : cx + patch.shape[1]] = patch
    mirrored[y0:y1, x0:x1] = 128
    assert cv2.pointPolygonTest(poly.astype(np.float32), (float(cx + 5), float(cy + 5)), False) > 0
    assert 1 in TagDetector(TagConfig(), intr, mask_mirrors=False).detect(mirrored)
    assert 1 not in TagDetector(TagConfig(), intr).detect(mirrored)


def test_gripper_range_of_the_calibration_recording(tag_ws) -> None:
    ws_root, _, cal_truth = tag_ws
    ws = Workspace.open(ws_root)
    cal_id = _rid(ws_root, "gripper_calibration")
    doc = ws.location.read_json(range_rel(cal_id), "gripper_range")
    assert (doc["gripper_id"], doc["left_finger_tag_id"], doc["right_finger_tag_id"]) == (0, 0, 1)
    assert doc["session_id"] == ws.recording(cal_id).session_id
    # the true range of the clip: closed at its ends, fully open in its middle
    assert doc["min_width"] == pytest.approx(cal_truth.width_m.min(), abs=1e-3)
    assert doc["max_width"] == pytest.approx(cal_truth.width_m.max(), abs=1e-3)
    det, _ = read_tags(ws, cal_id)
    assert doc == {**doc, **_umi_range_fields(umi_calibrate_gripper_range(det.to_umi()))}


def _umi_range_fields(cal: dict) -> dict:
    return {k: (float(v) if "width" in k else int(v)) for k, v in cal.items()}


def test_split_umi_plan_uses_our_detections_when_the_demo_has_none(tag_ws, tmp_path: Path) -> None:
    import shutil

    from maniwav_data.split import split_workspace
    from maniwav_data.store.episodes import read_poses

    ws_root, truth, _ = tag_ws
    ws2 = tmp_path / "ws"
    shutil.copytree(ws_root, ws2, symlinks=True)
    summary = split_workspace(ws2, "umi-plan", SplitConfig(min_frames=10))
    assert summary.episodes and summary.has_poses
    [diag] = summary.gripper
    assert diag["width_source"] == "maniwav detect-tags"
    assert diag["gripper_id"] == 0 and diag["frames_without_width"] == 2
    assert diag["detection_rate"]["0"] == pytest.approx(1 - 3 / 48)
    rng = diag["gripper_range"]
    poses = read_poses(Workspace.open(ws2).location)
    for ep in summary.episodes:
        p = poses[ep.episode_id]
        frames = np.asarray(p.frame_index)
        expected = (
            np.clip(truth.width_m[frames], rng["min_width"], rng["max_width"]) - rng["min_width"]
        )
        # detected frames within 1 mm; the 2 frames without a width are interpolated
        assert np.abs(np.asarray(p.gripper_width_m) - expected).max() <= 1.5e-3


def test_split_drops_a_demo_whose_gripper_is_not_identified(tag_ws, tmp_path: Path) -> None:
    import shutil

    from maniwav_data.split import split_workspace

    ws_root, _, _ = tag_ws
    ws2 = tmp_path / "ws"
    shutil.copytree(ws_root, ws2, symlinks=True)
    ws = Workspace.open(ws2)
    rid = _only(ws2)
    det, meta = read_tags(ws, rid)
    det.detected[:30, det.column(1)] = False  # right tag in only 18 of 48 frames
    det.tvec[:30, det.column(1)] = np.nan
    ws.location.write_bytes(tags_rel(rid), encode(det, meta))
    with pytest.raises(WorkspaceError, match="gripper not identified"):
        split_workspace(ws2, "umi-plan", SplitConfig(min_frames=10))


def test_cli_detect_tags_json(tag_ws, capsys: pytest.CaptureFixture[str]) -> None:
    from maniwav_cli.app import main

    ws_root, _, _ = tag_ws
    assert (
        main(["detect-tags", str(ws_root), "-r", _only(ws_root), "--json", "-q", "--workers", "1"])
        == 0
    )
    summary = json.loads(capsys.readouterr().out)
    assert summary["command"] == "detect-tags" and summary["status"] == "ok"
    [row] = summary["result"]["recordings"]
    assert row["skipped"] and row["gripper_id"] == 0 and row["frames_without_width"] == 2
    assert main(["detect-tags", str(ws_root), "--scale", "3"]) == 2
    assert "--scale" in capsys.readouterr().err


def test_export_carries_gripper_width_without_slam_poses(tag_ws, tmp_path: Path) -> None:
    import shutil

    import zarr

    from maniwav_data.export import export_workspace
    from maniwav_data.split import split_workspace

    ws_root, truth, _ = tag_ws
    ws2 = tmp_path / "ws"
    shutil.copytree(ws_root, ws2, symlinks=True)
    split_workspace(ws2, "file", SplitConfig(recordings=(_only(ws2),), min_frames=10))
    out = tmp_path / "dataset.zarr"
    summary = export_workspace(ws2, "umi-zarr", out, latency=0.0, workers=1)
    assert any("finger tags" in w for w in summary.warnings)
    data = zarr.open_group(out, mode="r")["data"]
    assert "robot0_eef_pos" not in data  # no SLAM poses
    width = data["robot0_gripper_width"][:, 0]
    assert width.shape == (truth.width_m.shape[0],)
    rng = Workspace.open(ws2).location.read_json(
        range_rel(_rid(ws2, "gripper_calibration")), "gripper_range"
    )
    expected = np.clip(truth.width_m, rng["min_width"], rng["max_width"]) - rng["min_width"]
    assert np.abs(width - expected).max() <= 1.5e-3
    # the sharded (parallel) umi-zarr export writes the same widths
    sharded = tmp_path / "sharded.zarr"
    export_workspace(ws2, "umi-zarr", sharded, latency=0.0, workers=2)
    got = zarr.open_group(sharded, mode="r")["data/robot0_gripper_width"][:, 0]
    np.testing.assert_array_equal(got, width)
    # MCAP: /gripper/width without /tf or /pose; parquet: gripper_width_m filled
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    export_workspace(ws2, "mcap", tmp_path / "mcap", latency=0.0)
    [mcap_file] = (tmp_path / "mcap").glob("*.mcap")
    topics: dict[str, list[float]] = {}
    with mcap_file.open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _s, channel, _m, msg in reader.iter_decoded_messages():
            if channel.topic in ("/gripper/width", "/tf", "/pose"):
                topics.setdefault(channel.topic, []).append(msg.width_m)
    assert set(topics) == {"/gripper/width"}
    np.testing.assert_allclose(topics["/gripper/width"], width, atol=1e-6)
    import pyarrow.parquet as pq

    export_workspace(ws2, "parquet", tmp_path / "tables", latency=0.0)
    frames = [p for p in (tmp_path / "tables").rglob("*.parquet") if "frame" in p.name]
    col = pq.read_table(frames[0], columns=["gripper_width_m"]).column(0).to_numpy()
    np.testing.assert_allclose(col, width, atol=1e-6)


def test_report_shows_width_per_episode_and_flags_rare_tags(tag_ws, tmp_path: Path) -> None:
    import shutil

    from maniwav_data.report import ReportConfig, build_report
    from maniwav_data.split import split_workspace

    ws_root, truth, _ = tag_ws
    ws2 = tmp_path / "ws"
    shutil.copytree(ws_root, ws2, symlinks=True)
    demo = _only(ws2)
    split_workspace(ws2, "file", SplitConfig(recordings=(demo,), min_frames=10))
    # the calibration recording's right tag is hidden in most frames: it must be flagged
    ws = Workspace.open(ws2)
    cal = _rid(ws2, "gripper_calibration")
    det, meta = read_tags(ws, cal)
    det.detected[:30, det.column(1)] = False
    meta = {
        **meta,
        "gripper": {
            "gripper_id": None,
            "reason": "finger tags of gripper 0 detected in only 38% of frames (UMI needs 80%)",
        },
    }
    ws.location.write_bytes(tags_rel(cal), encode(det, meta))
    summary = build_report(ws2, tmp_path / "report", ReportConfig(thumbnails=1), workers=1)
    doc = json.loads((tmp_path / "report" / "report.json").read_text())
    rows = {r["recording_id"]: r for r in doc["tags"]}
    assert rows[demo]["gripper_id"] == 0 and rows[demo]["frames_without_width"] == 2
    assert rows[demo]["detection_rate"]["1"] == pytest.approx(1 - 3 / 48)
    flagged = [f for f in summary.findings if f.check == "tag_detection"]
    assert [f.recording_id for f in flagged] == [cal]
    assert flagged[0].value == pytest.approx(18 / 48)
    [ep] = doc["episodes"]
    g = ep["gripper_width"]
    assert g["source"] == "finger tags" and g["frames_without_width"] == 2
    # calibrated with the session's range: ~0 closed, ~(max - min) open (within 1 mm)
    assert g["min_m"] == pytest.approx(0.0, abs=1e-3)
    assert g["max_m"] == pytest.approx(np.ptp(truth.width_m), abs=1.5e-3)
    html = (tmp_path / "report" / "index.html").read_text()
    assert "Finger tags" in html and "gripper width (mm)" in html


def test_a_malformed_umi_tag_pickle_is_a_one_line_error() -> None:
    from maniwav_data.errors import InputError
    from maniwav_data.tags.plan import detections_from_umi

    good = [{"frame_idx": 0, "time": 0.0, "tag_dict": {0: {"tvec": [0.0, 0.0, 0.072]}}}]
    assert detections_from_umi(good, "t.pkl").detected.tolist() == [[True]]
    for bad, why in (
        ({"frame_idx": 0}, "list"),
        ([{"tag_dict": {0: {"tvec": [1.0, 2.0]}}}], "tvec has 2 values"),
        ([{"tag_dict": {"x": {"tvec": [1.0, 2.0, 3.0]}}}], "malformed"),
        ([{"time": "soon", "tag_dict": {}}], "bad time"),
    ):
        with pytest.raises(InputError, match=why):
            detections_from_umi(bad, "t.pkl")


def test_real_gopro_footage_without_finger_tags_gets_no_width(
    gopro_dir: Path, tmp_path: Path
) -> None:
    """Real HERO7 video (no gripper in view): no gripper, every frame reported without a
    width, and the reason said, not a width made up."""
    src = tmp_path / "src"
    src.mkdir()
    (src / "hero7.mp4").symlink_to(gopro_dir / "hero7.mp4")
    ingest([src], tmp_path / "ws", workers=1)
    [r] = detect_tags(tmp_path / "ws", workers=1)
    assert r.error == "" and r.n_frames == 352
    assert r.gripper_id is None and "no gripper finger tag pair" in r.reason
    assert r.frames_without_width == 352
    det, _ = read_tags(Workspace.open(tmp_path / "ws"), r.recording_id)
    assert np.isnan(gripper_width_m(det, 0, 1).width_m).all()
    # frame times are the real file's (29.97 fps), not assumed
    assert np.diff(det.time_s).mean() == pytest.approx(1001 / 30000, rel=1e-3)


def test_real_gopro_max_footage_gets_no_pose_for_corners_it_cannot_undistort(
    gopro_dir: Path, tmp_path: Path
) -> None:
    """A GoPro MAX file (another lens than the intrinsics'): OpenCV's fisheye model cannot
    undistort a marker found there (it returns -1e6 for each corner) and solvePnP asserted
    on the four equal points; the marker has no pose, as a tag not found."""
    src = tmp_path / "src"
    src.mkdir()
    (src / "max-heromode.mp4").symlink_to(gopro_dir / "max-heromode.mp4")
    ingest([src], tmp_path / "ws", workers=1)
    [r] = detect_tags(tmp_path / "ws", workers=1)
    assert r.error == "" and r.n_frames == 315
    assert r.gripper_id is None and r.frames_without_width == 315


def test_cli_a_failure_in_a_worker_is_a_failed_line_and_debug_shows_its_traceback(
    gopro_dir: Path, tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    from maniwav_cli.app import main

    src = tmp_path / "src"
    src.mkdir()
    for name in ("hero7.mp4", "max-heromode.mp4"):
        (src / name).write_bytes((gopro_dir / name).read_bytes())
    ingest([src], tmp_path / "ws", workers=1)
    data = (src / "hero7.mp4").read_bytes()
    (src / "hero7.mp4").write_bytes(data[: len(data) // 3])  # cut after ingest
    args = ["detect-tags", str(tmp_path / "ws"), "--workers", "2"]
    assert main(args) == 1
    out, err = capfd.readouterr()
    assert "src-max-heromode: 315 frames" in out
    [line] = [x for x in err.splitlines() if "src-hero7" in x]
    assert line.startswith("failed src-hero7: ") and "cannot open video" in line
    assert "Traceback" not in err
    assert main([*args, "--debug"]) == 1
    err = capfd.readouterr().err
    # the worker's frames, not only the CLI's
    assert 'maniwav_data/tags/run.py", line' in err and "in detect_recording" in err
    assert "failed src-hero7: " in err


def test_cli_bad_intrinsics_is_a_one_line_error(tmp_path: Path, capsys) -> None:
    from maniwav_cli.app import main

    bad = tmp_path / "intr.json"
    bad.write_text('{"intrinsic_type": "PINHOLE"}')
    assert main(["detect-tags", str(tmp_path), "--intrinsics", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "intr.json" in err[0] and "FISHEYE" in err[0]


def _fail_detection_of(monkeypatch: pytest.MonkeyPatch, recording_id: str, message: str) -> None:
    """Detection of ``recording_id`` raises ``RuntimeError(message)``; the others run."""
    import maniwav_data.tags.run as run

    real = run.detect_recording

    def flaky(ws: Workspace, rid: str, opts: DetectConfig):
        if rid == recording_id:
            raise RuntimeError(message)
        return real(ws, rid, opts)

    monkeypatch.setattr(run, "detect_recording", flaky)


def _copy_ws(tag_ws, tmp_path: Path) -> Path:
    import shutil

    ws2 = tmp_path / "ws"
    shutil.copytree(tag_ws[0], ws2, symlinks=True)
    return ws2


def test_detections_of_an_older_ingest_are_refused(tag_ws, tmp_path: Path) -> None:
    """A source re-ingested since detect-tags ran (another fingerprint or frame count):
    its detections are refused with one line, never used for another video's widths."""
    from dataclasses import replace

    from maniwav_data.split import split_workspace
    from maniwav_data.tags.plan import demo_widths

    ws2 = _copy_ws(tag_ws, tmp_path)
    rid = _only(ws2)
    manifest_path = ws2 / "manifest.json"
    manifest = json.loads(manifest_path.read_text())
    [record] = [r for r in manifest["recordings"] if r["recording_id"] == rid]
    record["sources"][0]["fingerprint"] = "changed-since-detection"
    manifest_path.write_text(json.dumps(manifest))
    with pytest.raises(
        WorkspaceError,
        match=r"older ingest \(its source changed since\); run maniwav detect-tags",
    ) as info:
        read_tags(Workspace.open(ws2), rid)
    assert "\n" not in info.value.one_line()
    with pytest.raises(WorkspaceError, match="older ingest"):
        split_workspace(ws2, "umi-plan", SplitConfig(min_frames=10))
    # detect-tags sees it is stale and detects again; then it is current
    [summary] = detect_tags(ws2, recordings=[rid], workers=1)
    assert not summary.skipped and summary.error == ""
    det, meta = read_tags(Workspace.open(ws2), rid)
    assert meta["source_fingerprint"] == "changed-since-detection"
    # fewer stored frames than the recording has: an error, not the last width repeated
    ws = Workspace.open(ws2)
    n = det.n_frames
    short = replace(
        det, **{name: getattr(det, name)[: n - 5] for name in
                ("frame_index", "time_s", "detected", "rvec", "tvec", "corners")},
    )  # fmt: skip
    ws.location.write_bytes(tags_rel(rid), encode(short, {**meta, "n_frames": n - 5}))
    with pytest.raises(WorkspaceError, match=f"{n - 5} frames, the recording has {n}"):
        read_tags(ws, rid)
    with pytest.raises(InputError, match=f"has {n - 5} frames, but frames 0..{n - 1}"):
        demo_widths(ws, ws.recording(rid), np.arange(n), None, short, "UMI tag_detection.pkl")


def test_a_bad_umi_gripper_range_is_a_one_line_error(tag_ws, tmp_path: Path) -> None:
    from maniwav_data.split import split_workspace

    ws2 = _copy_ws(tag_ws, tmp_path)
    cal_dir = Workspace.open(ws2).recording(_rid(ws2, "gripper_calibration")).sources[0].parent
    path = cal_dir / "gripper_range.json"
    good = {"gripper_id": 0, "left_finger_tag_id": 0, "right_finger_tag_id": 1}
    try:
        for doc, why in (
            ({**good, "min_width": 0.01}, "max_width must be a finite number, got None"),
            ({**good, "min_width": "0.01", "max_width": 0.09}, "min_width must be a finite"),
            ({**good, "min_width": 0.01, "max_width": float("nan")}, "got nan"),
            ({**good, "gripper_id": "0", "min_width": 0.0, "max_width": 0.1}, "gripper_id"),
            ({**good, "min_width": 0.1, "max_width": 0.01}, "min_width 0.1 > max_width"),
            ([0.0, 0.1], "JSON object"),
        ):
            path.write_text(json.dumps(doc))
            with pytest.raises(InputError, match=why) as info:
                split_workspace(ws2, "umi-plan", SplitConfig(min_frames=10))
            assert str(path) in info.value.one_line() and "\n" not in info.value.one_line()
    finally:
        path.unlink(missing_ok=True)  # the session is the module's fixture


def test_bimanual_session_uses_each_grippers_own_umi_range(tag_ws, tmp_path: Path) -> None:
    """Gripper 1's UMI range is not the demo's (gripper 0): it is not used, and the
    diagnostics say so; gripper 0's is used even when found second."""
    from maniwav_data.split import split_workspace

    ws2 = _copy_ws(tag_ws, tmp_path)
    cal_dir = Workspace.open(ws2).recording(_rid(ws2, "gripper_calibration")).sources[0].parent
    session_demos = cal_dir.parent
    first = cal_dir / "gripper_range.json"  # sorts before gripper_z
    second = session_demos / "gripper_z" / "gripper_range.json"
    ours = Workspace.open(ws2).location.read_json(
        range_rel(_rid(ws2, "gripper_calibration")), "gripper_range"
    )
    g1 = {"gripper_id": 1, "left_finger_tag_id": 6, "right_finger_tag_id": 7,
          "min_width": 0.005, "max_width": 0.2}  # fmt: skip
    try:
        first.write_text(json.dumps(g1))
        [diag] = split_workspace(ws2, "umi-plan", SplitConfig(min_frames=10)).gripper
        assert diag["gripper_id"] == 0
        assert diag["gripper_range"] == {
            "min_width": ours["min_width"],
            "max_width": ours["max_width"],
        }
        assert diag["gripper_range_source"] == "maniwav detect-tags"
        assert "no UMI gripper_range.json of gripper 0 (only of gripper 1)" in diag["reason"]
        # without our range either: raw distance, and both reasons said
        (ws2 / range_rel(_rid(ws2, "gripper_calibration"))).unlink()
        [diag] = split_workspace(ws2, "umi-plan", SplitConfig(min_frames=10)).gripper
        assert diag["gripper_range"] is None and diag["gripper_range_source"] is None
        assert diag["reason"].startswith("no UMI gripper_range.json of gripper 0")
        assert diag["reason"].endswith("raw tag distance")
        # gripper 0's own UMI range, found after gripper 1's, is the one used
        second.parent.mkdir()
        g0 = {**g1, "gripper_id": 0, "left_finger_tag_id": 0, "right_finger_tag_id": 1,
              "min_width": 0.011, "max_width": 0.088}  # fmt: skip
        second.write_text(json.dumps(g0))
        [diag] = split_workspace(ws2, "umi-plan", SplitConfig(min_frames=10)).gripper
        assert diag["gripper_range"] == {"min_width": 0.011, "max_width": 0.088}
        assert diag["gripper_range_source"] == "UMI" and diag["reason"] == ""
    finally:
        first.unlink(missing_ok=True)
        second.unlink(missing_ok=True)
        if second.parent.exists():
            second.parent.rmdir()


def test_a_calibration_without_its_range_is_calibrated_again_not_skipped(
    tag_ws, tmp_path: Path
) -> None:
    ws2 = _copy_ws(tag_ws, tmp_path)
    ws = Workspace.open(ws2)
    cal = _rid(ws2, "gripper_calibration")
    doc = ws.location.read_json(range_rel(cal), "gripper_range")
    (ws2 / range_rel(cal)).unlink()
    [r] = detect_tags(ws2, recordings=[cal], workers=1)
    assert r.skipped and r.error == ""
    assert r.gripper_range == (doc["min_width"], doc["max_width"])
    assert ws.location.read_json(range_rel(cal), "gripper_range") == doc
    # detections from which no range can be computed: the failure is the recording's error,
    # every time, not a success without a range
    det, meta = read_tags(ws, cal)
    det.detected[:30, det.column(1)] = False
    det.tvec[:30, det.column(1)] = np.nan
    ws.location.write_bytes(tags_rel(cal), encode(det, meta))
    (ws2 / range_rel(cal)).unlink()
    for _ in range(2):
        [r] = detect_tags(ws2, recordings=[cal], workers=1)
        assert r.skipped and r.gripper_range is None
        assert r.error.startswith("gripper range:") and "gripper 0" in r.error
        assert not (ws2 / range_rel(cal)).exists()


def test_an_unexpected_error_is_that_recordings_not_the_batchs(
    tag_ws, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    ws2 = _copy_ws(tag_ws, tmp_path)
    demo, cal = _only(ws2), _rid(ws2, "gripper_calibration")
    _fail_detection_of(
        monkeypatch, demo, "cv2.error: (-215:Assertion failed) in function 'detectMarkers'"
    )
    by_id = {r.recording_id: r for r in detect_tags(ws2, recordings=[demo, cal], workers=1)}
    assert by_id[demo].error == (
        "RuntimeError: cv2.error: (-215:Assertion failed) in function 'detectMarkers'"
    )
    assert by_id[demo].n_frames == 0
    assert by_id[cal].error == "" and by_id[cal].gripper_range is not None


def test_cli_failures_are_error_lines_and_detect_tags_takes_the_writer_lock(
    tag_ws, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from maniwav_cli.app import main

    ws2 = _copy_ws(tag_ws, tmp_path)
    demo = _only(ws2)
    _fail_detection_of(monkeypatch, demo, "decoder gave up")
    args = ["detect-tags", str(ws2), "-r", demo, "--workers", "1"]
    assert main([*args, "-q"]) == 1
    out, err = capsys.readouterr()
    assert out == ""  # -q: no results, but the failure is still said
    assert f"failed {demo}: RuntimeError: decoder gave up" in err
    monkeypatch.undo()  # the real detection again
    # another stage writing the workspace: refused before anything is written
    before = (ws2 / tags_rel(demo)).read_bytes()
    with Workspace.open(ws2).lock("ingest"):
        assert main([*args, "--force", "-q"]) == WorkspaceError.exit_code
        assert "another maniwav stage is writing this workspace" in capsys.readouterr().err
    assert (ws2 / tags_rel(demo)).read_bytes() == before
    assert main([*args, "-q"]) == 0  # released


def test_export_and_report_decode_each_recordings_tags_once(
    tag_ws, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import maniwav_data.tags.store as store
    from maniwav_data.export import export_workspace
    from maniwav_data.export.common import ExportRequest, build_plan
    from maniwav_data.report import ReportConfig, build_report
    from maniwav_data.split import split_workspace

    ws2 = _copy_ws(tag_ws, tmp_path)
    demo = _only(ws2)
    csv = tmp_path / "cuts.csv"
    csv.write_text(f"recording,start_frame,stop_frame\n{demo},0,16\n{demo},16,32\n{demo},32,48\n")
    split_workspace(ws2, "csv", SplitConfig(csv_path=csv, min_frames=10))
    decoded: list[str] = []
    real = store.decode

    def counting(data: bytes, where: str):
        decoded.append(Path(where).stem)
        return real(data, where)

    monkeypatch.setattr(store, "decode", counting)
    plan = build_plan(
        Workspace.open(ws2), ExportRequest("umi-zarr", tmp_path / "d.zarr", latency=0.0)
    )
    assert decoded == [demo]  # three episodes, one decode
    assert [e.gripper_width_m is not None for e in plan.episodes] == [True] * 3
    decoded.clear()
    export_workspace(ws2, "parquet", tmp_path / "tables", latency=0.0)
    assert decoded == [demo]
    decoded.clear()
    build_report(ws2, tmp_path / "report", ReportConfig(thumbnails=1), workers=1)
    assert sorted(decoded) == sorted([demo, _rid(ws2, "gripper_calibration")])
    doc = json.loads((tmp_path / "report" / "report.json").read_text())
    assert [e["gripper_width"]["source"] for e in doc["episodes"]] == ["finger tags"] * 3


def test_a_tags_file_claiming_huge_arrays_is_refused_before_they_are_read(tag_ws) -> None:
    """The .npy headers are bounded before np.load allocates what they claim."""
    import io
    import zipfile

    from maniwav_data.tags.store import MAX_CELLS

    ws = Workspace.open(tag_ws[0])
    data = ws.location.read_bytes(tags_rel(_only(tag_ws[0])))

    def with_header(name: str, shape: tuple[int, ...], dtype: str = "<f8") -> bytes:
        out = io.BytesIO()
        with zipfile.ZipFile(io.BytesIO(data)) as src, zipfile.ZipFile(out, "w") as dst:
            for item in src.namelist():
                body = src.read(item)
                if item == f"{name}.npy":
                    buf = io.BytesIO()
                    np.lib.format.write_array_header_1_0(
                        buf, {"descr": dtype, "fortran_order": False, "shape": shape}
                    )
                    body = buf.getvalue()  # the header alone: the data is never reached
                dst.writestr(item, body)
        return out.getvalue()

    for name, shape, why in (
        ("frame_index", (10**12,), "claim shapes"),
        ("tag_ids", (1 << 20,), "claim shapes"),
        ("frame_index", (MAX_CELLS,), "claim shapes"),  # with k tags: over the cell bound
        ("rvec", (48, 2, 10**9), r"rvec has shape \(48, 2, 1000000000\)"),
        ("meta", (1 << 40,), "meta claims shape"),
    ):
        with pytest.raises(SchemaError, match=why):
            decode(with_header(name, shape), "big.npz")
    with pytest.raises(SchemaError, match="holds objects"):
        decode(with_header("time_s", (48,), "|O"), "obj.npz")
