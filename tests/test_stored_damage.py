"""Damaged workspace stores: a missing or garbled zarr chunk is a one-line error naming the
store and the key (zarr itself would read it as zeros), never data; re-ingest rebuilds it
and the report has a check for it.

Each damage class is made by hand on a generated workspace (tests/_export_support.py):
a deleted chunk file, flipped bytes in one (caught by the chunk's crc32c), a truncated one,
a deleted array ``zarr.json``.
"""

from __future__ import annotations

import json
import re
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from _export_support import Generated, make_workspace
from maniwav_cli.app import main

from maniwav_data import Workspace, ingest
from maniwav_data.errors import StoredDataError


@pytest.fixture(scope="module")
def generated(tmp_path_factory: pytest.TempPathFactory) -> Generated:
    return make_workspace(tmp_path_factory.mktemp("damage"))


@pytest.fixture()
def damaged_copy(generated: Generated, tmp_path: Path) -> Callable[[str, str], Path]:
    """``damage(key, how)``: a copy of the workspace with the store file ``key`` damaged;
    returns the workspace folder."""

    def damage(key: str, how: str) -> Path:
        shutil.copytree(generated.root.parent / "src", tmp_path / "src")
        ws = tmp_path / "ws"
        shutil.copytree(generated.root, ws)
        target = ws / "recordings" / f"{generated.recording_id}.zarr" / key
        data = target.read_bytes()
        if how == "delete":
            target.unlink()
        elif how == "flip":
            mid = len(data) // 2
            flipped = bytes(b ^ 0xFF for b in data[mid : mid + 8])
            target.write_bytes(data[:mid] + flipped + data[mid + 8 :])
        elif how == "truncate":
            target.write_bytes(data[: len(data) // 2])
        else:
            raise ValueError(how)
        return ws

    return damage


def _sources(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def _one_error(capfd: pytest.CaptureFixture[str]) -> str:
    err = capfd.readouterr().err
    lines = [line for line in err.splitlines() if line.startswith("ERROR")]
    assert len(lines) == 1, err
    assert "Traceback" not in err and "internal error" not in err
    return lines[0]


@pytest.mark.parametrize(
    ("key", "how", "problem"),
    [
        ("audio/c/0/0", "delete", "chunk audio/c/0/0 is missing"),
        ("frame_time_s/c/0", "delete", "chunk frame_time_s/c/0 is missing"),
        ("audio/c/0/0", "flip", "chunk audio/c/0/0 cannot be decoded"),
        ("audio/c/0/0", "truncate", "chunk audio/c/0/0 cannot be decoded"),
        ("audio/zarr.json", "delete", "array audio is missing"),
    ],
)
def test_export_of_a_damaged_store_is_one_line_naming_store_and_key(
    damaged_copy: Callable[[str, str], Path],
    generated: Generated,
    tmp_path: Path,
    capfd: pytest.CaptureFixture[str],
    key: str,
    how: str,
    problem: str,
) -> None:
    ws = damaged_copy(key, how)
    before = _sources(tmp_path / "src")
    out = tmp_path / "out"
    code = main(["export", str(ws), "-f", "parquet", "-o", str(out), "-q"])
    assert code == StoredDataError.exit_code
    line = _one_error(capfd)
    assert f"{generated.recording_id}.zarr" in line and problem in line, line
    assert "maniwav ingest" in line  # says how to repair it
    assert not out.exists()  # nothing half-written that looks finished
    assert _sources(tmp_path / "src") == before


def test_every_reader_refuses_a_missing_chunk(
    damaged_copy: Callable[[str, str], Path], generated: Generated
) -> None:
    ws = Workspace.open(damaged_copy("audio/c/0/0", "delete"))
    rec = generated.recording_id
    for read in (
        lambda: ws.read_audio(rec, 0, 100),
        lambda: ws.audio(rec)[:10],
    ):
        with pytest.raises(StoredDataError, match=r"chunk audio/c/0/0 is missing"):
            read()
    # the arrays that are whole still read
    np.testing.assert_array_equal(ws.frame_times_s(rec), generated.truth.frame_time_s)


def test_telemetry_with_a_missing_chunk_is_refused(
    damaged_copy: Callable[[str, str], Path], generated: Generated
) -> None:
    ws = Workspace.open(damaged_copy("imu/GYRO/values/c/0/0", "delete"))
    with pytest.raises(StoredDataError, match=r"chunk imu/GYRO/values/c/0/0 is missing"):
        ws.imu(generated.recording_id)


def test_split_of_a_store_without_frame_times_fails_instead_of_a_short_episode(
    damaged_copy: Callable[[str, str], Path], capfd: pytest.CaptureFixture[str]
) -> None:
    ws = damaged_copy("frame_time_s/c/0", "delete")
    before = (ws / "episodes.parquet").read_bytes()
    assert main(["split", str(ws), "--by", "file"]) == StoredDataError.exit_code
    assert "chunk frame_time_s/c/0 is missing" in _one_error(capfd)
    assert (ws / "episodes.parquet").read_bytes() == before  # the old split is kept


def test_report_has_a_check_for_damaged_stores(
    damaged_copy: Callable[[str, str], Path],
    generated: Generated,
    tmp_path: Path,
    capfd: pytest.CaptureFixture[str],
) -> None:
    ws = damaged_copy("audio/c/0/0", "delete")
    out = tmp_path / "report"
    code = main(["report", str(ws), "-o", str(out), "-f", "json", "-q", "--fail-on", "error"])
    assert code != 0
    doc = json.loads((out / "report.json").read_text())
    (finding,) = [f for f in doc["findings"] if f["check"] == "store_damaged"]
    assert finding["severity"] == "error"
    assert finding["recording_id"] == generated.recording_id
    assert "chunk audio/c/0/0 is missing" in finding["message"]
    assert doc["counts"]["error"] >= 1
    assert "store_damaged" in {c["check"] for c in doc["checks"]}


def test_reingest_rebuilds_a_damaged_store(
    damaged_copy: Callable[[str, str], Path], generated: Generated, tmp_path: Path
) -> None:
    ws = damaged_copy("audio/c/0/0", "delete")
    intact = Workspace.open(generated.root).read_audio(generated.recording_id)
    src = generated.root.parent / "src"  # the sources the manifest names: unchanged
    before = _sources(src)
    summary = ingest([src], ws, workers=1)
    assert summary.rebuilt == (generated.recording_id,)
    assert summary.skipped == () and summary.failed == ()
    np.testing.assert_array_equal(Workspace.open(ws).read_audio(generated.recording_id), intact)
    # a second run finds it whole again
    assert ingest([src], ws, workers=1).skipped == (generated.recording_id,)
    assert _sources(src) == before


def test_stores_hold_every_chunk_even_when_it_is_all_zeros(tmp_path: Path) -> None:
    # zarr skips chunks equal to the fill value unless told otherwise: a silent stretch
    # would then be indistinguishable from a deleted chunk
    import zarr

    from maniwav_data.store.checked import WRITE_ALL_CHUNKS, checksummed, open_checked

    group = zarr.open_group(str(tmp_path / "s.zarr"), mode="w", zarr_format=3)
    group.create_array(
        "a", data=np.zeros(10, np.float32), chunks=(4,), compressors=checksummed(),
        config=WRITE_ALL_CHUNKS,
    )  # fmt: skip
    arr = open_checked(zarr.open_group(str(tmp_path / "s.zarr"), mode="r"), "a", tmp_path, "x")
    assert arr.array.nchunks_initialized == 3
    np.testing.assert_array_equal(arr[:], np.zeros(10, np.float32))


def test_a_garbled_episodes_table_is_one_line_naming_it(
    generated: Generated, tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    ws = tmp_path / "ws"
    shutil.copytree(generated.root, ws)
    table = ws / "episodes.parquet"
    data = table.read_bytes()
    table.write_bytes(data[:100] + bytes(50) + data[150:])  # a data page, not the footer
    code = main(["export", str(ws), "-f", "parquet", "-o", str(tmp_path / "out"), "-q"])
    assert code == StoredDataError.exit_code
    line = _one_error(capfd)
    assert f"{table}: the table cannot be decoded" in line, line
    assert not (tmp_path / "out").exists()
    # the report must not take a damaged table for "no split yet" and report recordings
    code = main(["report", str(ws), "-f", "json", "-o", str(tmp_path / "rep"), "-q"])
    assert code == StoredDataError.exit_code
    assert f"{table}: the table cannot be decoded" in _one_error(capfd)
    assert not (tmp_path / "rep").exists()


def test_augment_of_a_damaged_store_names_the_chunk_and_writes_nothing(
    damaged_copy: Callable[[str, str], Path], tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    from maniwav_data.synth.noise import write_robot_noise

    ws = damaged_copy("audio/c/0/0", "delete")
    noise = write_robot_noise(tmp_path / "noise", n_files=1, duration_s=0.5)
    code = main(
        ["augment", str(ws), "--robot-noise", str(noise), "--cache-dir", str(tmp_path / "c"),
         "-q"]
    )  # fmt: skip
    assert code != 0
    err = capfd.readouterr().err
    assert "chunk audio/c/0/0 is missing" in err and "Traceback" not in err, err
    assert not (ws / "augment").exists()


@pytest.fixture(scope="module")
def two_recordings(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[str]]:
    """A workspace of two recordings (different audio) in chunks of 0.5 s."""
    from dataclasses import replace

    from _export_support import SPEC

    from maniwav_data.ingestion import IngestConfig
    from maniwav_data.synth import write_recording

    root = tmp_path_factory.mktemp("bound")
    for i in range(2):
        write_recording(root / "src" / f"GX01000{i + 1}.MP4", replace(SPEC, seed=11 + i))
    summary = ingest(
        [root / "src"], root / "ws", workers=1, config=IngestConfig(audio_chunk_samples=24_000)
    )
    assert not summary.failed
    from maniwav_data.split import split_workspace

    split_workspace(root / "ws", "file")
    return root / "ws", sorted(r.recording_id for r in Workspace.open(root / "ws").recordings())


@pytest.mark.parametrize(
    ("copy", "problem"),
    [
        # another recording's chunk, same array and position: valid, and not ours
        (("B", "audio/c/0/0", "audio/c/0/0"), "chunk audio/c/0/0 is not the chunk written there"),
        # the same recording's chunk from another position
        (("A", "audio/c/1/0", "audio/c/0/0"), "chunk audio/c/0/0 is not the chunk written there"),
        # another array's chunk (the same length: one chunk of frame times)
        (("A", "frame_pts/c/0", "frame_time_s/c/0"), "chunk frame_time_s/c/0 is not the chunk"),
        # a whole array, table and all, from the other recording
        (("B", "frame_time_s", "frame_time_s"), "chunk frame_time_s/c/0 is not the chunk"),
        # the last audio chunk (a padded part-chunk: other bytes, other length) in place of one
        (
            ("A", "audio/c/7/0", "audio/c/0/0"),
            r"audio/c/0/0 is not the chunk written there \(\d+ bytes where \d+ were written",
        ),
    ],
    ids=["other-recording", "other-position", "other-array", "whole-array", "other-length"],
)
def test_a_valid_chunk_that_is_not_the_one_written_there_is_refused(
    two_recordings: tuple[Path, list[str]],
    tmp_path: Path,
    capfd: pytest.CaptureFixture[str],
    copy: tuple[str, str, str],
    problem: str,
) -> None:
    source, (rec_a, rec_b) = two_recordings
    ws = tmp_path / "ws"
    shutil.copytree(source, ws)
    stores = {"A": ws / "recordings" / f"{rec_a}.zarr", "B": ws / "recordings" / f"{rec_b}.zarr"}
    which, src_key, dst_key = copy
    src, dst = stores[which] / src_key, stores["A"] / dst_key
    if src.is_dir():
        shutil.rmtree(dst)
        shutil.copytree(src, dst)
    else:
        assert src.read_bytes() != dst.read_bytes()
        shutil.copyfile(src, dst)
    array = dst_key.split("/c/")[0]
    with pytest.raises(StoredDataError, match=problem) as err:
        Workspace.open(ws).array(rec_a, array)[:]
    assert err.value.path == str(stores["A"]) and "maniwav ingest --force" in err.value.message
    code = main(["export", str(ws), "-f", "parquet", "-o", str(tmp_path / "out"), "-q"])
    assert code == StoredDataError.exit_code
    assert re.search(problem, _one_error(capfd))


def test_a_store_written_before_chunks_were_bound_is_read_as_before(
    two_recordings: tuple[Path, list[str]], tmp_path: Path
) -> None:
    source, (rec_a, _) = two_recordings
    ws = tmp_path / "ws"
    shutil.copytree(source, ws)
    intact = Workspace.open(ws).read_audio(rec_a)
    for meta in (ws / "recordings" / f"{rec_a}.zarr").rglob("zarr.json"):
        doc = json.loads(meta.read_text())
        doc["attributes"].pop("chunk_binding", None)
        doc["attributes"].pop("chunk_crc32c", None)
        meta.write_text(json.dumps(doc))
    np.testing.assert_array_equal(Workspace.open(ws).read_audio(rec_a), intact)
