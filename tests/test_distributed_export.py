"""Sharded umi-zarr export through a Dask LocalCluster (2 worker processes on loopback):
identical to the one-process export, resumable, safe when a worker dies, and on S3."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("distributed")
pytest.importorskip("s3fs")

from _distributed import (
    assert_zarr_equal,
    export_with_a_recording_unreadable,
    local_cluster,
    run_killing_a_worker,
    s3_server,
)

from maniwav_data.errors import ExportError
from maniwav_data.execution.executor import DaskExecutor
from maniwav_data.export import ExportConfig, export_workspace
from maniwav_data.export.sharded import export_sharded, shards_location
from maniwav_data.ingestion.run import ingest
from maniwav_data.progress import ProgressEvent
from maniwav_data.store.episodes import write_episodes
from maniwav_data.store.location import Location
from maniwav_data.store.workspace import Workspace
from maniwav_data.synth import RecordingSpec, write_recording
from maniwav_data.synth.episodes import frame_range_episodes

OPTIONS = ExportConfig(image_size=64, batch_frames=16)
VOLATILE = ("maniwav_export.created_utc",)


@pytest.fixture(scope="module")
def env():
    """An S3 server (first, so the workers inherit its environment) and a 2-worker cluster."""
    with s3_server() as endpoint, local_cluster(2) as client:
        yield {"endpoint": endpoint, "client": client}


@pytest.fixture(scope="module")
def workspace(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two generated 1.5 s recordings, ingested, split into 4 episodes with poses."""
    root = tmp_path_factory.mktemp("export")
    for k in range(2):
        write_recording(root / "src" / f"clip{k}.mp4", RecordingSpec(duration_s=1.5, seed=k))
    ws_root = root / "ws"
    assert not ingest([root / "src"], ws_root, workers=1).failed
    ws = Workspace.open(ws_root)
    episodes, poses = frame_range_episodes(
        ws, lambda n: [(3, 41), (45, n - 3)], rng=np.random.default_rng(7)
    )
    write_episodes(ws.location, episodes, poses)
    return ws_root


@pytest.fixture(scope="module")
def reference(workspace: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The one-process export every sharded export must equal."""
    out = tmp_path_factory.mktemp("ref") / "dataset.zarr"
    export_workspace(workspace, "umi-zarr", out, config=OPTIONS)
    return out


def _raw_keys(fs: Any, root: str) -> dict[str, bytes]:
    """Every key of a zarr v2 store except the root metadata, as bytes."""
    paths = [
        p
        for p in fs.find(root)
        if p.rsplit("/", 1)[-1] not in (".zattrs", ".zmetadata")
        or p.count("/") > root.count("/") + 1
    ]
    return {p[len(root) + 1 :]: v for p, v in fs.cat(paths).items()}


def assert_same_export(reference: Path, other: Any) -> None:
    """Arrays and attributes equal, frame chunks byte-identical; export info equal except
    its creation time."""
    import fsspec
    import zarr

    assert_zarr_equal(str(reference), other, VOLATILE)
    fs_ref = fsspec.filesystem("file")
    fs_other, root_other = fsspec.core.url_to_fs(str(other))
    assert _raw_keys(fs_ref, str(reference)) == _raw_keys(fs_other, root_other.rstrip("/"))
    info_ref = dict(zarr.open_group(str(reference), mode="r").attrs["maniwav_export"])
    info = dict(zarr.open_group(other, mode="r").attrs["maniwav_export"])
    assert info.pop("created_utc") and info_ref.pop("created_utc")
    assert info == info_ref and info["n_frames"] > 0


def test_sharded_export_on_dask_equals_local_export(env, workspace, reference, tmp_path):
    out = tmp_path / "dataset.zarr"
    events: list[ProgressEvent] = []
    summary = export_sharded(
        workspace,
        out,
        config=OPTIONS,
        executor=DaskExecutor(client=env["client"]),
        progress=events.append,
    )
    assert sorted(summary.written) == sorted(
        e["episode_id"] for e in json.loads(json.dumps(_episodes(reference)))
    )
    assert summary.reused == ()
    assert_same_export(reference, str(out))
    assert not shards_location(Location(out)).exists()  # removed after success
    shard_events = [e for e in events if e.stage == "export" and e.item]
    assert len(shard_events) == 4 and shard_events[-1].done == shard_events[-1].total
    assert all(e.message is None for e in events)


def _episodes(store: Path) -> list[dict[str, Any]]:
    import zarr

    return list(zarr.open_group(str(store), mode="r").attrs["maniwav_export"]["episodes"])


def test_killed_worker_is_retried_and_the_export_is_identical(env, workspace, reference, tmp_path):
    out = tmp_path / "dataset.zarr"
    run = run_killing_a_worker(
        env["client"],
        tmp_path,
        lambda executor: export_sharded(workspace, out, config=OPTIONS, executor=executor),
    )
    assert len(run.result.written) == 4
    assert_same_export(reference, str(out))
    assert run.workers_after != run.workers_before  # the nanny replaced it


def test_failed_shard_leaves_no_dataset_and_rerun_resumes(env, workspace, reference, tmp_path):
    out = tmp_path / "dataset.zarr"
    failed = export_with_a_recording_unreadable(
        env["client"],
        workspace,
        out,
        lambda executor, progress: export_sharded(
            workspace, out, config=OPTIONS, executor=executor, progress=progress
        ),
    )
    assert all("\n" not in e.message for e in failed.errors)

    summary = export_sharded(workspace, out, config=OPTIONS, executor=failed.executor)
    assert sorted(summary.reused) == failed.kept
    assert sorted(summary.written) == [f"{failed.victim}-e00{j}" for j in (0, 1)]
    assert_same_export(reference, str(out))
    with pytest.raises(ExportError, match="already exists"):
        export_sharded(workspace, out, config=OPTIONS, executor=failed.executor)


@pytest.mark.parametrize("name", ["dataset.zarr", "dataset.zarr.zip"])
def test_export_to_s3_reads_back_identically(env, workspace, reference, tmp_path, name):
    import fsspec
    import zarr

    fs = fsspec.filesystem("s3")
    bucket = f"maniwav-{name.replace('.', '-')}"
    fs.mkdir(bucket)
    url = f"s3://{bucket}/exports/{name}"
    summary = export_sharded(
        workspace, url, config=OPTIONS, executor=DaskExecutor(client=env["client"])
    )
    assert summary.output == url and len(summary.written) == 4
    assert not fs.exists(shards_location(Location(url)).url.removeprefix("s3://"))
    if name.endswith(".zip"):
        local = tmp_path / name
        fs.get_file(url, str(local))
        store = zarr.storage.ZipStore(local, mode="r")
        assert_zarr_equal(str(reference), store, VOLATILE)
        store.close()
    else:
        assert_same_export(reference, url)
