"""The fsspec side of locations: URLs (``s3://``, ``gs://``), sources on object storage,
and datasets published there.

Stages name places by :class:`~maniwav_data.store.location.Location`, which reads and
writes through :func:`filesystem` here (an fsspec filesystem and the path inside it; a
plain path or ``file://`` is the local filesystem). Credentials and endpoints come from the usual places of each backend (for S3:
``AWS_ACCESS_KEY_ID``/``AWS_SECRET_ACCESS_KEY``, ``AWS_ENDPOINT_URL`` for an S3-compatible
server, or ``~/.aws``), never from our options, so they are not written into any output.

Sources (MP4s) may be URLs too: discovery lists a prefix (:func:`maniwav_data.store.listing.list_prefix`)
and finds the same sessions in it as in a local copy of the tree; each ingest task fetches
its object to a local temporary file (``Location.as_local``) because PyAV needs a seekable
file; the workspace records the URL, and :func:`fingerprint_url` tells
an unchanged object from its metadata and a few ranged reads, without downloading it.
Later stages that decode frames get a local file from :func:`local_source`: the object is
fetched once into the workspace's cache, named by that fingerprint, and reused after.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from datetime import datetime
from pathlib import Path, PurePosixPath
from typing import Any

from maniwav_data.errors import ConfigError, InputError, MediaError

from . import source_cache
from .atomic import atomic_path

FINGERPRINT_BYTES = 1 << 20
"""Bytes hashed at each end of a source (the same rule as local sources)."""
MP4_SUFFIXES = (".mp4", ".mov")

LOCAL_PROTOCOLS = ("file", "local")


def is_url(path: str | Path) -> bool:
    """Whether ``path`` names a remote location (``scheme://...`` other than ``file://``)."""
    text = str(path)
    if "://" not in text or isinstance(path, Path):
        return False
    return text.split("://", 1)[0].lower() not in LOCAL_PROTOCOLS


def _fsspec() -> Any:
    try:
        import fsspec  # optional extra `remote`; dask brings it too
    except ImportError as err:
        raise ConfigError(
            "object-storage paths need fsspec (and s3fs/gcsfs): pip install -e '.[remote]' in the maniwav-data folder"
        ) from err
    return fsspec


def filesystem(path: str | Path) -> tuple[Any, str]:
    """``(fsspec filesystem, path inside it)`` for a URL or a local path.

    Raises:
        ConfigError: when fsspec (or the protocol's package, e.g. s3fs) is missing.
    """
    fsspec = _fsspec()
    text = str(path)
    if not is_url(text):
        if text.startswith("file://"):
            text = text[len("file://") :]
        return fsspec.filesystem("file"), str(Path(text).absolute())
    try:
        fs, inner = fsspec.core.url_to_fs(text)
    except (ImportError, ValueError) as err:
        raise ConfigError(f"cannot open {text}: {err}") from err
    return fs, str(inner).rstrip("/")


def join(root: str, *parts: str) -> str:
    """``root/part/...`` with single slashes (fsspec paths use ``/`` everywhere)."""
    return "/".join([root.rstrip("/"), *(p.strip("/") for p in parts)])


def url_of(fs: Any, inner: str) -> str:
    """The URL of ``inner`` on ``fs`` (``s3://bucket/key``)."""
    return str(fs.unstrip_protocol(inner))


def fingerprint_url(url: str) -> dict[str, Any]:
    """A manifest source record of an object: size, mtime and a sha256 of size, ETag, and
    the first and last MiB (ranged reads), so re-ingest skips unchanged objects.

    Raises:
        OSError: the object cannot be read (FileNotFoundError when it does not exist).
    """
    fs, inner = filesystem(url)
    info = fs.info(inner)
    if info.get("type") == "directory":
        raise IsADirectoryError(21, "is a prefix, not an object", url)
    size = int(info.get("size") or 0)
    etag = etag_of(info)
    try:
        modified = fs.modified(inner)
        mtime_ns = int(modified.timestamp() * 1e9) if isinstance(modified, datetime) else 0
    except (NotImplementedError, OSError, ValueError):
        mtime_ns = 0
    return {
        "path": url,
        "size_bytes": size,
        "mtime_ns": mtime_ns,
        "fingerprint": _digest(size, etag, lambda a, b: bytes(fs.cat_file(inner, start=a, end=b))),
    }


def etag_of(info: dict[str, Any]) -> str:
    """An object's ETag (GCS: its MD5) from ``fs.info``/``fs.find`` details, ``""`` if none."""
    return str(info.get("ETag") or info.get("etag") or info.get("md5Hash") or "")


def _digest(size: int, etag: str, read: Callable[[int, int | None], bytes]) -> str:
    """sha256 of size, ETag and the first and last MiB; ``read(start, end)`` reads bytes."""
    digest = hashlib.sha256(f"{size}:{etag}".encode())
    digest.update(read(0, min(size, FINGERPRINT_BYTES)))
    if size > FINGERPRINT_BYTES:
        digest.update(read(max(FINGERPRINT_BYTES, size - FINGERPRINT_BYTES), None))
    return digest.hexdigest()


def local_source(source: str | Path, fingerprint: str, cache_dir: Path | None) -> Path:
    """A local file with the content of ``source``, for PyAV (which needs a seekable file).

    A local path is returned as it is (no I/O). A URL's object is fetched once into
    ``cache_dir/<fingerprint><suffix>`` (``fingerprint``: the manifest's, so the cache is
    content-addressed), written under a temporary name and renamed, so concurrent tasks and
    later runs reuse it and an interrupted fetch leaves nothing. A fetched object whose
    fingerprint is not ``fingerprint`` (changed since ingest) is rejected, not cached.
    With ``$MANIWAV_SOURCE_CACHE_GB`` set, least recently used copies are removed after a
    fetch until the cache fits (:mod:`maniwav_data.store.source_cache`).

    Raises:
        InputError: no ``cache_dir``/``fingerprint`` for a URL, or the object cannot be fetched.
        MediaError: the object changed since ingest.
        ConfigError: fsspec or the protocol's package is missing.
    """
    if not is_url(source):
        return Path(source)
    url = str(source)
    if cache_dir is None or not fingerprint:
        raise InputError("a remote source needs a workspace cache and its fingerprint", url)
    suffix = PurePosixPath(url.rsplit("/", 1)[-1]).suffix.lower()
    cached = cache_dir / f"{fingerprint}{suffix}"
    limit = source_cache.limit_bytes()  # a bad limit fails before any download
    if cached.is_file():
        if limit is None:
            return cached
        try:
            source_cache.touch(cached)
            return cached
        except FileNotFoundError:  # pruned by another process just now: fetch it again
            pass
    fs, inner = filesystem(url)
    cache_dir.mkdir(parents=True, exist_ok=True)
    try:
        with atomic_path(cached) as tmp:
            etag = etag_of(fs.info(inner))
            fs.get_file(inner, str(tmp))
            with tmp.open("rb") as fh:

                def read(start: int, end: int | None) -> bytes:
                    fh.seek(start)
                    return fh.read(-1 if end is None else end - start)

                got = _digest(tmp.stat().st_size, etag, read)
            if got != fingerprint:
                raise MediaError("changed since ingest (fingerprint differs); re-run ingest", url)
    except OSError as err:
        raise InputError(f"cannot fetch ({err})", url) from err
    if limit is not None:
        source_cache.touch(cached)
        source_cache.prune(cache_dir, limit, keep=cached)
    return cached


# ------------------------------------------------------------------ datasets on object storage

REPLACING_SUFFIX = ".replacing"
"""Sibling prefix where a dataset that replaces an existing one is built (``OUT.replacing``)."""


def prefix_keys(fs: Any, root: str) -> list[str]:
    """Keys under the prefix ``root``, relative to it, sorted (``a/b.json``)."""
    if not fs.exists(root):
        return []
    base = root.rstrip("/") + "/"
    return sorted(p[len(base) :] for p in fs.find(root) if p.startswith(base))


def has_dataset(fs: Any, root: str, commit_keys: Sequence[str]) -> bool:
    """A dataset is readable at ``root``: its commit key (the last one written) exists."""
    return bool(fs.exists(join(root, commit_keys[-1])))


@contextmanager
def publishing(url: str, commit_keys: Sequence[str]) -> Iterator[tuple[Any, str]]:
    """``(fs, prefix)`` to write a dataset under, to be published at the prefix ``url``.

    The block writes the complete dataset under ``prefix``, the ``commit_keys`` last and
    in order (the dataset's root metadata: readers open those first, so a dataset without
    them is not one). Object stores have no rename, so:

    - nothing readable at ``url`` (no last commit key): ``prefix`` is ``url`` itself, and
      leftovers of an interrupted run there are removed first;
    - a dataset at ``url`` (a ``--force`` replace): ``prefix`` is ``url + .replacing``, and
      the old dataset stays untouched and readable while the new one is written. Only
      when the block has finished does :func:`_swap` move it into place, server side.

    After an exception nothing at ``url`` has changed; a ``.replacing`` leftover is removed
    by the next run.
    """
    fs, root = filesystem(url)
    staging = root.rstrip("/") + REPLACING_SUFFIX
    if fs.exists(staging):
        fs.rm(staging, recursive=True)
    if not has_dataset(fs, root, commit_keys):
        if fs.exists(root):
            fs.rm(root, recursive=True)
        yield fs, root
        return
    yield fs, staging
    _swap(fs, staging, root, commit_keys)


def _swap(fs: Any, staged: str, root: str, commit_keys: Sequence[str]) -> None:
    """Replace the dataset at ``root`` by the complete one at ``staged``.

    The old commit keys go first (new readers stop opening the old dataset, so none sees
    old metadata over new data), then every other key is copied server side (no data
    through this machine), the commit keys last, then keys only the old dataset had and
    the staged copy are removed. Readers see the old dataset, none during the copy, then
    the new one: never a mix.
    """
    new, old = prefix_keys(fs, staged), prefix_keys(fs, root)
    for key in reversed(commit_keys):
        if key in old:
            fs.rm_file(join(root, key))
    body = [k for k in new if k not in commit_keys]
    if body:
        fs.copy([join(staged, k) for k in body], [join(root, k) for k in body])
    for key in commit_keys:
        if key in new:
            fs.copy(join(staged, key), join(root, key))
    stale = [join(root, k) for k in sorted(set(old) - set(new))]
    if stale:
        fs.rm(stale)
    fs.rm(staged, recursive=True)


def put_tree(fs: Any, local: Path, root: str, commit_keys: Sequence[str]) -> None:
    """Upload the folder ``local`` under the prefix ``root``, the ``commit_keys`` last."""
    files = sorted(p.relative_to(local).as_posix() for p in local.rglob("*") if p.is_file())
    body = [f for f in files if f not in commit_keys]
    if body:  # one call: fsspec uploads them concurrently
        fs.put([str(local / f) for f in body], [join(root, f) for f in body])
    for key in commit_keys:
        if key in files:
            fs.put_file(str(local / key), join(root, key))
