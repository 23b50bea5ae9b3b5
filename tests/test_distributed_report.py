"""``maniwav report --executor dask``: the recording and episode tasks on a Dask LocalCluster
(2 worker processes on 127.0.0.1) give the same report, file for file, as the local
executor, and a recording whose task fails on a worker is one line, as locally, while
the rest of the report is written."""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("distributed")

from _distributed import assert_same_report, local_cluster, s3_server

from maniwav_data import Workspace, ingest
from maniwav_data.errors import QualityCheckError
from maniwav_data.report import build_report
from maniwav_data.store.episodes import Episode, write_episodes
from maniwav_data.synth import RecordingSpec, Tap, write_recording

TAPS = (Tap(0.4, 0.5), Tap(1.4, 0.5))


@pytest.fixture(scope="module")
def client() -> Any:
    with local_cluster(2) as c:
        yield c


def _episode(ws: Workspace, rec_id: str, index: int, k: int, t0: float, t1: float) -> Episode:
    """An episode of the frames in ``[t0, t1)`` s, its audio range as split computes it."""
    times = ws.frame_times_s(rec_id)
    rec = ws.recording(rec_id)
    start, stop = int(np.searchsorted(times, t0)), int(np.searchsorted(times, t1))
    start_s, end_s = float(times[start]), float(times[stop - 1] + 1 / rec.frame_rate)
    a0, a1 = ws.sample_index(rec_id, np.array([start_s, end_s]))
    return Episode(
        f"{rec_id}-e{k:03d}", index, rec_id, start_s, end_s, start, stop, int(a0), int(a1), "file"
    )


@pytest.fixture(scope="module")
def workspace(tmp_path_factory: pytest.TempPathFactory, fixtures_dir: Path) -> Path:
    """Three generated 2.0 s recordings (one clipping), four episodes (one too short),
    and augmented copies of one episode (drawn beside it)."""
    root = tmp_path_factory.mktemp("report-dask")
    for seed, (name, defects) in enumerate(
        (("clean", ()), ("clip", ("clipping",)), ("other", ())), start=1
    ):
        spec = RecordingSpec(duration_s=2.0, taps=TAPS, seed=seed, defects=frozenset(defects))
        write_recording(root / "src" / f"{name}.mp4", spec)
    ws_root = root / "ws"
    assert not ingest([root / "src"], ws_root, workers=1).failed
    ws = Workspace.open(ws_root)
    episodes = []
    for rec in ws.recordings():
        if rec.recording_id == "src-other":  # a split that left a too-short episode
            episodes.append(_episode(ws, rec.recording_id, len(episodes), 0, 0.0, 0.5))
            episodes.append(_episode(ws, rec.recording_id, len(episodes), 1, 0.5, 2.0))
        else:
            episodes.append(_episode(ws, rec.recording_id, len(episodes), 0, 0.0, 2.0))
    write_episodes(ws.location, episodes)
    from maniwav_data.augment import AugmentConfig, augment_workspace

    augment_workspace(
        ws_root,
        AugmentConfig(
            esc50=fixtures_dir / "noise" / "esc50-mini",
            copies=1,
            episodes=("src-clean-e000",),
            cache_dir=root / "noise-cache",
        ),
        workers=1,
    )
    return ws_root


def _main(args: list[str], capfd: pytest.CaptureFixture[str]) -> tuple[int, list[str]]:
    """Exit code and stderr lines of ``maniwav ARGS`` (file descriptors, so the output of
    worker processes started in the call is caught too)."""
    from maniwav_cli.app import main

    capfd.readouterr()
    code = main(args)
    return code, capfd.readouterr().err.splitlines()


def test_report_on_a_dask_scheduler_equals_the_local_report(
    client: Any, workspace: Path, tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    local = build_report(workspace, tmp_path / "local", workers=1)
    dask_out = tmp_path / "dask"
    code, err = _main(
        ["report", str(workspace), "-o", str(dask_out), "-q", "--executor", "dask",
         "--scheduler", client.scheduler.address],
        capfd,
    )  # fmt: skip
    assert code == 0, err
    assert (dask_out / "index.html").is_file()  # (-q: the summary naming it is not printed)
    doc = assert_same_report(local.out_dir, dask_out)
    # the comparison covers what the tasks made: flagged checks, pages, figures, variants
    fired = {c["check"]: (c["recordings"], c["episodes"]) for c in doc["checks"] if c["fired"]}
    assert fired == {
        "audio_clipping": (["src-clip"], []),
        "short_episode": ([], ["src-other-e000"]),
    }
    assert [e["episode_id"] for e in doc["episodes"] if e["files"]] == [
        "src-clean-e000", "src-clip-e000", "src-other-e000", "src-other-e001"
    ]  # fmt: skip
    (clean,) = [e for e in doc["episodes"] if e["episode_id"] == "src-clean-e000"]
    (variant,) = clean["variants"]  # the augmented copy, drawn beside the original
    assert (dask_out / variant["figure"]).is_file() and (dask_out / variant["audio"]).is_file()
    assert (dask_out / clean["files"]["original"]).is_file()
    assert not any(p.name.startswith(".") for p in dask_out.parent.iterdir())  # no temporaries


def test_html_report_to_object_storage_from_dask_workers_equals_the_local_report(
    client: Any, workspace: Path, tmp_path: Path
) -> None:
    """The report is uploaded from this machine; the workers, which cannot reach its
    temporary folder, send each episode's figures and audio back."""
    pytest.importorskip("s3fs")
    import fsspec

    from maniwav_data.execution.executor import DaskExecutor

    local = build_report(workspace, tmp_path / "local", workers=1)
    with s3_server():
        fs = fsspec.filesystem("s3")
        fs.mkdir("reports")
        summary = build_report(
            workspace, "s3://reports/lab/report", executor=DaskExecutor(client=client)
        )
        assert summary.html_path == "s3://reports/lab/report/index.html"
        fs.get("reports/lab/report", str(tmp_path / "fetched"), recursive=True)
    doc = assert_same_report(local.out_dir, tmp_path / "fetched")
    assert sum(1 for e in doc["episodes"] if e["files"]) == 4


def test_a_recording_failing_on_a_worker_is_one_line_and_the_rest_is_reported(
    workspace: Path, tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    broken = tmp_path / "ws"
    shutil.copytree(workspace, broken)
    shutil.rmtree(broken / "recordings" / "src-other.zarr" / "audio")  # its stats task fails
    # report.json only: the episode pages are drawn as above; what matters here is how a
    # failed task is reported (and json keeps the workers' start-up short)
    common = ["report", str(broken), "--fail-on", "error", "-f", "json"]
    code_local, err_local = _main([*common, "-o", str(tmp_path / "local"), "-j", "1"], capfd)
    # no --scheduler: a LocalCluster of 2 workers started for the run, sharing this stderr
    out = tmp_path / "dask"
    code, err = _main([*common, "-o", str(out), "--executor", "dask", "-j", "2"], capfd)
    assert code == code_local == QualityCheckError.exit_code
    failed = [line for line in err if line.startswith("failed")]
    # a store without its audio array is damaged: named with the store, not a KeyError
    assert len(failed) == 1 and failed[0].startswith("failed src-other: ")
    assert "src-other.zarr: array audio is missing" in failed[0]
    assert failed == [line for line in err_local if line.startswith("failed")]
    assert not any("Traceback" in line or "Compute Failed" in line for line in err)
    assert err[-1].startswith("ERROR: ") and "store_damaged on src-other" in err[-1]
    # everything else is measured, checked and drawn
    doc = assert_same_report(tmp_path / "local", out)
    (finding,) = [f for f in doc["findings"] if f["check"] == "store_damaged"]
    assert finding["recording_id"] == "src-other"
    assert "array audio is missing" in finding["message"]
    measured = {e["episode_id"]: e for e in doc["episodes"]}
    assert [k for k, e in measured.items() if e["rms_db"] is not None] == [
        "src-clean-e000", "src-clip-e000"
    ]  # fmt: skip
    assert all(measured[k]["onsets_s"] for k in ("src-clean-e000", "src-clip-e000"))
    for k in ("src-other-e000", "src-other-e001"):
        assert measured[k]["problems"] == ["recording src-other could not be measured"]
    assert [r["recording_id"] for r in doc["recordings"] if r["stats"]] == ["src-clean", "src-clip"]
    assert doc["counts"]["error"] == 1
