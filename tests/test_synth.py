"""The test-media generator writes what its truth says, checked by demuxing/decoding with
PyAV and by GoPro's reference GPMF parser (py_gpmf_parser), never by our own readers."""

from __future__ import annotations

import itertools
import json
import math
import pickle
import pickletools
import struct
import subprocess
import sys
from datetime import UTC
from fractions import Fraction
from pathlib import Path

import av
import numpy as np
import pytest
from scipy.signal import correlate

from maniwav_data.errors import ConfigError
from maniwav_data.synth import (
    RecordingSpec,
    Tap,
    expected_frame,
    gpmf_payloads,
    hostile_pickle_marker,
    read_frame_index,
    umi_start_datetime,
    write_chaptered_recording,
    write_gopro_sd_card,
    write_hostile_pickle,
    write_recording,
    write_umi_session,
)
from maniwav_data.synth.spec import format_timecode, parse_timecode
from maniwav_data.synth.video import FrameRenderer

NTSC60 = Fraction(60000, 1001)


# --------------------------------------------------------------------------- helpers


def demux_video(path: Path) -> tuple[list[int], list[int], list[bool]]:
    with av.open(str(path)) as c:
        pk = [(p.pts, p.dts, p.is_keyframe) for p in c.demux(video=0) if p.pts is not None]
    return [p for p, _, _ in pk], [d for _, d, _ in pk], [k for _, _, k in pk]


def stream_starts(path: Path) -> tuple[Fraction, Fraction]:
    """(video start, audio start) in seconds from the streams' start_time."""
    with av.open(str(path)) as c:
        v, a = c.streams.video[0], c.streams.audio[0]
        return v.start_time * v.time_base, a.start_time * a.time_base


def decode_audio(path: Path) -> tuple[np.ndarray, int]:
    """(samples, channels) float32 (int16 / 32768 for PCM) and the first decoded pts."""
    with av.open(str(path)) as c:
        frames = list(c.decode(audio=0))
    first = frames[0].pts
    if frames[0].format.name == "s16":
        ch = len(frames[0].layout.channels)
        data = np.concatenate([f.to_ndarray().reshape(-1, ch) for f in frames])
        return data.astype(np.float32) / 32768.0, first
    return np.concatenate([f.to_ndarray() for f in frames], axis=1).T, first


def decode_rgb(path: Path) -> list[np.ndarray]:
    with av.open(str(path)) as c:
        return [f.to_ndarray(format="rgb24") for f in c.decode(video=0)]


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)
    return 10 * math.log10(255.0**2 / max(mse, 1e-12))


def crop_resize_224(rgb: np.ndarray) -> np.ndarray:
    """Centre square crop, area-resized to 224x224 (as the UMI export does)."""
    h, w = rgb.shape[:2]
    s = min(h, w)
    crop = np.ascontiguousarray(rgb[(h - s) // 2 : (h + s) // 2, (w - s) // 2 : (w + s) // 2])
    frame = av.VideoFrame.from_ndarray(crop, format="rgb24")
    return frame.reformat(width=224, height=224, interpolation="AREA").to_ndarray()


def xcorr_lag(decoded: np.ndarray, clean: np.ndarray, centre: int, half: int = 1500) -> int:
    seg = slice(centre - half, centre + half)
    c = correlate(decoded[seg], clean[seg], mode="full", method="fft")
    return int(np.argmax(c)) - (2 * half - 1)


def klv_walk(buf: bytes, depth: int = 0) -> list[tuple[int, str, str, int, int]]:
    """(depth, key, type, struct size, repeat) of every KLV item, checking 4-byte alignment."""
    out = []
    pos = 0
    while pos < len(buf):
        key = buf[pos : pos + 4].decode("latin-1")
        typ = chr(buf[pos + 4])
        size, repeat = buf[pos + 5], struct.unpack(">H", buf[pos + 6 : pos + 8])[0]
        n = size * repeat
        out.append((depth, key, typ, size, repeat))
        body = buf[pos + 8 : pos + 8 + n]
        assert len(body) == n
        if typ == "\0":
            out.extend(klv_walk(body, depth + 1))
        pos += 8 + n + (-n % 4)
    assert pos == len(buf)
    return out


# --------------------------------------------------------------------------- video timing


@pytest.mark.parametrize(
    ("codec", "b_frames"),
    [("h264", 0), ("h264", 2), ("hevc", 3)],
    ids=["h264", "h264-b2", "hevc-b3"],
)
def test_frame_count_and_pts_equal_the_demuxed_packets(tmp_path: Path, codec: str, b_frames: int):
    spec = RecordingSpec(duration_s=2.0, video_codec=codec, b_frames=b_frames)
    truth = write_recording(tmp_path / "v.mp4", spec)
    pts, dts, key = demux_video(truth.path)
    assert len(pts) == truth.n_frames == spec.n_frames == 120
    np.testing.assert_array_equal(np.sort(pts), truth.frame_pts)
    np.testing.assert_array_equal(truth.frame_pts, 1001 * np.arange(120))
    assert truth.video_time_base == Fraction(1, 60000)
    np.testing.assert_array_equal(
        truth.frame_time_s, truth.frame_pts * float(truth.video_time_base)
    )
    assert key[0] and sum(key) == 4  # gop 30
    if b_frames:
        assert sum(p != d for p, d in zip(pts, dts, strict=True)) > 60  # composition offsets
        assert pts != sorted(pts)  # decode order differs from presentation order
    else:
        assert pts == dts
    with av.open(str(truth.path)) as c:
        v = c.streams.video[0]
        assert v.codec_context.name == codec
        assert v.average_rate == NTSC60
        if codec == "hevc":
            assert v.codec_context.codec_tag == "hvc1"


@pytest.mark.parametrize(
    ("rate", "timecode"),
    [(Fraction(30), "01:02:03:04"), (Fraction(120000, 1001), "01:02:03;004")],
    ids=["30", "119.88"],
)
def test_other_frame_rates_keep_exact_pts_offsets_and_timecodes(
    tmp_path: Path, rate: Fraction, timecode: str
):
    spec = RecordingSpec(
        duration_s=1.0, frame_rate=rate, b_frames=2, audio_offset_s=-0.0123, timecode=timecode
    )
    truth = write_recording(tmp_path / "r.mp4", spec)
    pts, _, _ = demux_video(truth.path)
    np.testing.assert_array_equal(np.sort(pts), truth.frame_pts)
    video_start, audio_start = stream_starts(truth.path)
    assert audio_start - video_start == Fraction(-590, 48000)
    with av.open(str(truth.path)) as c:
        assert c.streams.video[0].average_rate == rate
        assert c.streams.video[0].metadata["timecode"] == timecode


def test_dropped_frames_leave_gaps_in_pts_and_barcodes(tmp_path: Path):
    spec = RecordingSpec(duration_s=2.0, defects=frozenset({"dropped_frames"}), taps=(Tap(1.0),))
    truth = write_recording(tmp_path / "d.mp4", spec)
    pts, _, _ = demux_video(truth.path)
    np.testing.assert_array_equal(np.sort(pts), truth.frame_pts)
    gaps = np.diff(truth.frame_pts)
    assert set(np.unique(gaps)) >= {1001, 2002, 3003}  # 1- and 2-frame drops
    assert truth.n_frames == spec.n_frames - 4
    np.testing.assert_array_equal(truth.frame_pts, 1001 * truth.frame_numbers)
    frames = decode_rgb(truth.path)
    for i in (0, 30, 60, 90, truth.n_frames - 1):
        assert read_frame_index(frames[i]) == truth.frame_numbers[i]
    # the contact frame index is a file position; its barcode is the nominal frame number
    assert truth.frame_numbers[truth.tap_contact_frames[0]] == 60


# --------------------------------------------------------------------------- audio timing


@pytest.mark.parametrize("audio_codec", ["aac", "pcm_s16le"])
@pytest.mark.parametrize("offset_s", [0.137, -0.05, 0.0])
def test_audio_offset_is_recovered_exactly_and_taps_sit_where_the_truth_says(
    tmp_path: Path, offset_s: float, audio_codec: str
):
    spec = RecordingSpec(
        duration_s=2.5,
        audio_offset_s=offset_s,
        audio_codec=audio_codec,
        audio_latency_s=0.06,
        b_frames=2,
        taps=(Tap(0.7), Tap(1.8, amplitude=0.8)),
    )
    truth = write_recording(tmp_path / "a.mp4", spec)
    assert truth.audio_start_s == offset_s
    video_start, audio_start = stream_starts(truth.path)
    # exact rational arithmetic: the offset is a whole number of samples
    assert audio_start - video_start == Fraction(round(offset_s * 48000), 48000)
    assert video_start == truth.frame_pts[0] * truth.video_time_base
    pts, _, _ = demux_video(truth.path)
    np.testing.assert_array_equal(np.sort(pts), truth.frame_pts)

    decoded, first_pts = decode_audio(truth.path)
    assert Fraction(first_pts, 48000) == audio_start  # first decoded frame, not priming
    assert decoded.shape[0] >= truth.n_audio_samples == 120000
    decoded = decoded[: truth.n_audio_samples]
    fps = float(NTSC60)
    for k, (onset, frame) in enumerate(
        zip(truth.tap_sample_indices, truth.tap_contact_frames, strict=True)
    ):
        assert frame == round(spec.taps[k].contact_time_s * fps)
        exact = (
            Fraction(frame * 1001, 60000)
            + Fraction(0.06)
            - Fraction(round(offset_s * 48000), 48000)
        )
        assert onset == round(exact * 48000)
        assert xcorr_lag(decoded[:, 0], truth.audio_clean[:, 0], onset) == 0
        if audio_codec == "pcm_s16le":
            # the first sample of the transient is exactly at the onset
            assert np.abs(decoded[onset - 200 : onset, 0]).max() < 0.01
            assert abs(decoded[onset, 0]) > 0.2 * spec.taps[k].amplitude
    if audio_codec == "pcm_s16le":
        np.testing.assert_array_equal(decoded, truth.audio_clean)
        assert decoded.shape[0] == truth.n_audio_samples
    else:
        assert np.corrcoef(decoded[:, 0], truth.audio_clean[:, 0])[0, 1] > 0.95


def test_audio_content_contact_louder_than_environment_and_tap_shape():
    spec = RecordingSpec(duration_s=3.0, taps=(Tap(1.5, amplitude=0.6),))
    from maniwav_data.synth.recording import _make_plan

    plan = _make_plan(spec)
    contact, env = plan.audio[:, 0], plan.audio[:, 1]
    assert np.sqrt(np.mean(contact**2)) > np.sqrt(np.mean(env**2))
    onset = plan.tap_onsets[0]
    assert abs(np.abs(contact[onset : onset + 50]).max() - 0.6) < 0.01
    ring = contact[onset + int(0.02 * 48000) : onset + int(0.03 * 48000)]
    assert np.abs(ring).max() < 0.05 * 0.6  # rung down after ~20 ms
    quiet = contact[onset - 2400 : onset]  # camera still before a tap: only the noise floor
    assert 5e-4 < np.sqrt(np.mean(quiet**2)) < 2e-3  # about -60 dBFS


@pytest.mark.parametrize(
    "defect", ["clipping", "silent_contact", "swapped_channels", "dc_offset", "dropped_frames"]
)
def test_defects_are_present_in_the_clean_signal(defect: str):
    from maniwav_data.synth.recording import _make_plan

    base = _make_plan(RecordingSpec(duration_s=2.0, taps=(Tap(1.0),)))
    plan = _make_plan(RecordingSpec(duration_s=2.0, taps=(Tap(1.0),), defects=frozenset({defect})))
    a = plan.audio
    if defect == "clipping":
        assert a[:, 0].max() == 1.0 and (np.abs(a[:, 0]) == 1.0).sum() > 3
    elif defect == "silent_contact":
        assert not a[:, 0].any() and a[:, 1].any()
    elif defect == "swapped_channels":
        np.testing.assert_array_equal(a[:, ::-1], base.audio)
    elif defect == "dc_offset":
        assert abs(a[:, 0].mean() - 0.1) < 0.002
    else:
        assert len(plan.dropped) == 4 and len(plan.frame_numbers) == 116


def test_silent_contact_decodes_to_digital_silence(tmp_path: Path):
    spec = RecordingSpec(duration_s=1.0, defects=frozenset({"silent_contact"}))
    truth = write_recording(tmp_path / "s.mp4", spec)
    decoded, _ = decode_audio(truth.path)
    assert np.abs(decoded[:, 0]).max() < 1e-6 and np.abs(decoded[:, 1]).max() > 1e-4


# --------------------------------------------------------------------------- frames


def test_barcode_reads_back_from_decoded_frames_and_after_224_crop(tmp_path: Path):
    spec = RecordingSpec(duration_s=1.5, b_frames=2, taps=(Tap(0.6),))
    truth = write_recording(tmp_path / "f.mp4", spec)
    frames = decode_rgb(truth.path)
    assert len(frames) == truth.n_frames
    for i, rgb in enumerate(frames):
        assert read_frame_index(rgb) == i
    for i in (0, 17, 36, 89):
        small = crop_resize_224(frames[i])
        assert small.shape == (224, 224, 3)
        assert read_frame_index(small) == i
        assert psnr(frames[i], expected_frame(spec, i)) > 35
        assert psnr(small, crop_resize_224(expected_frame(spec, i))) > 35


def test_finger_stops_exactly_at_the_contact_frame():
    spec = RecordingSpec(duration_s=2.0, taps=(Tap(1.0),))
    c = round(1.0 * float(NTSC60))
    e = [expected_frame(spec, i).astype(np.int16) for i in range(c - 3, c + 4)]
    moved = [np.abs(b - a).sum() for a, b in itertools.pairwise(e)]
    # frames c-3..c move (finger approaching; background still around taps) ...
    assert all(m > 0 for m in moved[:3])
    # ... and from the contact frame on nothing changes but the barcode
    bar = slice(0, spec.height // 10)
    for a, b in itertools.pairwise(e[3:]):
        assert not np.abs(b - a)[bar.stop :].any()
    # the moving part is the finger, near the mic
    r = FrameRenderer(spec)
    assert r.finger_visible[c] and not r.finger_visible[c - 40]
    np.testing.assert_array_equal(r.finger_pos[c], r.finger_pos[c + 5])
    assert (r.finger_pos[c - 1] != r.finger_pos[c]).any()


def test_background_moves_outside_still_intervals_and_stops_inside():
    spec = RecordingSpec(duration_s=3.0, still_intervals_s=((1.0, 2.0),))
    r = FrameRenderer(spec)
    t = np.arange(spec.n_frames) / float(NTSC60)
    inside = (t > 1.0) & (t < 2.0)
    shifts = r.shifts
    assert (np.abs(np.diff(shifts[inside], axis=0)) == 0).all()
    outside = np.diff(shifts[t < 0.85], axis=0)
    assert np.abs(outside).sum() > 20


# --------------------------------------------------------------------------- telemetry


def test_gpmd_track_is_a_gopro_met_data_stream_read_by_the_reference_parser(tmp_path: Path):
    pgfp = pytest.importorskip("py_gpmf_parser")
    from py_gpmf_parser.gopro_telemetry_extractor import GoProTelemetryExtractor

    spec = RecordingSpec(duration_s=3.5, still_intervals_s=((2.0, 3.0),))
    truth = write_recording(tmp_path / "imu.mp4", spec)
    with av.open(str(truth.path)) as c:
        data = [s for s in c.streams if s.type == "data"]
        met = [s for s in data if s.metadata.get("handler_name") == "GoPro MET"]
        assert len(met) == 1
        packets = [bytes(p) for p in c.demux(met[0]) if p.size]
    assert packets == gpmf_payloads(spec)
    assert len(packets) == math.ceil(spec.n_frames * 1001 / 60000 / 1.001) == 4
    moov = truth.path.read_bytes()
    assert b"gpmd" in moov and b"GoPro MET" in moov

    ex = GoProTelemetryExtractor(str(truth.path))
    ex.open_source()
    try:
        accl, t_accl = ex.extract_data("ACCL")
        gyro, t_gyro = ex.extract_data("GYRO")
        rate, start, _ = pgfp.GetGPMFSampleRate(
            ex.handle, pgfp.Str2FourCC("ACCL"), pgfp.Str2FourCC("SHUT")
        )
    finally:
        ex.close()
    np.testing.assert_array_equal(accl, truth.accl)
    np.testing.assert_array_equal(gyro, truth.gyro)
    np.testing.assert_allclose(t_accl, truth.imu_time_s, atol=1e-9)
    np.testing.assert_allclose(t_gyro, truth.imu_time_s, atol=1e-9)
    assert rate == pytest.approx(200000 / 1001)
    assert abs(start) < 1e-9
    # known motion: still in the still interval, moving before it
    still = (truth.imu_time_s > 2.0) & (truth.imu_time_s < 3.0)
    assert np.abs(truth.gyro[still]).max() < 0.02
    np.testing.assert_allclose(np.linalg.norm(truth.accl[still], axis=1), 9.80665, atol=0.1)
    assert np.abs(truth.gyro[truth.imu_time_s < 1.5]).max() > 0.3


def test_klv_payload_layout_follows_gpmf():
    items = klv_walk(gpmf_payloads(RecordingSpec(duration_s=1.2))[0])
    keys = [(d, k) for d, k, *_ in items]
    assert keys[:4] == [(0, "DEVC"), (1, "DVID"), (1, "DVNM"), (1, "STRM")]
    strm = [k for d, k in keys if d == 2]
    assert strm[:7] == ["STMP", "TSMP", "STNM", "SIUN", "SCAL", "TMPC", "ACCL"]
    assert strm[7:] == ["STMP", "TSMP", "STNM", "SIUN", "SCAL", "TMPC", "GYRO"]
    accl = next(i for i in items if i[1] == "ACCL")
    assert accl[2:] == ("s", 6, 200)


@pytest.mark.parametrize("imu_offset_s", [0.085, -0.005])
def test_imu_offset_shows_in_the_sample_counts_as_on_a_gopro(tmp_path: Path, imu_offset_s: float):
    pgfp = pytest.importorskip("py_gpmf_parser")
    spec = RecordingSpec(duration_s=3.0, imu_offset_s=imu_offset_s, audio_offset_s=0.02)
    truth = write_recording(tmp_path / "o.mp4", spec)
    assert truth.imu_time_s[0] == pytest.approx(imu_offset_s)
    np.testing.assert_allclose(np.diff(truth.imu_time_s), 1001 / 200000)
    handle = pgfp.OpenMP4Source(
        str(truth.path), pgfp.MOV_GPMF_TRAK_TYPE, pgfp.MOV_GPMF_TRAK_SUBTYPE, 0
    )
    try:
        _, start, _ = pgfp.GetGPMFSampleRate(
            handle, pgfp.Str2FourCC("ACCL"), pgfp.Str2FourCC("SHUT")
        )
    finally:
        pgfp.CloseSource(handle)
    assert start == pytest.approx(imu_offset_s, abs=0.0051)  # one sample period


# --------------------------------------------------------------------------- metadata


@pytest.mark.parametrize("timecode", ["11:12:47:22", "11:12:47;22"])
def test_timecode_and_camera_metadata_read_back(tmp_path: Path, timecode: str):
    spec = RecordingSpec(duration_s=0.5, timecode=timecode)
    truth = write_recording(tmp_path / "t.mp4", spec)
    with av.open(str(truth.path)) as c:
        v = c.streams.video[0]
        assert v.metadata["timecode"] == timecode
        tmcd = [s for s in c.streams if s.type == "data" and "timecode" in s.metadata]
        assert [s.metadata["timecode"] for s in tmcd] == [timecode]
        assert v.metadata["creation_time"] == "2024-03-14T11:12:47.000000Z"
        assert c.metadata["camera_model"] == "HERO9 Black"
        assert c.metadata["camera_serial"] == "C3441325134679"
        assert c.metadata["firmware"] == "HD9.01.01.72.00"
    raw = truth.path.read_bytes()
    firm = raw.find(b"FIRM")
    assert raw[firm + 4 : firm + 19] == b"HD9.01.01.72.00"
    gpmf = raw.find(b"GPMFDEVC") + 4  # the udta GPMF box's payload: one DEVC
    devc_len = 8 + struct.unpack(">H", raw[gpmf + 6 : gpmf + 8])[0]
    items = klv_walk(raw[gpmf : gpmf + devc_len])
    assert [k for _, k, *_ in items] == ["DEVC", "DVID", "DVNM", "FMWR", "CASN", "MINF"]
    assert b"CASNc\x0e\x00\x01C3441325134679" in raw


def test_timecode_arithmetic_round_trips_including_drop_frame():
    for drop in (False, True):
        for n in range(0, 60 * 60 * 60 * 2, 41):  # two hours, every 41st frame
            label = format_timecode(n, NTSC60, drop)
            assert parse_timecode(label, NTSC60) == (n, drop)
    assert format_timecode(3599, NTSC60, True) == "00:00:59;59"
    assert format_timecode(3600, NTSC60, True) == "00:01:00;04"  # ;00-;03 are skipped
    assert parse_timecode("11:12:47;22", NTSC60)[0] == 2422042 - 4 * (672 - 67)
    with pytest.raises(ConfigError):
        parse_timecode("00:01:00;01", NTSC60)  # a dropped label


# --------------------------------------------------------------------------- chapters and cards


def test_chapters_concatenate_to_the_truth(tmp_path: Path):
    spec = RecordingSpec(
        duration_s=5.0,
        audio_codec="pcm_s16le",
        audio_offset_s=-0.03,
        b_frames=2,
        taps=(Tap(0.8), Tap(2.6)),
        defects=frozenset({"dropped_frames"}),
    )
    paths, truth = write_chaptered_recording(tmp_path / "card", spec, n_chapters=3, file_number=42)
    assert [p.name for p in paths] == ["GX010042.MP4", "GX020042.MP4", "GX030042.MP4"]
    assert truth.path == paths[0] and len(truth.chapters) == 3
    audio, numbers, taps = [], [], []
    for path, ch in zip(paths, truth.chapters, strict=True):
        pts, _, key = demux_video(path)
        assert key[0]  # every chapter starts at a keyframe
        np.testing.assert_array_equal(np.sort(pts), ch.frame_pts)
        v0, a0 = stream_starts(path)
        assert a0 - v0 == Fraction(-0.03).limit_denominator(48000)  # same offset per chapter
        decoded, _ = decode_audio(path)
        np.testing.assert_array_equal(decoded, ch.audio_clean)
        frames = decode_rgb(path)
        assert [read_frame_index(f) for f in frames[:: len(frames) - 1]] == [
            ch.frame_numbers[0],
            ch.frame_numbers[-1],
        ]
        offset = sum(len(a) for a in audio)
        taps += [offset + s for s in ch.tap_sample_indices]
        audio.append(decoded)
        numbers.append(ch.frame_numbers)
    joined = np.concatenate(audio)
    np.testing.assert_array_equal(joined, truth.audio_clean)  # continuous across chapters
    np.testing.assert_array_equal(np.concatenate(numbers), truth.frame_numbers)
    assert tuple(taps) == truth.tap_sample_indices
    np.testing.assert_array_equal(truth.frame_pts - truth.frame_pts[0], 1001 * truth.frame_numbers)
    np.testing.assert_array_equal(np.concatenate([c.accl for c in truth.chapters]), truth.accl)
    # IMU: each chapter's samples on its own clock, continuous on the joined clock
    shifted = [c.imu_time_s + c.frame_numbers[0] * 1001 / 60000 for c in truth.chapters]
    np.testing.assert_allclose(np.concatenate(shifted), truth.imu_time_s, atol=1e-9)
    with av.open(str(paths[1])) as c:  # chapter 2 starts 100 frames on
        assert c.streams.video[0].metadata["timecode"] == "11:12:49:02"


def test_too_many_chapters_or_a_tap_on_a_join_is_refused(tmp_path: Path):
    with pytest.raises(ConfigError):
        write_chaptered_recording(tmp_path, RecordingSpec(duration_s=0.5), n_chapters=4)
    with pytest.raises(ConfigError):
        write_chaptered_recording(
            tmp_path, RecordingSpec(duration_s=4.0, taps=(Tap(2.0),)), n_chapters=2
        )


def test_gopro_sd_card_layout(tmp_path: Path):
    specs = [RecordingSpec(duration_s=0.5, seed=1), RecordingSpec(duration_s=0.7, seed=2)]
    truths = write_gopro_sd_card(tmp_path / "sd", specs)
    folder = tmp_path / "sd" / "DCIM" / "100GOPRO"
    assert sorted(p.name for p in folder.iterdir()) == [
        "GL010001.LRV",
        "GL010002.LRV",
        "GX010001.MP4",
        "GX010001.THM",
        "GX010002.MP4",
        "GX010002.THM",
    ]
    assert [t.path for t in truths] == [folder / "GX010001.MP4", folder / "GX010002.MP4"]
    assert (folder / "GX010001.THM").read_bytes()[:2] == b"\xff\xd8"
    with av.open(str(folder / "GL010002.LRV")) as c:
        assert (c.streams.video[0].width, c.streams.video[0].height) == (240, 180)
    assert (
        json.loads((tmp_path / "sd" / "MISC" / "version.txt").read_text())["camera type"]
        == "HERO9 Black"
    )
    assert not list(folder.glob(".*"))  # no temporary files left


# --------------------------------------------------------------------------- UMI


def test_umi_raw_session_layout_and_plan(tmp_path: Path):
    spec = RecordingSpec(duration_s=1.5)
    truth = write_umi_session(tmp_path / "s", n_demos=2, spec=spec)
    root = tmp_path / "s"
    raw = root / "raw_videos"
    assert truth.mapping.path == raw / "mapping.mp4"
    assert truth.gripper_calibration.path == raw / "gripper_calibration" / "GX010002.MP4"
    assert [d.path for d in truth.demos] == [raw / "GX010003.MP4", raw / "GX010004.MP4"]
    assert truth.mapping.path.stat().st_size == max(p.stat().st_size for p in raw.rglob("*.*"))
    starts = [umi_start_datetime(d.spec) for d in truth.demos]
    assert starts[0] < starts[1]
    assert truth.demo_dirs == [f"demo_C3441325134679_{s:%Y.%m.%d_%H.%M.%S.%f}" for s in starts]

    with (root / "dataset_plan.pkl").open("rb") as f:
        plan = pickle.load(f)
    assert truth.plan_episodes is not None and len(plan) == 2
    for ep, ref, demo, d in zip(
        plan, truth.plan_episodes, truth.demos, truth.demo_dirs, strict=True
    ):
        assert set(ep) == {"episode_timestamps", "grippers", "cameras"}
        n = len(ep["episode_timestamps"])
        start, end = ep["cameras"][0]["video_start_end"]
        assert ep["cameras"][0]["video_path"] == f"{d}/raw_video.mp4"
        assert end - start == n and start >= 0 and end <= demo.n_frames
        g = ep["grippers"][0]
        assert g["tcp_pose"].shape == (n, 6) and g["tcp_pose"].dtype == np.float64
        assert g["gripper_width"].shape == (n,)
        np.testing.assert_array_equal(g["demo_start_pose"], g["tcp_pose"][0])
        np.testing.assert_array_equal(g["demo_end_pose"], g["tcp_pose"][-1])
        np.testing.assert_allclose(np.diff(ep["episode_timestamps"]), 1001 / 60000, atol=1e-6)
        assert ep["episode_timestamps"][0] == pytest.approx(
            starts[truth.demos.index(demo)].replace(tzinfo=UTC).timestamp() + start * 1001 / 60000
        )
        np.testing.assert_array_equal(ep["episode_timestamps"], ref["episode_timestamps"])
        np.testing.assert_array_equal(g["tcp_pose"], ref["grippers"][0]["tcp_pose"])
        assert np.abs(np.diff(g["tcp_pose"], axis=0)).max() < 0.01  # smooth
    assert b"cnumpy.core.multiarray\n_reconstruct" in (root / "dataset_plan.pkl").read_bytes()


def test_umi_processed_session_layout(tmp_path: Path):
    spec = RecordingSpec(duration_s=1.0)
    truth = write_umi_session(tmp_path / "s", n_demos=1, spec=spec, processed=True, with_plan=False)
    root = tmp_path / "s"
    demo_dir = root / "demos" / truth.demo_dirs[0]
    assert truth.demos[0].path == demo_dir / "raw_video.mp4"
    link = root / "raw_videos" / "GX010003.MP4"
    assert link.is_symlink() and link.resolve() == (demo_dir / "raw_video.mp4").resolve()
    assert str(link.readlink()).startswith("../demos/")
    assert (root / "demos" / "mapping" / "raw_video.mp4").is_file()
    cal_dirs = list((root / "demos").glob("gripper_calibration_C3441325134679_*"))
    assert len(cal_dirs) == 1
    rng = json.loads((cal_dirs[0] / "gripper_range.json").read_text())
    assert set(rng) == {
        "gripper_id",
        "left_finger_tag_id",
        "right_finger_tag_id",
        "max_width",
        "min_width",
    }
    import pandas as pd

    df = pd.read_csv(demo_dir / "camera_trajectory.csv")
    assert list(df.columns) == [
        "frame_idx",
        "timestamp",
        "state",
        "is_lost",
        "is_keyframe",
        "x",
        "y",
        "z",
        "q_x",
        "q_y",
        "q_z",
        "q_w",
    ]
    assert len(df) == truth.demos[0].n_frames and df["is_lost"].dtype == bool
    assert df["is_lost"].iloc[0] and not df["is_lost"].iloc[-1]
    q = df[["q_x", "q_y", "q_z", "q_w"]].to_numpy()[2:]
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-6)
    imu = json.loads((demo_dir / "imu_data.json").read_text())
    samples = imu["1"]["streams"]["ACCL"]["samples"]
    assert len(samples) == len(truth.demos[0].accl)
    assert samples[1]["cts"] == pytest.approx(5.005)
    assert imu["frames/second"] == pytest.approx(59.94, abs=0.001)
    tags = pickle.loads((demo_dir / "tag_detection.pkl").read_bytes())
    assert len(tags) == truth.demos[0].n_frames and set(tags[0]["tag_dict"]) == {0, 1}
    assert not (root / "dataset_plan.pkl").exists() and truth.plan_episodes is None


def test_hostile_pickle_runs_nothing_when_written_but_would_when_loaded(tmp_path: Path):
    path = tmp_path / "dataset_plan.pkl"
    write_hostile_pickle(path)
    marker = hostile_pickle_marker(path)
    assert path.is_file() and not marker.exists()
    ops = [(op.name, arg) for op, arg, _ in pickletools.genops(path.read_bytes())]
    assert ("GLOBAL", "os system") in ops and ("REDUCE", None) in ops
    # Proof that it is hostile: an unrestricted load in a child process runs the command.
    code = f"import pickle; pickle.load(open({str(path)!r}, 'rb'))"
    subprocess.run([sys.executable, "-c", code], check=True, cwd=tmp_path, timeout=60)
    assert marker.exists()


# --------------------------------------------------------------------------- specs


@pytest.mark.parametrize(
    "kwargs",
    [
        {"width": 321},
        {"video_codec": "vp9"},
        {"audio_codec": "mp3"},
        {"defects": frozenset({"wobble"})},
        {"taps": (Tap(3.99),)},
        {"taps": (Tap(1.0), Tap(1.3))},
        {"timecode": "25:00:00:00"},
        {"timecode": "01:00:00;00", "frame_rate": Fraction(30)},
        {"audio_channels": 1, "defects": frozenset({"swapped_channels"})},
        {"audio_offset_s": 0.2, "audio_latency_s": -0.3, "taps": (Tap(0.32),)},
    ],
)
def test_invalid_specs_are_refused(kwargs: dict):
    with pytest.raises(ConfigError):
        RecordingSpec(**kwargs)


def test_generation_is_deterministic_and_specs_are_hashable():
    from maniwav_data.synth.recording import _make_plan

    a = _make_plan(RecordingSpec(duration_s=1.0, seed=5))
    b = _make_plan(RecordingSpec(duration_s=1.0, seed=5))
    c = _make_plan(RecordingSpec(duration_s=1.0, seed=6))
    np.testing.assert_array_equal(a.audio, b.audio)
    np.testing.assert_array_equal(a.accl_raw, b.accl_raw)
    assert not np.array_equal(a.audio, c.audio)
    assert hash(RecordingSpec(taps=[Tap(1.0)])) == hash(RecordingSpec(taps=(Tap(1.0),)))


@pytest.mark.slow
def test_2p7k_recording_barcode_survives_the_224_export(tmp_path: Path):
    spec = RecordingSpec(duration_s=1.0, width=2704, height=2028, taps=(Tap(0.4),))
    truth = write_recording(tmp_path / "big.mp4", spec)
    assert truth.n_frames == 60
    with av.open(str(truth.path)) as c:
        for i, frame in enumerate(c.decode(video=0)):
            if i in (0, 24, 59):
                rgb = frame.to_ndarray(format="rgb24")
                assert read_frame_index(rgb) == i
                assert read_frame_index(crop_resize_224(rgb)) == i
                if i == 24:
                    assert psnr(rgb, expected_frame(spec, i)) > 35


def _decoded(path: Path, skip_loop_filter: bool) -> np.ndarray:
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        if skip_loop_filter:
            stream.codec_context.options = {"skip_loop_filter": "all"}
        return np.stack([f.to_ndarray(format="rgb24") for f in container.decode(stream)])


def test_a_camera_like_preset_keeps_the_deblocking_that_ultrafast_drops(tmp_path: Path):
    """``video_preset="veryfast"`` writes what cameras write (CABAC, in-loop deblocking), so
    skipping the deblocking changes its frames; ``ultrafast`` H.264 has none to skip."""
    for preset, deblocked in (("ultrafast", False), ("veryfast", True)):
        path = tmp_path / f"{preset}.mp4"
        spec = RecordingSpec(duration_s=0.5, width=320, height=240, seed=2, video_preset=preset)
        write_recording(path, spec)
        with av.open(str(path)) as container:
            assert container.streams.video[0].codec_context.name == "h264"
        exact, fast = _decoded(path, False), _decoded(path, True)
        assert exact.shape == fast.shape == (spec.n_frames, 240, 320, 3)
        assert (not np.array_equal(exact, fast)) == deblocked, preset
    with pytest.raises(ConfigError, match="video_preset"):
        RecordingSpec(video_preset="placebo-ish")
