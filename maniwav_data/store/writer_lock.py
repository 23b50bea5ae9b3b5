"""One writer at a time per workspace.

Two stages writing one workspace at once would each write the manifest (or the episodes
table, ``augment/``) from what they read at their start, and the last one would drop what
the other wrote. A stage that writes a local workspace therefore holds an exclusive
``flock`` on ``WORKSPACE/.maniwav.lock`` while it runs; a second writer is refused at once
with a one-line error naming the stage and process that holds it (the lock is the
kernel's, so a killed writer releases it with its last file descriptor).

Object storage has no locks: there ingest merges its records into the manifest as it is
when it writes (:func:`maniwav_data.ingestion.run.ingest`), so two ingests into one workspace
both stay recorded unless they write within the same moment.
"""

from __future__ import annotations

import os
import socket
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from maniwav_data.errors import WorkspaceError

from .location import Location

LOCK_FILE = ".maniwav.lock"

try:
    import fcntl
except ImportError:  # not POSIX: no locking, as on object storage
    fcntl = None  # type: ignore[assignment]


@contextmanager
def workspace_lock(workspace: Location | str | Path, stage: str) -> Iterator[None]:
    """Hold the workspace's writer lock for ``stage`` (``ingest``, ``split``...).

    Raises:
        WorkspaceError: another process holds it.
    """
    loc = Location.of(workspace)
    if loc.remote or fcntl is None:
        yield
        return
    loc.makedirs()
    path = Path(loc.url) / LOCK_FILE
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 200, 0).decode(errors="replace").strip() or "another process"
            raise WorkspaceError(
                f"another maniwav stage is writing this workspace ({holder}); "
                "wait for it to finish, then run this again",
                loc.path,
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{stage}, pid {os.getpid()} on {socket.gethostname()}\n".encode(), 0)
        yield
    finally:
        os.close(fd)  # releases the lock; the file stays, removing it would race
