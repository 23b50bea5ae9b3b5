"""Noise banks: ESC-50 read from its own layout, or any folder of sound files.

A :class:`NoiseBank` is a list of noise clips decoded once, resampled with soxr (``VHQ``)
to the rate of the recordings they will be mixed into, and kept as ``(n, c) float32``
arrays (``c == 1`` in ``mono`` mode, the file's channels in ``keep`` mode). Leading and
trailing digital silence is trimmed before resampling: ESC-50 pads short events to 5 s
with zeros, and a crop that lands in the padding would add nothing.

Decoded clips are cached in two places: in this process (keyed by path, size and mtime),
and optionally on disk (``cache_dir``, keyed by the file's SHA-256 and the decoding
parameters), from which worker processes memory-map them instead of decoding again. A
bank pickles without its arrays when it has a disk cache, so sending it to a process pool
is cheap.
"""

from __future__ import annotations

import csv
import hashlib
import io
import os
import threading
from collections import OrderedDict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import soundfile as sf
import soxr

from maniwav_data.config.augment import ChannelMode, Esc50FilterConfig
from maniwav_data.errors import ConfigError, InputError, MediaError
from maniwav_data.store.atomic import write_bytes_atomic
from maniwav_data.store.schema import read_json

BankKind = Literal["esc50", "folder"]

AUDIO_EXTENSIONS = (".wav", ".flac", ".ogg", ".mp3")
ESC50_META = Path("meta") / "esc50.csv"
ESC50_COLUMNS = ("filename", "fold", "target", "category", "esc10")
BANK_FILE = "bank.json"  # written by build_robot_bank; validated when a folder has one
RESAMPLER_QUALITY = "VHQ"
_CACHE_VERSION = 1
# Below half an LSB of 16-bit PCM: what "digital silence" means for trimming.
_SILENCE_LEVEL = 1.0 / 65536.0
_MEMO_LIMIT_BYTES = 1 << 30


@dataclass(frozen=True)
class NoiseClip:
    """One noise file of a bank.

    Attributes:
        clip_id: the file's path relative to the bank root (posix), unique in the bank.
        path: absolute path of the file.
        sha256: hex digest of the file's bytes (provenance: which exact file was mixed).
        source_rate_hz: the file's own sample rate.
        source_channels: the file's channel count.
        n_samples: length after trimming and resampling to the bank rate.
        channels: channels of the decoded array (1 in ``mono`` mode).
        category, target, fold, esc10: ESC-50 labels (``None`` for folder banks).
    """

    clip_id: str
    path: Path
    sha256: str
    source_rate_hz: int
    source_channels: int
    n_samples: int
    channels: int
    category: str | None = None
    target: int | None = None
    fold: int | None = None
    esc10: bool | None = None


@dataclass
class NoiseBank:
    """Decoded noise clips at one sample rate.

    Use :func:`load_esc50` or :func:`load_folder_bank` to build one. ``audio(i)`` returns
    clip ``i`` as a read-only ``(n_samples, channels) float32`` array.
    """

    kind: BankKind
    root: Path
    sample_rate_hz: int
    channel_mode: ChannelMode
    trim_silence: bool
    clips: tuple[NoiseClip, ...]
    esc50_filter: Esc50FilterConfig | None = None
    _arrays: list[np.ndarray | None] = field(default_factory=list, repr=False)
    _cache_files: list[Path | None] = field(default_factory=list, repr=False)
    _index: dict[str, int] = field(default_factory=dict, repr=False)

    def __len__(self) -> int:
        return len(self.clips)

    def audio(self, index: int) -> np.ndarray:
        """Clip ``index`` as ``(n_samples, channels) float32`` (read-only)."""
        arr = self._arrays[index]
        if arr is None:
            cache_file = self._cache_files[index]
            assert cache_file is not None  # arrays are only dropped when a cache file exists
            try:
                arr = np.load(cache_file, mmap_mode="r")
            except (OSError, ValueError):
                # a worker on another machine may not see this cache: decode the file again,
                # and make sure it is still the file the bank was built from
                clip = self.clips[index]
                sha, _, _, arr, _ = _load_clip(
                    clip.path, self.sample_rate_hz, self.channel_mode, self.trim_silence, None
                )
                if sha != clip.sha256:
                    raise InputError(
                        "noise file changed while in use (sha256 differs)", clip.path
                    ) from None
            self._arrays[index] = arr
        return arr

    def index_of(self, clip_id: str) -> int:
        """Position of ``clip_id`` in the bank.

        Raises:
            InputError: when the bank has no such clip (the file was removed or filtered out).
        """
        if len(self._index) != len(self.clips):
            self._index.update({c.clip_id: i for i, c in enumerate(self.clips)})
        try:
            return self._index[clip_id]
        except KeyError:
            raise InputError(f"noise bank has no clip {clip_id!r}", self.root) from None

    @property
    def fingerprint(self) -> str:
        """SHA-256 over the clip ids and file digests plus the decoding options.

        Independent of the sample rate, so a provenance table can check that a bank loaded
        again (at any rate) holds the same files.
        """
        h = hashlib.sha256(f"{self.channel_mode}|{self.trim_silence}|".encode())
        for clip in self.clips:
            h.update(f"{clip.clip_id}\0{clip.sha256}\n".encode())
        return h.hexdigest()

    def describe(self) -> dict[str, Any]:
        """A JSON-ready summary (stored in ``augment.json``)."""
        return {
            "kind": self.kind,
            "root": str(self.root),
            "n_clips": len(self.clips),
            "channel_mode": self.channel_mode,
            "trim_silence": self.trim_silence,
            "fingerprint": self.fingerprint,
            "esc50_filter": self.esc50_filter.as_dict() if self.esc50_filter else None,
        }

    def __getstate__(self) -> dict[str, Any]:
        # Arrays that live in the disk cache are memory-mapped again by the receiver instead
        # of being copied through the pickle.
        state = self.__dict__.copy()
        state["_arrays"] = [
            None if cache is not None else arr
            for arr, cache in zip(self._arrays, self._cache_files, strict=True)
        ]
        return state


def default_cache_dir() -> Path:
    """``$MANIWAV_CACHE_DIR``, else ``$XDG_CACHE_HOME/maniwav-data``, else ``~/.cache/maniwav-data``."""
    env = os.environ.get("MANIWAV_CACHE_DIR")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME")
    return (Path(base) if base else Path.home() / ".cache") / "maniwav-data"


# ---- decoding ---------------------------------------------------------------------------

_memo: OrderedDict[tuple[Any, ...], tuple[str, int, int, np.ndarray]] = OrderedDict()
_memo_bytes = 0
_memo_lock = threading.Lock()


def _ram_bytes(arr: np.ndarray) -> int:
    """Bytes an array holds in this process (a memory-mapped cache file holds none)."""
    return 0 if isinstance(arr, np.memmap) else int(arr.nbytes)


def _sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def decode_file(path: Path) -> tuple[np.ndarray, int]:
    """Decode a sound file to ``(n, channels) float32`` and its rate.

    Raises:
        MediaError: naming the file when it cannot be decoded or holds no samples.
    """
    try:
        data, rate = sf.read(str(path), dtype="float32", always_2d=True)
    except (sf.LibsndfileError, RuntimeError, ValueError, OSError) as err:
        raise MediaError(f"cannot decode noise file ({err})", path) from err
    if data.shape[0] == 0 or data.shape[1] == 0:
        raise MediaError("noise file is zero-length (no samples)", path)
    return np.ascontiguousarray(data), int(rate)


def _prepare(
    data: np.ndarray, rate: int, target_rate_hz: int, mode: ChannelMode, trim: bool, path: Path
) -> np.ndarray:
    if mode == "mono" and data.shape[1] > 1:
        data = data.mean(axis=1, dtype=np.float64).astype(np.float32)[:, None]
    if trim:
        loud = np.flatnonzero(np.abs(data).max(axis=1) > _SILENCE_LEVEL)
        if len(loud) == 0:
            raise MediaError("noise file is silent (all samples are zero)", path)
        data = data[loud[0] : loud[-1] + 1]
    if rate != target_rate_hz:
        data = soxr.resample(data, rate, target_rate_hz, quality=RESAMPLER_QUALITY)
    data = np.ascontiguousarray(data, dtype=np.float32)
    if data.shape[0] == 0:
        raise MediaError("noise file is too short to resample", path)
    if not np.isfinite(data).all():
        raise MediaError("noise file holds NaN or infinite samples", path)
    return data


def _load_clip(
    path: Path, target_rate_hz: int, mode: ChannelMode, trim: bool, cache_dir: Path | None
) -> tuple[str, int, int, np.ndarray, Path | None]:
    """Decode one clip, or fetch it from a cache.

    Returns:
        ``(sha256, source_rate_hz, source_channels, (n, c) float32 array, cache_file)``.
    """
    global _memo_bytes
    try:
        st = path.stat()
    except OSError as err:
        raise MediaError(f"cannot read noise file ({err.strerror})", path) from err
    if st.st_size == 0:
        raise MediaError("noise file is zero-length (0 bytes)", path)
    memo_key = (str(path.resolve()), st.st_size, st.st_mtime_ns, target_rate_hz, mode, trim)
    with _memo_lock:
        hit = _memo.get(memo_key)
        if hit is not None:
            _memo.move_to_end(memo_key)
    if hit is not None:
        sha, src_rate, src_channels, arr = hit
    else:
        try:
            sha = _sha256_file(path)
        except OSError as err:
            raise MediaError(f"cannot read noise file ({err.strerror})", path) from err
    cache_file = None
    if cache_dir is not None:
        name = (
            f"{sha}-{target_rate_hz}-{mode}-t{int(trim)}-{RESAMPLER_QUALITY}-v{_CACHE_VERSION}.npy"
        )
        cache_file = cache_dir / "noise" / sha[:2] / name
    if hit is None:
        loaded = None
        if cache_file is not None and cache_file.is_file():
            try:
                loaded = np.load(cache_file, mmap_mode="r")
                info = sf.info(str(path))  # the header only: the cache holds the samples
                src_rate, src_channels = int(info.samplerate), int(info.channels)
            except (OSError, ValueError, RuntimeError):
                loaded = None  # a damaged cache entry is rebuilt below
        if loaded is None:
            data, src_rate = decode_file(path)
            src_channels = int(data.shape[1])
            loaded = _prepare(data, src_rate, target_rate_hz, mode, trim, path)
            loaded.setflags(write=False)
        arr = loaded
        with _memo_lock:
            _memo[memo_key] = (sha, src_rate, src_channels, arr)
            _memo_bytes += _ram_bytes(arr)
            while _memo_bytes > _MEMO_LIMIT_BYTES and len(_memo) > 1:
                _, old = _memo.popitem(last=False)
                _memo_bytes -= _ram_bytes(old[3])
    if cache_file is not None and not isinstance(arr, np.memmap):
        if not cache_file.is_file():
            buf = io.BytesIO()
            np.save(buf, np.asarray(arr))
            write_bytes_atomic(cache_file, buf.getvalue())
        # hand out the memory-mapped file, not the decoded copy: all of ESC-50 at 48 kHz is
        # about 2 GB, which then lives in the page cache, shared with the worker processes
        arr = np.load(cache_file, mmap_mode="r")
        with _memo_lock:
            if memo_key in _memo:
                _memo_bytes -= _ram_bytes(_memo[memo_key][3])
            _memo[memo_key] = (sha, src_rate, src_channels, arr)
    return sha, src_rate, src_channels, arr, cache_file


def _build(
    kind: BankKind,
    root: Path,
    entries: Sequence[tuple[Path, dict[str, Any]]],
    sample_rate_hz: int,
    channel_mode: ChannelMode,
    trim_silence: bool,
    cache_dir: str | Path | None,
    esc50_filter: Esc50FilterConfig | None,
) -> NoiseBank:
    if sample_rate_hz <= 0:
        raise ConfigError(f"sample rate must be positive, got {sample_rate_hz} Hz")
    if channel_mode not in ("mono", "keep"):
        raise ConfigError(f"channel mode must be 'mono' or 'keep', got {channel_mode!r}")
    # "~/.cache/..." as the docs write it: expanded, not a folder named "~" here
    cache = None if cache_dir is None else Path(cache_dir).expanduser()
    clips, arrays, cache_files = [], [], []
    for path, labels in entries:
        sha, src_rate, src_ch, arr, cache_file = _load_clip(
            path, sample_rate_hz, channel_mode, trim_silence, cache
        )
        clips.append(
            NoiseClip(
                clip_id=path.relative_to(root).as_posix(),
                path=path,
                sha256=sha,
                source_rate_hz=src_rate,
                source_channels=src_ch,
                n_samples=int(arr.shape[0]),
                channels=int(arr.shape[1]),
                **labels,
            )
        )
        arrays.append(arr)
        cache_files.append(cache_file)
    return NoiseBank(
        kind=kind,
        root=root,
        sample_rate_hz=sample_rate_hz,
        channel_mode=channel_mode,
        trim_silence=trim_silence,
        clips=tuple(clips),
        esc50_filter=esc50_filter,
        _arrays=list(arrays),
        _cache_files=cache_files,
    )


# ---- ESC-50 -----------------------------------------------------------------------------


def _parse_bool(text: str, path: Path, line: int) -> bool:
    value = text.strip().lower()
    if value in ("true", "1", "yes"):
        return True
    if value in ("false", "0", "no"):
        return False
    raise InputError(f"line {line}: esc10 must be True or False, got {text!r}", path)


def read_esc50_meta(root: str | Path) -> list[dict[str, Any]]:
    """Rows of ``meta/esc50.csv``: ``{filename, fold, target, category, esc10}``.

    Raises:
        InputError: when the folder, the meta file or a column is missing.
    """
    root = Path(root)
    if not root.is_dir():
        raise InputError("ESC-50 folder does not exist", root)
    meta = root / ESC50_META
    if not meta.is_file():
        raise InputError("not an ESC-50 folder: meta/esc50.csv is missing", meta)
    try:
        # utf-8-sig: a spreadsheet's BOM would otherwise become part of the first column name
        with meta.open(newline="", encoding="utf-8-sig") as fh:
            reader = csv.DictReader(fh)
            missing = [c for c in ESC50_COLUMNS if c not in (reader.fieldnames or [])]
            if missing:
                raise InputError(f"ESC-50 meta file lacks columns {missing}", meta)
            rows = []
            for line, row in enumerate(reader, start=2):
                name = (row["filename"] or "").strip()
                if name in ("", ".", "..") or any(c in name for c in "/\\\0"):
                    # an absolute or relative path would read a file outside audio/
                    raise InputError(
                        f"line {line}: filename {name!r} is not a file name inside audio/", meta
                    )
                try:
                    rows.append(
                        {
                            "filename": name,
                            "fold": int(row["fold"]),
                            "target": int(row["target"]),
                            "category": row["category"].strip(),
                            "esc10": _parse_bool(row["esc10"], meta, line),
                        }
                    )
                except (TypeError, ValueError) as err:
                    raise InputError(f"line {line}: bad fold or target ({err})", meta) from err
    except (OSError, UnicodeDecodeError, csv.Error) as err:
        raise InputError(f"cannot read ESC-50 meta file ({err})", meta) from err
    return rows


def select_esc50(
    rows: list[dict[str, Any]], flt: Esc50FilterConfig, meta: Path
) -> list[dict[str, Any]]:
    """The rows that pass ``flt``.

    Raises:
        ConfigError: naming an unknown category, target or fold, or when nothing is left.
    """
    known = {
        "categories": {r["category"] for r in rows},
        "targets": {r["target"] for r in rows},
        "folds": {r["fold"] for r in rows},
    }
    for name in ("categories", "targets", "folds"):
        wanted = getattr(flt, name) or ()
        unknown = [w for w in wanted if w not in known[name]]
        if unknown:
            have = ", ".join(str(k) for k in sorted(known[name]))
            raise ConfigError(f"unknown ESC-50 {name} {unknown}; the meta file has: {have}", meta)
    out = [
        r
        for r in rows
        if (not flt.categories or r["category"] in flt.categories)
        and (not flt.targets or r["target"] in flt.targets)
        and (not flt.folds or r["fold"] in flt.folds)
        and (flt.esc10 is None or r["esc10"] == flt.esc10)
    ]
    if not out:
        raise ConfigError("no ESC-50 clip passes the category/target/fold/esc10 filter", meta)
    return out


def load_esc50(
    root: str | Path,
    sample_rate_hz: int,
    esc50_filter: Esc50FilterConfig | None = None,
    channel_mode: ChannelMode = "mono",
    trim_silence: bool = True,
    cache_dir: str | Path | None = None,
) -> NoiseBank:
    """Load ESC-50 (``audio/*.wav`` + ``meta/esc50.csv``) resampled to ``sample_rate_hz``.

    Args:
        esc50_filter: keep only some categories, targets, folds or the ESC-10 subset, e.g.
            ``Esc50FilterConfig(folds=(1, 2, 3, 4))`` to hold fold 5 out for evaluation.
        cache_dir: where to keep decoded clips between runs (``None``: this process only).

    Raises:
        InputError: missing folder or meta file, a listed file that is missing.
        MediaError: a file that cannot be decoded, is empty or silent.
        ConfigError: a filter naming something the meta file does not have.
    """
    root = Path(root).resolve()
    flt = esc50_filter or Esc50FilterConfig()
    rows = select_esc50(read_esc50_meta(root), flt, root / ESC50_META)
    entries = []
    for r in sorted(rows, key=lambda r: r["filename"]):
        path = root / "audio" / r["filename"]
        if not path.is_file():
            raise InputError("file listed in meta/esc50.csv is missing", path)
        labels = {k: r[k] for k in ("category", "target", "fold", "esc10")}
        entries.append((path, labels))
    return _build(
        "esc50", root, entries, sample_rate_hz, channel_mode, trim_silence, cache_dir, flt
    )


# ---- any folder -------------------------------------------------------------------------


def find_audio_files(root: str | Path, extensions: Iterable[str] = AUDIO_EXTENSIONS) -> list[Path]:
    """Sound files under ``root`` (recursive, sorted), skipping hidden files and folders
    (macOS ``._*`` resource forks are not audio)."""
    root = Path(root)
    exts = {e.lower() for e in extensions}
    out = []
    for path in root.rglob("*"):
        rel = path.relative_to(root)
        if any(part.startswith(".") for part in rel.parts):
            continue
        if path.suffix.lower() in exts and path.is_file():
            out.append(path)
    return sorted(out, key=lambda p: p.relative_to(root).as_posix())


def load_folder_bank(
    root: str | Path,
    sample_rate_hz: int,
    channel_mode: ChannelMode = "mono",
    trim_silence: bool = True,
    cache_dir: str | Path | None = None,
) -> NoiseBank:
    """Load every wav, flac, ogg or mp3 file under ``root`` (recursively).

    A ``bank.json`` in ``root`` (written by :func:`~maniwav_data.augment.robot_bank.build_robot_bank`)
    is validated against ``schemas/noise_bank.schema.json``, and the files it lists must exist.

    Raises:
        InputError: the folder is missing or has no sound files; ``bank.json`` lists a
            missing file.
        MediaError: a file that cannot be decoded, is empty or silent.
        SchemaError: ``bank.json`` does not validate.
    """
    root = Path(root).resolve()
    if not root.is_dir():
        raise InputError("noise folder does not exist", root)
    if (root / BANK_FILE).is_file():
        doc = read_json(root / BANK_FILE, "noise_bank")
        for clip in doc["clips"]:
            if not (root / clip["file"]).is_file():
                raise InputError("file listed in bank.json is missing", root / clip["file"])
    files = find_audio_files(root)
    if not files:
        exts = ", ".join(AUDIO_EXTENSIONS)
        raise InputError(f"noise folder has no sound files ({exts})", root)
    entries: list[tuple[Path, dict[str, Any]]] = [(p, {}) for p in files]
    return _build(
        "folder", root, entries, sample_rate_hz, channel_mode, trim_silence, cache_dir, None
    )
