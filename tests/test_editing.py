"""Editing a workspace (issue 27 item 3): remove recordings, exclude or mark episodes with
a reason, merge workspaces; each with --dry-run, on the real GoPro clips."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from maniwav_cli.app import main

from maniwav_data import (
    Workspace,
    exclude_episodes,
    ingest,
    merge_workspaces,
    remove_recordings,
    workspace_info,
)
from maniwav_data.errors import ConfigError, WorkspaceError
from maniwav_data.export import export_workspace
from maniwav_data.export.ownership import read_export_info
from maniwav_data.report import ReportConfig, build_report
from maniwav_data.split import split_workspace
from maniwav_data.store.episodes import write_episodes


def _workspace(tmp: Path, clips: dict[str, Path], folder: str = "gopro") -> Path:
    src = tmp / "src" / folder
    src.mkdir(parents=True)
    for name, clip in clips.items():
        shutil.copy(clip, src / name)
    root = tmp / "ws"
    ingest([src], root, workers=1)
    split_workspace(root)
    return root


def _files(ws: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in ws.iterdir() if p.is_file() and p.suffix != ".lock"}


@pytest.fixture
def ws(tmp_path: Path, gopro_dir: Path) -> Path:
    return _workspace(
        tmp_path, {"hero7.mp4": gopro_dir / "hero7.mp4", "max.mp4": gopro_dir / "max-heromode.mp4"}
    )


def test_remove_a_recording_with_dry_run_first(ws: Path, tmp_path: Path, capsys):
    before = _files(ws)
    assert main(["remove", str(ws), "-r", "gopro-max", "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "would episodes.parquet: remove 1 episode(s) (gopro-max-e000)" in out
    assert "would manifest.json: remove recording gopro-max" in out
    assert "would delete recordings/gopro-max.zarr" in out
    assert _files(ws) == before and (ws / "recordings" / "gopro-max.zarr").is_dir()

    summary = remove_recordings(ws, ["gopro-max"])
    assert summary.recordings == ("gopro-max",) and summary.episodes == ("gopro-max-e000",)
    w = Workspace.open(ws)
    assert [r.recording_id for r in w.recordings()] == ["gopro-hero7"]
    assert [e.episode_id for e in w.episodes()] == ["gopro-hero7-e000"]
    assert not (ws / "recordings" / "gopro-max.zarr").exists()
    assert (tmp_path / "src" / "gopro" / "max.mp4").is_file()  # sources are never touched
    # ingesting the folder again brings it back
    again = ingest([tmp_path / "src" / "gopro"], ws, workers=1)
    assert again.new == ("gopro-max",)
    with pytest.raises(WorkspaceError, match="did you mean 'gopro-hero7"):
        remove_recordings(ws, ["hero7x"])


def test_exclude_mark_and_undo_are_honoured_by_export_report_and_split(
    ws: Path, tmp_path: Path, capsys
):
    assert main(["exclude", str(ws), "-e", "1", "-q"]) == 2  # a reason is required
    assert "--reason" in capsys.readouterr().err
    before = _files(ws)
    dry = exclude_episodes(ws, ["1"], "gripper slipped", dry_run=True)
    assert dry.changes == ("episodes.parquet: exclude gopro-max-e000 (gripper slipped)",)
    assert _files(ws) == before

    assert main(["exclude", str(ws), "-e", "gopro-max-e000", "--reason", "gripper slipped"]) == 0
    (kept,) = [e for e in Workspace.open(ws).episodes() if e.episode_id == "gopro-max-e000"]
    assert kept.excluded and kept.note == "gripper slipped"
    assert workspace_info(ws)["episodes"]["excluded"] == 1
    summary = export_workspace(ws, "parquet", tmp_path / "t", latency=0.0)
    assert summary.episodes == ("gopro-hero7-e000",)
    assert any("gopro-max-e000 (gripper slipped)" in w for w in summary.warnings)
    info = read_export_info(tmp_path / "t")
    assert info is not None and [e["episode_id"] for e in info["episodes"]] == ["gopro-hero7-e000"]
    report = build_report(ws, tmp_path / "report", ReportConfig(format="json"), workers=1)
    (finding,) = [f for f in report.findings if f.check == "episode_excluded"]
    assert finding.episode_id == "gopro-max-e000" and "gripper slipped" in finding.message
    split_workspace(ws)  # a new split keeps the choice
    assert [e.episode_id for e in Workspace.open(ws).episodes() if e.excluded] == ["gopro-max-e000"]

    exclude_episodes(ws, ["gopro-max-e000"], "check the audio", exclude=False)  # only marked
    summary = export_workspace(ws, "parquet", tmp_path / "t", latency=0.0, force=True)
    assert len(summary.episodes) == 2
    exclude_episodes(ws, ["gopro-max-e000"], undo=True)
    episodes = Workspace.open(ws).episodes()
    assert not any(e.excluded or e.note for e in episodes)
    with pytest.raises(ConfigError, match="--reason"):
        exclude_episodes(ws, ["0"], "  ")


def test_merge_skips_what_is_there_and_renames_taken_ids(tmp_path: Path, gopro_dir: Path, capsys):
    a = _workspace(tmp_path / "a", {"clip.mp4": gopro_dir / "hero7.mp4"})
    b = _workspace(
        tmp_path / "b",
        {"clip.mp4": gopro_dir / "max-heromode.mp4", "again.mp4": gopro_dir / "hero7.mp4"},
    )
    before = _files(a)
    assert main(["merge", str(a), str(b), "--dry-run", "--json"]) == 0
    dry = json.loads(capsys.readouterr().out)["result"]
    assert dry["dry_run"] and dry["recordings"] == ["gopro-clip-2"]
    assert dry["skipped"] == [
        {"id": f"{b}:gopro-again", "reason": "the workspace has this recording"}
    ]
    assert _files(a) == before and not (a / "recordings" / "gopro-clip-2.zarr").exists()

    summary = merge_workspaces(a, [b])
    assert summary.recordings == ("gopro-clip-2",) and summary.episodes == ("gopro-clip-2-e000",)
    w = Workspace.open(a)
    assert sorted(r.recording_id for r in w.recordings()) == ["gopro-clip", "gopro-clip-2"]
    assert sorted(s["session_id"] for s in w.manifest["sessions"]) == ["gopro", "gopro-2"]
    merged = w.recording("gopro-clip-2")
    assert merged.raw["camera"]["serial"] == "C3353424500199" and merged.n_frames == 315
    ref = Workspace.open(b)
    assert (w.read_audio("gopro-clip-2") == ref.read_audio("gopro-clip")).all()
    assert [(e.episode_id, e.episode_index) for e in w.episodes()] == [
        ("gopro-clip-e000", 0),
        ("gopro-clip-2-e000", 1),
    ]
    export = export_workspace(a, "parquet", tmp_path / "t", latency=0.0)
    assert len(export.episodes) == 2
    again = merge_workspaces(a, [b])  # everything is there now
    assert again.recordings == () and len(again.skipped) == 2 and again.episodes == ()
    # a merge cut off after the manifest, before the episodes table, is finished by
    # merging again: the recording is there, its episodes are added
    w = Workspace.open(a)
    kept = [e for e in w.episodes() if e.recording_id != "gopro-clip-2"]
    write_episodes(w.location, kept)
    resumed = merge_workspaces(a, [b])
    assert resumed.recordings == () and resumed.episodes == ("gopro-clip-2-e000",)
    assert len(Workspace.open(a).episodes()) == 2
    with pytest.raises(ConfigError, match="into itself"):
        merge_workspaces(a, [a])


def test_merge_binds_a_renamed_store_to_its_new_id_and_refuses_a_damaged_one(
    tmp_path: Path, gopro_dir: Path
):
    """A store copied under a taken id was read against its old id: every chunk "not the
    chunk written there". Rebinding checks the source's chunks first, so a foreign chunk
    is refused, not bound anew."""
    from maniwav_data.errors import StoredDataError

    a = _workspace(tmp_path / "a", {"clip.mp4": gopro_dir / "hero7.mp4"})
    b = _workspace(tmp_path / "b", {"clip.mp4": gopro_dir / "max-heromode.mp4"})
    c = _workspace(tmp_path / "c", {"clip.mp4": gopro_dir / "max-heromode.mp4"})
    merge_workspaces(a, [b])
    w = Workspace.open(a)
    assert (w.read_audio("gopro-clip-2") == Workspace.open(b).read_audio("gopro-clip")).all()
    assert w.frame_times_s("gopro-clip-2").shape == (315,)
    # c's audio chunk replaced by a whole, valid chunk of another store
    chunk = "recordings/gopro-clip.zarr/audio/c/0/0"
    shutil.copy(a / chunk, c / chunk)
    d = _workspace(tmp_path / "d", {"clip.mp4": gopro_dir / "hero7.mp4"})
    before = sorted(p.name for p in (d / "recordings").iterdir())
    with pytest.raises(StoredDataError, match="chunk audio/c/0/0 is not the chunk written"):
        merge_workspaces(d, [c])
    assert sorted(p.name for p in (d / "recordings").iterdir()) == before
