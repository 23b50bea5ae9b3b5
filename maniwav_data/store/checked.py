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
"""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Any

import numpy as np
import zarr
from zarr.codecs import Crc32cCodec, ZstdCodec
from zarr.core.array_spec import ArrayConfigParams

from maniwav_data.errors import InputError, ManiwavError, StoredDataError

WRITE_ALL_CHUNKS: ArrayConfigParams = {"write_empty_chunks": True}
"""``config`` of every array we create: store a chunk even when it is all fill value, so a
missing chunk always means damage."""


def checksummed(*compressors: Any) -> tuple[Any, ...]:
    """``compressors`` (zstd when none) followed by a crc32c of the compressed chunk."""
    return (*(compressors or (ZstdCodec(level=0),)), Crc32cCodec())


class CheckedArray:
    """A zarr array whose reads fail loudly on damage.

    Attributes:
        store: the store (folder or URL) it belongs to, named in errors.
        name: the array's path inside the store (``audio``, ``imu/ACCL/values``).
    """

    def __init__(self, array: zarr.Array, store: str | Path, name: str, repair: str) -> None:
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


def open_group_checked(open_group: Any, store: str | Path, repair: str) -> zarr.Group:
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


def open_checked(group: zarr.Group, name: str, store: str | Path, repair: str) -> CheckedArray:
    """The array ``name`` of ``group``, checked complete.

    Raises:
        StoredDataError: the array or one of its chunks is missing, or its metadata is
            unreadable.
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
    checked = CheckedArray(arr, store, name, repair)
    checked.check_complete()
    return checked


def check_store(group: zarr.Group, store: str | Path, repair: str) -> None:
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
