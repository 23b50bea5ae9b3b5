"""A recording is known by its content (issue 27 item 2): the same card ingested again as
a folder, as a glob of its files or from a moved copy is the same recordings, chapters
are joined by GoPro's naming and the camera's serial, and a missing chapter is said."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from maniwav_cli.app import main

from maniwav_data import Workspace, ingest
from maniwav_data.store.schema import validate
from maniwav_data.synth import RecordingSpec, write_chaptered_recording, write_recording


@pytest.fixture(scope="module")
def card(tmp_path_factory: pytest.TempPathFactory, gopro_dir: Path) -> Path:
    """A GoPro card folder: a generated capture in 2 chapters (GX010042, GX020042, one
    camera) and the two real clips under GoPro names of their own."""
    folder = tmp_path_factory.mktemp("card") / "100GOPRO"
    write_chaptered_recording(folder, RecordingSpec(duration_s=3.0, imu=False), 2, 42)
    shutil.copy(gopro_dir / "hero7.mp4", folder / "GX010051.MP4")
    shutil.copy(gopro_dir / "max-heromode.mp4", folder / "GX010052.MP4")
    return folder


def _shape(ws: Path) -> dict[str, list[str]]:
    """``{recording id: [source file names]}`` of the workspace."""
    return {
        r.recording_id: [Path(s).name for s in r.sources] for r in Workspace.open(ws).recordings()
    }


def test_folder_glob_and_moved_copy_are_the_same_recordings(card: Path, tmp_path: Path):
    ws = tmp_path / "ws"
    first = ingest([card], ws, workers=1)
    shape = _shape(ws)
    assert sorted(shape.values()) == [
        ["GX010042.MP4", "GX020042.MP4"],
        ["GX010051.MP4"],
        ["GX010052.MP4"],
    ]
    assert sorted(first.new) == sorted(shape)

    # the natural glob: one session, the chapters joined, nothing new
    files = sorted(card.glob("*.MP4"))
    again = ingest(files, ws, workers=1)
    assert _shape(ws) == shape and again.new == () and again.ingested == ()
    assert sorted(again.skipped) == sorted(shape)
    assert len(Workspace.open(ws).manifest["sessions"]) == 1

    # a moved copy: re-linked under the same ids, not ingested again
    moved = tmp_path / "backup" / "card-copy"
    shutil.move(str(card), str(moved))
    try:
        relinked = ingest([moved], ws, workers=1)
        assert _shape(ws) == shape and relinked.new == () and relinked.ingested == ()
        assert sorted(r for r, _, _ in relinked.moved) == sorted(shape)
        assert relinked.workspace == ws  # the summary names the workspace, not the copy
        w = Workspace.open(ws)
        assert all(Path(s).parent == moved for r in w.recordings() for s in r.sources)
        (session,) = w.manifest["sessions"]
        assert session["root"] == str(moved.resolve())  # the old root is gone: re-linked

        # a second copy while the first is still there: a duplicate, not a recording
        copy = tmp_path / "copy2"
        shutil.copytree(moved, copy)
        code = main(["ingest", str(copy), "-o", str(ws), "-j", "1"])
        assert code == 0 and _shape(ws) == shape
        assert len(Workspace.open(ws).manifest["sessions"]) == 1
    finally:
        shutil.move(str(moved), str(card))


def test_the_summary_says_new_unchanged_moved_duplicated(card: Path, tmp_path: Path, capsys):
    ws = tmp_path / "ws"
    assert main(["ingest", str(card), "-o", str(ws), "-j", "1", "-q"]) == 0
    copy = tmp_path / "copy"
    shutil.copytree(card, copy)
    assert main(["ingest", str(card), str(copy), "-o", str(ws), "-j", "1"]) == 0
    captured = capsys.readouterr()
    assert "0 ingested (0 new), 3 unchanged, 0 moved, 3 duplicated, 0 failed" in captured.out
    assert f"duplicated {copy / 'GX010051.MP4'}: the workspace has it already as" in captured.err
    assert main(["ingest", str(copy), "-o", str(ws), "-j", "1", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    validate(summary, "cli_summary")
    assert summary["result"]["new"] == [] and len(summary["result"]["duplicated"]) == 3
    assert {d["path"] for d in summary["result"]["duplicated"]} == {
        str(copy / n) for n in ("GX010042.MP4", "GX010051.MP4", "GX010052.MP4")
    }


def test_next_step_is_split_only_when_there_is_something_new(card: Path, tmp_path: Path, capsys):
    """After "0 new" ingest still ended with "next: maniwav split ws"."""
    ws = tmp_path / "ws"
    assert main(["ingest", str(card), "-o", str(ws), "-j", "1"]) == 0
    assert capsys.readouterr().out.splitlines()[-1] == f"next: maniwav split {ws}"
    # not split yet: nothing new, but split is still to do
    assert main(["ingest", str(card), "-o", str(ws), "-j", "1"]) == 0
    assert capsys.readouterr().out.splitlines()[-1] == f"next: maniwav split {ws}"
    assert main(["split", str(ws), "-q"]) == 0
    assert main(["ingest", str(card), "-o", str(ws), "-j", "1"]) == 0
    out = capsys.readouterr().out
    assert "(0 new), 3 unchanged" in out and "next:" not in out
    assert out.splitlines()[-1] == "the episodes are up to date: nothing new to split"
    assert main(["ingest", str(card), "-o", str(ws), "-j", "1", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["result"]["split_needed"] is False


def test_chapters_of_two_cameras_are_never_joined(gopro_dir: Path, tmp_path: Path):
    """The issue's case: GX010042 from a HERO7 (C3281...) and GX020042 from a MAX
    (C3353...) became one recording with only the first camera recorded."""
    folder = tmp_path / "100GOPRO"
    folder.mkdir()
    shutil.copy(gopro_dir / "hero7.mp4", folder / "GX010042.MP4")
    shutil.copy(gopro_dir / "max-heromode.mp4", folder / "GX020042.MP4")
    for source in ([folder], sorted(folder.glob("*.MP4"))):
        ws = tmp_path / f"ws{len(source)}"
        summary = ingest(source, ws, workers=1)
        recs = Workspace.open(ws).recordings()
        assert sorted([Path(s).name for s in r.sources] for r in recs) == [
            ["GX010042.MP4"],
            ["GX020042.MP4"],
        ]
        assert {r.raw["camera"]["serial"] for r in recs} == {"C3281324500963", "C3353424500199"}
        assert sorted(r.n_frames for r in recs) == [315, 352]
        # each named by its first chapter, as a single file is: not GX0042 beside GX020042
        assert {r.recording_id: Path(r.sources[0]).name for r in recs} == {
            "100GOPRO-GX010042": "GX010042.MP4",
            "100GOPRO-GX020042": "GX020042.MP4",
        }
        ((rid, note),) = [(r, w) for r, w in summary.warnings if "different cameras" in w]
        assert rid in {r.recording_id for r in recs}  # named by an id the workspace has
        assert "GX010042.MP4 from HERO7 Black serial C3281324500963" in note
        assert "GX020042.MP4 from GoPro Max serial C3353424500199" in note


def test_a_missing_chapter_is_a_warning_naming_it(tmp_path: Path, capsys):
    folder = tmp_path / "100GOPRO"
    paths, _ = write_chaptered_recording(folder, RecordingSpec(duration_s=4.5, imu=False), 3, 42)
    paths[1].unlink()  # GX020042.MP4
    code = main(["ingest", str(folder), "-o", str(tmp_path / "ws"), "-j", "1"])
    err = capsys.readouterr().err
    assert code == 0
    assert f"chapter GX020042.MP4 of GX0042 is missing in {folder.resolve()}" in err
    # not joined across the gap: GX03 would sit a chapter early on the clock
    assert sorted(_shape(tmp_path / "ws").values()) == [["GX010042.MP4"], ["GX030042.MP4"]]


def test_a_recording_changed_in_place_keeps_its_id_and_another_folder_a_new_one(
    gopro_dir: Path, tmp_path: Path
):
    ws = tmp_path / "ws"
    card_a, card_b = tmp_path / "a" / "100GOPRO", tmp_path / "b" / "100GOPRO"
    for card, clip in ((card_a, "hero7.mp4"), (card_b, "max-heromode.mp4")):
        card.mkdir(parents=True)
        shutil.copy(gopro_dir / clip, card / "GX010001.MP4")
    ingest([card_a], ws, workers=1)
    # another card with the same folder and file names is other recordings, not a rewrite
    summary = ingest([card_b], ws, workers=1)
    assert len(summary.new) == 1
    shape = _shape(ws)
    assert len(shape) == 2 and len(Workspace.open(ws).manifest["sessions"]) == 2
    # a file rewritten at its path is the same recording, ingested again
    write_recording(card_a / "GX010001.MP4", RecordingSpec(duration_s=1.5, imu=False))
    changed = ingest([card_a], ws, workers=1)
    assert changed.new == () and len(changed.ingested) == 1 and _shape(ws) == shape
