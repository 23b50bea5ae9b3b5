"""Ingest on a Dask LocalCluster (2 worker processes on loopback) gives the same workspace
as the local executor, and remote failures reach the progress callback as local ones do."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("distributed")

from _distributed import (
    assert_zarr_equal,
    comparable_manifest,
    local_cluster,
    recording_stores,
)
from typer.testing import CliRunner

from maniwav_data.errors import ConfigError
from maniwav_data.execution.executor import (
    DaskExecutor,
    ExecutorConfig,
    LocalExecutor,
    make_executor,
    run_tasks,
)
from maniwav_data.ingestion.run import ingest
from maniwav_data.progress import ProgressEvent
from maniwav_data.store.workspace import Workspace


@pytest.fixture(scope="module")
def dask_client():
    with local_cluster(2) as client:
        yield client


@pytest.fixture()
def sources(gopro_dir: Path, tmp_path: Path) -> Path:
    """The two real GoPro fixtures plus a truncated copy of one (a bad recording)."""
    src = tmp_path / "src"
    src.mkdir()
    for mp4 in sorted(gopro_dir.glob("*.mp4")):
        (src / mp4.name).symlink_to(mp4)
    data = (gopro_dir / "hero7.mp4").read_bytes()
    (src / "truncated.mp4").write_bytes(data[: len(data) // 50])
    return src


def test_dask_ingest_identical_to_local(dask_client, sources: Path, tmp_path: Path) -> None:
    local_ws, dask_ws = tmp_path / "local", tmp_path / "dask"
    local = ingest([sources], local_ws, workers=1)
    events: list[ProgressEvent] = []
    remote = ingest(
        [sources], dask_ws, executor=DaskExecutor(client=dask_client), progress=events.append
    )
    assert remote.ingested and sorted(remote.ingested) == sorted(local.ingested)
    assert sorted(remote.failed) == sorted(local.failed)
    assert [rid for rid, _ in remote.failed] == ["src-truncated"]

    a, b = Workspace.open(local_ws), Workspace.open(dask_ws)
    rec_a, rec_b = comparable_manifest(a.manifest), comparable_manifest(b.manifest)
    assert rec_a == rec_b
    assert sum(r["status"] == "ok" for r in rec_b) == 2
    stores_a, stores_b = recording_stores(local_ws), recording_stores(dask_ws)
    assert [p.name for p in stores_a] == [p.name for p in stores_b] and len(stores_a) == 2
    for sa, sb in zip(stores_a, stores_b, strict=True):
        assert_zarr_equal(sa, sb)

    # progress from remote workers: one event per finished recording, counting up, and
    # the bad recording's one-line error names its file
    finished = [e for e in events if e.item is not None]
    assert [e.done for e in finished] == [1, 2, 3]
    assert all(e.total == 3 and e.stage == "ingest" for e in events)
    errors = [e for e in finished if e.message]
    assert len(errors) == 1 and errors[0].item == "src-truncated"
    assert "truncated.mp4" in errors[0].message and "\n" not in errors[0].message


def _square(x: int) -> int:
    return x * x


def _fail_on_three(x: int) -> int:
    if x == 3:
        raise ValueError("three is not allowed")
    return x


def test_run_tasks_same_outcomes_on_every_backend(dask_client) -> None:
    tasks = [(f"k{i}", (i,)) for i in range(6)]
    expected = {f"k{i}": i * i for i in range(6)}
    for executor in (None, LocalExecutor(1), LocalExecutor(2), DaskExecutor(client=dask_client)):
        got = {o.key: o.value for o in run_tasks(_square, tasks, executor=executor)}
        assert got == expected, executor
    outcomes = {
        o.key: o
        for o in run_tasks(
            _fail_on_three,
            tasks,
            executor=DaskExecutor(ExecutorConfig("dask", retries=0), client=dask_client),
        )
    }
    assert outcomes["k3"].value is None and isinstance(outcomes["k3"].error, ValueError)
    assert "three is not allowed" in str(outcomes["k3"].error)
    assert {k: o.value for k, o in outcomes.items() if k != "k3"} == {
        f"k{i}": i for i in range(6) if i != 3
    }


def _weigh_shared(shared: Any, key: str) -> int:
    return sum(shared.table[key])


def test_an_argument_every_task_shares_is_sent_once_to_the_cluster(dask_client) -> None:
    """The stages hand each task the same opened workspace (with its manifest): on Dask it
    is scattered once to every worker instead of pickled into each task; plain values and
    containers stay in the task. The results are those of a local run."""
    from maniwav_data.execution.executor import _scatter_shared

    class Shared:  # stands for the opened workspace (any object that is not plain data)
        def __init__(self, table: dict[str, list[int]]) -> None:
            self.table = table

    shared = Shared({f"k{i}": list(range(i * 1000)) for i in range(8)})
    tasks = [(f"k{i}", (shared, f"k{i}")) for i in range(8)]
    futures = _scatter_shared(dask_client, tasks)
    assert list(futures) == [id(shared)]  # not the per-task strings
    assert len(dask_client.who_has(list(futures.values()))) == 1
    assert _scatter_shared(dask_client, tasks[:1]) == {}  # one task: nothing to share
    expected = {f"k{i}": sum(range(i * 1000)) for i in range(8)}
    got = {
        o.key: o.value
        for o in run_tasks(_weigh_shared, tasks, executor=DaskExecutor(client=dask_client))
    }
    assert got == expected


def _env_of(name: str) -> str | None:
    import os

    return os.environ.get(name)


def test_local_pool_workers_see_the_environment_as_it_is_now(monkeypatch) -> None:
    """The reused process pool is replaced when the environment changed since it started
    (an object-storage endpoint set anew in a notebook), so no worker runs with the old."""
    tasks = [(f"k{i}", ("MANIWAV_TEST_ENDPOINT",)) for i in range(4)]
    for value in ("http://127.0.0.1:1", "http://127.0.0.1:2"):
        monkeypatch.setenv("MANIWAV_TEST_ENDPOINT", value)
        got = {o.value for o in run_tasks(_env_of, tasks, executor=LocalExecutor(2))}
        assert got == {value}


def test_executor_config_errors() -> None:
    with pytest.raises(ConfigError, match="unknown executor 'ray'"):
        make_executor(ExecutorConfig(kind="ray"))
    with pytest.raises(ConfigError, match="needs --executor dask"):
        ExecutorConfig(kind="local", scheduler_address="tcp://127.0.0.1:1").check()
    unreachable = ExecutorConfig(
        kind="dask", scheduler_address="tcp://127.0.0.1:1", connect_timeout_s=1.0
    )
    with pytest.raises(ConfigError, match="cannot reach the Dask scheduler"):
        list(run_tasks(_square, [("a", (1,)), ("b", (2,))], executor=unreachable))


def test_cli_ingest_on_dask_scheduler(dask_client, sources: Path, tmp_path: Path) -> None:
    from maniwav_cli.app import _register, app

    _register()
    ws = tmp_path / "ws"
    address = dask_client.scheduler.address
    result = CliRunner().invoke(
        app, ["ingest", str(sources), "-o", str(ws), "--executor", "dask", "--scheduler", address]
    )
    assert result.exit_code == 1, result.output  # the truncated file fails, the rest is in
    assert "failed src-truncated" in result.output and "truncated.mp4" in result.output
    manifest = json.loads((ws / "manifest.json").read_text())
    ok = sorted(r["recording_id"] for r in manifest["recordings"] if r["status"] == "ok")
    assert ok == ["src-hero7", "src-max-heromode"]
    assert Workspace.open(ws).audio("src-hero7").shape[0] > 0
