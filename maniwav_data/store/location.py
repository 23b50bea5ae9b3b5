"""A file or folder on this machine or on object storage, named alike (``loc / "a.json"``).

A workspace (and the report or dataset written into it) may live on object storage
(``s3://bucket/ws``, ``gs://...``) as well as in a local folder. Stages never join paths or
rename files themselves; they go through a :class:`Location`:

* small documents (manifest, calibration, episodes tables) are read and written whole:
  a local file is written beside the target and renamed, an object is one ``PUT``, which
  object stores make visible at once, complete or not at all;
* files and folders built by libraries that want a local path (zarr stores, parquet,
  figures) are built in a local temporary under :meth:`Location.output` and committed when
  the block ends without error: renamed into place locally, uploaded to object storage;
* zarr stores are read in place (:meth:`Location.open_group`), chunk by chunk, through
  fsspec on object storage.

On object storage a folder cannot be swapped in one step: a folder is uploaded with its
commit keys (the files a reader opens first: ``zarr.json``, ``augment.json``,
``report.json``) last, beside the old one when there is one, and moved into place only
when complete (:func:`maniwav_data.store.remote.publishing`); and the manifest, written after
the recording stores it names, is the workspace's own commit point.
"""

from __future__ import annotations

import json
import os
import posixpath
import shutil
import tempfile
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from functools import cached_property
from pathlib import Path, PurePosixPath
from typing import Any

from maniwav_data.errors import ConfigError, InputError

from .atomic import atomic_path, write_bytes_atomic
from .remote import (
    REPLACING_SUFFIX,
    filesystem,
    fingerprint_url,
    is_url,
    join,
    publishing,
    put_tree,
    url_of,
)
from .schema import parse_json

_MISSING = (FileNotFoundError, IsADirectoryError, NotADirectoryError)

CACHE_ENV = "MANIWAV_CACHE_DIR"
"""Overrides where sources of a workspace on object storage are cached on this machine."""


def user_cache_dir() -> Path:
    """This machine's cache of maniwav (``$MANIWAV_CACHE_DIR``, else ``~/.cache/maniwav``)."""
    given = os.environ.get(CACHE_ENV)
    if given:
        return Path(given)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "maniwav"


class Location:
    """A file or folder: a local path or an fsspec URL, read and written alike.

    ``loc / "recordings/x.zarr"`` is a location again (as zarr's ``StorePath``), so stages
    name places by locations from the workspace down and never test what kind of path
    they hold. Methods that take ``rel`` act on ``self / rel`` (``rel=""``: on ``self``).

    Pickles as its URL (the filesystem object is made again where it is used), so a
    location travels to process-pool and Dask workers as plain data.
    """

    def __init__(self, root: str | Path) -> None:
        self.remote = is_url(root)
        text = str(root)
        self.url = (
            text.rstrip("/") if self.remote else str(Path(text.removeprefix("file://")).absolute())
        )

    @classmethod
    def of(cls, where: Location | str | Path) -> Location:
        """``where`` itself when it is a location already (what the stages hand down),
        else the location of a folder or URL a caller gave (a public call's argument)."""
        return where if isinstance(where, Location) else cls(where)

    def __reduce__(self) -> tuple[Any, tuple[str]]:
        return (Location, (self.url,))

    def __str__(self) -> str:
        return self.url

    def __repr__(self) -> str:
        return f"Location({self.url!r})"

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Location) and other.url == self.url

    def __hash__(self) -> int:
        return hash(self.url)

    def __truediv__(self, rel: str) -> Location:
        """The file or folder ``rel`` (``recordings/x.zarr``) below this one."""
        return self.child(rel)

    @cached_property
    def _fs(self) -> tuple[Any, str]:
        return filesystem(self.url)

    @property
    def fs(self) -> Any:
        """The fsspec filesystem (remote locations only need it)."""
        return self._fs[0]

    @property
    def path(self) -> Path | str:
        """The location as results hand it to callers: a :class:`Path` here, else the URL."""
        return self.url if self.remote else Path(self.url)

    @property
    def local(self) -> Path:
        """The local path, for libraries that want one.

        Raises:
            ConfigError: the location is on object storage.
        """
        if self.remote:
            raise ConfigError("needs a local path, not a URL", self.url)
        return Path(self.url)

    @property
    def name(self) -> str:
        """The last part of the path or URL (``clip.mp4``)."""
        return self.url.rsplit("/", 1)[-1] if self.remote else Path(self.url).name

    @property
    def suffix(self) -> str:
        """The name's suffix (``.mp4``), as :attr:`pathlib.PurePath.suffix`."""
        return PurePosixPath(self.name).suffix

    @property
    def stem(self) -> str:
        """The name without its suffix."""
        return PurePosixPath(self.name).stem

    @property
    def parent(self) -> Location:
        """The folder (prefix) that holds this one; a bucket is its own parent."""
        if not self.remote:
            return Location(Path(self.url).parent)
        scheme, _, rest = self.url.partition("://")
        return Location(f"{scheme}://{rest.rsplit('/', 1)[0]}") if "/" in rest else self

    def with_name(self, name: str) -> Location:
        """The sibling ``name`` of this location (``OUT`` -> ``OUT.shards``)."""
        if not self.remote:
            return Location(Path(self.url).with_name(name))
        return Location(f"{self.url.rsplit('/', 1)[0]}/{name}")

    def resolved(self) -> Location:
        """Symbolic links resolved here (a moved or linked file keyed by its real path);
        a URL is itself."""
        if self.remote:
            return self
        try:
            return Location(Path(self.url).resolve())
        except OSError:
            return self

    def child(self, rel: str) -> Location:
        """``self / rel``: ``..`` and ``.`` are folded in a URL, kept in a local path."""
        if not self.remote:
            return Location(Path(self.url) / rel)
        scheme, _, rest = self.url.partition("://")
        return Location(f"{scheme}://{posixpath.normpath('/'.join([rest, rel.strip('/')]))}")

    def relative_to(self, other: Location) -> str:
        """This location's path below ``other`` (``a/b.json``).

        Raises:
            ValueError: it is not below ``other``.
        """
        base = other.url.rstrip("/") + "/"
        if not self.url.startswith(base):
            raise ValueError(f"{self.url} is not below {other.url}")
        return self.url[len(base) :]

    def _inner(self, rel: str) -> str:
        return join(self._fs[1], rel) if rel else self._fs[1]

    def makedirs(self) -> None:
        """Create the folder (object stores have no folders: nothing to do there)."""
        if not self.remote:
            Path(self.url).mkdir(parents=True, exist_ok=True)

    def exists(self, rel: str = "") -> bool:
        """Whether the file (or folder, or prefix) ``rel`` exists.

        Raises:
            InputError: object storage refused the request (credentials, permissions).
        """
        if not self.remote:
            return (Path(self.url) / rel).exists()
        try:
            return bool(self.fs.exists(self._inner(rel)))
        except OSError as err:
            raise InputError(f"cannot read ({err})", self.child(rel)) from err

    def is_file(self, rel: str = "") -> bool:
        """Whether a file (object) exists at ``rel``; False when it cannot be asked."""
        if not self.remote:
            return (Path(self.url) / rel).is_file()
        try:
            return bool(self.fs.isfile(self._inner(rel)))
        except OSError:
            return False

    def info(self) -> dict[str, Any] | None:
        """``fs.info`` of an object (``type`` is ``"file"``, or ``"directory"`` for a
        prefix or folder), or None when nothing exists here.

        Raises:
            InputError: it cannot be asked (no access, no such bucket endpoint...).
        """
        if not self.remote:
            here = Path(self.url)
            if here.is_file():
                return {"name": self.url, "type": "file", "size": here.stat().st_size}
            return {"name": self.url, "type": "directory"} if here.is_dir() else None
        inner = self._inner("")
        try:
            if self.fs.isfile(inner):
                return dict(self.fs.info(inner))
            if self.fs.isdir(inner):
                return {"name": inner, "type": "directory"}
        except OSError as err:
            raise InputError(f"cannot list ({err})", self.url) from err
        return None

    def glob(self, pattern: str) -> list[Location]:
        """Files matching ``pattern`` (``*`` within one name) below this folder, sorted;
        none when object storage cannot be asked."""
        if not self.remote:
            return [Location(p) for p in sorted(Path(self.url).glob(pattern))]
        try:
            found = self.fs.glob(self._inner(pattern))
        except OSError:
            return []
        return [Location(u) for u in sorted(url_of(self.fs, str(p)) for p in found)]

    @contextmanager
    def open(self, mode: str = "rb") -> Iterator[Any]:
        """The file opened for reading (``rb``, ``r``); on object storage a buffered,
        seekable fsspec file that reads ranges on demand.

        Raises:
            FileNotFoundError: when it does not exist.
        """
        if not self.remote:
            with open(self.url, mode) as fh:
                yield fh
            return
        with self.fs.open(self._inner(""), mode) as fh:
            yield fh

    def read_bytes(self, rel: str = "") -> bytes:
        """The bytes of ``rel``.

        Raises:
            FileNotFoundError: when it does not exist.
            InputError: object storage refused the request (credentials, permissions).
        """
        path = self.child(rel) if rel else self
        try:
            if not self.remote:
                return Path(path.url).read_bytes()
            return bytes(self.fs.cat_file(self._inner(rel)))
        except _MISSING:
            raise
        except OSError as err:
            if not self.remote:
                raise
            raise InputError(f"cannot read ({err})", path) from err

    def read_json(self, rel: str, schema: str) -> dict[str, Any]:
        """A JSON document we wrote, validated against ``schema``.

        Raises:
            FileNotFoundError: when it does not exist.
            SchemaError: when it is not JSON or does not validate.
        """
        return parse_json(self.read_bytes(rel), schema, self.child(rel))

    def write_bytes(self, rel: str, data: bytes) -> None:
        """Write ``rel`` whole: atomically renamed here, one PUT on object storage.

        Raises:
            InputError: object storage refused the write (no bucket, no permission).
        """
        if not self.remote:
            write_bytes_atomic(Path(self.url) / rel, data)
            return
        try:
            self.fs.pipe_file(self._inner(rel), data)
        except OSError as err:
            raise InputError(f"cannot write ({err})", self.child(rel)) from err

    def read_many(self, rels: Sequence[str]) -> list[bytes]:
        """The bytes of each of ``rels``, in order; object storage fetches them concurrently.

        Raises:
            FileNotFoundError: when one does not exist.
        """
        if not self.remote:
            return [(Path(self.url) / rel).read_bytes() for rel in rels]
        paths = [self._inner(rel) for rel in rels]
        got = self.fs.cat(paths, on_error="raise") if paths else {}
        if len(paths) == 1 and not isinstance(got, dict):
            got = {paths[0]: got}
        return [bytes(got[p]) for p in paths]

    def write_many(self, files: dict[str, bytes]) -> None:
        """Write each ``{rel: bytes}`` whole (see :meth:`write_bytes`); object storage
        writes them in one concurrent batch instead of a round trip per file."""
        if not self.remote:
            for rel, data in files.items():
                write_bytes_atomic(Path(self.url) / rel, data)
            return
        if files:
            self.fs.pipe({self._inner(rel): data for rel, data in files.items()})

    def write(self, data: bytes) -> None:
        """Write this file whole (see :meth:`write_bytes`)."""
        self.write_bytes("", data)

    def write_json(self, rel: str, document: Any) -> None:
        """Write ``document`` as indented JSON (see :meth:`write_bytes`)."""
        self.write_bytes(rel, (json.dumps(document, indent=2) + "\n").encode())

    @contextmanager
    def output(self, rel: str = "", commit_keys: Sequence[str] = ()) -> Iterator[Path]:
        """A local path to build the file or folder ``rel`` (``""``: this one) in,
        committed on success.

        Here: a temporary sibling renamed into place (:func:`maniwav_data.store.atomic.atomic_path`).
        On object storage: a local temporary, uploaded when the block ends without error
        (see :meth:`upload` for folders and ``commit_keys``); on an error nothing is
        uploaded.
        """
        if not rel:
            with self.parent.output(self.name, commit_keys) as built:
                yield built
            return
        if not self.remote:
            with atomic_path(Path(self.url) / rel) as tmp:
                yield tmp
            return
        with tempfile.TemporaryDirectory(prefix="maniwav-upload-") as tmp_dir:
            local = Path(tmp_dir) / Path(rel).name
            yield local
            self.upload(local, rel, commit_keys)

    def upload(self, local: Path, rel: str, commit_keys: Sequence[str] = ()) -> None:
        """Copy the local file or folder ``local`` to ``rel``, replacing what was there.

        A file is one PUT. A folder on object storage is published with
        :func:`maniwav_data.store.remote.publishing`: its ``commit_keys`` (the files a reader
        opens first: ``zarr.json``, ``report.json``, ``meta/info.json``) are written last,
        and an existing folder stays whole and readable until the new one is complete.

        Raises:
            ConfigError: a folder on object storage without ``commit_keys``.
            InputError: object storage refused the upload (no bucket, no permission).
        """
        if not self.remote:
            with atomic_path(Path(self.url) / rel) as tmp:
                if local.is_dir():
                    shutil.copytree(local, tmp)
                else:
                    shutil.copy2(local, tmp)
            return
        if local.is_dir() and not commit_keys:
            raise ConfigError(f"uploading the folder {rel} needs its commit keys", self.url)
        try:
            if not local.is_dir():
                self.fs.put_file(str(local), self._inner(rel))
                return
            with publishing(join(self.url, rel), commit_keys) as (fs, prefix):
                put_tree(fs, local, prefix, commit_keys)
        except OSError as err:  # no bucket, no permission, expired credentials...
            raise InputError(f"cannot write ({err})", self.child(rel)) from err

    @contextmanager
    def publishing(self, commit_keys: Sequence[str]) -> Iterator[Location]:
        """Where to write a folder that is published here on object storage, its
        ``commit_keys`` last: this prefix when no dataset is here yet, else a sibling
        ``.replacing`` prefix, moved into place when the block ends without error (see
        :func:`maniwav_data.store.remote.publishing`); the old one stays readable until then.

        Raises:
            ConfigError: a local location (a local folder is renamed into place instead:
                :meth:`output`).
        """
        if not self.remote:
            raise ConfigError("publishing is for object storage, not a local folder", self.url)
        with publishing(self.url, commit_keys) as (fs, prefix):
            yield Location(url_of(fs, prefix))

    @property
    def replacing(self) -> Location:
        """The sibling (``OUT.replacing``) where :meth:`publishing` builds a folder that
        replaces this one on object storage."""
        return self.with_name(self.name + REPLACING_SUFFIX)

    @contextmanager
    def as_local(self) -> Iterator[Path]:
        """The file or folder as a local path for the block: itself here; on object
        storage a temporary copy, fetched first and removed after.

        Raises:
            InputError: object storage refused the fetch (one line naming the URL).
        """
        if not self.remote:
            yield Path(self.url)
            return
        with tempfile.TemporaryDirectory(prefix="maniwav-fetch-") as tmp:
            local = Path(tmp) / (self.name or "fetched")
            try:
                self.fs.get(self._inner(""), str(local), recursive=True)
            except OSError as err:
                raise InputError(f"cannot fetch ({err})", self.url) from err
            yield local

    def fingerprint(self) -> dict[str, Any]:
        """The manifest source record of an object on storage (size, mtime, a sha256 of
        size, ETag and ranged reads: :func:`~maniwav_data.store.remote.fingerprint_url`),
        without downloading it.

        Raises:
            OSError: the object cannot be read (FileNotFoundError when it does not exist).
        """
        return fingerprint_url(self.url)

    def remove(self, rel: str = "") -> None:
        """Delete the file or folder ``rel`` if it exists."""
        if not self.remote:
            target = Path(self.url) / rel
            if target.is_dir() and not target.is_symlink():
                shutil.rmtree(target, ignore_errors=True)
            else:
                target.unlink(missing_ok=True)
            return
        inner = self._inner(rel)
        if self.fs.exists(inner):
            self.fs.rm(inner, recursive=True)

    def open_group(self, rel: str = "") -> Any:
        """The zarr group at ``rel``, read-only; on object storage chunks are read on demand."""
        import zarr

        if not self.remote:
            return zarr.open_group(str(Path(self.url) / rel), mode="r")
        return zarr.open_group(self.child(rel).url if rel else self.url, mode="r")


def parent_and_name(path: Location | str | Path) -> tuple[Location, str]:
    """``(folder, file name)`` of a location, to write one file through its folder.

    Raises:
        ConfigError: a URL that names a bucket, not a key in it (``s3://bucket``).
    """
    loc = Location.of(path)
    if loc.remote and "/" not in loc.url.partition("://")[2].strip("/"):
        raise ConfigError("name a key under the bucket (s3://bucket/name), not the bucket", loc.url)
    return loc.parent, loc.name
