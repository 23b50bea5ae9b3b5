"""Read a umi-zarr export lazily: a folder or a ``.zarr.zip``, zarr format 2.

:class:`ExportReader` reads what one sample needs: the image chunks of a few frames, a
slice of the continuous audio, and the small per-frame arrays (poses, indices: a few dozen
bytes per frame, read once). Images and audio are never read whole; an uncompressed
array is read by byte range, so a 2 s audio window costs one ``pread`` of 384 kB however
large its chunk is.

Why not ``zarr.open`` for the reads: every zarr 3 read hands the request to zarr's event
loop thread and waits for it, which can cost more than decoding a 224x224 frame
(docs/performance.md, Training loader); a sample reads three or four arrays. The layout
is plain zarr v2 (``.zmetadata``/``.zarray`` JSON, chunk keys ``i.j.k``, numcodecs
codecs), so this module reads the chunks itself: metadata from the store's JSON, bytes with
``os.pread`` (a ZIP's entries are stored uncompressed, so an entry is a byte range of
the file), decoding with the codec the ``.zarray`` names. Chunks are what zarr would
decode (the tests compare every array with zarr's own reading of the same store).

One reader belongs to one process: the dataset opens a reader on first use in each
process, never sharing a file handle across ``fork``.

Every chunk is checked against the export's chunk table (``.maniwav_chunks.json``, written
by ``maniwav_data.export.zarr_v2``: per key, the CRC-32 of the key and the chunk's bytes,
and its length) before it is decoded, so a chunk cut short, swapped with another or
replaced (also inside a ZIP rebuilt with valid CRC-32s, and in a folder store, which has
none) is refused by name. A JPEG must also end with its EOI marker: libjpeg decodes a cut
stream and fills the missing rows with grey. An export whose info names no table is read
with the ZIP CRCs alone.
"""

from __future__ import annotations

import json
import os
import struct
import threading
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numcodecs
import numpy as np
from numcodecs.compat import ensure_contiguous_ndarray

from maniwav_data.errors import ExportError, InputError, SchemaError
from maniwav_data.store.schema import validate

EXPORT_ATTR = "maniwav_export"
_LOCAL_HEADER = struct.Struct("<4sHHHHHIIIHH")  # ZIP local file header (30 bytes)
_CRC_BLOCK_BYTES = 1 << 20
# the chunk table of maniwav_data/export/zarr_v2.py (not imported: it would import the
# export stage into every training process; tests/test_torch_damage.py checks they agree)
CHUNK_TABLE = ".maniwav_chunks.json"
_METADATA = (".zarray", ".zattrs", ".zgroup", ".zmetadata")


def _is_chunk(key: str) -> bool:
    return key != CHUNK_TABLE and key.rsplit("/", 1)[-1] not in _METADATA


def _chunk_crc32_start(key: str) -> int:
    return zlib.crc32(key.encode() + b"\0")


class DamagedExportError(ExportError):
    """Stored data of an export is missing or corrupt (a missing chunk, a wrong CRC, a chunk
    that does not decode to its shape, non-finite values): one line naming the store and
    the key. The loader never turns such damage into zeros or NaN."""

    def __init__(self, path: str | Path, key: str, problem: str) -> None:
        self.key = key
        super().__init__(f"{key}: {problem}", path)


class _JpegXlDecoder:
    """Decoder of the ``imagecodecs_jpegxl`` codec camera frames name (UMI's codec id).

    Decoding is one ``imagecodecs.jpegxl_decode`` call with the codec's stored settings;
    registering the export's numcodecs class instead would import the export stage
    (pandas, pyarrow: a large, slow import) into every training process.
    """

    def __init__(self, config: dict[str, Any]) -> None:
        self.index = config.get("index")
        self.keeporientation = config.get("keeporientation")
        self.numthreads = config.get("numthreads")

    def decode(self, buf: Any) -> Any:
        import imagecodecs

        return imagecodecs.jpegxl_decode(
            buf, index=self.index, keeporientation=self.keeporientation, numthreads=self.numthreads
        )


class _JpegDecoder:
    """Decoder of the ``imagecodecs_jpeg`` codec (the export's default camera codec), one
    ``imagecodecs.jpeg8_decode`` call, for the same reason as :class:`_JpegXlDecoder`."""

    def __init__(self, config: dict[str, Any]) -> None:
        if config.get("tables") is not None or config.get("header") is not None:
            raise ValueError("abbreviated JPEG streams (tables, header) are not supported")
        self.colorspace = config.get("colorspace_jpeg")
        self.outcolorspace = config.get("colorspace_data")

    def decode(self, buf: Any) -> Any:
        import imagecodecs

        # libjpeg decodes a stream cut short and fills the rows it lacks with grey
        tail = bytes(memoryview(buf)[-2:]) if len(buf) >= 2 else b""
        if tail != b"\xff\xd9":
            raise ValueError("JPEG stream has no end-of-image marker (truncated)")
        return imagecodecs.jpeg8_decode(
            buf, colorspace=self.colorspace, outcolorspace=self.outcolorspace
        )


def _get_codec(config: dict[str, Any]) -> Any:
    if config.get("id") == "imagecodecs_jpegxl":
        return _JpegXlDecoder(config)
    if config.get("id") == "imagecodecs_jpeg":
        return _JpegDecoder(config)
    return numcodecs.get_codec(config)


class _Keys:
    """Raw bytes of the keys of a zarr v2 store: a folder, or a ZIP of stored entries."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._zip: zipfile.ZipFile | None = None
        self._fd: int | None = None
        self._data_offset: dict[str, int] = {}
        self._verified: set[str] = set()
        self._lock = threading.Lock()
        self.table: dict[str, Any] | None = None  # the chunk table's "chunks", once read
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
                raise DamagedExportError(self.path, info.filename, "corrupt ZIP local header")
            offset = info.header_offset + _LOCAL_HEADER.size + fields[9] + fields[10]
            self._data_offset[info.filename] = offset
        return offset

    def get(self, key: str, start: int = 0, length: int | None = None) -> bytes | None:
        """Bytes ``[start, start + length)`` of ``key`` (all when ``length`` is None), or
        None when the key does not exist.

        A ZIP entry is checked against its CRC-32: a whole read directly, a partial read
        by reading the whole entry once per process (in blocks, so memory stays flat), as
        ``zipfile`` would on a full read; a mismatch or a short entry is a
        :class:`DamagedExportError`. A folder store has no checksums.
        """
        if self._zip is None:
            bound = self.table is not None and _is_chunk(key)
            try:
                with open(self.path / key, "rb") as fh:
                    if length is None and start == 0:
                        data = fh.read()
                        if bound:
                            self._check_table(key, data)
                        return data
                    if bound and key not in self._verified:
                        self._verify_file(key, fh.fileno())
                    if length is None:
                        fh.seek(start)
                        return fh.read()
                    data = os.pread(fh.fileno(), length, start)
            except FileNotFoundError:
                return None
            except OSError as err:
                raise DamagedExportError(self.path, key, f"cannot be read ({err})") from err
            if len(data) != length:
                raise DamagedExportError(
                    self.path, key, f"truncated: {len(data)} of {length} bytes at {start}"
                )
            return data
        try:
            info = self._zip.getinfo(key)
        except KeyError:
            return None
        if info.compress_type != zipfile.ZIP_STORED:
            try:
                with self._lock:  # ZipFile reads share one file position
                    data = self._zip.read(key)  # zipfile checks the CRC of a whole read
            except (zipfile.BadZipFile, zlib.error, OSError, EOFError) as err:
                raise DamagedExportError(self.path, key, f"corrupt ZIP entry ({err})") from err
            if self.table is not None and _is_chunk(key):
                self._check_table(key, data)
            return data[start : None if length is None else start + length]
        assert self._fd is not None
        base = self._entry_offset(info)
        if length is None and start == 0:
            data = os.pread(self._fd, info.file_size, base)
            self._check_crc(info, zlib.crc32(data), len(data))
            if self.table is not None and _is_chunk(key):
                self._check_table(key, data)
            return data
        if info.filename not in self._verified:
            self._verify_entry(info, base)
        n = info.file_size - start if length is None else length
        if start < 0 or start + n > info.file_size:
            raise DamagedExportError(
                self.path, key, f"bytes [{start}, {start + n}) outside its {info.file_size} bytes"
            )
        return os.pread(self._fd, n, base + start)

    def _check_crc(self, info: zipfile.ZipInfo, crc: int, size: int) -> None:
        if size != info.file_size:
            raise DamagedExportError(
                self.path, info.filename, f"truncated: {size} of {info.file_size} bytes"
            )
        if crc != info.CRC:
            raise DamagedExportError(
                self.path,
                info.filename,
                f"CRC-32 {crc:08x} does not match the ZIP entry's {info.CRC:08x}: the data "
                "was modified or damaged",
            )

    def _verify_entry(self, info: zipfile.ZipInfo, base: int) -> None:
        assert self._fd is not None
        bound = self.table is not None and _is_chunk(info.filename)
        crc, digest, done = 0, _chunk_crc32_start(info.filename), 0
        while done < info.file_size:
            block = os.pread(self._fd, min(_CRC_BLOCK_BYTES, info.file_size - done), base + done)
            if not block:
                break
            crc = zlib.crc32(block, crc)
            if bound:
                digest = zlib.crc32(block, digest)
            done += len(block)
        self._check_crc(info, crc, done)
        if bound:
            self._check_digest(info.filename, digest, done)
        self._verified.add(info.filename)

    def _verify_file(self, key: str, fd: int) -> None:
        """Check a folder store's chunk file whole against the table (once per process)."""
        digest, done = _chunk_crc32_start(key), 0
        while True:
            block = os.pread(fd, _CRC_BLOCK_BYTES, done)
            if not block:
                break
            digest = zlib.crc32(block, digest)
            done += len(block)
        self._check_digest(key, digest, done)
        self._verified.add(key)

    def _check_table(self, key: str, data: bytes) -> None:
        self._check_digest(key, zlib.crc32(data, _chunk_crc32_start(key)), len(data))

    def _check_digest(self, key: str, digest: int, size: int) -> None:
        """Refuse a chunk whose length or CRC-32 is not the chunk table's for its key."""
        assert self.table is not None
        entry = self.table.get(key)
        if entry is None:
            raise DamagedExportError(self.path, key, "chunk is not in the export's chunk table")
        want_crc, want_size = entry
        if size != want_size:
            raise DamagedExportError(
                self.path, key, f"chunk is {size} bytes, the export's chunk table says {want_size}"
            )
        if digest != want_crc:
            raise DamagedExportError(
                self.path,
                key,
                "chunk does not match its CRC-32 in the export's chunk table: it was "
                "replaced, swapped with another or damaged",
            )

    def json(self, key: str) -> dict[str, Any] | None:
        data = self.get(key)
        if data is None:
            return None
        try:
            doc = json.loads(data)
        except (ValueError, UnicodeDecodeError) as err:
            raise DamagedExportError(self.path, key, f"is not valid JSON ({err})") from err
        if not isinstance(doc, dict):
            raise DamagedExportError(self.path, key, "is not a JSON object")
        return doc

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
            codec = _get_codec(meta["compressor"]) if meta.get("compressor") else None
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
            meta.get("dimension_separator") or ".",
        )

    @property
    def row_shape(self) -> tuple[int, ...]:
        return self.shape[1:]

    def _chunk_key(self, c: int) -> str:
        return f"{self.name}/" + self.separator.join([str(c)] + ["0"] * (len(self.shape) - 1))

    def _row_bytes(self) -> int:
        return int(np.prod(self.row_shape, dtype=np.int64)) * self.dtype.itemsize

    def _damaged(self, key: str, problem: str) -> DamagedExportError:
        return DamagedExportError(self.keys.path, key, problem)

    def _n_chunks(self) -> int:
        return -(-self.shape[0] // self.rows_per_chunk) if self.shape else 1

    def _raw(self, c: int, start: int = 0, length: int | None = None) -> bytes:
        """Stored bytes of chunk ``c``; a missing chunk is damage: the export writes every
        chunk, so zarr's "missing means fill value" would only hide a lost file."""
        key = self._chunk_key(c)
        if not 0 <= c < self._n_chunks():
            raise IndexError(f"chunk {c} outside {self.name}")
        data = self.keys.get(key, start, length)
        if data is None:
            raise self._damaged(key, "chunk is missing")
        return data

    def chunk(self, c: int) -> np.ndarray:
        """Chunk ``c`` decoded: ``(rows_per_chunk, *row_shape)``.

        Raises:
            DamagedExportError: the chunk is missing, fails its CRC, does not decode, or
                decodes to another size than its ``.zarray`` says.
        """
        full = (self.rows_per_chunk, *self.row_shape)
        key = self._chunk_key(c)
        buf: Any = self._raw(c)
        try:
            if self.codec is not None:
                buf = self.codec.decode(buf)
            for f in reversed(self.filters):
                buf = f.decode(buf)
            arr = ensure_contiguous_ndarray(buf).view(self.dtype)
        except Exception as err:  # any codec's failure on damaged bytes
            raise self._damaged(key, f"cannot be decoded ({type(err).__name__}: {err})") from err
        n_expected = int(np.prod(full, dtype=np.int64))
        if arr.size != n_expected:
            raise self._damaged(
                key, f"decodes to {arr.size} values, its .zarray says {n_expected} {full}"
            )
        return arr.reshape(full)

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
                data = self._raw(c, (pos - c_lo) * rb, take * rb)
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


def _check_finite(path: Path, key: str, values: np.ndarray) -> None:
    if values.dtype.kind == "f" and not np.isfinite(values).all():
        bad = int(np.flatnonzero(~np.isfinite(values.reshape(-1)))[0])
        raise DamagedExportError(path, key, f"holds NaN or infinite values (first at {bad})")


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
            self._read_chunk_table(info)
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
            self._check_ends("meta/episode_ends", self.episode_ends, self._camera.shape[0])
            for arr in self._audio.values():
                self._check_ends("audio/episode_ends", self.audio_episode_ends, arr.shape[0])
        except BaseException:
            self._keys.close()
            raise
        self._rows: dict[str, np.ndarray] = {}
        self._lock = threading.Lock()

    def _check_ends(self, key: str, ends: np.ndarray, n_rows: int) -> None:
        """Cumulative ends must rise from 0 to the arrays' length: anything else is a
        damaged or mismatched store, never data to index with."""
        steps = np.diff(np.concatenate([[0], ends]))
        if len(ends) and (np.any(steps < 0) or int(ends[-1]) != n_rows):
            raise DamagedExportError(
                self.path,
                key,
                f"cumulative ends {ends[:4].tolist()}... do not rise to the {n_rows} rows "
                "the arrays hold",
            )

    def _read_chunk_table(self, info: dict[str, Any]) -> None:
        """Load the chunk table the export info names; the key missing is damage."""
        named = (info.get("format_details") or {}).get("chunk_table")
        if named is None:
            return  # written before chunk tables
        if named != CHUNK_TABLE:
            raise SchemaError(f"export names chunk table {named!r}, not {CHUNK_TABLE}", self.path)
        doc = self._keys.json(CHUNK_TABLE)
        if doc is None:
            raise DamagedExportError(self.path, CHUNK_TABLE, "the chunk table is missing")
        validate(doc, "chunk_table", f"{self.path}/{CHUNK_TABLE}")
        self._keys.table = doc["chunks"]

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
                    cached = self.array(f"data/{name}").read_all()
                    _check_finite(self.path, f"data/{name}", cached)
                    self._rows[name] = cached
        return cached

    def frames(self, indices: np.ndarray) -> np.ndarray:
        """``(k, H, W, 3) uint8`` images of the frames ``indices`` (repeats decoded once)."""
        return self._camera.take(indices)

    def audio(self, channel: str, lo: int, hi: int) -> np.ndarray:
        """``(hi - lo,) float32`` samples ``[lo, hi)`` of ``audio/<channel>`` (inside it)."""
        out = np.asarray(self._audio[channel].rows(lo, hi), np.float32)
        # a folder store has no CRC: bytes flipped in a float's exponent show up here
        _check_finite(self.path, f"audio/{channel}[{lo}:{hi}]", out)
        return out

    def close(self) -> None:
        """Release the file handles."""
        self._keys.close()

    def __enter__(self) -> ExportReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
