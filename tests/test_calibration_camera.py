"""A latency calibration holds for the camera it was measured on (issue 27 item 4): one
calibration.json was applied to three other cameras' exports without a word."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from maniwav_cli.app import main

from maniwav_data import Workspace, ingest
from maniwav_data.calibrate import calibrate_latency
from maniwav_data.errors import ExportError
from maniwav_data.export import export_workspace
from maniwav_data.export.ownership import read_export_info
from maniwav_data.report import ReportConfig, build_report
from maniwav_data.split import split_workspace
from maniwav_data.store.offset import resolve_offset
from maniwav_data.store.schema import read_json
from maniwav_data.synth import RecordingSpec, Tap, write_recording

HERO9 = {"model": "HERO9 Black", "serial": "C3441325134679"}  # the generator's camera
MAX = {"model": "GoPro Max", "serial": "C3353424500199"}  # the real fixture's


@pytest.fixture(scope="module")
def ws(tmp_path_factory: pytest.TempPathFactory, gopro_dir: Path) -> Path:
    """A generated tap recording (HERO9, serial C344...) and the real GoPro MAX clip."""
    tmp = tmp_path_factory.mktemp("camera")
    spec = RecordingSpec(
        duration_s=5.0,
        audio_latency_s=0.06,
        taps=tuple(Tap(t, 0.6) for t in (0.9, 2.0, 3.1)),
        seed=5,
    )
    write_recording(tmp / "src" / "taps.mp4", spec)
    shutil.copy(gopro_dir / "max-heromode.mp4", tmp / "src" / "max-heromode.mp4")
    root = tmp / "ws"
    ingest([tmp / "src"], root, workers=1)
    split_workspace(root)
    return root


def _ids(ws: Path) -> tuple[str, str]:
    recs = {r.recording_id: r for r in Workspace.open(ws).recordings()}
    taps = next(i for i in recs if i.endswith("taps"))
    other = next(i for i in recs if i.endswith("max-heromode"))
    return taps, other


def test_calibration_records_its_camera_and_export_refuses_another_cameras(
    ws: Path, tmp_path: Path
):
    taps, other = _ids(ws)
    result = calibrate_latency(ws, recordings=[taps], workers=1, plot=False)
    doc = read_json(ws / "calibration.json", "calibration")
    assert doc["format_version"] == 2 and doc["cameras"] == [HERO9]
    assert abs(result.audio_video_offset_s - 0.06) < 0.5 / 59.94
    assert resolve_offset(None, ws).cameras == (HERO9,)

    with pytest.raises(ExportError) as err:
        export_workspace(ws, "parquet", tmp_path / "t")
    message = err.value.message
    assert other in message and "GoPro Max (serial C3353424500199)" in message
    assert "HERO9 Black (serial C3441325134679)" in message and "--allow-other-camera" in message
    assert taps not in message and not (tmp_path / "t").exists()

    # the recording it was measured on exports without a word
    episodes = [e.episode_id for e in Workspace.open(ws).episodes() if e.recording_id == taps]
    quiet = export_workspace(ws, "parquet", tmp_path / "same", episodes=episodes)
    assert not [w for w in quiet.warnings if "calibration" in w]

    summary = export_workspace(ws, "parquet", tmp_path / "t", allow_other_camera=True)
    warning = next(w for w in summary.warnings if "another camera" in w)
    assert other in warning and taps not in warning
    info = read_export_info(tmp_path / "t")
    assert info is not None and info["latency"]["calibration_cameras"] == [HERO9]
    matches = {e["recording_id"]: e["calibration_match"] for e in info["episodes"]}
    assert matches == {taps: "same", other: "other"}
    cameras = {e["recording_id"]: e["camera"] for e in info["episodes"]}
    assert cameras[other] == MAX

    report = build_report(ws, tmp_path / "report", ReportConfig(format="json"), workers=1)
    fired = [f for f in report.findings if f.check == "export_calibration"]
    assert {f.recording_id for f in fired} == {other}
    assert all(str(tmp_path / "t") in f.message and "GoPro Max" in f.message for f in fired)
    table = json.loads((tmp_path / "report" / "report.json").read_text())["checks"]
    assert next(c for c in table if c["check"] == "export_calibration")["fired"]


def test_an_old_calibration_is_still_read_and_its_unknown_camera_said(ws: Path, tmp_path: Path):
    taps, _ = _ids(ws)
    calibrate_latency(ws, tmp_path / "new.json", recordings=[taps], workers=1, plot=False)
    old = json.loads((tmp_path / "new.json").read_text())
    old["format_version"] = 1
    del old["cameras"]
    (tmp_path / "old.json").write_text(json.dumps(old))
    summary = export_workspace(ws, "parquet", tmp_path / "t", latency=tmp_path / "old.json")
    assert summary.offset_s == old["audio_video_offset_s"]
    assert any("does not say which camera" in w for w in summary.warnings)
    broken = dict(old, format_version=2)  # format 2 must name its cameras
    (tmp_path / "broken.json").write_text(json.dumps(broken))
    with pytest.raises(Exception, match="cameras"):
        resolve_offset(tmp_path / "broken.json")


def test_an_export_without_calibration_says_so_and_the_report_checks_it(
    tmp_path: Path, gopro_dir: Path, capsys
):
    root = tmp_path / "ws"
    ingest([gopro_dir / "hero7.mp4"], root, workers=1)
    split_workspace(root)
    code = main(["export", str(root), "-f", "parquet", "-o", str(tmp_path / "t")])
    captured = capsys.readouterr()
    assert code == 0
    assert "offset +0.0000 s (no calibration)" in captured.out
    assert "no latency calibration" in captured.err and "calibrate-latency" in captured.err
    report = build_report(root, tmp_path / "report", ReportConfig(format="json"), workers=1)
    fired = [f for f in report.findings if f.check == "export_calibration"]
    assert len(fired) == len(Workspace.open(root).episodes()) == 1
    assert "without a latency calibration" in fired[0].message
    # a given offset is the user's word: no warning, no finding
    export_workspace(root, "parquet", tmp_path / "t", latency=0.05, force=True)
    report = build_report(root, tmp_path / "report", ReportConfig(format="json"), workers=1)
    assert not [f for f in report.findings if f.check == "export_calibration"]
