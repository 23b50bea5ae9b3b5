"""Ingest of generated 59.94 fps recordings: exact frame times, audio offsets, chapters."""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import av
import numpy as np
import pytest

from maniwav_data import Workspace, ingest
from maniwav_data.synth import RecordingSpec, Tap, write_chaptered_recording, write_recording

NTSC60 = Fraction(60000, 1001)


@pytest.mark.parametrize(
    ("codec", "b_frames", "offset_s", "audio_codec"),
    [
        ("h264", 0, 0.137, "aac"),
        ("h264", 2, -0.05, "aac"),
        ("h264", 0, -0.2, "aac"),  # audio before the first keyframe: nothing may be skipped
        ("hevc", 3, 0.0, "aac"),
        ("h264", 0, 0.25, "pcm_s16le"),
    ],
)
def test_every_frame_pts_and_the_audio_offset_are_recovered_exactly(
    tmp_path: Path, codec: str, b_frames: int, offset_s: float, audio_codec: str
):
    spec = RecordingSpec(
        duration_s=2.0,
        video_codec=codec,
        b_frames=b_frames,
        audio_offset_s=offset_s,
        audio_codec=audio_codec,
        taps=(Tap(1.0),),
    )
    truth = write_recording(tmp_path / "src" / "clip.mp4", spec)
    summary = ingest([tmp_path / "src"], tmp_path / "ws", workers=1)
    assert not summary.failed
    ws = Workspace.open(tmp_path / "ws")
    rec = ws.recordings()[0]
    assert rec.frame_rate == NTSC60
    pts, time_base = ws.frame_pts(rec.recording_id)
    assert time_base == truth.video_time_base
    np.testing.assert_array_equal(pts - pts[0], truth.frame_pts - truth.frame_pts[0])
    np.testing.assert_array_equal(ws.frame_times_s(rec.recording_id), truth.frame_time_s)
    assert rec.audio_start_s == pytest.approx(truth.audio_start_s, abs=0.5 / truth.audio_rate_hz)
    assert rec.sample_rate_hz == 48000 and rec.channels == 2
    if audio_codec == "aac":  # the decoder returns whole 1024-sample frames
        assert truth.n_audio_samples <= rec.n_samples < truth.n_audio_samples + 1024
    else:
        assert rec.n_samples == truth.n_audio_samples
    # the tap lands on the sample the generator put it at
    contact = ws.read_audio(rec.recording_id)[:, 0]
    onset = truth.tap_sample_indices[0]
    window = contact[onset - 200 : onset + 200]
    assert np.argmax(np.abs(window) > 0.1) == pytest.approx(200, abs=24)
    if audio_codec == "pcm_s16le":
        np.testing.assert_array_equal(
            ws.read_audio(rec.recording_id), np.round(truth.audio_clean * 32767) / 32768
        )


def test_b_frame_pts_come_from_the_index_not_decode_order(tmp_path: Path):
    truth = write_recording(tmp_path / "b.mp4", RecordingSpec(duration_s=1.0, b_frames=3))
    with av.open(str(truth.path)) as container:
        packets = [(p.pts, p.dts) for p in container.demux(video=0) if p.pts is not None]
    assert any(pts != dts for pts, dts in packets)  # really has composition offsets
    ingest([truth.path], tmp_path / "ws", workers=1)
    ws = Workspace.open(tmp_path / "ws")
    rec = ws.recordings()[0]
    np.testing.assert_array_equal(
        ws.frame_pts(rec.recording_id)[0], np.sort([p for p, _ in packets])
    )


def test_chapters_ingest_as_one_recording_with_continuous_time(tmp_path: Path):
    spec = RecordingSpec(duration_s=6.0, taps=(Tap(0.6), Tap(3.0)))
    paths, truth = write_chaptered_recording(tmp_path / "card", spec, n_chapters=3, file_number=42)
    assert [p.name[:4] for p in paths] == ["GX01", "GX02", "GX03"]
    summary = ingest([tmp_path / "card"], tmp_path / "ws", workers=1)
    assert not summary.failed and summary.recordings == 1
    ws = Workspace.open(tmp_path / "ws")
    rec = ws.recordings()[0]
    assert rec.recording_id.endswith("GX0042")
    assert [s.name for s in rec.sources] == [p.name for p in paths]
    times = ws.frame_times_s(rec.recording_id)
    np.testing.assert_allclose(times, truth.frame_time_s, atol=1e-9)
    assert np.all(np.diff(times) > 0)
    assert rec.n_frames == len(truth.frame_pts)
    # audio is continuous: both taps where the truth says, across the chapter joins
    contact = ws.read_audio(rec.recording_id)[:, 0]
    for onset in truth.tap_sample_indices:
        window = np.abs(contact[onset - 200 : onset + 200])
        assert np.argmax(window > 0.1) == pytest.approx(200, abs=24)


def test_timecode_forms_and_creation_time_are_recorded(tmp_path: Path):
    ndf = write_recording(
        tmp_path / "src" / "ndf.mp4", RecordingSpec(duration_s=0.5, timecode="11:12:47:22")
    )
    df = write_recording(
        tmp_path / "src" / "df.mp4", RecordingSpec(duration_s=0.5, timecode="11:12:47;22")
    )
    del ndf, df
    ingest([tmp_path / "src"], tmp_path / "ws", workers=1)
    ws = Workspace.open(tmp_path / "ws")
    by_name = {r.recording_id: r.raw for r in ws.recordings()}
    assert by_name["src-ndf"]["timecode"]["text"] == "11:12:47:22"
    assert not by_name["src-ndf"]["timecode"]["drop_frame"]
    assert by_name["src-df"]["timecode"]["drop_frame"]
    assert by_name["src-df"]["timecode"]["frame_number"] == (
        ((11 * 60 + 12) * 60 + 47) * 60 + 22 - 4 * (11 * 60 + 12 - (11 * 60 + 12) // 10)
    )
    assert by_name["src-ndf"]["creation_time"].startswith("2024-03-14")


def test_dropped_frames_keep_the_nominal_rate_and_show_as_pts_gaps(tmp_path: Path):
    truth = write_recording(
        tmp_path / "drop.mp4", RecordingSpec(duration_s=2.0, defects=frozenset({"dropped_frames"}))
    )
    ingest([truth.path], tmp_path / "ws", workers=1)
    ws = Workspace.open(tmp_path / "ws")
    rec = ws.recordings()[0]
    assert rec.frame_rate == NTSC60  # not frames / duration
    assert rec.n_frames == len(truth.frame_pts) < RecordingSpec(duration_s=2.0).n_frames
    steps = np.diff(ws.frame_pts(rec.recording_id)[0])
    assert set(np.unique(steps)) > {1001}  # the gaps are there, as the container has them
