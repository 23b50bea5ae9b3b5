"""Atomic writes: write beside the target, then rename.

An interrupted run never leaves a file that looks finished: readers see the old file or
the new one. Folders (zarr stores, datasets) are built under a temporary sibling name and
renamed into place the same way.

Temporaries are named ``.<name>.tmp-<pid>-<random>`` (and ``.<name>.old-<pid>-<random>``
for the old folder during a swap), so the next write of the same target can tell the
leftovers of a killed run (its process is gone) from a write in progress, and remove
them (:func:`remove_stale_temporaries`). Files are created with the mode the umask gives
(0644 under umask 022), as ``open`` would, not mkstemp's 0600.

Running out of space (or writing into a read-only folder) is a :class:`StorageError`
naming the path, not a bare ``OSError``.
"""

from __future__ import annotations

import errno
import json
import os
import re
import shutil
import time
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from maniwav_data.errors import StorageError

TEMPORARY_KINDS = ("tmp", "old", "shard")
"""What a leftover beside a target can be: a file or folder being built, the old folder
of a swap, a scratch folder of an export (see :func:`temporary_name`)."""

_TEMPORARY = re.compile(r"^\.(?P<name>.+)\.(?P<kind>tmp|old|shard)-(?P<pid>\d+)-[0-9a-z_]+$")
_NO_SPACE = {errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS}
_NOT_ALLOWED = {errno.EACCES, errno.EPERM}


def temporary_name(name: str, kind: str = "tmp") -> str:
    """``.<name>.<kind>-<pid>-<random>``: a hidden sibling name of this process."""
    return f".{name}.{kind}-{os.getpid()}-{uuid.uuid4().hex[:8]}"


def pid_alive(pid: int) -> bool:
    """Whether process ``pid`` exists on this machine (another user's counts)."""
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    except OverflowError:
        return False
    return True


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        path.unlink(missing_ok=True)


def remove_stale_temporaries(path: str | Path) -> list[Path]:
    """Remove the temporaries of ``path`` left by killed runs; return what was removed.

    Only leftovers whose process is gone are touched, so a write in progress in another
    process is safe. The old folder of a swap that was cut off between its two renames
    (``path`` itself missing) is put back instead of removed. Best effort: an entry that
    cannot be removed is left.
    """
    path = Path(path)
    return _sweep(path.parent, path.name)


def sweep_folder(folder: str | Path) -> list[Path]:
    """:func:`remove_stale_temporaries` for every target in ``folder`` (a stage's output
    folder at its start: a target it will not write again keeps no leftovers either)."""
    return _sweep(Path(folder), None)


def _sweep(folder: Path, name: str | None) -> list[Path]:
    removed: list[Path] = []
    prefix = f".{name}." if name is not None else "."
    try:
        entries = [p for p in folder.iterdir() if p.name.startswith(prefix)]
    except OSError:
        return removed
    for entry in entries:
        match = _TEMPORARY.match(entry.name)
        if not match or name not in (None, match["name"]) or pid_alive(int(match["pid"])):
            continue
        target = folder / match["name"]
        try:
            if match["kind"] == "old" and not os.path.lexists(target):
                entry.rename(target)
                continue
            _remove(entry)
        except OSError:
            continue
        removed.append(entry)
    return removed


def storage_error(err: OSError, path: str | Path, writing: bool = False) -> StorageError | None:
    """The one-line error for a write that failed for lack of space or permission, else
    None. Names the file the OS named, else ``path``.

    A permission error counts only when ``writing`` (the failed call was a write) or it
    is about a file beside ``path``: one about a source read while building is not a
    write error.
    """
    if err.errno in _NO_SPACE:
        problem = "disk full" if err.errno in (errno.ENOSPC, errno.EDQUOT) else "cannot write"
    elif err.errno in _NOT_ALLOWED and (
        writing or str(err.filename or "").startswith(str(Path(path).parent))
    ):
        problem = "cannot write (permission denied)"
    else:
        return None
    return StorageError(f"{problem} ({err.strerror or err})", err.filename or path)


def _mkdir(folder: Path) -> None:
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:  # no space, read-only, not ours, a file in the way
        raise (
            storage_error(err, folder, writing=True)
            or StorageError(f"cannot create the folder ({err.strerror or err})", folder)
        ) from err


def write_bytes_atomic(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (same-folder temp file, fsync, rename).

    Raises:
        StorageError: the disk is full or the folder is not writable.
    """
    path = Path(path)
    _mkdir(path.parent)
    remove_stale_temporaries(path)
    tmp = path.parent / temporary_name(path.name)
    try:
        # os.open with 0o666 gives the umask's mode, like open(); mkstemp would give 0600
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        tmp.replace(path)
    except BaseException as err:
        tmp.unlink(missing_ok=True)
        if isinstance(err, OSError) and (wrapped := storage_error(err, path, True)) is not None:
            raise StorageError(wrapped.message, path) from err  # the target, not the temporary
        raise


def write_json_atomic(path: str | Path, document: Any) -> None:
    """Write ``document`` as indented JSON atomically."""
    write_bytes_atomic(path, (json.dumps(document, indent=2, sort_keys=False) + "\n").encode())


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary sibling path to build a file or folder in; rename on success.

    On an exception the temporary is removed and ``path`` is left as it was. An existing
    ``path`` is replaced only after the new one is complete. Leftovers of killed runs
    beside ``path`` are removed first (:func:`remove_stale_temporaries`).

    Raises:
        StorageError: the disk filled up, or the folder is not writable, while building.
    """
    path = Path(path)
    _mkdir(path.parent)
    remove_stale_temporaries(path)
    tmp = path.parent / temporary_name(path.name)
    old = path.parent / temporary_name(path.name, "old")
    try:
        yield tmp
        if path.is_dir() and not path.is_symlink():
            path.rename(old)
            tmp.rename(path)
            shutil.rmtree(old, ignore_errors=True)
        else:
            tmp.replace(path)
    except BaseException as err:
        if old.exists() and not path.exists():  # the swap failed half-way: put it back
            old.rename(path)
        _remove_temporary(tmp)
        named: BaseException = err
        if isinstance(err, OSError) and (wrapped := storage_error(err, path)) is not None:
            named = wrapped
        if isinstance(named, StorageError) and (named.path or "").startswith(str(tmp)):
            # name the file as the user will find it, not inside our temporary
            assert named.path is not None
            named = StorageError(named.message, f"{path}{named.path[len(str(tmp)) :]}")
        if named is not err:
            raise named from err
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
