"""Atomic writes: write beside the target, then rename.

An interrupted run never leaves a file that looks finished: readers see the old file or
the new one. Folders (zarr stores, datasets) are built under a temporary sibling name and
renamed into place the same way.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import time
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any


def write_bytes_atomic(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (same-folder temp file, fsync, rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        Path(tmp).replace(path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_json_atomic(path: str | Path, document: Any) -> None:
    """Write ``document`` as indented JSON atomically."""
    write_bytes_atomic(path, (json.dumps(document, indent=2, sort_keys=False) + "\n").encode())


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary sibling path to build a file or folder in; rename on success.

    On an exception the temporary is removed and ``path`` is left as it was. An existing
    ``path`` is replaced only after the new one is complete.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.parent / f".{path.name}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    old = path.parent / f".{path.name}.old-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    try:
        yield tmp
        if path.is_dir() and not path.is_symlink():
            path.rename(old)
            tmp.rename(path)
            shutil.rmtree(old, ignore_errors=True)
        else:
            tmp.replace(path)
    except BaseException:
        if old.exists() and not path.exists():  # the swap failed half-way: put it back
            old.rename(path)
        _remove_temporary(tmp)
        raise


def _remove_temporary(tmp: Path, attempts: int = 10, settle_s: float = 0.05) -> None:
    """Remove a temporary file or folder so that it stays removed: on Ctrl-C the writer
    interrupted is the caller's thread, and zarr's I/O thread may still store a chunk into
    the folder while it is being removed (seen as a hidden ``.X.tmp-PID-*`` holding one
    array after an interrupted ingest)."""
    for _ in range(attempts):
        if tmp.is_dir() and not tmp.is_symlink():
            shutil.rmtree(tmp, ignore_errors=True)
        else:
            tmp.unlink(missing_ok=True)
        time.sleep(settle_s)
        if not tmp.exists():
            return
