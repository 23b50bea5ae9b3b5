"""A small streaming writer of zarr format 2 stores (folder or ``.zarr.zip``).

UMI's and ManiWAV's training code reads zarr v2 with zarr 2.16. Writing the v2 layout
ourselves (``.zgroup``/``.zarray``/``.zattrs`` JSON plus chunk files named ``i.j.k``)
lets an export write every key exactly once, in order, straight into a ZIP without
building the store in memory first (UMI's ``MemoryStore`` limits datasets to RAM) and
without rewriting ZIP entries. A consolidated ``.zmetadata`` is added at the end, so
zarr 2 and 3 open the store with one read. Readers need nothing from this module.

Beside it, :data:`CHUNK_TABLE` (``schemas/chunk_table.schema.json``) lists every chunk
key with the CRC-32 of the key and its bytes (:func:`chunk_crc32`) and its length. A
ZIP entry's CRC-32 is rebuilt by any tool that re-zips a store and a folder has none; the
table binds each chunk to its key, so a truncated, swapped or replaced chunk is refused
by the training loader (:mod:`maniwav_data.torch.store`). zarr and UMI's readers ignore
the key. It is zlib's CRC-32, in the standard library, so the torch adapter checks it in
the environments it installs into without a package of its own.
"""

from __future__ import annotations

import json
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

CHUNK_TABLE = ".maniwav_chunks.json"
"""The store key of the chunk table."""
CHUNK_TABLE_VERSION = 1
_METADATA = (".zarray", ".zattrs", ".zgroup", ".zmetadata")


def chunk_crc32(key: str, data: bytes | memoryview) -> int:
    """CRC-32 of ``key``, a NUL, then the chunk's stored bytes."""
    return zlib.crc32(data, zlib.crc32(key.encode() + b"\0"))


def is_chunk_key(key: str) -> bool:
    """Whether ``key`` is a chunk (not zarr metadata, not the chunk table)."""
    return key != CHUNK_TABLE and key.rsplit("/", 1)[-1] not in _METADATA


def _json(doc: Any) -> bytes:
    return json.dumps(doc, indent=2, sort_keys=True).encode()


class V2Store:
    """Write-once key/value store: a folder, or a ZIP with stored (uncompressed) entries.

    zarr's ``ZipStore`` expects ``ZIP_STORED`` entries; chunks are compressed by their
    codec already. Use as a context manager; :meth:`close` writes ``.zmetadata``.
    """

    def __init__(self, path: Path, *, as_zip: bool) -> None:
        self.path = path
        self._zip = (
            zipfile.ZipFile(path, "w", compression=zipfile.ZIP_STORED, allowZip64=True)
            if as_zip
            else None
        )
        if not as_zip:
            path.mkdir(parents=True, exist_ok=False)
        self._written: set[str] = set()
        self._metadata: dict[str, Any] = {}
        self._chunks: dict[str, list[int]] = {}

    def __enter__(self) -> V2Store:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close(consolidate=exc[0] is None)

    def put(self, key: str, data: bytes) -> None:
        """Write ``data`` under ``key`` (once)."""
        if key in self._written:
            raise ValueError(f"zarr key {key} written twice")
        self._written.add(key)
        self._track(key, data)
        if self._zip is not None:
            info = zipfile.ZipInfo(key, date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_STORED
            self._zip.writestr(info, data)
        else:
            target = self.path / key
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(data)

    def _track(self, key: str, data: bytes) -> None:
        """Note a chunk's digest and length for the chunk table."""
        if is_chunk_key(key):
            self._chunks[key] = [chunk_crc32(key, data), len(data)]

    def _meta(self, key: str, doc: dict[str, Any]) -> None:
        self._metadata[key] = doc
        self.put(key, _json(doc))

    def group(self, name: str = "", attrs: dict[str, Any] | None = None) -> None:
        """Create group ``name`` ("" for the root) with optional attributes."""
        prefix = f"{name}/" if name else ""
        self._meta(f"{prefix}.zgroup", {"zarr_format": 2})
        if attrs:
            self._meta(f"{prefix}.zattrs", attrs)

    def array(
        self,
        name: str,
        shape: tuple[int, ...],
        chunks: tuple[int, ...],
        dtype: np.dtype | str,
        compressor: dict[str, Any] | None = None,
        attrs: dict[str, Any] | None = None,
    ) -> V2Array:
        """Create array ``name``; chunks are written through the returned handle."""
        dt = np.dtype(dtype)
        chunks = tuple(max(1, int(c)) for c in chunks)
        self._meta(
            f"{name}/.zarray",
            {
                "zarr_format": 2,
                "shape": [int(s) for s in shape],
                "chunks": list(chunks),
                "dtype": dt.str,
                "compressor": compressor,
                "fill_value": 0,
                "order": "C",
                "filters": None,
                "dimension_separator": ".",
            },
        )
        if attrs:
            self._meta(f"{name}/.zattrs", attrs)
        return V2Array(self, name, tuple(int(s) for s in shape), chunks, dt)

    def close(self, consolidate: bool = True) -> None:
        """Write ``.zmetadata`` (when ``consolidate``) and close the ZIP."""
        if consolidate and CHUNK_TABLE not in self._written:
            table = {"version": CHUNK_TABLE_VERSION, "algorithm": "crc32(key NUL bytes)"}
            self.put(CHUNK_TABLE, _json({**table, "chunks": self._chunks}))
        if consolidate and ".zmetadata" not in self._written:
            self.put(
                ".zmetadata",
                _json({"zarr_consolidated_format": 1, "metadata": self._metadata}),
            )
        if self._zip is not None:
            self._zip.close()
            self._zip = None


@dataclass
class V2Array:
    """Handle of one array of a :class:`V2Store`."""

    store: V2Store
    name: str
    shape: tuple[int, ...]
    chunks: tuple[int, ...]
    dtype: np.dtype

    def put_chunk(self, index: tuple[int, ...], data: bytes) -> None:
        """Write the (already encoded) chunk at chunk-grid ``index``."""
        self.store.put(f"{self.name}/{'.'.join(str(i) for i in index)}", data)

    def put_raw(self, index: tuple[int, ...], values: np.ndarray) -> None:
        """Write an uncompressed chunk; a partial edge chunk is padded to full size (v2)."""
        full = np.zeros(self.chunks, self.dtype)
        full[tuple(slice(0, n) for n in values.shape)] = values
        self.put_chunk(index, full.tobytes(order="C"))


class RowStream:
    """Append rows along axis 0 of an uncompressed array, writing each chunk once.

    Rows are buffered until a chunk is full (bounded memory: one chunk); :meth:`close`
    writes the last, partial chunk.
    """

    def __init__(self, array: V2Array) -> None:
        if array.chunks[1:] != array.shape[1:]:
            raise ValueError("RowStream needs chunks spanning all but the first axis")
        self.array = array
        self._rows = array.chunks[0]
        self._buffer = np.zeros(array.chunks, array.dtype)
        self._fill = 0
        self._chunk = 0
        self.rows_written = 0

    def append(self, values: np.ndarray) -> None:
        """Append ``values`` (shape ``(n, *shape[1:])``)."""
        values = np.asarray(values, self.array.dtype).reshape((-1, *self.array.shape[1:]))
        pos = 0
        while pos < len(values):
            take = min(self._rows - self._fill, len(values) - pos)
            self._buffer[self._fill : self._fill + take] = values[pos : pos + take]
            self._fill += take
            pos += take
            if self._fill == self._rows:
                self._flush()
        self.rows_written += len(values)
        if self.rows_written > self.array.shape[0]:
            raise ValueError(f"{self.array.name}: more rows than its shape")

    def _flush(self) -> None:
        zeros = (0,) * (len(self.array.shape) - 1)
        self.array.put_raw((self._chunk, *zeros), self._buffer[: self._fill])
        self._chunk += 1
        self._fill = 0
        self._buffer[:] = 0

    def close(self) -> None:
        """Write the remaining rows; the array must then be complete."""
        if self._fill:
            self._flush()
        if self.rows_written != self.array.shape[0]:
            raise ValueError(
                f"{self.array.name}: {self.rows_written} rows written, shape says "
                f"{self.array.shape[0]}"
            )


def rows_per_chunk(row_shape: tuple[int, ...], dtype: np.dtype | str, target_bytes: int) -> int:
    """Rows per chunk so one chunk is about ``target_bytes``."""
    row_bytes = int(np.prod(row_shape, dtype=np.int64)) * np.dtype(dtype).itemsize
    return max(1, target_bytes // max(1, row_bytes))
