"""``maniwav info``: what a workspace holds and what is stale (issue 27 item 3), and unknown
ids answered with the valid ones."""

from __future__ import annotations

import json
import os
import shutil
import time
from pathlib import Path

import pytest
from maniwav_cli.app import main

from maniwav_data import Workspace, ingest, workspace_info
from maniwav_data.calibrate import calibrate_latency
from maniwav_data.errors import WorkspaceError
from maniwav_data.export import export_workspace
from maniwav_data.split import SplitConfig, split_workspace
from maniwav_data.store.schema import validate
from maniwav_data.synth import RecordingSpec, Tap, write_recording


@pytest.fixture
def ws(tmp_path: Path, gopro_dir: Path) -> Path:
    """The two real clips and a generated tap recording, split by file."""
    src = tmp_path / "card"
    src.mkdir()
    for name in ("hero7.mp4", "max-heromode.mp4"):
        shutil.copy(gopro_dir / name, src / name)
    spec = RecordingSpec(duration_s=5.0, taps=tuple(Tap(t, 0.6) for t in (0.9, 2.0, 3.1)))
    write_recording(src / "taps.mp4", spec)
    root = tmp_path / "ws"
    ingest([src], root, workers=1)
    split_workspace(root)
    return root


def test_info_json_lists_everything_and_validates(ws: Path, tmp_path: Path, capsys):
    calibrate_latency(ws, recordings=["card-taps"], workers=1, plot=False)
    export_workspace(ws, "parquet", tmp_path / "tables", allow_other_camera=True)
    code = main(["info", str(ws), "--json"])
    summary = json.loads(capsys.readouterr().out)
    assert code == 0 and summary["command"] == "info"
    validate(summary, "cli_summary")
    doc = summary["result"]
    validate(doc, "info")
    assert doc == workspace_info(ws) | {"manifest_updated_utc": doc["manifest_updated_utc"]}
    assert [s["session_id"] for s in doc["sessions"]] == ["card"]
    cameras = {c["serial"]: c["recordings"] for c in doc["cameras"]}
    assert cameras == {
        "C3281324500963": ["card-hero7"],
        "C3353424500199": ["card-max-heromode"],
        "C3441325134679": ["card-taps"],
    }
    recs = {r["recording_id"]: r for r in doc["recordings"]}
    assert recs["card-hero7"]["n_frames"] == 352 and recs["card-hero7"]["missing_sources"] == []
    assert doc["episodes"]["by_source"] == {"file": 3}
    (cal,) = doc["calibrations"]
    assert cal["measured_on"] == ["card-taps"] and cal["applies_to"] == ["card-taps"]
    (export,) = doc["exports"]
    assert export["format"] == "parquet" and export["episodes"] == 3 and export["exists"]
    assert doc["stale"] == []


def test_info_says_what_is_stale_and_which_sources_are_gone(ws: Path, tmp_path: Path, capsys):
    calibrate_latency(ws, recordings=["card-taps"], workers=1, plot=False)
    export_workspace(ws, "parquet", tmp_path / "tables", latency=0.0)
    time.sleep(0.01)
    split_workspace(ws)  # the same episodes again: the export is not stale for that
    assert workspace_info(ws)["stale"] == []
    # re-ingest the calibrated recording (its file rewritten in place)
    calibration = ws / "calibration.json"
    past = time.time() - 60
    os.utime(calibration, (past, past))
    write_recording(
        tmp_path / "card" / "taps.mp4",
        RecordingSpec(duration_s=5.0, taps=tuple(Tap(t, 0.6) for t in (1.0, 2.2, 3.3)), seed=3),
    )
    ingest([tmp_path / "card"], ws, workers=1)
    (tmp_path / "card" / "hero7.mp4").unlink()
    doc = workspace_info(ws)
    reasons = {(s["what"], s["reason"].split(":")[0]) for s in doc["stale"]}
    assert ("export", "recording card-taps re-ingested since") in reasons
    assert ("calibration", "older than the re-ingest of card-taps") in reasons
    recs = {r["recording_id"]: r for r in doc["recordings"]}
    assert recs["card-hero7"]["missing_sources"] == [str(tmp_path / "card" / "hero7.mp4")]
    assert doc["totals"]["with_missing_sources"] == 1
    assert main(["info", str(ws)]) == 0
    out = capsys.readouterr().out
    assert "1 with missing sources" in out and "1 source(s) gone" in out
    assert "stale export" in out and "stale calibration" in out


def test_unknown_ids_list_the_valid_or_nearest_ones(ws: Path, capsys):
    """The issue's messages: "no recording 'taps'" and "no such episode(s): 7"."""
    assert main(["calibrate-latency", str(ws), "-r", "taps", "--no-plot"]) != 0
    assert "no recording 'taps' in this workspace; did you mean 'card-taps'?" in (
        capsys.readouterr().err
    )
    assert main(["export", str(ws), "-f", "parquet", "-e", "7"]) != 0
    assert "no such episode(s): 7; indices run from 0 to 2" in capsys.readouterr().err
    with pytest.raises(WorkspaceError, match="valid: card-hero7, card-max-heromode, card-taps"):
        Workspace.open(ws).recording("zz")
    with pytest.raises(WorkspaceError, match="did you mean 'card-hero7-e000'"):
        export_workspace(ws, "parquet", episodes=["card-hero7-e0"])


def test_failed_files_are_no_camera_and_are_listed_with_their_reason(
    gopro_dir: Path, tmp_path: Path, capsys
):
    """The review's folder: a good clip, a truncated copy and a text file named fake.mp4
    were "3 recordings", "2 cameras" and "an unidentified camera: 2 recordings"."""
    src = tmp_path / "bad"
    src.mkdir()
    shutil.copy(gopro_dir / "hero7.mp4", src / "good.mp4")
    data = (gopro_dir / "hero7.mp4").read_bytes()
    (src / "trunc.mp4").write_bytes(data[: len(data) // 3])
    (src / "fake.mp4").write_text("not a video\n")
    ingest([src], tmp_path / "wsbad", workers=1)
    doc = workspace_info(tmp_path / "wsbad")
    assert [(c["serial"], c["recordings"]) for c in doc["cameras"]] == [
        ("C3281324500963", ["bad-good"])
    ]
    assert main(["info", str(tmp_path / "wsbad")]) == 0
    out = capsys.readouterr().out
    head = out.splitlines()[0]
    assert "1 camera, 1 recording (11.7 s;" in head and "2 files failed to ingest" in head
    assert "unidentified" not in out
    fake = src / "fake.mp4"
    assert f"  failed {fake}: not a readable media file (invalid data found" in out
    assert f"  failed {src / 'trunc.mp4'}: " in out


def test_durations_read_as_a_person_reads_them(ws: Path, capsys):
    """ "0.006 h" for 22 s was the review's line."""
    assert main(["info", str(ws)]) == 0
    out = capsys.readouterr().out
    assert " h;" not in out and " h)" not in out
    head = out.splitlines()[0]
    total_s = sum(r["duration_s"] for r in workspace_info(ws)["recordings"])
    assert f"3 recordings ({total_s:.1f} s;" in head, head
    assert "recording card-hero7 [unknown] 11.7 s, 1 chapter" in out


def test_an_export_is_stale_only_when_what_it_took_changed(ws: Path, tmp_path: Path, capsys):
    """The review: `exclude --mark` (and --mark then --undo) made every export "older
    than the episodes table (split again since)", though no split happened and nothing
    exported changed."""
    from maniwav_data.store.editing import exclude_episodes

    export_workspace(ws, "parquet", tmp_path / "all", latency=0.0)
    export_workspace(ws, "parquet", tmp_path / "one", latency=0.0, episodes=["card-taps-e000"])

    def stale() -> dict[str, str]:
        return {Path(s["path"]).name: s["reason"] for s in workspace_info(ws)["stale"]}

    assert main(["exclude", str(ws), "-e", "0", "--reason", "check audio", "--mark", "-q"]) == 0
    assert stale() == {}
    assert main(["exclude", str(ws), "-e", "0", "--undo", "-q"]) == 0
    assert stale() == {}
    # an exclusion that changes an export says so, naming the episode and its reason
    exclude_episodes(ws, ["card-hero7-e000"], "gripper slipped")
    assert stale() == {
        "all": "excluded since but still in it: card-hero7-e000 (gripper slipped): export again"
    }
    assert main(["info", str(ws)]) == 0
    assert f"stale export {tmp_path / 'all'}: excluded since but still in it" in (
        capsys.readouterr().out
    )
    # undone: the export matches the workspace again; excluded before exporting: fresh
    exclude_episodes(ws, ["card-hero7-e000"], undo=True)
    assert stale() == {}
    exclude_episodes(ws, ["card-hero7-e000"], "gripper slipped")
    export_workspace(ws, "parquet", tmp_path / "all", latency=0.0, force=True)
    assert stale() == {}
    exclude_episodes(ws, ["card-hero7-e000"], undo=True)
    assert stale() == {
        "all": "card-hero7-e000 not in it (split again, or an exclusion undone, since): "
        "export again"
    }
    # a split that gives other episodes: the exports that took them are stale
    cuts = tmp_path / "cuts.csv"
    cuts.write_text("recording,start_frame,stop_frame\ncard-taps,0,100\ncard-hero7,0,352\n")
    split_workspace(ws, "csv", SplitConfig(csv_path=cuts))
    assert stale()["one"] == "split again since: card-taps-e000 with other frames: export again"
