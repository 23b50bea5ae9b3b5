"""The README's first command: `maniwav demo` runs every stage on generated data."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from maniwav_data import Workspace
from maniwav_data.store.schema import read_json


def test_demo_runs_every_stage_and_says_where_results_are(tmp_path: Path):
    out = tmp_path / "demo"
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "maniwav_cli",
            "demo",
            "-o",
            str(out),
            "--demos",
            "1",
            "--duration",
            "4",
        ],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert result.returncode == 0, result.stderr
    text = result.stdout + result.stderr
    for stage in ("workspace", "calibration", "episodes", "augment", "export umi-zarr", "report"):
        assert stage in text
    ws = Workspace.open(out / "workspace")
    assert {r.role for r in ws.recordings()} == {"mapping", "gripper_calibration", "demo"}
    assert not ws.failed()
    calibration = read_json(out / "workspace" / "calibration.json", "calibration")
    assert calibration["audio_video_offset_s"] == pytest.approx(0.06, abs=0.5 / 59.94)
    assert len(Workspace.open(out / "workspace").episodes()) == 1
    # the exports are where `maniwav export` writes by default
    for name in ("dataset.zarr.zip", "lerobot/meta/info.json", "mcap", "tables"):
        assert (out / "workspace" / "export" / name).exists(), name
    assert list((out / "workspace" / "export" / "mcap").glob("*.mcap"))  # one per episode
    # the listing is the result: on stdout, in English counts
    assert "export mcap" in result.stdout and " x 1 copy," in result.stdout
    assert re.search(r"\b(0|[2-9]) (error|warning)\b|\b1 copies\b", result.stdout) is None
    assert (out / "workspace" / "report" / "index.html").is_file()
    assert str(out / "workspace" / "report" / "index.html") in text.replace("\n", "")


def test_demo_refuses_to_replace_a_folder_without_force(tmp_path: Path):
    (tmp_path / "mine").mkdir()
    result = subprocess.run(
        [sys.executable, "-m", "maniwav_cli", "demo", "-o", str(tmp_path / "mine")],
        capture_output=True,
        text=True,
    )
    assert result.returncode == 2
    assert result.stderr.strip() == f"ERROR: {tmp_path / 'mine'} exists; pass --force to replace it"
    (tmp_path / "mine" / "thesis.tex").write_text("my work")
    forced = subprocess.run(
        [sys.executable, "-m", "maniwav_cli", "demo", "-o", str(tmp_path / "mine"), "--force"],
        capture_output=True,
        text=True,
    )
    assert forced.returncode == 2 and "is not a demo folder" in forced.stderr
    assert (tmp_path / "mine" / "thesis.tex").read_text() == "my work"


def test_demo_run_twice_replaces_its_default_folder(tmp_path: Path):
    """docs/demo.md: the default folder is replaced on every run (it failed the second
    time with "exists; pass --force"); a folder of the user's own there is still kept."""
    command = [sys.executable, "-m", "maniwav_cli", "demo", "--demos", "1", "--duration", "4"]
    for _ in range(2):
        run = subprocess.run([*command, "-j", "1"], cwd=tmp_path, capture_output=True, text=True)
        assert run.returncode == 0, run.stderr
        assert (tmp_path / "maniwav-demo" / "workspace" / "report" / "index.html").is_file()
    ws = Workspace.open(tmp_path / "maniwav-demo" / "workspace")
    assert len(ws.episodes()) == 1
    mine = tmp_path / "other"
    mine.mkdir()
    (mine / "maniwav-demo").mkdir()
    (mine / "maniwav-demo" / "thesis.tex").write_text("my work")
    refused = subprocess.run(command, cwd=mine, capture_output=True, text=True)
    assert refused.returncode == 2 and "is not a demo folder" in refused.stderr
    assert (mine / "maniwav-demo" / "thesis.tex").read_text() == "my work"
