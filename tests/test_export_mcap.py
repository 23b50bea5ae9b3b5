"""``--format mcap``: passes ``pymcap-cli doctor``, reads back with protobuf decoding, and
holds the generator's frames, the shifted audio, the IMU and the plan's poses."""

from __future__ import annotations

import json
import shutil
import subprocess
from collections import defaultdict
from pathlib import Path
from typing import Any

import av
import imagecodecs
import numpy as np
import pytest
from _export_support import (
    LATENCY_S,
    SPEC,
    Generated,
    make_workspace,
    psnr_db,
    reference_resized,
    truth_audio,
)
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from maniwav_data.errors import ExportError
from maniwav_data.export import ExportConfig, McapConfig, export_workspace
from maniwav_data.export.mcap_export import recording_epoch_ns, rotvec_to_quaternion
from maniwav_data.store.schema import validate
from maniwav_data.store.workspace import Workspace
from maniwav_data.synth import read_frame_index


@pytest.fixture(scope="module")
def gen(tmp_path_factory: pytest.TempPathFactory) -> Generated:
    return make_workspace(tmp_path_factory.mktemp("mcap"))


def _read(path: Path) -> tuple[dict[str, list[tuple[int, Any]]], list[int], dict[str, dict], list]:
    by_topic: dict[str, list[tuple[int, Any]]] = defaultdict(list)
    order: list[int] = []
    with path.open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _schema, channel, message, decoded in reader.iter_decoded_messages(
            log_time_order=False
        ):
            by_topic[channel.topic].append((message.log_time, decoded))
            order.append(message.log_time)
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        attachments = list(reader.iter_attachments())
    return by_topic, order, metadata, attachments


def _doctor(path: Path) -> dict[str, Any]:
    exe = shutil.which("pymcap-cli")
    if exe is None:
        pytest.skip("pymcap-cli is not installed")
    proc = subprocess.run(
        [exe, "doctor", "--format", "jsonl", str(path)], capture_output=True, text=True, timeout=120
    )
    lines = [json.loads(line) for line in proc.stdout.splitlines() if line.startswith("{")]
    summary = next(d for d in lines if d.get("type") == "summary")
    summary["findings"] = [d for d in lines if d.get("type") == "finding"]
    return summary


@pytest.fixture(scope="module")
def jpeg_export(gen: Generated) -> Path:
    """A ``.mcap`` output name: one MCAP file with every episode."""
    out = gen.root.parent / "all.mcap"
    export_workspace(gen.root, "mcap", out, latency=LATENCY_S)
    assert out.is_file()
    return out


def test_doctor_finds_no_errors_and_no_warnings(jpeg_export: Path):
    summary = _doctor(jpeg_export)
    assert summary["complete"] and summary["errors"] == 0 and summary["warnings"] == 0, summary


def test_messages_are_in_log_time_order_on_the_recordings_clock(gen: Generated, jpeg_export: Path):
    by_topic, order, metadata, attachments = _read(jpeg_export)
    assert order == sorted(order)
    ws = Workspace.open(gen.root)
    epoch = recording_epoch_ns(ws.record(gen.recording_id))
    # creation date + the timecode 11:12:47:22 at 60 labels/s (microseconds in the manifest)
    assert SPEC.creation_time is not None and SPEC.timecode == "11:12:47:22"
    assert abs(epoch - (int(SPEC.creation_time.timestamp()) * 10**9 + 22 * 10**9 // 60)) <= 1000
    frames = by_topic["/camera"]
    want = [
        epoch + round(t * 1e9)
        for ep in gen.episodes
        for t in gen.truth.frame_time_s[ep.start_frame : ep.stop_frame]
    ]
    assert [t for t, _ in frames] == want
    events = [(m.event, m.episode_id) for _, m in by_topic["/episode"]]
    assert events == [(e, ep.episode_id) for ep in gen.episodes for e in ("start", "end")]
    info = json.loads(metadata["maniwav.export"]["export_info"])
    validate(info, "export")
    assert float(metadata["maniwav.calibration"]["audio_video_offset_s"]) == LATENCY_S
    assert json.loads(metadata["maniwav.recording"]["manifest_record"])["recording_id"] == (
        gen.recording_id
    )
    assert [a.name for a in attachments] == ["export_info.json"]


def test_camera_images_are_the_generators_frames(gen: Generated, jpeg_export: Path):
    by_topic, *_ = _read(jpeg_export)
    frames = by_topic["/camera"]
    assert len(frames) == sum(e.n_frames for e in gen.episodes)
    indices = [i for ep in gen.episodes for i in range(ep.start_frame, ep.stop_frame)]
    for j in (0, 50, len(frames) - 1):
        msg = frames[j][1]
        assert msg.format == "jpeg" and msg.frame_id == "camera"
        img = imagecodecs.jpeg8_decode(msg.data)
        assert img.shape == (240, 320, 3)  # below the 480-line default: kept at source size
        assert read_frame_index(img) == indices[j]
        assert psnr_db(img, reference_resized(SPEC, indices[j], 320, 240)) > 35


def test_audio_is_pcm_of_the_recording_shifted_by_the_latency(gen: Generated, jpeg_export: Path):
    by_topic, *_ = _read(jpeg_export)
    ws = Workspace.open(gen.root)
    epoch = recording_epoch_ns(ws.record(gen.recording_id))
    rate = gen.truth.audio_rate_hz
    for topic, channel in (("/audio/contact", 0), ("/audio/environment", 1)):
        msgs = by_topic[topic]
        assert msgs and all(m.format == "pcm-s16" and m.sample_rate == rate for _, m in msgs)
        assert all(m.number_of_channels == 1 for _, m in msgs)
        for log_time, m in msgs[:: max(1, len(msgs) // 7)]:
            # a message at video time t holds the samples recorded at t + latency
            t = (log_time - epoch) / 1e9
            start = round((t + LATENCY_S - gen.truth.audio_start_s) * rate)
            pcm = np.frombuffer(m.data, "<i2").astype(np.float32) / 32767
            want = truth_audio(gen, start, start + len(pcm))[:, channel]
            np.testing.assert_allclose(pcm, want, atol=1.5 / 32767)
    # the tap of frame 72 is heard at frame 72's log time
    contact = by_topic["/audio/contact"]
    tap_frame, onset = gen.truth.tap_contact_frames[0], gen.truth.tap_sample_indices[0]
    tap_t = epoch + round(gen.truth.frame_time_s[tap_frame] * 1e9)
    near = [(t, m) for t, m in contact if abs(t - tap_t) < 0.3e9]
    times = np.concatenate([t + np.arange(len(m.data) // 2) * 1e9 / rate for t, m in near])
    pcm = np.concatenate([np.frombuffer(m.data, "<i2") for _, m in near]).astype(float)
    # the onset: the first sample of the transient (it starts at the generator's sample)
    first = np.flatnonzero(np.abs(pcm) > 0.5 * np.abs(pcm).max())[0]
    assert abs(times[first] - tap_t) < 4 * 1e9 / rate
    want = truth_audio(gen, onset, onset + 100)[:, 0]
    hit = int(np.argmin(np.abs(times - tap_t)))
    np.testing.assert_allclose(pcm[hit : hit + 100] / 32767, want, atol=1.5 / 32767)


def test_imu_and_poses(gen: Generated, jpeg_export: Path):
    by_topic, *_ = _read(jpeg_export)
    accl = by_topic["/gpmf/ACCL"]
    gyro = by_topic["/gpmf/GYRO"]
    assert accl and gyro
    in_episodes = [
        i
        for i, t in enumerate(gen.truth.imu_time_s)
        if any(ep.start_s <= t < ep.end_s for ep in gen.episodes)
    ]
    assert len(accl) == len(in_episodes)
    np.testing.assert_allclose(
        np.array([list(m.values) for _, m in accl]),
        gen.truth.accl[in_episodes],
        rtol=1e-5,
        atol=1e-4,
    )
    assert accl[0][1].units == "m/s²" and gyro[0][1].units == "rad/s"
    poses = np.concatenate([gen.poses[ep.episode_id].pose for ep in gen.episodes])
    tf = [m for _, m in by_topic["/tf"]]
    assert len(tf) == len(poses)
    got = np.array([[m.translation.x, m.translation.y, m.translation.z] for m in tf])
    np.testing.assert_allclose(got, poses[:, :3], rtol=1e-12)
    quat = np.array([[m.rotation.x, m.rotation.y, m.rotation.z, m.rotation.w] for m in tf])
    np.testing.assert_allclose(quat, rotvec_to_quaternion(poses[:, 3:]), rtol=1e-12)
    widths = np.concatenate([gen.poses[ep.episode_id].gripper_width_m for ep in gen.episodes])
    np.testing.assert_allclose([m.width_m for _, m in by_topic["/gripper/width"]], widths)
    assert len(by_topic["/pose"]) == len(poses)


def test_rotvec_to_quaternion_matches_the_axis_angle_definition():
    rng = np.random.default_rng(0)
    axis = rng.normal(size=(20, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    angle = rng.uniform(0, np.pi, 20)
    q = rotvec_to_quaternion(axis * angle[:, None])
    np.testing.assert_allclose(q[:, :3], axis * np.sin(angle / 2)[:, None], atol=1e-12)
    np.testing.assert_allclose(q[:, 3], np.cos(angle / 2), atol=1e-12)
    np.testing.assert_allclose(rotvec_to_quaternion(np.zeros((1, 3))), [[0, 0, 0, 1]])


def test_h264_video_is_annex_b_without_b_frames_and_decodes(gen: Generated, tmp_path: Path):
    out = tmp_path / "h264"
    export_workspace(
        gen.root,
        "mcap",
        out,
        episodes=[gen.episodes[0].episode_id],
        latency=LATENCY_S,
        config=ExportConfig(mcap=McapConfig(video="h264")),
    )
    path = out / f"{gen.episodes[0].episode_id}.mcap"  # a folder: one file per episode
    assert _doctor(path)["errors"] == 0
    by_topic, *_ = _read(path)
    packets = [m for _, m in by_topic["/camera/h264"]]
    ep = gen.episodes[0]
    assert len(packets) == ep.n_frames  # one access unit per frame
    assert all(p.format == "h264" and p.data.startswith(b"\x00\x00\x00\x01") for p in packets)

    def nal_types(data: bytes) -> set[int]:
        parts = data.split(b"\x00\x00\x01")[1:]
        return {p[0] & 0x1F for p in parts if p}

    keyframes = [i for i, p in enumerate(packets) if 5 in nal_types(p.data)]
    assert keyframes and keyframes[0] == 0
    assert all({7, 8} <= nal_types(packets[i].data) for i in keyframes)  # SPS and PPS
    decoder = av.CodecContext.create("h264", "r")
    decoded = []
    for j, p in enumerate(packets):
        for frame in decoder.decode(av.Packet(p.data)):
            decoded.append(frame.to_ndarray(format="rgb24"))
        # no B-frames: every packet yields its own frame at once, in order
        assert len(decoded) == j + 1
    for j in (0, len(decoded) - 1):
        assert read_frame_index(decoded[j]) == ep.start_frame + j
        assert psnr_db(decoded[j], reference_resized(SPEC, ep.start_frame + j, 320, 240)) > 30


def _info(path: Path) -> str:
    """``pymcap-cli info``: what a user runs to see what the file holds."""
    exe = shutil.which("pymcap-cli")
    if exe is None:
        pytest.skip("pymcap-cli is not installed")
    proc = subprocess.run([exe, "info", str(path)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return proc.stdout


def test_a_mcap_name_is_one_file_that_pymcap_cli_reads(gen: Generated, jpeg_export: Path):
    text = _info(jpeg_export)
    total = sum(ep.n_frames for ep in gen.episodes)
    row = next(line for line in text.splitlines() if " /camera " in line)
    assert f"{total:,}" in row  # every episode's frames in the one file
    by_topic, _, metadata, attachments = _read(jpeg_export)
    starts = [m.episode_id for _, m in by_topic["/episode"] if m.event == "start"]
    assert starts == [ep.episode_id for ep in gen.episodes]
    assert [a.name for a in attachments] == ["export_info.json"]
    assert json.loads(metadata["maniwav.export"]["export_info"])["format_details"]["files"] == [
        "all.mcap"
    ]


def test_a_folder_name_gets_one_file_per_episode(gen: Generated, tmp_path: Path):
    out = tmp_path / "per-episode"
    export_workspace(gen.root, "mcap", out, latency=LATENCY_S)
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted([*(f"{ep.episode_id}.mcap" for ep in gen.episodes), "export_info.json"])
    for ep in gen.episodes:
        by_topic, *_ = _read(out / f"{ep.episode_id}.mcap")
        assert len(by_topic["/camera"]) == ep.n_frames
        assert {m.episode_id for _, m in by_topic["/episode"]} == {ep.episode_id}
    info = json.loads((out / "export_info.json").read_text())
    assert info["format_details"]["layout"] == "one file per episode"


def test_telemetry_is_under_gpmf_with_the_cameras_units_or_none(fixtures_dir: Path, tmp_path: Path):
    """A real GoPro file: GPS5, WBAL, ISOE... are not IMU; unitless streams carry no unit
    (not the text "None")."""
    from maniwav_data import ingest
    from maniwav_data.split import split_workspace

    src = tmp_path / "src"
    src.mkdir()
    (src / "hero7.mp4").symlink_to(fixtures_dir / "gopro" / "hero7.mp4")
    ingest([src], tmp_path / "ws", workers=1)
    split_workspace(tmp_path / "ws", "file")
    out = tmp_path / "hero7.mcap"
    export_workspace(
        tmp_path / "ws", "mcap", out, config=ExportConfig(mcap=McapConfig(image_height=64))
    )
    by_topic, *_ = _read(out)
    telemetry = {t for t in by_topic if not t.startswith(("/camera", "/audio", "/episode"))}
    assert telemetry and all(t.startswith("/gpmf/") for t in telemetry), telemetry
    assert {"/gpmf/GPS5", "/gpmf/WBAL", "/gpmf/ISOE"} <= telemetry
    units = {t: by_topic[t][0][1].units for t in telemetry}
    assert units["/gpmf/ACCL"] == "m/s²" and units["/gpmf/GPS5"] == "deg,deg,m,m/s,m/s"
    assert units["/gpmf/WBAL"] == "" and "None" not in units.values()


def test_include_augmented_exports_every_variant_and_fails_before_publishing(
    gen: Generated, tmp_path: Path, fixtures_dir: Path, monkeypatch: pytest.MonkeyPatch
):
    """Issue 13 item 6: variants share their original's frames; the frame count checks
    out, and a short count is an error that leaves no output."""
    augment = pytest.importorskip("maniwav_data.augment")
    noise = fixtures_dir / "noise" / "contact"
    augment.augment_workspace(
        gen.root,
        augment.AugmentConfig(
            robot_noise=noise,
            copies=1,
            mix=augment.MixConfig(p_background=0.0, p_robot=1.0),
            cache_dir=tmp_path / "cache",
            force=True,
        ),
        workers=1,
    )
    out = tmp_path / "aug.mcap"
    summary = export_workspace(gen.root, "mcap", out, latency=LATENCY_S, include_augmented=True)
    assert summary.n_frames == 2 * sum(ep.n_frames for ep in gen.episodes)
    by_topic, *_ = _read(out)
    assert len(by_topic["/camera"]) == sum(ep.n_frames for ep in gen.episodes)
    assert by_topic["/augmented/aug00/audio/contact"]

    from maniwav_data.export import mcap_export

    real = mcap_export._write_group

    def drops_a_batch(writer, plan, group, clock, imu, pool, on_batch, sequences):
        return real(writer, plan, group, clock, imu, pool, lambda n: on_batch(n - 1), sequences)

    monkeypatch.setattr(mcap_export, "_write_group", drops_a_batch)
    short = tmp_path / "short.mcap"
    with pytest.raises(ExportError, match="wrote"):
        export_workspace(gen.root, "mcap", short, latency=LATENCY_S, include_augmented=True)
    # nothing of the failed export is left (the noise cache may or may not have been
    # written: clips already decoded by this process are served from memory)
    assert sorted(p.name for p in tmp_path.iterdir() if p.name != "cache") == ["aug.mcap"]
