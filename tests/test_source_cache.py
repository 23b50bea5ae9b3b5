"""The size limit of the remote-source cache: least recently used copies go first, copies
in use (recent, or the one just fetched) stay, and a bad limit is a one-line error."""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest

from maniwav_data.errors import ConfigError
from maniwav_data.store import source_cache
from maniwav_data.store.remote import fingerprint_url, local_source

HOUR_S = 3600.0


def _aged(path: Path, hours: float) -> None:
    """Pretend ``path`` was last used ``hours`` ago (its mtime is left alone)."""
    st = path.stat()
    os.utime(path, ns=(int((time.time() - hours * HOUR_S) * 1e9), st.st_mtime_ns))


def test_prune_removes_least_recently_used_first_and_keeps_copies_in_use(tmp_path: Path) -> None:
    sizes = {"a.mp4": 400, "b.mp4": 300, "c.mp4": 200, "d.mp4": 100}
    for name, size in sizes.items():
        (tmp_path / name).write_bytes(b"x" * size)
    (tmp_path / ".e.mp4.tmp-1").write_bytes(b"x" * 999)  # a fetch in progress
    killed = tmp_path / ".f.mp4.tmp-2"  # a fetch killed hours ago
    killed.write_bytes(b"x" * 999)
    old_ns = int((time.time() - 7 * HOUR_S) * 1e9)
    os.utime(killed, ns=(old_ns, old_ns))
    _aged(tmp_path / "a.mp4", 1)
    _aged(tmp_path / "b.mp4", 3)  # used longest ago
    _aged(tmp_path / "c.mp4", 2)
    # d.mp4: just used
    removed = source_cache.prune(tmp_path, max_bytes=500)
    # the killed fetch's leftover, then the oldest use first until it fits (temporaries
    # do not count towards the size)
    assert [p.name for p in removed] == [".f.mp4.tmp-2", "b.mp4", "c.mp4"]
    assert sorted(p.name for p in tmp_path.iterdir()) == [".e.mp4.tmp-1", "a.mp4", "d.mp4"]
    # nothing old enough to remove: the cache stays above the limit rather than losing d
    _aged(tmp_path / "a.mp4", 0)
    assert source_cache.prune(tmp_path, max_bytes=0) == []
    assert source_cache.prune(tmp_path, max_bytes=0, keep=tmp_path / "a.mp4", recent_s=0) == [
        tmp_path / "d.mp4"
    ]


def test_fetches_keep_the_cache_under_the_limit(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    fs = pytest.importorskip("fsspec").filesystem("memory")
    blobs = {f"memory://cache-test/clip{k}.mp4": bytes([k]) * (3000 + k) for k in range(3)}
    for url, data in blobs.items():
        fs.pipe_file(url, data)
    prints = {url: fingerprint_url(url)["fingerprint"] for url in blobs}
    cache = tmp_path / "sources"
    monkeypatch.setenv(source_cache.LIMIT_ENV, str(7000 / 1e9))  # room for two copies
    urls = list(blobs)
    first = local_source(urls[0], prints[urls[0]], cache)
    second = local_source(urls[1], prints[urls[1]], cache)
    assert first.read_bytes() == blobs[urls[0]] and second.read_bytes() == blobs[urls[1]]
    _aged(first, 2)
    _aged(second, 1)
    assert local_source(urls[0], prints[urls[0]], cache) == first  # a hit marks it used
    mtime = first.stat().st_mtime_ns
    third = local_source(urls[2], prints[urls[2]], cache)
    # the second copy was the least recently used: it went to make room for the third
    assert sorted(p.name for p in cache.iterdir()) == sorted([first.name, third.name])
    assert first.stat().st_mtime_ns == mtime  # use is recorded without touching the content
    assert local_source(urls[1], prints[urls[1]], cache).read_bytes() == blobs[urls[1]]

    monkeypatch.setenv(source_cache.LIMIT_ENV, "lots")
    fs.pipe_file("memory://cache-test/clip9.mp4", b"y" * 10)
    with pytest.raises(ConfigError, match="MANIWAV_SOURCE_CACHE_GB must be a size in GB"):
        local_source("memory://cache-test/clip9.mp4", "f" * 64, cache)


def test_a_copy_this_user_may_not_retime_is_used_as_it_is(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    copy = tmp_path / "a.mp4"
    copy.write_bytes(b"x")

    def refuse(*args: object, **kwargs: object) -> None:
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "utime", refuse)
    source_cache.touch(copy)  # another user's copy on a shared cache: not an error
    copy.unlink()
    with pytest.raises(FileNotFoundError):  # gone is gone: the caller fetches it again
        source_cache.touch(copy)
