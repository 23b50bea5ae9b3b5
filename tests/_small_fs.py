"""A real small filesystem to fill: a size-limited tmpfs mounted for one test.

``RLIMIT_FSIZE`` (tests/test_writing_safety.py) limits each file, and a monkeypatched
``ENOSPC`` hits one call; a filesystem that is really full fails every writer (FFmpeg,
libsndfile, matplotlib, zarr, pyarrow) the way a user's disk does, at whatever byte it is
writing. Mounting needs root; elsewhere the tests using it are skipped (the RLIMIT tests
still run).
"""

from __future__ import annotations

import os
import shutil
import subprocess
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

FILLER = "filler.bin"


class SmallFs:
    """A mounted tmpfs at ``root``, filled with :meth:`leave` to leave a few bytes free."""

    def __init__(self, root: Path) -> None:
        self.root = root

    def free_bytes(self) -> int:
        return shutil.disk_usage(self.root).free

    def leave(self, n_bytes: int) -> None:
        """Fill the filesystem so that about ``n_bytes`` stay free."""
        filler = self.root / FILLER
        filler.unlink(missing_ok=True)
        size = max(0, self.free_bytes() - n_bytes)
        fd = os.open(filler, os.O_WRONLY | os.O_CREAT, 0o644)
        try:
            if size:
                os.posix_fallocate(fd, 0, size)
        finally:
            os.close(fd)

    def empty(self) -> None:
        (self.root / FILLER).unlink(missing_ok=True)


def can_mount() -> bool:
    return os.geteuid() == 0 and shutil.which("mount") is not None


@contextmanager
def small_fs(where: Path, size_mb: int = 20) -> Iterator[SmallFs | None]:
    """A ``size_mb`` tmpfs mounted at ``where`` (None when it cannot be mounted)."""
    where.mkdir(parents=True, exist_ok=True)
    if not can_mount():
        yield None
        return
    mounted = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={size_mb}m", "tmpfs", str(where)],
        capture_output=True,
    )
    if mounted.returncode != 0:
        yield None
        return
    try:
        yield SmallFs(where)
    finally:
        subprocess.run(["umount", "-l", str(where)], capture_output=True)
