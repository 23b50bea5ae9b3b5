"""A full disk, for real: every stage and export format run on a small filesystem filled
to leave a fraction of what the run writes, over an earlier good result (``--force``).

Each must exit with the disk-full error and its exit code (export: 6, as docs/cli.md says;
the others StorageError's 1), one line naming the path as the user will find it (never a
hidden temporary), and keep the earlier result byte for byte, with no temporaries left.
The filesystem is a size-limited tmpfs (maniwav_data.synth.hostile.small_fs): mounting it
needs root, so elsewhere these tests are skipped and tests/test_writing_safety.py's RLIMIT_FSIZE and
ENOSPC cases remain.
"""

from __future__ import annotations

import json
import re
import shutil
from collections.abc import Iterator
from pathlib import Path

import pytest
from _export_support import Generated, make_workspace
from maniwav_cli.app import main

from maniwav_data.errors import ExportError, StorageError
from maniwav_data.synth.hostile import SmallFs, small_fs

# fractions of the earlier result's size left free: the new run stops at a different
# writer each time (video, audio, images, tables, the report's pages)
LEFT = (0.05, 0.2, 0.3, 0.6)


@pytest.fixture(scope="module")
def generated(tmp_path_factory: pytest.TempPathFactory) -> Generated:
    return make_workspace(tmp_path_factory.mktemp("diskfull"))


@pytest.fixture()
def fs(tmp_path: Path) -> Iterator[SmallFs]:
    with small_fs(tmp_path / "fs") as mounted:
        if mounted is None:
            pytest.skip("needs root to mount a size-limited tmpfs")
        yield mounted


def _tree(root: Path) -> dict[str, bytes]:
    if root.is_file():
        return {"": root.read_bytes()}
    return {
        p.relative_to(root).as_posix(): p.read_bytes()
        for p in sorted(root.rglob("*"))
        if p.is_file() and p.name != ".maniwav.lock"
    }


def _size(root: Path) -> int:
    return sum(len(v) for v in _tree(root).values())


_TEMPORARY = re.compile(r"\.(tmp|old|shard)-\d+")  # store/atomic.py's, lerobot's scratch


def _hidden(root: Path) -> list[str]:
    """Our temporaries left under ``root``."""
    return sorted(p.name for p in root.rglob(".*") if _TEMPORARY.search(p.name))


def _disk_full_line(capfd: pytest.CaptureFixture[str], where: Path) -> str:
    err = capfd.readouterr().err
    lines = [line for line in err.splitlines() if line.startswith("ERROR")]
    assert len(lines) == 1 and "Traceback" not in err and "internal error" not in err, err
    line = lines[0]
    assert "disk full" in line and str(where) in line, line
    assert ".tmp-" not in line and ".shard-" not in line, line  # not our temporaries
    return line


def _records(ws: Path) -> list[dict]:
    """The manifest's recordings (a run that kept them all still notes when it ran)."""
    return json.loads((ws / "manifest.json").read_text())["recordings"]


def _on_fs(fs: SmallFs, generated: Generated) -> Path:
    ws = fs.root / "ws"
    shutil.copytree(generated.root, ws)
    return ws


def _each_level(
    fs: SmallFs, good: Path, args: list[str], code: int, capfd: pytest.CaptureFixture[str]
) -> list[str]:
    """Run ``args`` with each fraction of ``good``'s size left free; check the failure."""
    before = _tree(good)
    size = _size(good)
    lines = []
    for frac in LEFT:
        fs.leave(int(size * frac))
        try:
            got = main(args)
        finally:
            fs.empty()
        assert got == code, (frac, capfd.readouterr().err)
        lines.append(_disk_full_line(capfd, good))
        assert _tree(good) == before, frac  # nothing good replaced
        assert _hidden(fs.root) == [], frac  # no temporaries left
    return lines


def test_report_on_a_full_disk_fails_and_keeps_the_earlier_report(
    fs: SmallFs, generated: Generated, capfd: pytest.CaptureFixture[str]
) -> None:
    ws = _on_fs(fs, generated)
    out = fs.root / "report"
    assert main(["report", str(ws), "-o", str(out), "-q"]) == 0
    capfd.readouterr()
    args = ["report", str(ws), "-o", str(out), "-q"]
    _each_level(fs, out, args, StorageError.exit_code, capfd)


@pytest.mark.parametrize("fmt", ["parquet", "umi-zarr", "lerobot", "mcap"])
def test_export_on_a_full_disk_exits_6_and_keeps_the_earlier_export(
    fs: SmallFs, generated: Generated, capfd: pytest.CaptureFixture[str], fmt: str
) -> None:
    ws = _on_fs(fs, generated)
    out = fs.root / "out" / f"dataset-{fmt}"
    assert main(["export", str(ws), "-f", fmt, "-o", str(out), "-q"]) == 0
    capfd.readouterr()
    args = ["export", str(ws), "-f", fmt, "-o", str(out), "--force", "-q"]
    lines = _each_level(fs, out, args, ExportError.exit_code, capfd)
    if fmt == "lerobot":  # its WAVs, written by libsndfile, fail as the rest
        assert any("libsndfile" in line for line in lines), lines


def test_augment_on_a_full_disk_keeps_the_earlier_run_and_names_no_temporary(
    fs: SmallFs, generated: Generated, capfd: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    from maniwav_data.synth.noise import write_esc50_like

    ws = _on_fs(fs, generated)
    esc50 = write_esc50_like(tmp_path / "esc50", clips_per_class=1)
    base = ["augment", str(ws), "--esc50", str(esc50), "--copies", "2", "-j", "1", "-q"]
    base += ["--cache-dir", str(tmp_path / "cache")]
    assert main(base) == 0
    capfd.readouterr()
    _each_level(fs, ws / "augment", [*base, "--force"], StorageError.exit_code, capfd)


def test_ingest_and_split_on_a_full_disk_keep_the_workspace(
    fs: SmallFs, generated: Generated, capfd: pytest.CaptureFixture[str]
) -> None:
    ws = _on_fs(fs, generated)
    src = generated.root.parent / "src"
    stores = ws / "recordings"
    before = _tree(stores), _records(ws)
    for frac in LEFT:
        fs.leave(int(_size(stores) * frac))
        try:
            code = main(["ingest", str(src), "-o", str(ws), "--force", "-q", "-j", "1"])
        finally:
            fs.empty()
        assert code != 0
        err = capfd.readouterr().err
        assert "disk full" in err and "kept the earlier ingest" in err and "Traceback" not in err
        assert (_tree(stores), _records(ws)) == before
        assert _hidden(fs.root) == []
    tables = {p.name: p.read_bytes() for p in ws.glob("episode*.parquet")}
    fs.leave(100)
    try:
        code = main(["split", str(ws), "--by", "file", "-q"])
    finally:
        fs.empty()
    assert code == StorageError.exit_code
    _disk_full_line(capfd, ws)
    assert {p.name: p.read_bytes() for p in ws.glob("episode*.parquet")} == tables


@pytest.mark.parametrize("fmt", ["parquet", "umi-zarr", "lerobot", "mcap"])
def test_a_first_export_on_a_full_disk_exits_6_and_leaves_nothing(
    fs: SmallFs, generated: Generated, capfd: pytest.CaptureFixture[str], fmt: str
) -> None:
    ws = _on_fs(fs, generated)
    out = fs.root / "out" / f"dataset-{fmt}"
    out.parent.mkdir()
    fs.leave(4 << 10)  # less than any format writes
    try:
        code = main(["export", str(ws), "-f", fmt, "-o", str(out), "-q"])  # no --force
    finally:
        fs.empty()
    assert code == ExportError.exit_code
    _disk_full_line(capfd, out.parent)
    assert list(out.parent.iterdir()) == []  # no output, no temporaries


def test_detect_tags_on_a_full_disk_fails_that_recording_and_says_so(
    fs: SmallFs, generated: Generated, capfd: pytest.CaptureFixture[str]
) -> None:
    ws = _on_fs(fs, generated)
    fs.leave(0)
    try:
        code = main(["detect-tags", str(ws), "-j", "1", "-q"])
    finally:
        fs.empty()
    assert code == 1
    err = capfd.readouterr().err
    assert f"failed {generated.recording_id}: " in err and "disk full" in err, err
    assert "Traceback" not in err and _hidden(fs.root) == []
