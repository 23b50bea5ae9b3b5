"""Size limit of the cache of remote sources fetched for decoding.

PyAV needs a local, seekable file, so a remote MP4 that a stage decodes is fetched once into
a cache (:func:`maniwav_data.remote.local_source`). GoPro files are gigabytes each; with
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

from .errors import ConfigError

LIMIT_ENV = "MANIWAV_SOURCE_CACHE_GB"
RECENT_S = 600.0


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
    """Record a use of ``path`` (its access time; the modification time is kept)."""
    st = path.stat()
    os.utime(path, ns=(time.time_ns(), st.st_mtime_ns))


def prune(
    cache_dir: Path,
    max_bytes: int,
    keep: Path | None = None,
    recent_s: float = RECENT_S,
) -> list[Path]:
    """Remove least recently used copies until ``cache_dir`` holds at most ``max_bytes``.

    Copies used in the last ``recent_s`` seconds, ``keep``, and temporaries of fetches in
    progress (names starting with ``.``) are left. Returns the removed paths (oldest use
    first); the cache may stay above the limit when only such copies remain.
    """
    if not cache_dir.is_dir():
        return []
    now = time.time()
    entries = []
    for p in cache_dir.iterdir():
        if p.name.startswith(".") or not p.is_file():
            continue
        try:
            st = p.stat()
        except FileNotFoundError:  # removed by a concurrent prune
            continue
        entries.append((st.st_atime, st.st_size, p))
    total = sum(size for _, size, _ in entries)
    removed: list[Path] = []
    for used, size, p in sorted(entries, key=lambda e: e[0]):
        if total <= max_bytes:
            break
        if p == keep or now - used < recent_s:
            continue
        p.unlink(missing_ok=True)
        total -= size
        removed.append(p)
    return removed
