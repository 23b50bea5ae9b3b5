"""Manifests that pass the schema but cannot be used, and names too long for a file
system: one-line errors naming the manifest (exit 3), or ids cut to fit."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from maniwav_data import Workspace, ingest
from maniwav_data.errors import SchemaError
from maniwav_data.ingestion.discover import MAX_ID_CHARS


@pytest.fixture(scope="module")
def good(gopro_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("sem")
    (root / "src").mkdir()
    shutil.copy(gopro_dir / "hero7.mp4", root / "src" / "a.mp4")
    assert not ingest([root / "src"], root / "ws", workers=1).failed
    return root / "ws"


def _damaged(good: Path, tmp_path: Path, edit: Any) -> Path:
    ws = tmp_path / "ws"
    shutil.copytree(good, ws)
    manifest = json.loads((ws / "manifest.json").read_text())
    edit(manifest["recordings"][0])
    (ws / "manifest.json").write_text(json.dumps(manifest))
    return ws


def _set(part: str, key: str, value: Any) -> Any:
    return lambda r: r[part].__setitem__(key, value)


@pytest.mark.parametrize(
    ("edit", "reason"),
    [
        (_set("video", "frame_rate", "0/1"), "video frame_rate '0/1' is not a positive fraction"),
        (_set("video", "frame_rate", "30000/0"), "video frame_rate '30000/0' is not a positive"),
        (_set("video", "time_base", "1/0"), "video time_base '1/0' is not a positive fraction"),
        (lambda r: r.pop("video"), "is ok but has no video record"),
        (_set("container", "chapter_frame_counts", [5]), "do not add up to the frame count"),
        (_set("container", "chapter_pts_offsets", [0, 0]), "has 2 entries for 1 sources"),
    ],
)
def test_a_manifest_that_passes_the_schema_but_cannot_be_used_is_refused(
    good: Path, tmp_path: Path, edit: Any, reason: str
):
    ws = _damaged(good, tmp_path, edit)
    with pytest.raises(SchemaError) as err:
        Workspace.open(ws)
    assert err.value.path == str(ws / "manifest.json")
    assert err.value.message.startswith("recording 'src-a': ") and reason in err.value.message


def test_the_cli_names_the_manifest_and_exits_3_not_70(good: Path, tmp_path: Path):
    ws = _damaged(good, tmp_path, _set("video", "frame_rate", "0/1"))
    result = subprocess.run(
        [sys.executable, "-m", "maniwav_cli", "split", str(ws)], capture_output=True, text=True
    )
    assert result.returncode == 3
    assert result.stderr.strip() == (
        f"ERROR: {ws / 'manifest.json'}: recording 'src-a': video frame_rate '0/1' is not a "
        "positive fraction"
    )


def test_a_250_character_file_name_gets_an_id_that_fits_every_derived_name(
    gopro_dir: Path, tmp_path: Path
):
    from maniwav_data.split import split_workspace

    name = "x" * 246 + ".mp4"
    (tmp_path / "src").mkdir()
    shutil.copy(gopro_dir / "hero7.mp4", tmp_path / "src" / name)
    summary = ingest([tmp_path / "src"], tmp_path / "ws", workers=1)
    assert not summary.failed
    (rid,) = summary.ingested
    assert len(rid) == MAX_ID_CHARS and rid.startswith("src-xxx")
    (episode,) = split_workspace(tmp_path / "ws", "file").episodes
    assert episode.recording_id == rid and len(episode.episode_id) < 200
    again = ingest([tmp_path / "src"], tmp_path / "ws", workers=1)
    assert again.skipped == (rid,)  # the same id on every run
