"""Helpers of the tests/test_distributed_*.py files: a Dask cluster and an S3 server, both on
loopback and started by the tests, and exact comparisons of zarr stores and manifests."""

from __future__ import annotations

import logging
import os
import socket
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zarr

from maniwav_data.store.schema import read_json

VOLATILE_RECORD_KEYS = ("probe_seconds",)
VOLATILE_SOURCE_KEYS: tuple[str, ...] = ()


@contextmanager
def local_cluster(n_workers: int = 2) -> Iterator[Any]:
    """A Dask client of a LocalCluster of ``n_workers`` processes on 127.0.0.1."""
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(
        n_workers=n_workers,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=":0",  # a free port: 8787 may be taken (no warning)
    )
    client = distributed.Client(cluster)
    try:
        yield client
    finally:
        client.close()
        cluster.close()


def crash_once(marker: str, fn: Any, *args: Any) -> Any:
    """Kill this worker process the first time any task runs, then behave as ``fn``."""
    try:
        fd = os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except FileExistsError:
        return fn(*args)
    os.close(fd)
    os._exit(1)  # the worker dies mid-export, as a killed or OOM-ed process does


class CrashingExecutor:
    """A real Dask executor whose tasks kill their worker process on the first attempt
    (the first task to start creates ``marker`` and exits its process)."""

    name = "dask-crash-once"

    def __init__(self, inner: Any, marker: Path) -> None:
        import cloudpickle

        # crash_once must reach the workers by value (they do not import tests/)
        cloudpickle.register_pickle_by_value(sys.modules[__name__])
        self.inner = inner
        self.marker = str(marker)

    def map_unordered(self, fn: Any, tasks: list[Any]) -> Any:
        wrapped = [(key, (self.marker, fn, *args)) for key, args in tasks]
        return iter(list(self.inner.map_unordered(crash_once, wrapped)))


@dataclass(frozen=True)
class KilledWorkerRun:
    """What :func:`run_killing_a_worker` saw: the stage's result and the cluster's workers
    before and after (a nanny replaces a killed worker under a new address)."""

    result: Any
    workers_before: frozenset[str]
    workers_after: frozenset[str]


def run_killing_a_worker(
    client: Any, tmp_path: Path, run: Callable[[Any], Any], n_workers: int = 2
) -> KilledWorkerRun:
    """``run(executor)`` on a real Dask executor whose first task kills its worker process.

    Asserts that a worker really died, then waits until the cluster has ``n_workers`` again.
    """
    from maniwav_data.execution.executor import DaskExecutor

    marker = tmp_path / "crashed"
    before = frozenset(client.scheduler_info()["workers"])
    result = run(CrashingExecutor(DaskExecutor(client=client), marker))
    assert marker.exists()  # a worker really died
    client.wait_for_workers(n_workers, timeout=30)
    return KilledWorkerRun(result, before, frozenset(client.scheduler_info()["workers"]))


@contextmanager
def source_hidden(source: Path) -> Iterator[None]:
    """``source`` renamed away for the block (its frames cannot be decoded), then back."""
    hidden = source.with_suffix(".hidden")
    source.rename(hidden)
    try:
        yield
    finally:
        hidden.rename(source)


@dataclass(frozen=True)
class FailedShards:
    """What :func:`export_with_a_recording_unreadable` left: the first recording's finished
    shards (``kept``) in ``shards``, the two error events, and the executor it used."""

    victim: str
    kept: list[str]
    shards: Path
    errors: list[Any]
    executor: Any


def export_with_a_recording_unreadable(
    client: Any, workspace: Path, out: Path, export: Callable[[Any, Any], Any]
) -> FailedShards:
    """``export(executor, progress)`` of 2 recordings x 2 episodes with the second
    recording's source hidden (its frames cannot be decoded), on Dask without retries.

    Asserts that the export fails on that recording's 2 of 4 shards, leaves no dataset,
    keeps exactly the first recording's shards, and reports one error event per failed
    shard naming the recording.
    """
    from maniwav_data.errors import ExportError
    from maniwav_data.execution.executor import DaskExecutor, ExecutorConfig
    from maniwav_data.export.sharded import MARKER_SUFFIX, shards_location
    from maniwav_data.store.location import Location
    from maniwav_data.store.workspace import Workspace

    ws = Workspace.open(workspace)
    victim = ws.recordings()[1]
    events: list[Any] = []
    executor = DaskExecutor(ExecutorConfig("dask", retries=0), client=client)
    with source_hidden(victim.sources[0]), pytest.raises(ExportError, match="2 of 4 episode shard"):
        export(executor, events.append)
    assert not out.exists()  # no half dataset
    shards = shards_location(Location(out)).local
    kept = [f"{ws.recordings()[0].recording_id}-e00{j}" for j in (0, 1)]
    done = sorted(p.name for p in shards.glob(f"*{MARKER_SUFFIX}"))
    assert done == [k + MARKER_SUFFIX for k in kept]
    errors = [e for e in events if e.message]
    assert len(errors) == 2 and all(victim.recording_id in e.item for e in errors)
    return FailedShards(victim.recording_id, kept, shards, errors, executor)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextmanager
def s3_server() -> Iterator[str]:
    """A moto S3 server on loopback with dummy credentials in the environment.

    The environment is set before any Dask cluster starts, so worker processes (which
    inherit it) reach the same server. Yields the endpoint URL.
    """
    s3fs = pytest.importorskip("s3fs")
    moto_server = pytest.importorskip("moto.server")
    # fsspec caches filesystem instances; one made for an earlier server (its endpoint read
    # from the environment) would keep talking to that server's closed port.
    s3fs.S3FileSystem.clear_instance_cache()
    logging.getLogger("werkzeug").setLevel(logging.ERROR)
    port = free_port()
    server = moto_server.ThreadedMotoServer(ip_address="127.0.0.1", port=port, verbose=False)
    server.start()
    endpoint = f"http://127.0.0.1:{port}"
    env = {
        "AWS_ACCESS_KEY_ID": "testing",
        "AWS_SECRET_ACCESS_KEY": "testing",
        "AWS_DEFAULT_REGION": "us-east-1",
        "AWS_ENDPOINT_URL": endpoint,
    }
    saved = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        yield endpoint
    finally:
        server.stop()
        s3fs.S3FileSystem.clear_instance_cache()
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def zarr_tree(store: Any) -> dict[str, Any]:
    """``{path: attrs dict or (dtype, shape, chunks, values)}`` of every node of a store."""
    root = zarr.open_group(store, mode="r")
    out: dict[str, Any] = {"/": dict(root.attrs)}
    for path, node in root.members(max_depth=None):
        if isinstance(node, zarr.Array):
            out[path] = (str(node.dtype), node.shape, dict(node.attrs), node[...])
        else:
            out[path] = dict(node.attrs)
    return out


def _drop(attrs: dict[str, Any], dotted: str) -> dict[str, Any]:
    head, _, rest = dotted.partition(".")
    if head not in attrs:
        return attrs
    attrs = dict(attrs)
    if rest:
        attrs[head] = _drop(dict(attrs[head]), rest)
    else:
        attrs.pop(head)
    return attrs


def assert_zarr_equal(
    a: Any,
    b: Any,
    volatile_root_attrs: tuple[str, ...] = (),
    volatile_node_attrs: dict[str, tuple[str, ...]] | None = None,
) -> None:
    """Same nodes, attributes, dtypes, shapes and array contents (bit for bit).

    ``volatile_root_attrs``: dotted root attributes that differ between runs by design
    (``maniwav_export.created_utc``), left out of the comparison; ``volatile_node_attrs``:
    the same for other groups (``{"audio": ("offset_source",)}``).
    """
    ta, tb = zarr_tree(a), zarr_tree(b)
    for node, dotted_names in {"/": volatile_root_attrs, **(volatile_node_attrs or {})}.items():
        for dotted in dotted_names:
            ta[node], tb[node] = _drop(ta[node], dotted), _drop(tb[node], dotted)
    assert sorted(ta) == sorted(tb)
    for key in ta:
        va, vb = ta[key], tb[key]
        if isinstance(va, tuple):
            assert va[:3] == vb[:3], key
            assert np.array_equal(va[3], vb[3], equal_nan=va[3].dtype.kind == "f"), key
        else:
            assert va == vb, key


def comparable_manifest(manifest: dict[str, Any]) -> list[dict[str, Any]]:
    """The manifest's recordings without what differs between two runs (timings)."""
    out = []
    for r in manifest["recordings"]:
        r = {k: v for k, v in r.items() if k not in VOLATILE_RECORD_KEYS}
        r["sources"] = [
            {k: v for k, v in s.items() if k not in VOLATILE_SOURCE_KEYS} for s in r["sources"]
        ]
        out.append(r)
    return out


def recording_stores(ws_root: Path) -> list[Path]:
    return sorted((ws_root / "recordings").glob("*.zarr"))


def upload_tree(fs: Any, local_root: Path, prefix: str) -> list[str]:
    """Put every file below ``local_root`` under ``prefix`` on ``fs``, following links as
    ``aws s3 sync`` does (a linked file is stored again under the link's name). Returns
    the keys written."""
    keys = []
    for dirpath, _dirnames, filenames in os.walk(local_root, followlinks=True):
        for name in sorted(filenames):
            path = Path(dirpath) / name
            key = f"{prefix.rstrip('/')}/{path.relative_to(local_root).as_posix()}"
            fs.put_file(str(path), key)
            keys.append(key)
    return keys


def _files(report: Path) -> dict[str, bytes]:
    return {str(p.relative_to(report)): p.read_bytes() for p in report.rglob("*") if p.is_file()}


def assert_same_report(a: Path, b: Path) -> dict[str, Any]:
    """The same files, byte for byte, except the creation time; returns ``a``'s document."""
    doc_a, doc_b = read_json(a / "report.json", "report"), read_json(b / "report.json", "report")
    files_a, files_b = _files(a), _files(b)
    assert sorted(files_a) == sorted(files_b)
    stamp_a, stamp_b = doc_a.pop("created_utc"), doc_b.pop("created_utc")
    assert doc_a == doc_b
    for name in files_a:
        if name == "report.json":
            continue
        # the dataset page names the creation time in its header
        assert files_a[name].replace(stamp_a.encode(), b"T") == files_b[name].replace(
            stamp_b.encode(), b"T"
        ), name
    return doc_a
