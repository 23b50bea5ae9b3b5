"""Probe and ingest the real GoPro fixtures and compare with GoPro's reference parser."""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import av
import numpy as np
import pytest

from maniwav_data import Workspace, ingest
from maniwav_data.media.probe import probe

EXPECTED = {
    "hero7.mp4": {
        "frames": 352,
        "timecode": "11:12:47:22",
        "creation": "2019-05-06",
        "camera": ("HERO7 Black", "C3281324500963", "HD7.01.01.70.00"),
    },
    "max-heromode.mp4": {
        "frames": 315,
        "timecode": "15:44:35:10",
        "creation": "2019-11-18",
        "camera": ("GoPro Max", "C3353424500199", "H19.03.01.30.00"),
    },
}


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_probe_reads_real_gopro_files(gopro_dir: Path, name: str):
    result = probe(gopro_dir / name)
    want = EXPECTED[name]
    assert result.video.frame_count == want["frames"]
    assert Fraction(result.video.frame_rate) == Fraction(30000, 1001)
    assert result.audio.codec == "aac"
    assert result.audio.sample_rate_hz == 48000
    assert result.audio.channels == 2
    assert result.timecode is not None and result.timecode.text == want["timecode"]
    assert result.creation_time is not None and result.creation_time.startswith(want["creation"])
    assert result.gpmd_stream_index is not None
    camera = result.camera
    assert (camera.model, camera.serial, camera.firmware) == want["camera"]


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_index_pts_equal_demuxed_packet_pts(gopro_dir: Path, name: str):
    """The fast path (sample index + ctts) must give exactly what demuxing gives."""
    result = probe(gopro_dir / name)
    with av.open(str(gopro_dir / name)) as container:
        stream = container.streams.video[0]
        demuxed = np.sort([p.pts for p in container.demux(stream) if p.pts is not None])
    np.testing.assert_array_equal(result.frame_pts, demuxed)


def _reference_imu(path: Path) -> dict[str, tuple[int, float]]:
    """``{fourcc: (sample count, rate_hz)}`` as GoPro's C parser reads them."""
    gpmf = pytest.importorskip("py_gpmf_parser")
    extractor = gpmf.GoProTelemetryExtractor(str(path))
    extractor.open_source()
    counts = {key: len(extractor.extract_data(key)[0]) for key in ("ACCL", "GYRO")}
    extractor.close_source()
    handle = gpmf.OpenMP4Source(str(path), gpmf.MOV_GPMF_TRAK_TYPE, gpmf.MOV_GPMF_TRAK_SUBTYPE, 0)
    try:
        rates = {k: gpmf.GetGPMFSampleRate(handle, gpmf.Str2FourCC(k), 0)[0] for k in counts}
    finally:
        gpmf.CloseSource(handle)
    return {k: (counts[k], float(rates[k])) for k in counts}


@pytest.fixture(scope="module")
def fixture_workspace(gopro_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Workspace:
    root = tmp_path_factory.mktemp("ws")
    summary = ingest([gopro_dir], root, workers=1)
    assert not summary.failed
    return Workspace.open(root)


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_ingest_matches_reference_imu_counts_and_rates(
    fixture_workspace: Workspace, gopro_dir: Path, name: str
):
    rec_id = f"gopro-{Path(name).stem}"
    record = fixture_workspace.record(rec_id)
    reference = _reference_imu(gopro_dir / name)
    for key, (count, rate_hz) in reference.items():
        assert record["imu"][key]["count"] == count
        assert record["imu"][key]["rate_hz"] == pytest.approx(rate_hz, rel=1e-9)
        times, values = fixture_workspace.imu(rec_id)[key]
        assert len(times) == count and values.shape == (count, 3)
        assert np.all(np.diff(times) > 0)


def test_ingest_extracts_audio_at_native_rate(fixture_workspace: Workspace, gopro_dir: Path):
    rec = fixture_workspace.recording("gopro-hero7")
    assert rec.sample_rate_hz == 48000 and rec.channels == 2
    audio = fixture_workspace.read_audio(rec.recording_id)
    # the decoder's own output, sample for sample
    with av.open(str(gopro_dir / "hero7.mp4")) as container:
        decoded = np.concatenate([f.to_ndarray() for f in container.decode(audio=0)], axis=1).T
    assert audio.shape == decoded.shape
    np.testing.assert_array_equal(audio, decoded)
    assert rec.audio_start_s == 0.0
    np.testing.assert_allclose(
        fixture_workspace.frame_times_s(rec.recording_id)[:3], [0, 1001 / 30000, 2002 / 30000]
    )


def test_first_imu_sample_time_on_the_video_clock(fixture_workspace: Workspace):
    # ANCHORS/fixture README: first ACCL sample +0.085 s (hero7) and -0.005 s (max)
    hero = fixture_workspace.record("gopro-hero7")["imu"]["ACCL"]["first_time_s"]
    maxh = fixture_workspace.record("gopro-max-heromode")["imu"]["ACCL"]["first_time_s"]
    assert hero == pytest.approx(0.085, abs=0.003)
    assert maxh == pytest.approx(-0.005, abs=0.003)


def test_start_time_is_creation_date_plus_timecode(fixture_workspace: Workspace):
    record = fixture_workspace.record("gopro-hero7")
    assert record["start_time_utc"].startswith("2019-05-06T11:12:47.7333")
