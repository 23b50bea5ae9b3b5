"""Paths that may be fsspec URLs (``s3://``, ``gs://``, ``file://``) or plain local paths.

Stages that run on a cluster read and write through :func:`filesystem`, which returns an
fsspec filesystem and the path inside it; a plain path (or ``file://``) is the local
filesystem. Credentials and endpoints come from the usual places of each backend (for S3:
``AWS_ACCESS_KEY_ID``/``AWS_SECRET_ACCESS_KEY``, ``AWS_ENDPOINT_URL`` for an S3-compatible
server, or ``~/.aws``), never from our options, so they are not written into any output.

Sources (MP4s) are still read from local or shared folders: PyAV needs a seekable file, so
a remote source would have to be fetched to a temporary file on the worker first (not done
yet; see docs/scale-out.md).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from .errors import ConfigError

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
            "object-storage paths need fsspec (and s3fs/gcsfs): pip install 'maniwav-data[remote]'"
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
