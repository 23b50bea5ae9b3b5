"""The CLI's --executor/--scheduler options and object-storage paths, end to end: one Dask
LocalCluster (2 worker processes on 127.0.0.1) and one moto S3 server on loopback, shared
by every test of this module (both are slow to start)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("distributed")
pytest.importorskip("s3fs")

from _distributed import assert_zarr_equal, local_cluster, s3_server, source_hidden
from typer.testing import CliRunner

from maniwav_data.calibrate.latency import CalibrationConfig
from maniwav_data.calibrate.run import calibrate_latency
from maniwav_data.errors import ConfigError, ExportError
from maniwav_data.export import ExportConfig, export_workspace
from maniwav_data.ingestion.run import ingest
from maniwav_data.store.episodes import write_episodes
from maniwav_data.store.workspace import Workspace
from maniwav_data.synth import RecordingSpec, Tap, write_recording
from maniwav_data.synth.episodes import frame_range_episodes

IMAGE_SIZE = 64
VOLATILE = ("maniwav_export.created_utc",)


@pytest.fixture(scope="module")
def env() -> Any:
    """An S3 server (first, so the workers inherit its environment) and a 2-worker cluster."""
    with s3_server() as endpoint, local_cluster(2) as client:
        yield {"endpoint": endpoint, "address": client.scheduler.address, "client": client}


def _cli(args: list[str]) -> Any:
    from maniwav_cli.app import _register, app

    _register()
    return CliRunner().invoke(app, args)


def _main_error(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    """Exit code and stderr of ``maniwav ARGS`` through ``main`` (which maps errors)."""
    from maniwav_cli.app import main

    capsys.readouterr()
    code = main(args)
    return code, capsys.readouterr().err


@pytest.fixture(scope="module")
def workspace(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One generated 1.5 s recording with 3 taps, ingested and split into 2 episodes."""
    root = tmp_path_factory.mktemp("cli")
    spec = RecordingSpec(
        duration_s=3.6, audio_latency_s=0.05, taps=(Tap(0.8, 0.5), Tap(1.8, 0.3), Tap(2.8, 0.7))
    )
    write_recording(root / "src" / "clip.mp4", spec)
    ws_root = root / "ws"
    assert not ingest([root / "src"], ws_root, workers=1).failed
    ws = Workspace.open(ws_root)
    episodes, _ = frame_range_episodes(ws, lambda n: [(3, 80), (90, n - 3)])
    write_episodes(ws.location, episodes, [])
    return ws_root


@pytest.fixture(scope="module")
def reference(workspace: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The one-process export through the library, which every CLI export must equal."""
    out = tmp_path_factory.mktemp("ref") / "dataset.zarr"
    export_workspace(
        workspace, "umi-zarr", out, latency=0.0, config=ExportConfig(image_size=IMAGE_SIZE)
    )
    return out


def _export_args(workspace: Path, out: str) -> list[str]:
    return [
        "export",
        str(workspace),
        "-f",
        "umi-zarr",
        "-o",
        out,
        "--image-size",
        str(IMAGE_SIZE),
        "--latency",
        "0",
    ]


def test_cli_export_on_a_dask_scheduler_equals_the_local_export(
    env: Any,
    workspace: Path,
    reference: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    out = tmp_path / "dataset.zarr"
    args = [*_export_args(workspace, str(out)), "--executor", "dask", "--scheduler", env["address"]]
    result = _cli(args)
    assert result.exit_code == 0, result.output
    assert "2 episodes" in result.output and "2 shards written, 0 reused" in result.output
    assert_zarr_equal(str(reference), str(out), VOLATILE)
    assert not Path(f"{out}.shards").exists()
    # the output exists now: the same one-line error as a local export
    code, err = _main_error(args, capsys)
    assert code == ExportError.exit_code
    assert err.strip() == f"ERROR: {out}: output already exists; pass --force to replace it"


def test_cli_export_failures_on_workers_are_one_line_each_and_the_rerun_resumes(
    env: Any,
    workspace: Path,
    reference: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    out = tmp_path / "dataset.zarr"
    args = [*_export_args(workspace, str(out)), "--executor", "dask", "--scheduler", env["address"]]
    source = Workspace.open(workspace).recordings()[0].sources[0]
    with source_hidden(source):  # no frames can be decoded now, on any worker
        code, err = _main_error(args, capsys)
    lines = err.strip().splitlines()
    assert code == ExportError.exit_code
    assert sorted(line.split(":")[0] for line in lines[:2]) == [
        "failed src-clip-e000",
        "failed src-clip-e001",
    ]
    assert all(source.name in line for line in lines[:2])
    assert lines[2].startswith(f"ERROR: {out}: 2 of 2 episode shard(s) failed") and len(lines) == 3
    assert not out.exists()
    result = _cli(args)  # the source is back: the shards are written and assembled
    assert result.exit_code == 0, result.output
    assert_zarr_equal(str(reference), str(out), VOLATILE)


def test_cli_export_to_s3_reads_back_identically(
    env: Any, workspace: Path, reference: Path
) -> None:
    import fsspec

    fs = fsspec.filesystem("s3")
    fs.mkdir("cli-export")
    url = "s3://cli-export/runs/dataset.zarr"
    result = _cli([*_export_args(workspace, url), "--workers", "2"])  # local processes
    assert result.exit_code == 0, result.output
    assert url in result.output
    assert fs.exists("cli-export/runs/dataset.zarr/.zgroup")
    assert not fs.exists("cli-export/runs/dataset.zarr.shards")
    assert_zarr_equal(str(reference), url, VOLATILE)


def test_cli_export_rejects_sharding_for_other_formats(
    workspace: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, err = _main_error(["export", str(workspace), "-f", "mcap", "--executor", "dask"], capsys)
    assert code == ConfigError.exit_code
    assert "mcap exports run in one process" in err and len(err.strip().splitlines()) == 1
    assert not (workspace / "export" / "mcap").exists()


def test_cli_lerobot_export_on_a_dask_scheduler_equals_the_local_export(
    env: Any, workspace: Path, tmp_path: Path
) -> None:
    reference = tmp_path / "reference"
    export_workspace(
        workspace, "lerobot", reference, latency=0.0, config=ExportConfig(image_size=IMAGE_SIZE)
    )
    out = tmp_path / "lerobot"
    args = [*_export_args(workspace, str(out)), "--executor", "dask", "--scheduler", env["address"]]
    args[args.index("umi-zarr")] = "lerobot"
    result = _cli(args)
    assert result.exit_code == 0, result.output
    assert "lerobot: 2 episodes" in result.output
    assert "2 shards written, 0 reused" in result.output
    files = sorted(p.relative_to(reference) for p in reference.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(out) for p in out.rglob("*") if p.is_file())
    for name in files:
        if name.name != "export_info.json":  # its creation time differs
            assert (out / name).read_bytes() == (reference / name).read_bytes(), name
    assert not Path(f"{out}.shards").exists()


def test_cli_calibrate_on_a_dask_scheduler_equals_local(
    env: Any, workspace: Path, tmp_path: Path
) -> None:
    local = calibrate_latency(workspace, tmp_path / "local.json", CalibrationConfig(), plot=False)
    out = tmp_path / "dask.json"
    result = _cli(
        [
            "calibrate-latency",
            str(workspace),
            "-o",
            str(out),
            "--no-plot",
            "--executor",
            "dask",
            "--scheduler",
            env["address"],
        ]
    )
    assert result.exit_code == 0, result.output
    doc, ref = json.loads(out.read_text()), local.document
    assert doc["audio_video_offset_s"] == ref["audio_video_offset_s"]
    assert abs(doc["audio_video_offset_s"] - 0.05) < 0.5 / 59.94  # the generated latency
    assert doc["n_taps"] == ref["n_taps"] == 3
    assert np.allclose(
        [t["audio_time_s"] for t in doc["taps"]], [t["audio_time_s"] for t in ref["taps"]]
    )


def test_cli_calibrate_rejects_a_scheduler_without_dask(
    workspace: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, err = _main_error(
        ["calibrate-latency", str(workspace), "--scheduler", "tcp://127.0.0.1:1"], capsys
    )
    assert code == ConfigError.exit_code and "needs --executor dask" in err


def test_cli_augment_on_a_dask_scheduler_equals_local(
    env: Any, workspace: Path, fixtures_dir: Path, tmp_path: Path
) -> None:
    from maniwav_data.augment import (
        AugmentConfig,
        augment_workspace,
        read_augmented,
        read_provenance,
    )

    esc50, robot = fixtures_dir / "noise" / "esc50-mini", fixtures_dir / "noise" / "contact"
    local_ws, dask_ws = tmp_path / "local", tmp_path / "dask"
    shutil.copytree(workspace, local_ws)
    shutil.copytree(workspace, dask_ws)
    config = AugmentConfig(
        esc50=esc50, robot_noise=robot, copies=2, seed=3, window_s=1.0, cache_dir=tmp_path / "c"
    )
    augment_workspace(local_ws, config, workers=1)
    result = _cli(
        [
            "augment", str(dask_ws), "--esc50", str(esc50), "--robot-noise", str(robot),
            "--copies", "2", "--seed", "3", "--window-s", "1.0",
            "--cache-dir", str(tmp_path / "c"), "-q",
            "--executor", "dask", "--scheduler", env["address"],
        ]
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    a, b = read_augmented(local_ws), read_augmented(dask_ws)
    assert [(v.episode_id, v.copy_index) for v in a] == [(v.episode_id, v.copy_index) for v in b]
    assert len(b) == 4
    for va, vb in zip(a, b, strict=True):
        np.testing.assert_array_equal(va.load(), vb.load())
    pa = read_provenance(local_ws / "augment" / "provenance.parquet")
    pb = read_provenance(dask_ws / "augment" / "provenance.parquet")
    assert pa.equals(pb) and pb.background_clip_id.notna().any()


# ----------------------------------------------------------------------------- remote sources


@pytest.fixture(scope="module")
def s3_sources(env: Any, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """Two generated 1 s recordings (320x240) in a local folder and under s3://rec/src/."""
    import fsspec

    src = tmp_path_factory.mktemp("s3src") / "src"
    for k in range(2):
        write_recording(src / f"clip{k}.mp4", RecordingSpec(duration_s=1.0, seed=10 + k))
    fs = fsspec.filesystem("s3")
    fs.mkdir("rec")
    for mp4 in sorted(src.glob("*.mp4")):
        fs.put_file(str(mp4), f"rec/src/{mp4.name}")
    fs.pipe_file("rec/src/notes.txt", b"not a recording")
    local_ws = src.parent / "local-ws"
    assert not ingest([src], local_ws, workers=1).failed
    return {"fs": fs, "src": src, "url": "s3://rec/src", "local_ws": local_ws}


def _without_sources(manifest: dict[str, Any]) -> list[dict[str, Any]]:
    return [
        {k: v for k, v in r.items() if k not in ("sources", "probe_seconds")}
        for r in manifest["recordings"]
    ]


def _assert_same_workspace(a_root: Path, b_root: Path) -> None:
    a, b = Workspace.open(a_root), Workspace.open(b_root)
    assert _without_sources(a.manifest) == _without_sources(b.manifest)
    ids = [r.recording_id for r in a.recordings()]
    assert ids == [r.recording_id for r in b.recordings()] and len(ids) == 2
    for rid in ids:
        np.testing.assert_array_equal(a.audio(rid)[...], b.audio(rid)[...])
        np.testing.assert_array_equal(a.frame_pts(rid)[0], b.frame_pts(rid)[0])
        np.testing.assert_array_equal(a.frame_times_s(rid), b.frame_times_s(rid))
        ia, ib = a.imu(rid), b.imu(rid)
        assert sorted(ia) == sorted(ib) and ia
        for fourcc in ia:
            for xa, xb in zip(ia[fourcc], ib[fourcc], strict=True):
                np.testing.assert_array_equal(xa, xb)


def test_ingest_from_s3_on_dask_equals_a_local_ingest(
    env: Any, s3_sources: dict[str, Any], tmp_path: Path
) -> None:
    from maniwav_data.execution.executor import DaskExecutor
    from maniwav_data.progress import ProgressEvent

    ws_root = tmp_path / "ws"
    events: list[ProgressEvent] = []
    summary = ingest(
        [s3_sources["url"]],
        ws_root,
        executor=DaskExecutor(client=env["client"]),  # the workers fetch the objects
        progress=events.append,
    )
    assert not summary.failed and len(summary.ingested) == 2
    _assert_same_workspace(s3_sources["local_ws"], ws_root)
    manifest = Workspace.open(ws_root).manifest
    assert [s["root"] for s in manifest["sessions"]] == ["s3://rec/src"]
    fs = s3_sources["fs"]
    for r in manifest["recordings"]:
        (source,) = r["sources"]
        name = r["recording_id"].removeprefix("src-")
        assert source["path"] == f"s3://rec/src/{name}.mp4"
        assert source["size_bytes"] == fs.info(f"rec/src/{name}.mp4")["size"]
        assert source["mtime_ns"] > 0 and len(source["fingerprint"]) == 64
    assert [e.done for e in events if e.item] == [1, 2]
    # nothing changed on the bucket: a re-run skips both without fetching them
    again = ingest([s3_sources["url"]], ws_root, workers=1)
    assert sorted(again.skipped) == ["src-clip0", "src-clip1"] and not again.ingested


def test_cli_ingest_from_s3_reports_a_bad_object_by_its_url(
    env: Any, s3_sources: dict[str, Any], tmp_path: Path
) -> None:
    fs = s3_sources["fs"]
    data = (s3_sources["src"] / "clip0.mp4").read_bytes()
    fs.mkdir("bad")
    fs.pipe_file("bad/cam/clip0.mp4", data)
    fs.pipe_file("bad/cam/truncated.mp4", data[: len(data) // 40])
    ws_root = tmp_path / "ws"
    result = _cli(["ingest", "s3://bad/cam", "-o", str(ws_root), "-j", "1"])
    assert result.exit_code == 1, result.output  # the truncated object fails, the other is in
    assert "failed cam-truncated: s3://bad/cam/truncated.mp4:" in result.output
    assert "maniwav-source-" not in result.output  # the temporary copy is never named
    ws = Workspace.open(ws_root)
    assert [r.recording_id for r in ws.recordings()] == ["cam-clip0"]
    (bad,) = ws.failed()
    assert bad["error"].startswith("s3://bad/cam/truncated.mp4:")
    ref = Workspace.open(s3_sources["local_ws"])
    np.testing.assert_array_equal(ws.audio("cam-clip0")[...], ref.audio("src-clip0")[...])
    # the object is replaced by a good one: only it is ingested again
    fs.pipe_file("bad/cam/truncated.mp4", data)
    result = _cli(["ingest", "s3://bad/cam", "-o", str(ws_root), "-j", "1"])
    assert result.exit_code == 0, result.output
    assert "1 ingested (0 new), 1 unchanged, 0 moved, 0 duplicated, 0 failed" in " ".join(
        result.output.split()
    )


def test_ingest_from_a_missing_prefix_is_one_line_error(
    env: Any, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from maniwav_data.errors import InputError

    code, err = _main_error(["ingest", "s3://rec/nothing-here", "-o", str(tmp_path / "ws")], capsys)
    assert code == InputError.exit_code
    assert err.strip() == "ERROR: s3://rec/nothing-here: no such object or prefix"
    assert not (tmp_path / "ws").exists()


def test_cli_ingest_takes_file_urls(s3_sources: dict[str, Any], tmp_path: Path) -> None:
    ws_root = tmp_path / "ws"
    result = _cli(["ingest", f"file://{s3_sources['src']}", "-o", str(ws_root), "-j", "1"])
    assert result.exit_code == 0, result.output
    _assert_same_workspace(s3_sources["local_ws"], ws_root)


def test_everything_on_the_cluster_and_object_storage_equals_a_local_run(
    env: Any,
    s3_sources: dict[str, Any],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Sources, workspace and dataset all on S3, every task on the Dask workers: the
    workers read the workspace's arrays from the bucket and fetch the sources into this
    machine's cache (not the workspace), and the dataset equals a local one's."""
    import os

    cache = tmp_path / "cache"
    monkeypatch.setenv("MANIWAV_CACHE_DIR", str(cache))
    # a lambda, not os.environ.__setitem__: cloudpickle would send a copy of the mapping
    env["client"].run(lambda: os.environ.__setitem__("MANIWAV_CACHE_DIR", str(cache)))
    try:
        ws, out = "s3://rec/all-remote/ws", "s3://rec/all-remote/dataset.zarr"
        on_cluster = ["--executor", "dask", "--scheduler", env["address"]]
        assert _cli(["ingest", s3_sources["url"], "-o", ws, "-q", *on_cluster]).exit_code == 0
        assert _cli(["split", ws, "--by", "file"]).exit_code == 0
        result = _cli([*_export_args(ws, out), "-q", *on_cluster])  # type: ignore[arg-type]
        assert result.exit_code == 0, result.output
    finally:
        env["client"].run(lambda: os.environ.pop("MANIWAV_CACHE_DIR", None))

    local = s3_sources["local_ws"]
    _assert_same_workspace(local, ws)  # type: ignore[arg-type]
    split_workspace_local = tmp_path / "local-ws"
    shutil.copytree(local, split_workspace_local)
    from maniwav_data.split import split_workspace

    split_workspace(split_workspace_local, "file")
    want = tmp_path / "local.zarr"
    export_workspace(
        split_workspace_local,
        "umi-zarr",
        want,
        latency=0.0,
        config=ExportConfig(image_size=IMAGE_SIZE),
    )
    # inputs hashes the recordings' source fingerprints, an object's with its ETag
    volatile = (
        "maniwav_export.source.workspace",
        "maniwav_export.source.manifest_updated_utc",
        "maniwav_export.inputs",
    )
    assert_zarr_equal(str(want), out, VOLATILE + volatile)
    # the workers decoded frames from the objects, fetched once into the given cache
    fingerprints = {
        s["fingerprint"] for r in Workspace.open(ws).manifest["recordings"] for s in r["sources"]
    }
    assert {p.stem for p in (cache / "sources").iterdir()} == fingerprints
