"""Writing safely: a replace never loses the old result, a full disk is a one-line error
naming the path, one writer per workspace, files get the umask's mode, leftovers of killed
runs are removed and pool workers die with their parent.

A full disk is simulated two ways, both without a tmpfs:
* ``RLIMIT_FSIZE`` (with ``SIGXFSZ`` ignored): the kernel itself refuses every write past
  the limit with ``EFBIG``, in whatever library writes (zarr, pyarrow, mcap, matplotlib);
* ``ENOSPC`` raised where the bytes go: zarr's ``LocalStore.set`` (chunks) and ``os.fsync``
  of an atomic write (the point where a full disk shows for buffered writes).
"""

from __future__ import annotations

import errno
import json
import os
import resource
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
import zarr
from _export_support import SPEC, Generated, make_workspace
from maniwav_cli.app import main

from maniwav_data import IngestConfig, Workspace, ingest
from maniwav_data.errors import ExportError, StorageError, WorkspaceError
from maniwav_data.store.atomic import (
    atomic_path,
    remove_stale_temporaries,
    temporary_name,
    write_json_atomic,
)
from maniwav_data.synth import write_recording


@pytest.fixture(scope="module")
def generated(tmp_path_factory: pytest.TempPathFactory) -> Generated:
    return make_workspace(tmp_path_factory.mktemp("writing"))


@pytest.fixture()
def ws_copy(generated: Generated, tmp_path: Path) -> Path:
    ws = tmp_path / "ws"
    shutil.copytree(generated.root, ws)
    return ws


@pytest.fixture(scope="module")
def two_sources(tmp_path_factory: pytest.TempPathFactory) -> Path:
    src = tmp_path_factory.mktemp("two") / "src"
    for i in (1, 2):
        write_recording(src / f"GX01000{i}.MP4", SPEC.__class__(duration_s=1.0, seed=i))
    return src


@contextmanager
def file_size_limit(limit_bytes: int) -> Iterator[None]:
    """Every write past ``limit_bytes`` of a file fails with EFBIG, as on a full disk."""
    old = resource.getrlimit(resource.RLIMIT_FSIZE)
    handler = signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, old[1]))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, old)
        signal.signal(signal.SIGXFSZ, handler)


def _hidden(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.rglob(".*") if p.name != ".maniwav.lock")


def _stores(ws: Path) -> dict[str, bytes]:
    root = ws / "recordings"
    return {str(p.relative_to(root)): p.read_bytes() for p in root.rglob("*") if p.is_file()}


def _error_line(capfd: pytest.CaptureFixture[str]) -> str:
    err = capfd.readouterr().err
    lines = [line for line in err.splitlines() if line.startswith("ERROR")]
    assert len(lines) == 1 and "Traceback" not in err and "internal error" not in err, err
    return lines[0]


# ---- item 2: --force keeps the good stores --------------------------------------------


def test_ingest_force_on_a_full_disk_keeps_the_good_stores(
    two_sources: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    ws = tmp_path / "ws"
    assert not ingest([two_sources], ws, workers=1).failed
    before = _stores(ws)
    intact = {r.recording_id: Workspace.open(ws).read_audio(r.recording_id) for r in
              Workspace.open(ws).recordings()}  # fmt: skip

    async def no_space(self: object, key: str, value: object) -> None:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), f"{self}/{key}")

    monkeypatch.setattr(zarr.storage.LocalStore, "set", no_space)
    summary = ingest([two_sources], ws, workers=1, config=IngestConfig(force=True))
    monkeypatch.undo()

    assert sorted(summary.kept) == sorted(intact)
    reasons = dict(summary.failed)
    assert set(reasons) == set(intact)
    for reason in reasons.values():
        assert "disk full" in reason and "kept the earlier ingest" in reason, reason
        assert "\n" not in reason
    after = Workspace.open(ws)
    assert {r.recording_id for r in after.recordings()} == set(intact)  # 2 ok, still
    assert _stores(ws) == before
    for rid, audio in intact.items():
        np.testing.assert_array_equal(after.read_audio(rid), audio)
    assert _hidden(ws) == []  # no half-built store left behind


def test_ingest_force_past_the_file_size_limit_keeps_the_good_stores(
    two_sources: Path, tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    ws = tmp_path / "ws"
    assert not ingest([two_sources], ws, workers=1).failed
    before = _stores(ws), (ws / "manifest.json").read_bytes()
    with file_size_limit(4096):  # the audio chunks, and the manifest, do not fit
        code = main(["ingest", str(two_sources), "-o", str(ws), "--force", "-q", "-j", "1"])
    assert code != 0
    capfd.readouterr()
    assert (_stores(ws), (ws / "manifest.json").read_bytes()) == before
    assert len(Workspace.open(ws).recordings()) == 2
    assert _hidden(ws) == []


# ---- item 8: a full disk in every writer is one line naming the path --------------------


@pytest.mark.parametrize("fmt", ["parquet", "umi-zarr", "lerobot", "mcap"])
def test_export_on_a_full_disk_is_one_line_naming_the_output(
    ws_copy: Path, tmp_path: Path, capfd: pytest.CaptureFixture[str], fmt: str
) -> None:
    out = tmp_path / "out" / "dataset"
    out.parent.mkdir()
    with file_size_limit(4096):
        code = main(["export", str(ws_copy), "-f", fmt, "-o", str(out), "-q"])
    assert code == ExportError.exit_code  # docs/cli.md's export code, also for a full disk
    line = _error_line(capfd)
    assert str(out.parent) in line and "cannot write" in line, line
    assert list(out.parent.iterdir()) == []  # no output, no temporaries


def test_report_on_a_full_disk_is_one_line_naming_the_report(
    ws_copy: Path, tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "report"
    with file_size_limit(4096):
        code = main(["report", str(ws_copy), "-o", str(out), "-f", "json", "-q"])
    assert code == StorageError.exit_code
    assert str(out) in _error_line(capfd)
    assert not out.exists() and _hidden(tmp_path) == []


def test_json_documents_on_a_full_disk_keep_the_old_file(
    ws_copy: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    manifest = ws_copy / "manifest.json"
    before = manifest.read_bytes()

    def no_space(fd: int) -> None:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "fsync", no_space)
    with pytest.raises(StorageError, match=r"disk full") as info:
        write_json_atomic(manifest, {"a": 1})
    assert info.value.path == str(manifest)
    assert manifest.read_bytes() == before and _hidden(ws_copy) == []


def test_calibrate_on_a_full_disk_is_one_line(
    ws_copy: Path,
    tmp_path: Path,
    capfd: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    out = tmp_path / "cal" / "calibration.json"

    def no_space(fd: int) -> None:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "fsync", no_space)
    code = main(
        ["calibrate-latency", str(ws_copy), "-o", str(out), "--no-plot", "-q", "--min-taps", "2"]
    )
    assert code == StorageError.exit_code
    line = _error_line(capfd)
    assert str(out) in line and "disk full" in line, line
    assert not out.exists()


def test_an_unwritable_cache_dir_is_one_line_naming_it(tmp_path: Path) -> None:
    from maniwav_data.augment.noise_bank import load_folder_bank
    from maniwav_data.synth.noise import write_robot_noise

    noise = write_robot_noise(tmp_path / "noise", n_files=1, duration_s=0.5)
    blocker = tmp_path / "cache"
    blocker.write_text("a file where the cache folder should be")
    with pytest.raises(StorageError, match="cannot") as info:
        load_folder_bank(noise, 48000, "mono", False, blocker)
    assert str(blocker) in info.value.one_line()
    assert "\n" not in info.value.one_line()


# ---- item 3: one writer per workspace --------------------------------------------------


def test_a_second_writer_is_refused_with_a_clear_message(
    ws_copy: Path, generated: Generated, capfd: pytest.CaptureFixture[str]
) -> None:
    before = (ws_copy / "manifest.json").read_bytes()
    with Workspace.open(ws_copy).lock("ingest"):
        code = main(["ingest", str(generated.root.parent / "src"), "-o", str(ws_copy), "-q"])
        assert code == WorkspaceError.exit_code
        line = _error_line(capfd)
        assert "another maniwav stage is writing this workspace" in line
        assert f"ingest, pid {os.getpid()}" in line
        assert main(["split", str(ws_copy), "--by", "file"]) == WorkspaceError.exit_code
        assert "another maniwav stage" in _error_line(capfd)
    assert (ws_copy / "manifest.json").read_bytes() == before
    # released: the next writer goes ahead
    assert main(["split", str(ws_copy), "--by", "file"]) == 0


def test_two_ingests_at_once_are_both_recorded_or_one_is_refused(
    two_sources: Path, tmp_path: Path
) -> None:
    ws = tmp_path / "ws"
    srcs = []
    for i, mp4 in enumerate(sorted(two_sources.iterdir())):
        srcs.append(tmp_path / f"s{i}")
        srcs[-1].mkdir()
        shutil.copy(mp4, srcs[-1] / mp4.name)
    procs = [
        subprocess.Popen(
            [sys.executable, "-m", "maniwav_cli", "ingest", str(s), "-o", str(ws), "-q"],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for s in srcs
    ]
    results = [(p.wait(timeout=120), p.stderr.read() if p.stderr else "") for p in procs]
    recorded = {r["recording_id"] for r in json.loads((ws / "manifest.json").read_text())["recordings"]}  # fmt: skip
    for (code, err), s in zip(results, srcs, strict=True):
        rid = f"{s.name}-{next(s.iterdir()).stem}"
        if code == 0:
            assert rid in recorded, (rid, recorded)
        else:
            assert code == WorkspaceError.exit_code, err
            assert "another maniwav stage is writing this workspace" in err
    assert any(code == 0 for code, _ in results)


# ---- item 10: the umask's mode ------------------------------------------------------


def test_written_files_get_the_mode_the_umask_gives(ws_copy: Path, tmp_path: Path) -> None:
    old = os.umask(0o022)
    try:
        write_json_atomic(
            ws_copy / "manifest.json", json.loads((ws_copy / "manifest.json").read_text())
        )
        out = tmp_path / "lerobot"
        assert main(["export", str(ws_copy), "-f", "lerobot", "-o", str(out), "-q"]) == 0
        report = tmp_path / "report"
        assert main(["report", str(ws_copy), "-o", str(report), "-f", "json", "-q"]) == 0
        files = [
            ws_copy / "manifest.json",
            out / "meta" / "info.json",
            out / "meta" / "stats.json",
            out / "export_info.json",
            report / "report.json",
        ]
        os.umask(0o027)
        write_json_atomic(tmp_path / "strict.json", {})
    finally:
        os.umask(old)
    for f in files:
        assert f.stat().st_mode & 0o777 == 0o644, f
    assert (tmp_path / "strict.json").stat().st_mode & 0o777 == 0o640


# ---- item 11: leftovers of killed runs, orphaned workers -----------------------------


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_temporaries_of_killed_runs_are_removed_by_the_next_write(tmp_path: Path) -> None:
    target = tmp_path / "dataset"
    dead = _dead_pid()
    stale_dir = tmp_path / f".dataset.tmp-{dead}-0123abcd"
    (stale_dir / "chunk").mkdir(parents=True)
    stale_shard = tmp_path / f".dataset.shard-{dead}-xy_12345"
    stale_shard.mkdir()
    stale_file = tmp_path / f".manifest.json.tmp-{dead}-deadbeef"
    stale_file.write_text("half")
    live = tmp_path / temporary_name("dataset")  # this process: a write in progress
    live.mkdir()
    other = tmp_path / ".dataset.notes"  # not ours
    other.write_text("keep")
    with atomic_path(target) as tmp:
        tmp.mkdir()
    write_json_atomic(tmp_path / "manifest.json", {})
    assert not stale_dir.exists() and not stale_shard.exists() and not stale_file.exists()
    assert live.exists() and other.exists() and target.is_dir()


def test_a_swap_cut_off_between_its_renames_is_put_back(tmp_path: Path) -> None:
    target = tmp_path / "store.zarr"
    old = tmp_path / f".store.zarr.old-{_dead_pid()}-0123abcd"
    old.mkdir()
    (old / "zarr.json").write_text("{}")  # the complete old store, target renamed away
    write_json_atomic(tmp_path / "store.zarr.json", {})  # another target: not touched
    assert old.exists()
    assert remove_stale_temporaries(target) == []  # put back, not removed
    assert (target / "zarr.json").read_text() == "{}" and not old.exists()


def test_pool_workers_exit_when_their_parent_is_killed(tmp_path: Path) -> None:
    pids = tmp_path / "pids"
    pids.mkdir()
    script = textwrap.dedent(
        f"""
        import sys
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        from _pool_tasks import record_pid_and_sleep
        from maniwav_data.execution.executor import LocalExecutor
        tasks = [(str(i), ({str(pids)!r},)) for i in range(2)]
        for _ in LocalExecutor(2).map_unordered(record_pid_and_sleep, tasks):
            pass
        """
    )
    parent = subprocess.Popen([sys.executable, "-c", script])
    try:
        deadline = time.monotonic() + 90
        while len(list(pids.iterdir())) < 2:
            assert time.monotonic() < deadline, "workers did not start"
            assert parent.poll() is None
            time.sleep(0.2)
        workers = [int(p.name) for p in pids.iterdir()]
        parent.send_signal(signal.SIGKILL)
        parent.wait()
        deadline = time.monotonic() + 10
        while any(_alive(pid) for pid in workers):
            assert time.monotonic() < deadline, "workers outlived their parent"
            time.sleep(0.1)
    finally:
        if parent.poll() is None:
            parent.kill()


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie (exited, not yet reaped by init) counts as gone
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split(") ")[1][0] != "Z"
    except OSError:
        return False


def test_a_rerun_of_ingest_removes_leftovers_of_a_killed_one(
    ws_copy: Path, generated: Generated
) -> None:
    dead = _dead_pid()
    leftovers = [
        ws_copy / "recordings" / f".{generated.recording_id}.zarr.tmp-{dead}-0123abcd",
        ws_copy / "recordings" / f".src-other.zarr.tmp-{dead}-0123abcd",  # not in this run
        ws_copy / f".manifest.json.tmp-{dead}-0123abcd",
    ]
    for p in leftovers:
        p.mkdir()
        (p / "chunk").write_bytes(bytes(1000))
    summary = ingest([generated.root.parent / "src"], ws_copy, workers=1)
    assert summary.skipped == (generated.recording_id,)  # nothing redone, still swept
    assert _hidden(ws_copy) == []


def test_a_split_on_a_full_disk_keeps_the_old_episodes_and_poses(
    ws_copy: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    before = {p.name: p.read_bytes() for p in ws_copy.glob("episode*.parquet")}
    assert set(before) == {"episodes.parquet", "episode_poses.parquet"}
    with file_size_limit(512):  # the new table does not fit
        code = main(["split", str(ws_copy), "--by", "file"])  # a split without poses
    assert code == StorageError.exit_code
    assert "episodes.parquet" in _error_line(capfd)
    assert {p.name: p.read_bytes() for p in ws_copy.glob("episode*.parquet")} == before
    assert _hidden(ws_copy) == []
