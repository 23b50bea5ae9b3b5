"""Size limit of the cache of remote sources fetched for decoding.

PyAV needs a local, seekable file, so a remote MP4 that a stage decodes is fetched once into
a cache (:func:`maniwav_data.store.remote.local_source`). GoPro files are gigabytes each; with
``MANIWAV_SOURCE_CACHE_GB`` set, each fetch is followed by :func:`prune`, which removes the
least recently used copies until the cache fits. Use is recorded in the file's access
time (set explicitly, so ``noatime`` mounts do not matter); the modification time stays
the fetch time. A copy used in the last :data:`RECENT_S` seconds is never removed: another
task of the same run may be about to open it (an already open copy stays readable after
removal anyway, on POSIX).
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path

from maniwav_data.errors import ConfigError

LIMIT_ENV = "MANIWAV_SOURCE_CACHE_GB"
RECENT_S = 600.0
STALE_TEMPORARY_S = 6 * 3600.0
"""A fetch temporary older than this belongs to a fetch that was killed."""


def limit_bytes() -> int | None:
    """The cache limit from ``$MANIWAV_SOURCE_CACHE_GB`` (decimal GB), None when unset.

    Raises:
        ConfigError: when it is not a non-negative number.
    """
    text = os.environ.get(LIMIT_ENV, "").strip()
    if not text:
        return None
    try:
        gb = float(text)
    except ValueError:
        gb = math.nan
    if not math.isfinite(gb) or gb < 0:
        raise ConfigError(f"{LIMIT_ENV} must be a size in GB (e.g. 200), got {text!r}")
    return int(gb * 1e9)


def touch(path: Path) -> None:
    """Record a use of ``path`` (its access time; the modification time is kept).

    Best effort: a copy this user may not retime (another user's, a read-only mount) is
    used as it is.

    Raises:
        FileNotFoundError: ``path`` is gone (removed by a prune in another process).
    """
    st = path.stat()
    try:
        os.utime(path, ns=(time.time_ns(), st.st_mtime_ns))
    except FileNotFoundError:
        raise
    except OSError:  # not ours to retime: it is only a hint for pruning
        pass


def prune(
    cache_dir: Path,
    max_bytes: int,
    keep: Path | None = None,
    recent_s: float = RECENT_S,
) -> list[Path]:
    """Remove least recently used copies until ``cache_dir`` holds at most ``max_bytes``.

    Copies used in the last ``recent_s`` seconds, ``keep``, and temporaries of fetches in
    progress (names starting with ``.``) are left; temporaries older than
    :data:`STALE_TEMPORARY_S` (a fetch that was killed) are removed and not counted.
    Returns the removed paths (oldest use first); the cache may stay above the limit when
    only such copies remain.
    """
    if not cache_dir.is_dir():
        return []
    now = time.time()
    entries = []
    removed: list[Path] = []
    for p in cache_dir.iterdir():
        try:
            st = p.stat()
        except FileNotFoundError:  # removed by a concurrent prune
            continue
        if not p.is_file():
            continue
        if p.name.startswith("."):
            if now - st.st_mtime > STALE_TEMPORARY_S:
                p.unlink(missing_ok=True)
                removed.append(p)
            continue
        entries.append((st.st_atime, st.st_size, p))
    total = sum(size for _, size, _ in entries)
    for _, size, p in sorted(entries, key=lambda e: e[0]):
        if total <= max_bytes:
            break
        if p == keep:
            continue
        try:  # again: another process may have used it since the listing
            used = p.stat().st_atime
        except FileNotFoundError:
            total -= size
            continue
        if now - used < recent_s:
            continue
        p.unlink(missing_ok=True)
        total -= size
        removed.append(p)
    return removed
