"""Read a umi-zarr export lazily: a folder or a ``.zarr.zip``, zarr format 2.

:class:`ExportReader` reads what one sample needs: the image chunks of a few frames, a
slice of the continuous audio, and the small per-frame arrays (poses, indices: a few dozen
bytes per frame, read once). Images and audio are never read whole; an uncompressed
array is read by byte range, so a 2 s audio window costs one ``pread`` of 384 kB however
large its chunk is.

Why not ``zarr.open`` for the reads: every zarr 3 read hands the request to zarr's event
loop thread and waits for it, 1-5 ms per call on a busy 2-core machine, while decoding a
224x224 JPEG XL frame takes 2 ms; a sample reads three or four arrays. The layout is plain
zarr v2 (``.zmetadata``/``.zarray`` JSON, chunk keys ``i.j.k``, numcodecs codecs), so
this module reads the chunks itself: metadata from the store's JSON, bytes with
``os.pread`` (a ZIP's entries are stored uncompressed, so an entry is a byte range of
the file), decoding with the codec the ``.zarray`` names. Chunks are what zarr would
decode (the tests compare every array with zarr's own reading of the same store).

One reader belongs to one process: the dataset opens a reader on first use in each
process, never sharing a file handle across ``fork``.
"""

from __future__ import annotations

import json
import os
import struct
import threading
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numcodecs
import numpy as np
from numcodecs.compat import ensure_contiguous_ndarray

from ..errors import ExportError, InputError, SchemaError
from ..schema import validate

EXPORT_ATTR = "maniwav_export"
_LOCAL_HEADER = struct.Struct("<4sHHHHHIIIHH")  # ZIP local file header (30 bytes)


def _register_codecs() -> None:
    # camera0_rgb names "imagecodecs_jpegxl"; the export module registers its UMI-compatible
    # codec under that id when imported.
    from ..export import umi_zarr  # noqa: F401


class _Keys:
    """Raw bytes of the keys of a zarr v2 store: a folder, or a ZIP of stored entries."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._zip: zipfile.ZipFile | None = None
        self._fd: int | None = None
        self._data_offset: dict[str, int] = {}
        self._lock = threading.Lock()
        if path.is_file():
            try:
                self._zip = zipfile.ZipFile(path, "r")
            except zipfile.BadZipFile as err:
                raise InputError(f"not a ZIP file ({err})", path) from err
            self._fd = os.open(path, os.O_RDONLY)

    def _entry_offset(self, info: zipfile.ZipInfo) -> int:
        """Where the data of a stored entry starts (after its local header)."""
        offset = self._data_offset.get(info.filename)
        if offset is None:
            assert self._fd is not None
            header = os.pread(self._fd, _LOCAL_HEADER.size, info.header_offset)
            fields = _LOCAL_HEADER.unpack(header)
            if fields[0] != b"PK\x03\x04":
                raise InputError(f"corrupt ZIP entry {info.filename}", self.path)
            offset = info.header_offset + _LOCAL_HEADER.size + fields[9] + fields[10]
            self._data_offset[info.filename] = offset
        return offset

    def get(self, key: str, start: int = 0, length: int | None = None) -> bytes | None:
        """Bytes ``[start, start + length)`` of ``key`` (all when ``length`` is None), or
        None when the key does not exist (a missing chunk is all fill value in zarr v2)."""
        if self._zip is None:
            try:
                with open(self.path / key, "rb") as fh:
                    if length is None:
                        fh.seek(start)
                        return fh.read()
                    return os.pread(fh.fileno(), length, start)
            except FileNotFoundError:
                return None
        try:
            info = self._zip.getinfo(key)
        except KeyError:
            return None
        if info.compress_type != zipfile.ZIP_STORED:
            with self._lock:  # ZipFile reads share one file position
                data = self._zip.read(key)
            return data[start : None if length is None else start + length]
        assert self._fd is not None
        n = info.file_size - start if length is None else length
        return os.pread(self._fd, n, self._entry_offset(info) + start)

    def json(self, key: str) -> dict[str, Any] | None:
        data = self.get(key)
        return None if data is None else json.loads(data)

    def close(self) -> None:
        if self._zip is not None:
            self._zip.close()
            self._zip = None
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


@dataclass
class _Array:
    """One zarr v2 array chunked along axis 0 only (every export array is)."""

    keys: _Keys
    name: str
    shape: tuple[int, ...]
    rows_per_chunk: int
    dtype: np.dtype
    codec: Any
    filters: tuple[Any, ...]
    fill_value: Any
    separator: str

    @classmethod
    def open(cls, keys: _Keys, name: str, meta: dict[str, Any]) -> _Array:
        shape, chunks = tuple(meta["shape"]), tuple(meta["chunks"])
        if meta.get("order", "C") != "C" or tuple(chunks[1:]) != tuple(shape[1:]):
            raise ExportError(
                f"array {name} is chunked {chunks} for shape {shape} (order "
                f"{meta.get('order')}); the training loader reads arrays chunked along the "
                "frame axis only, as maniwav exports them",
                keys.path,
            )
        try:
            codec = numcodecs.get_codec(meta["compressor"]) if meta.get("compressor") else None
            filters = tuple(numcodecs.get_codec(f) for f in meta.get("filters") or ())
        except (ValueError, KeyError, TypeError) as err:
            raise ExportError(f"array {name}: unsupported codec ({err})", keys.path) from err
        return cls(
            keys,
            name,
            shape,
            max(1, int(chunks[0])) if shape else 1,
            np.dtype(meta["dtype"]),
            codec,
            filters,
            meta.get("fill_value") or 0,
            meta.get("dimension_separator") or ".",
        )

    @property
    def row_shape(self) -> tuple[int, ...]:
        return self.shape[1:]

    def _chunk_key(self, c: int) -> str:
        return f"{self.name}/" + self.separator.join([str(c)] + ["0"] * (len(self.shape) - 1))

    def _row_bytes(self) -> int:
        return int(np.prod(self.row_shape, dtype=np.int64)) * self.dtype.itemsize

    def chunk(self, c: int) -> np.ndarray:
        """Chunk ``c`` decoded: ``(rows_per_chunk, *row_shape)`` (a missing one is fill)."""
        full = (self.rows_per_chunk, *self.row_shape)
        data = self.keys.get(self._chunk_key(c))
        if data is None:
            return np.full(full, self.fill_value, self.dtype)
        buf: Any = data
        if self.codec is not None:
            buf = self.codec.decode(buf)
        for f in reversed(self.filters):
            buf = f.decode(buf)
        return ensure_contiguous_ndarray(buf).view(self.dtype).reshape(full)

    def rows(self, lo: int, hi: int) -> np.ndarray:
        """Rows ``[lo, hi)`` (inside the array), ``(hi - lo, *row_shape)``."""
        if lo < 0 or hi > self.shape[0]:
            raise IndexError(f"rows [{lo}, {hi}) outside {self.name} of {self.shape[0]} rows")
        n = max(0, hi - lo)
        out = np.empty((n, *self.row_shape), self.dtype)
        pos = lo
        while pos < hi:
            c = pos // self.rows_per_chunk
            c_lo = c * self.rows_per_chunk
            take = min(hi, c_lo + self.rows_per_chunk) - pos
            if self.codec is None and not self.filters:
                # uncompressed: read just the rows' bytes, not the whole chunk
                rb = self._row_bytes()
                data = self.keys.get(self._chunk_key(c), (pos - c_lo) * rb, take * rb)
                if data is None:
                    out[pos - lo : pos - lo + take] = self.fill_value
                else:
                    out[pos - lo : pos - lo + take] = np.frombuffer(data, self.dtype).reshape(
                        (take, *self.row_shape)
                    )
            else:
                out[pos - lo : pos - lo + take] = self.chunk(c)[pos - c_lo : pos - c_lo + take]
            pos += take
        return out

    def take(self, indices: np.ndarray) -> np.ndarray:
        """Rows at ``indices`` (repeats allowed), ``(len(indices), *row_shape)``."""
        idx = np.asarray(indices, np.int64).reshape(-1)
        out = np.empty((len(idx), *self.row_shape), self.dtype)
        for c in np.unique(idx // self.rows_per_chunk):
            sel = np.flatnonzero(idx // self.rows_per_chunk == c)
            if self.rows_per_chunk == 1:
                out[sel] = self.chunk(int(c))[0]
            else:
                block = self.chunk(int(c))
                out[sel] = block[idx[sel] - int(c) * self.rows_per_chunk]
        return out

    def read_all(self) -> np.ndarray:
        return self.rows(0, self.shape[0])


class ExportReader:
    """Read-only access to a umi-zarr export (folder or ``.zarr.zip``).

    Attributes:
        path: the export.
        info: the export info document (``schemas/export.schema.json``), validated.
        episode_ends: ``(E,) int64`` cumulative frame counts (``meta/episode_ends``).
        audio_episode_ends: ``(E,) int64`` cumulative samples of the continuous audio.
        sample_rate_hz: audio rate of ``audio/<channel>``.
        channel_names: audio channels (``contact`` first).
        offset_s: the audio-video offset the export applied.

    Raises:
        InputError: the path does not exist or is not a zarr v2 store.
        SchemaError: the store is not a maniwav umi-zarr export.
        ExportError: an array the training loader needs is missing or laid out otherwise.
    """

    def __init__(self, path: str | Path) -> None:
        _register_codecs()
        self.path = Path(path)
        if not self.path.exists():
            raise InputError("export does not exist", self.path)
        self._keys = _Keys(self.path)
        try:
            self._meta = self._read_metadata()
            info = self._meta.get(".zattrs", {}).get(EXPORT_ATTR)
            if info is None:
                raise SchemaError(
                    "no 'maniwav_export' attribute: not written by "
                    "`maniwav export --format umi-zarr`",
                    self.path,
                )
            validate(info, "export", self.path)
            if info["format"] != "umi-zarr":
                raise SchemaError(f"export format is {info['format']!r}, not 'umi-zarr'", self.path)
            self.info: dict[str, Any] = info
            audio_attrs = self._meta.get("audio/.zattrs", {})
            self.sample_rate_hz = int(audio_attrs.get("sample_rate_hz", 0))
            self.channel_names = tuple(str(c) for c in audio_attrs.get("channel_names", ()))
            self.offset_s = float(audio_attrs.get("audio_video_offset_s", 0.0))
            if not self.sample_rate_hz or not self.channel_names:
                raise ExportError("export has no continuous audio group 'audio/'", self.path)
            self._arrays: dict[str, _Array] = {}
            self.episode_ends = np.asarray(self.array("meta/episode_ends").read_all(), np.int64)
            self.audio_episode_ends = np.asarray(
                self.array("audio/episode_ends").read_all(), np.int64
            )
            if len(info["episodes"]) != len(self.episode_ends):
                raise SchemaError(
                    f"export info lists {len(info['episodes'])} episodes, "
                    f"meta/episode_ends has {len(self.episode_ends)}",
                    self.path,
                )
            self._camera = self.array("data/camera0_rgb")
            self._audio = {name: self.array(f"audio/{name}") for name in self.channel_names}
        except BaseException:
            self._keys.close()
            raise
        self._rows: dict[str, np.ndarray] = {}
        self._lock = threading.Lock()

    def _read_metadata(self) -> dict[str, Any]:
        """``{key: JSON}`` of every ``.zattrs``/``.zarray``/``.zgroup`` (consolidated when
        the store has ``.zmetadata``, as maniwav exports do)."""
        consolidated = self._keys.json(".zmetadata")
        if consolidated is not None:
            return dict(consolidated["metadata"])
        root = self._keys.json(".zgroup")
        if root is None:
            raise InputError("not a zarr v2 store (no .zgroup or .zmetadata)", self.path)
        out: dict[str, Any] = {".zgroup": root}
        for key in (".zattrs", "audio/.zattrs"):
            doc = self._keys.json(key)
            if doc is not None:
                out[key] = doc
        return out

    def array(self, name: str) -> _Array:
        arr = self._arrays.get(name)
        if arr is None:
            meta = self._meta.get(f"{name}/.zarray") or self._keys.json(f"{name}/.zarray")
            if meta is None:
                raise ExportError(f"export has no array {name}", self.path)
            arr = self._arrays[name] = _Array.open(self._keys, name, meta)
        return arr

    def has_array(self, name: str) -> bool:
        return f"{name}/.zarray" in self._meta or self._keys.get(f"{name}/.zarray") is not None

    @property
    def n_frames(self) -> int:
        return int(self.episode_ends[-1]) if len(self.episode_ends) else 0

    @property
    def has_poses(self) -> bool:
        return bool(self.info["has_poses"])

    @property
    def image_shape(self) -> tuple[int, ...]:
        """``(H, W, 3)`` of ``camera0_rgb``."""
        return self._camera.row_shape

    def rows(self, name: str) -> np.ndarray:
        """The whole per-frame array ``data/<name>`` (poses, indices, times: small), cached."""
        cached = self._rows.get(name)
        if cached is None:
            with self._lock:
                cached = self._rows.get(name)
                if cached is None:
                    cached = self._rows[name] = self.array(f"data/{name}").read_all()
        return cached

    def frames(self, indices: np.ndarray) -> np.ndarray:
        """``(k, H, W, 3) uint8`` images of the frames ``indices`` (repeats decoded once)."""
        return self._camera.take(indices)

    def audio(self, channel: str, lo: int, hi: int) -> np.ndarray:
        """``(hi - lo,) float32`` samples ``[lo, hi)`` of ``audio/<channel>`` (inside it)."""
        return np.asarray(self._audio[channel].rows(lo, hi), np.float32)

    def close(self) -> None:
        """Release the file handles."""
        self._keys.close()

    def __enter__(self) -> ExportReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
