"""What discovery sees of a folder or a storage prefix: relative POSIX paths, nothing else.

:func:`maniwav_data.ingestion.discover.discover` decides sessions, layouts, roles and chapters from a
:class:`Listing` alone, so a local folder (:func:`list_folder`, an ``os.walk``) and an
fsspec prefix (:func:`list_prefix`, one recursive ``find``) holding the same tree are
discovered the same way by the same code. Nothing here opens a media file.

Two names of one file: a local symlink resolves to its target, so UMI's
``raw_videos/X.MP4`` link to ``demos/<name>/raw_video.mp4`` is one recording. Object
storage has no links: uploading such a tree (``aws s3 sync``, ``fsspec put``) stores the
content again under the link's name. An object therefore carries its content key (size and
ETag, the MD5 of its bytes or of its parts), which discovery uses for exactly UMI's case
only, a ``raw_videos/`` object equal to a ``demos/*/raw_video.mp4`` of its session; two
objects are otherwise two recordings even with equal bytes (users copy one mapping or
calibration video into several sessions, and each session keeps it, as locally).
"""

from __future__ import annotations

import os
import posixpath
import stat
from dataclasses import dataclass
from pathlib import Path

from maniwav_data.errors import InputError

from .remote import MP4_SUFFIXES, etag_of, filesystem, url_of


@dataclass(frozen=True)
class ListedFile:
    """One MP4/MOV under a listing's root.

    Attributes:
        rel: POSIX path below the root (``raw_videos/GX010003.MP4``).
        location: what a recording's chapter records: the local path (root joined with
            ``rel``, links not resolved) or the object's URL (``s3://bucket/key``).
        size_bytes: the size of the content (a link's target).
        identity: equal for two names of one file: the resolved local path, or the URL.
        content: an object's ``"<size>:<ETag>"`` (None locally, or without an ETag).
        via_link: local only: ``rel`` passes through a top-level child folder that is a
            symlink. Such a child is followed only when it is itself a session root (as
            ``os.walk`` follows its top but no link below it).
    """

    rel: str
    location: Path | str
    size_bytes: int
    identity: Path | str
    content: str | None = None
    via_link: bool = False


@dataclass(frozen=True)
class Listing:
    """The MP4/MOV files (hidden names, ``.*``, left out) and the folders below ``root``.

    ``dirs`` holds every folder as a POSIX path below the root, including the prefixes that
    object keys imply (object storage has no empty folders, so an empty local folder is the
    one thing a listing of an upload lacks; discovery only asks about folders holding
    recordings or UMI's ``raw_videos``/``demos``, which an upload keeps). ``remote``: the
    root is a prefix URL (a listing of object storage), else a local folder.
    """

    root: Path | str
    files: tuple[ListedFile, ...]
    dirs: frozenset[str]
    remote: bool = False

    def location(self, rel: str) -> Path | str:
        """The path or URL of ``rel`` below the root (``""``: the root)."""
        if not rel:
            return self.root
        if not self.remote:
            return Path(self.root) / rel
        return f"{str(self.root).rstrip('/')}/{rel}"


NOT_REGULAR = "not a regular file (a FIFO, socket or device): skipped"


def _is_recording_name(name: str) -> bool:
    return name.lower().endswith(MP4_SUFFIXES) and not name.startswith(".")


def list_folder(root: Path, errors: list[InputError]) -> Listing:
    """A local folder's listing (links below the top-level children are not followed).

    Folders that cannot be read are appended to ``errors`` (one :class:`InputError` each)
    and left out.
    """

    def onerror(err: OSError) -> None:
        errors.append(InputError(f"cannot read folder ({err.strerror})", err.filename))

    files: list[ListedFile] = []
    dirs: set[str] = set()

    def walk(top: Path, prefix: str, via_link: bool) -> list[str]:
        linked: list[str] = []
        for dirpath, dirnames, filenames in os.walk(top, onerror=onerror, followlinks=False):
            here = Path(dirpath)
            rel_dir = here.relative_to(top).as_posix()
            rel_dir = prefix if rel_dir == "." else posixpath.join(prefix, rel_dir)
            for d in dirnames:
                rel = posixpath.join(rel_dir, d) if rel_dir else d
                dirs.add(rel)
                if not rel_dir and not via_link and (here / d).is_symlink():
                    linked.append(d)
            for name in filenames:
                if not _is_recording_name(name):
                    continue
                path = here / name
                try:
                    real = path.resolve()
                    st = path.stat()
                    size = st.st_size
                except (OSError, RuntimeError):  # a dangling link or a loop: ingest reports it
                    real, size = path.absolute(), 0
                else:
                    if not stat.S_ISREG(st.st_mode):  # opening a FIFO would block forever
                        errors.append(InputError(NOT_REGULAR, path))
                        continue
                rel = posixpath.join(rel_dir, name) if rel_dir else name
                files.append(ListedFile(rel, path, size, real, via_link=via_link))
        return linked

    for child in walk(root, "", False):
        walk(root / child, child, True)
    files.sort(key=lambda f: f.rel)
    return Listing(root, tuple(files), frozenset(dirs))


def list_prefix(url: str) -> Listing:
    """Every object below ``url`` (a prefix), in one recursive listing.

    Raises:
        InputError: the prefix cannot be listed.
        ConfigError: fsspec or the protocol's package is missing.
    """
    fs, inner = filesystem(url)
    try:
        found = fs.find(inner, withdirs=True, detail=True)
    except OSError as err:
        raise InputError(f"cannot list ({err})", url) from err
    base = inner.rstrip("/") + "/"
    files: list[ListedFile] = []
    dirs: set[str] = set()
    for key, info in found.items():
        key = str(key).rstrip("/")
        if not key.startswith(base):
            continue
        rel = key[len(base) :]
        parent = posixpath.dirname(rel)
        while parent:  # a key implies its prefixes as folders
            dirs.add(parent)
            parent = posixpath.dirname(parent)
        if info.get("type") == "directory":
            dirs.add(rel)
        elif _is_recording_name(posixpath.basename(rel)):
            size = int(info.get("size") or 0)
            etag = etag_of(info)
            object_url = url_of(fs, key)
            content = f"{size}:{etag}" if etag else None
            files.append(ListedFile(rel, object_url, size, object_url, content))
    files.sort(key=lambda f: f.rel)
    return Listing(url_of(fs, inner), tuple(files), frozenset(dirs), remote=True)
