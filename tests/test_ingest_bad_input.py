"""Bad input: each class fails with a one-line reason, the rest of the batch still ingests."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

from maniwav_data import IngestConfig, Workspace, ingest
from maniwav_data.errors import InputError, MediaError
from maniwav_data.media.probe import probe


@pytest.fixture()
def mixed_folder(gopro_dir: Path, tmp_path: Path) -> Path:
    """One good recording beside every kind of broken file that needs no encoder."""
    src = tmp_path / "src"
    src.mkdir()
    shutil.copy(gopro_dir / "hero7.mp4", src / "good.mp4")
    data = (gopro_dir / "max-heromode.mp4").read_bytes()
    (src / "truncated.mp4").write_bytes(data[: len(data) // 3])
    (src / "empty.mp4").write_bytes(b"")
    (src / "notes.mp4").write_text("these are my notes, not a video\n" * 50)
    return src


def test_each_bad_file_fails_alone_with_a_one_line_reason(mixed_folder: Path, tmp_path: Path):
    before = {p.name: p.stat().st_mtime_ns for p in mixed_folder.iterdir()}
    summary = ingest([mixed_folder], tmp_path / "ws", workers=1)
    failed = dict(summary.failed)
    assert set(failed) == {"src-truncated", "src-empty", "src-notes"}
    assert "empty" in failed["src-empty"]
    assert "notes.mp4" in failed["src-notes"]
    assert "truncated.mp4" in failed["src-truncated"]
    # FFmpeg's reason once, without its errno, and the path once (the review's message was
    # "not a readable media file ([Errno 1094995529] Invalid data ...: '/tmp/.../fake.mp4')")
    notes = mixed_folder / "notes.mp4"
    assert failed["src-notes"] == (
        f"{notes}: not a readable media file (invalid data found when processing input)"
    )
    for reason in failed.values():
        assert "Errno" not in reason and reason.count(str(mixed_folder)) == 1
    for reason in failed.values():
        assert "\n" not in reason and "Traceback" not in reason
    ws = Workspace.open(tmp_path / "ws")
    assert [r.recording_id for r in ws.recordings()] == ["src-good"]
    assert {r["recording_id"] for r in ws.failed()} == set(failed)
    # sources untouched
    assert {p.name: p.stat().st_mtime_ns for p in mixed_folder.iterdir()} == before


def test_truncated_file_is_reported_as_such(mixed_folder: Path):
    with pytest.raises(MediaError, match=r"truncated|moov|not a readable"):
        probe(mixed_folder / "truncated.mp4")


def test_folder_without_recordings_is_an_error(tmp_path: Path):
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "readme.txt").write_text("nothing here")
    with pytest.raises(InputError, match="no recordings"):
        ingest([tmp_path / "empty"], tmp_path / "ws")


def test_missing_source_is_an_error(tmp_path: Path):
    with pytest.raises(InputError, match="no such file"):
        ingest([tmp_path / "nope"], tmp_path / "ws")


def test_unreadable_subfolder_is_reported_and_the_rest_ingests(
    gopro_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
):
    # Tests run as root, for whom chmod 000 does not stop reading: make the OS refuse
    # to list one folder instead.
    src = tmp_path / "src"
    (src / "locked").mkdir(parents=True)
    shutil.copy(gopro_dir / "hero7.mp4", src / "good.mp4")
    real_scandir = os.scandir

    def scandir(path: object = ".") -> object:
        if Path(str(path)).name == "locked":
            raise PermissionError(13, "Permission denied", str(path))
        return real_scandir(path)  # type: ignore[arg-type]

    monkeypatch.setattr(os, "scandir", scandir)
    summary = ingest([src], tmp_path / "ws", workers=1)
    assert any(
        "locked" in reason and "cannot read folder" in reason for _, reason in summary.failed
    )
    assert Workspace.open(tmp_path / "ws").recordings()[0].recording_id == "src-good"
    assert any("locked" in e for e in Workspace.open(tmp_path / "ws").manifest["errors"])


def test_rerun_skips_unchanged_and_force_redoes(gopro_dir: Path, tmp_path: Path):
    src = tmp_path / "src"
    src.mkdir()
    shutil.copy(gopro_dir / "hero7.mp4", src / "a.mp4")
    first = ingest([src], tmp_path / "ws", workers=1)
    assert first.ingested == ("src-a",) and not first.skipped
    again = ingest([src], tmp_path / "ws", workers=1)
    assert again.ingested == () and again.skipped == ("src-a",)
    forced = ingest([src], tmp_path / "ws", workers=1, config=IngestConfig(force=True))
    assert forced.ingested == ("src-a",)
    # a changed source is re-ingested
    shutil.copy(gopro_dir / "max-heromode.mp4", src / "a.mp4")
    changed = ingest([src], tmp_path / "ws", workers=1)
    assert changed.ingested == ("src-a",)
    assert Workspace.open(tmp_path / "ws").recording("src-a").n_frames == 315


def test_parallel_ingest_gives_the_same_manifest(gopro_dir: Path, tmp_path: Path):
    ingest([gopro_dir], tmp_path / "one", workers=1)
    ingest([gopro_dir], tmp_path / "two", workers=2)

    def strip(ws: Workspace) -> list[dict]:
        return [
            {k: v for k, v in r.items() if k != "probe_seconds"} for r in ws.manifest["recordings"]
        ]

    assert strip(Workspace.open(tmp_path / "one")) == strip(Workspace.open(tmp_path / "two"))


@pytest.mark.parametrize(
    ("kind", "reason"), [("no_audio", "no audio track"), ("no_video", "no video track")]
)
def test_file_missing_a_track_fails_with_that_reason(tmp_path: Path, kind: str, reason: str):
    from maniwav_data.synth.broken import write_broken

    path = write_broken(tmp_path / "src" / f"{kind}.mp4", kind)
    summary = ingest([tmp_path / "src"], tmp_path / "ws", workers=1)
    ((rec_id, message),) = summary.failed
    assert rec_id == f"src-{kind}"
    assert message == f"{path}: {reason}"


def test_cli_reports_failures_in_one_line_and_exits_non_zero(mixed_folder: Path, tmp_path: Path):
    import subprocess
    import sys

    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "maniwav_cli",
            "ingest",
            str(mixed_folder),
            "-o",
            str(tmp_path / "ws"),
            "-q",
        ],
        capture_output=True,
        text=True,
    )
    assert result.returncode == 1  # some recordings failed, the others were ingested
    assert "Traceback" not in result.stderr
    lines = [line for line in result.stderr.splitlines() if "failed src-" in line]
    assert len(lines) == 3 and any("empty.mp4: file is empty" in line for line in lines)
    assert result.stderr.strip().splitlines()[-1].startswith("ERROR: ")
    # --debug shows the traceback of the closing error
    debug = subprocess.run(
        [sys.executable, "-m", "maniwav_cli", "--debug", "ingest", str(tmp_path / "missing")],
        capture_output=True,
        text=True,
    )
    assert debug.returncode == 2 and "Traceback" in debug.stderr
    plain = subprocess.run(
        [sys.executable, "-m", "maniwav_cli", "ingest", str(tmp_path / "missing")],
        capture_output=True,
        text=True,
    )
    assert plain.stderr.strip() == f"ERROR: {tmp_path / 'missing'}: no such file or folder"
