"""Helpers of the tests/test_distributed_*.py files: a Dask cluster and an S3 server, both on
loopback and started by the tests, and exact comparisons of zarr stores and manifests."""

from __future__ import annotations

import logging
import os
import socket
import sys
from collections.abc import Iterator
from contextlib import contextmanager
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
