"""Reading stored zarr arrays whole or not at all.

zarr serves a chunk that is missing from the store as the array's fill value, so a
deleted chunk of a recording reads as silence or as time 0, and a stage downstream would
turn it into data. Every array a stage stores is therefore written with all its chunks
(:data:`WRITE_ALL_CHUNKS`: zarr otherwise skips chunks that are all fill value, a silent
stretch of audio), and every reader goes through :func:`open_checked`, which refuses an
array with a chunk missing and turns a chunk that cannot be decoded (truncated, garbled,
a failed crc32c) into a one-line :class:`~maniwav_data.errors.StoredDataError` naming
the store and the key.

Arrays we write carry a crc32c of every chunk (:func:`checksummed`), so a flipped bit is a
decode error too, not a wrong sample.

That checksum travels with the chunk: a valid chunk copied from another recording's store,
another array or another position decodes fine. So every store we write is *bound*
(:func:`bind_chunks`, on the local folder before it is committed): each array's
``zarr.json`` gets a table (attribute :data:`BINDING_ATTR`) of its chunks' keys, each with
the crc32c of the owner (recording or episode id), the array's name and the key followed
by the chunk's stored bytes, and the chunk's length; the root group gets
``chunk_binding: 1``. Reading a bound store, every chunk fetched is checked against its
array's table (:class:`_BoundStore`), so a chunk that is not the one written there, or cut
short, is refused by name wherever it is read. A store without the ``chunk_binding``
attribute is read unbound; ``maniwav ingest --force`` rebinds it.
"""

from __future__ import annotations

import itertools
import json
from pathlib import Path
from typing import Any

import google_crc32c
import numpy as np
import zarr
from zarr.abc.store import ByteRequest
from zarr.codecs import Crc32cCodec, ZstdCodec
from zarr.core.array import AsyncArray
from zarr.core.array_spec import ArrayConfigParams
from zarr.core.buffer import Buffer, BufferPrototype
from zarr.storage import StorePath, WrapperStore

from maniwav_data.errors import InputError, ManiwavError, StoredDataError, Where

WRITE_ALL_CHUNKS: ArrayConfigParams = {"write_empty_chunks": True}
"""``config`` of every array we create: store a chunk even when it is all fill value, so a
missing chunk always means damage."""


BINDING_ATTR = "chunk_crc32c"
"""Array attribute: ``{chunk key: [crc32c of owner/name/key + chunk bytes, length]}``."""
BINDING_VERSION = 1
"""Root group attribute ``chunk_binding``: every array of the store has its table."""


def chunk_digest(owner: str, name: str, key: str, data: bytes | memoryview) -> int:
    """crc32c binding ``data`` to the chunk ``key`` of array ``name`` of ``owner``'s store."""
    seed = google_crc32c.value(f"{owner}\0{name}\0{key}\0".encode())
    return int(google_crc32c.extend(seed, data))


def bind_chunks(store_dir: Path, owner: str) -> None:
    """Record every array's chunk table in its ``zarr.json`` and mark the root group bound.

    Called on a local store once all its chunks are written and before it is committed
    (renamed into place or uploaded); reads its chunk files back (from the page cache).
    """
    for meta in sorted(store_dir.rglob("zarr.json")):
        doc = json.loads(meta.read_bytes())
        if doc.get("node_type") != "array":
            continue
        array_dir = meta.parent
        name = array_dir.relative_to(store_dir).as_posix()
        table: dict[str, list[int]] = {}
        for chunk in sorted(array_dir.rglob("*")):
            if chunk.is_file() and chunk != meta:
                key = chunk.relative_to(array_dir).as_posix()
                data = chunk.read_bytes()
                table[key] = [chunk_digest(owner, name, key, data), len(data)]
        doc.setdefault("attributes", {})[BINDING_ATTR] = table
        meta.write_text(json.dumps(doc, indent=2))
    root = store_dir / "zarr.json"
    doc = json.loads(root.read_bytes())
    doc.setdefault("attributes", {})["chunk_binding"] = BINDING_VERSION
    root.write_text(json.dumps(doc, indent=2))


def rebind_chunks(
    store_dir: Path, old_owner: str, new_owner: str, source: Path | None = None
) -> None:
    """Bind a copied store to the id it is read by now (``maniwav merge`` renaming a
    recording whose id is taken). Every chunk is checked against its table under
    ``old_owner`` first, so a damaged or foreign chunk of the source is refused, not
    bound anew. A store written before binding is left as it is. Errors name
    ``source`` (the store copied) when given, else ``store_dir``.

    Raises:
        StoredDataError: an array without its table, or a chunk missing or not the one
            written there.
    """
    where = source or store_dir
    root = store_dir / "zarr.json"
    doc = json.loads(root.read_bytes())
    if doc.get("attributes", {}).get("chunk_binding") is None:
        return
    for meta in sorted(store_dir.rglob("zarr.json")):
        array_doc = json.loads(meta.read_bytes())
        if array_doc.get("node_type") != "array":
            continue
        name = meta.parent.relative_to(store_dir).as_posix()
        table = array_doc.get("attributes", {}).get(BINDING_ATTR)
        if not isinstance(table, dict):
            raise StoredDataError(f"array {name} has no chunk table", where)
        for key, entry in table.items():
            try:
                data = (meta.parent / key).read_bytes()
            except OSError as err:
                raise StoredDataError(f"chunk {name}/{key} is missing", where) from err
            ok = isinstance(entry, list) and len(entry) == 2 and len(data) == entry[1]
            if not ok or chunk_digest(old_owner, name, key, data) != entry[0]:
                raise StoredDataError(f"chunk {name}/{key} is not the chunk written there", where)
    bind_chunks(store_dir, new_owner)
    doc = json.loads(root.read_bytes())
    attrs = doc.setdefault("attributes", {})
    if "recording_id" in attrs:
        attrs["recording_id"] = new_owner
        root.write_text(json.dumps(doc, indent=2))


class _BoundStore(WrapperStore[Any]):
    """A store that checks each chunk of one array against the array's table when read."""

    def __init__(
        self, store: Any, array_path: str, table: dict[str, Any], owner: str, error: Any
    ) -> None:
        super().__init__(store)
        self._prefix = f"{array_path}/" if array_path else ""
        self._name = array_path
        self._table = table
        self._owner = owner
        self._raise = error

    def _with_store(self, store: Any) -> _BoundStore:
        return _BoundStore(store, self._name, self._table, self._owner, self._raise)

    async def get(
        self, key: str, prototype: BufferPrototype, byte_range: ByteRequest | None = None
    ) -> Buffer | None:
        buf = await self._store.get(key, prototype, byte_range)
        if buf is None or byte_range is not None or not key.startswith(self._prefix):
            return buf
        rel = key[len(self._prefix) :]
        if rel == "zarr.json":
            return buf
        data = buf.as_numpy_array().view(np.uint8)
        entry = self._table.get(rel)
        where = f"chunk {self._name}/{rel}"
        if not isinstance(entry, list) or len(entry) != 2:
            raise self._raise(f"{where} is not listed in the array's chunk table")
        digest, length = entry
        if len(data) == length and chunk_digest(self._owner, self._name, rel, data) == digest:
            return buf
        if not _self_consistent(data):
            return buf  # garbled or cut: its own crc32c fails, and decoding says so
        # a whole, valid chunk, but not the one written here
        sizes = "" if len(data) == length else f"{len(data)} bytes where {length} were written; "
        raise self._raise(
            f"{where} is not the chunk written there ({sizes}copied from another store, "
            "array or position?)"
        )


def _self_consistent(data: np.ndarray) -> bool:
    """Whether a chunk's trailing crc32c (:func:`checksummed`) matches the bytes before it."""
    if len(data) < 4:
        return False
    crc = int(google_crc32c.value(data[:-4]))
    return crc.to_bytes(4, "little") == data[-4:].tobytes()


def checksummed(*compressors: Any) -> tuple[Any, ...]:
    """``compressors`` (zstd when none) followed by a crc32c of the compressed chunk."""
    return (*(compressors or (ZstdCodec(level=0),)), Crc32cCodec())


class CheckedArray:
    """A zarr array whose reads fail loudly on damage.

    Attributes:
        store: the store (folder or URL) it belongs to, named in errors.
        name: the array's path inside the store (``audio``, ``imu/ACCL/values``).
    """

    def __init__(self, array: zarr.Array, store: Where, name: str, repair: str) -> None:
        self.array = array
        self.store = store
        self.name = name
        self.repair = repair

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(self.array.shape)

    @property
    def dtype(self) -> Any:
        return self.array.dtype

    @property
    def ndim(self) -> int:
        return len(self.array.shape)

    @property
    def chunks(self) -> tuple[int, ...]:
        return tuple(self.array.chunks)

    @property
    def attrs(self) -> Any:
        return self.array.attrs

    def __len__(self) -> int:
        return self.shape[0]

    def __array__(self, dtype: Any = None, copy: Any = None) -> np.ndarray:
        out = self[...]
        return out if dtype is None else out.astype(dtype)

    def _error(self, problem: str) -> StoredDataError:
        return StoredDataError(f"{problem}; the store is damaged, {self.repair}", self.store)

    def __getitem__(self, selection: Any) -> np.ndarray:
        try:
            return np.asarray(self.array[selection])
        except (ManiwavError, IndexError, TypeError):  # ours, or a bad selection: not damage
            raise
        except FileNotFoundError as err:  # removed since the check
            raise self._error(f"a chunk of {self.name} is missing ({err})") from err
        except OSError as err:  # permissions, the network of object storage: not damage
            raise InputError(f"cannot read {self.name} ({err})", self.store) from err
        except Exception as err:
            key = self._failing_key()
            what = f"chunk {self.name}/{key}" if key else f"array {self.name}"
            raise self._error(f"{what} cannot be decoded ({type(err).__name__}: {err})") from err

    def _failing_key(self) -> str | None:
        """The key of the first chunk that cannot be read (only asked after a failure)."""
        grid = [range(n) for n in self.array.cdata_shape]
        for coords in itertools.product(*grid):
            try:
                self.array.blocks[coords]
            except Exception:
                return str(self.array.metadata.encode_chunk_key(coords))
        return None

    def check_complete(self) -> None:
        """Raise when a chunk of the array is missing from the store (one listing)."""
        if self.array.nchunks_initialized >= self.array.nchunks:
            return
        store = self.array.store_path
        for coords in itertools.product(*(range(n) for n in self.array.cdata_shape)):
            key = str(self.array.metadata.encode_chunk_key(coords))
            if not _exists(store, key):
                raise self._error(f"chunk {self.name}/{key} is missing")
        raise self._error(f"array {self.name} lacks chunks")  # listed but unreadable


def _exists(store_path: Any, key: str) -> bool:
    from zarr.core.sync import sync

    return bool(sync((store_path / key).exists()))


def open_group_checked(open_group: Any, store: Where, repair: str) -> zarr.Group:
    """``open_group()`` (a zarr group, read-only), its failures as StoredDataError."""
    try:
        group: zarr.Group = open_group()
    except ManiwavError:
        raise
    except Exception as err:  # a missing or garbled zarr.json
        raise StoredDataError(
            f"cannot open the store ({type(err).__name__}: {err}); {repair}", store
        ) from err
    return group


def open_checked(
    group: zarr.Group, name: str, store: Where, repair: str, owner: str | None = None
) -> CheckedArray:
    """The array ``name`` of ``group``, checked complete; in a bound store (see the module
    docstring) its chunks are checked against its table, for ``owner`` (the recording or
    episode id the caller expects the store to hold), when read.

    Raises:
        StoredDataError: the array or one of its chunks is missing, its metadata is
            unreadable, or a bound store's array has no chunk table.
    """
    try:
        arr = group[name]
    except KeyError:
        raise StoredDataError(f"array {name} is missing; {repair}", store) from None
    except Exception as err:
        raise StoredDataError(
            f"array {name} cannot be opened ({type(err).__name__}: {err}); {repair}", store
        ) from err
    if not isinstance(arr, zarr.Array):
        raise StoredDataError(f"{name} is not an array; {repair}", store)
    if group.attrs.get("chunk_binding") is not None:
        arr = _bound(group, arr, name, store, repair, owner)
    checked = CheckedArray(arr, store, name, repair)
    checked.check_complete()
    return checked


def _bound(
    group: zarr.Group, arr: zarr.Array, name: str, store: Where, repair: str, owner: Any
) -> zarr.Array:
    """``arr`` reopened on a store that checks its chunks against its table."""
    table = arr.attrs.get(BINDING_ATTR)
    if not isinstance(table, dict):
        raise StoredDataError(f"array {name} has no chunk table; {repair}", store)
    if owner is None:  # the store's own word: still binds a chunk to its array and place
        owner = str(group.attrs.get("recording_id") or group.attrs.get("episode_id") or "")

    # ingest checks the stores of unchanged sources by listing their chunks, not reading
    # them, so only --force rebuilds a store whose chunks are all there but not its own
    rebuild = repair.replace("`maniwav ingest`", "`maniwav ingest --force`")

    def error(problem: str) -> StoredDataError:
        return StoredDataError(f"{problem}; the store is damaged, {rebuild}", store)

    bound = _BoundStore(arr.store_path.store, arr.path, table, str(owner), error)
    # the metadata already read, on the checking store: no second read of zarr.json (a
    # round trip on object storage)
    async_array = arr._async_array
    return zarr.Array(
        AsyncArray(async_array.metadata, StorePath(bound, arr.path), async_array.config)
    )


def check_store(group: zarr.Group, store: Where, repair: str) -> None:
    """Check every array of ``group`` (recursively) complete: one listing per array.

    Raises:
        StoredDataError: naming the first missing array or chunk.
    """
    try:
        members = sorted(group.members(max_depth=None), key=lambda item: item[0])
    except Exception as err:
        raise StoredDataError(
            f"cannot list the store ({type(err).__name__}: {err}); {repair}", store
        ) from err
    for name, member in members:
        if isinstance(member, zarr.Array):
            CheckedArray(member, store, name, repair).check_complete()
