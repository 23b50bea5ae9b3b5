"""GPMF telemetry: parse GoPro's KLV metadata and put its samples on the video clock.

GoPro cameras write telemetry to a ``gpmd`` ("GoPro MET") track, one payload per ~1 s.
A payload is a tree of KLV items: an 8-byte header (FourCC, type char, struct size,
big-endian uint16 repeat), then ``struct_size * repeat`` big-endian bytes padded to 4.
Type 0 nests: ``DEVC`` (a device) holds ``STRM`` (streams), whose "sticky" metadata (STNM,
SIUN/UNIT, SCAL, STMP in us, TSMP running total, TIMO offset, TYPE for '?' structs)
precede the sample array that names the stream (ACCL, GYRO, GPS5 ...).

Values and timing reproduce GoPro's reference parser (gpmf-parser ``GPMF_ScaledData`` and
``GetGPMFSampleRate(.., SHUT, GPMF_SAMPLE_RATE_PRECISE)`` as py-gpmf-parser calls it).
With STMP, the rate is the samples between the first and last payload's STMP over their
span, and the first sample sits at its STMP minus that of the SHUT (video frame) stream,
minus TIMO. Without, a least-squares line of cumulative samples on payload end times
gives the rate (slope) and first sample (zero crossing, minus TIMO). Sample ``i`` is at
``first + i / rate`` on the video clock (0 s = first video frame).
"""

from __future__ import annotations

import re
from collections.abc import Iterator, Sequence
from contextlib import nullcontext
from dataclasses import dataclass
from itertools import islice
from pathlib import Path
from typing import Any

import numpy as np

from maniwav_data.errors import ConfigError, MediaError, TelemetryError

_NEST_LIMIT = 16  # gpmf-parser's GPMF_NEST_LIMIT; deeper trees are malformed
_FOURCC = re.compile(rb"[A-Za-z0-9 ]{4}")  # the characters gpmf-parser accepts in keys
# Big-endian numpy dtypes of the numeric types; Q15.16 'q' and Q31.32 'Q' are fixed point.
_BE = (">i1", ">u1", ">i2", ">u2", ">i4", ">u4", ">i8", ">u8", ">f4", ">f8", ">i4", ">i8")
_NUMERIC = dict(zip("bBsSlLjJfdqQ", _BE, strict=True))
_FIXED_POINT = {"q": 65536.0, "Q": 4294967296.0}
_BYTES_TYPES = {"c": "S1", "u": "S1", "F": "S4", "U": "S16", "G": "V16"}  # in '?' structs
_COMPLEX_PART = re.compile(r"(.)(?:\[(\d+)\])?")  # TYPE "f[8]L": 8 floats, then a uint32
# device_info keys; the udta GPMF box spells firmware FMWR.
_DEVICE_KEYS = dict(
    CASN="serial", MINF="model", FIRM="firmware", FMWR="firmware", DVNM="device_name"
)


@dataclass(frozen=True)
class KlvItem:
    """One parsed GPMF KLV item.

    Attributes:
        key: FourCC, e.g. ``"DEVC"``, ``"STRM"``, ``"ACCL"``.
        type_char: GPMF type character (``'\\x00'`` for nested items).
        struct_size: bytes per struct (one sample).
        repeat: number of structs.
        value: ``list[KlvItem]`` when nested; for numeric types a native-endian array
            ``(repeat, struct_size // item_size)`` of the stored type (``float64`` for
            fixed-point 'q'/'Q'); ``str`` for 'c'/'u' strings, 'F' FourCCs and 'U' UTC
            dates ("yymmddhhmmss.sss"), ``tuple[str, ...]`` when there are several
            structs; ``(repeat, struct_size) uint8`` for 'G' GUIDs and '#' compressed
            data; for '?' structs a ``(repeat, n_fields) float64`` array when every TYPE
            field is numeric, else a ``(repeat,)`` structured array (fields ``f0..fN``).
    """

    key: str
    type_char: str
    struct_size: int
    repeat: int
    value: object


@dataclass(frozen=True)
class StreamSamples:
    """The samples of one stream in one GPMF buffer.

    Attributes:
        fourcc: key of the sample array (``"ACCL"``, ``"GYRO"``, ``"GPS5"`` ...); the
            same key from a second device gets ``"_<DVID>"`` appended.
        name: STNM, if present.
        units: SIUN, else UNIT, if present (several units joined with ``","``).
        values: ``(n_samples, n_elements) float64``: raw values divided by SCAL, then
            turned into camera axes (MTRX or ORIN -> ORIO) as GPMF_ScaledData does.
        payload_sample_counts: samples contributed by each payload (DEVC block).
        stmp_us: STMP (microseconds, camera clock) per payload, ``None`` where absent.
    """

    fourcc: str
    name: str | None
    units: str | None
    values: np.ndarray
    payload_sample_counts: tuple[int, ...]
    stmp_us: tuple[int | None, ...]


@dataclass(frozen=True)
class ImuSeries:
    """One telemetry stream of a whole recording, timed on the video clock.

    Attributes:
        fourcc: stream key (``"ACCL"``, ``"GYRO"`` ...).
        name: STNM, if present.
        units: SIUN/UNIT, if present (ACCL ``"m/s²"``, GYRO ``"rad/s"``).
        values: ``(n, k) float32`` in SI units as GoPro scales them (see StreamSamples).
        time_s: ``(n,) float64`` sample times in seconds on the video clock (0 = first
            video frame presentation time); may start below 0.
        rate_hz: measured sample rate in Hz (GoPro's reference method).
    """

    fourcc: str
    name: str | None
    units: str | None
    values: np.ndarray
    time_s: np.ndarray
    rate_hz: float


@dataclass(frozen=True)
class _Chunk:
    """One stream's samples in one payload, with the metadata timing needs."""

    values: np.ndarray  # (n, k) float64, scaled
    name: str | None
    units: str | None
    stmp_us: int | None
    tsmp: int | None  # running total of samples, this payload included
    timo_s: float


def parse_klv(buf: bytes | bytearray | memoryview) -> list[KlvItem]:
    """Parse one GPMF buffer (a ``gpmd`` payload or a ``udta/GPMF`` box) into KLV items.

    Args:
        buf: the raw big-endian GPMF bytes.

    Returns:
        The top-level items in file order (nested items hold their children).

    Raises:
        TelemetryError: on a truncated header, a length past the end of its parent, an
            invalid key, an unknown type, or a struct size that does not fit its type.
    """
    data = bytes(buf)
    return _parse_level(data, 0, len(data), 0)


def _parse_level(data: bytes, start: int, end: int, depth: int) -> list[KlvItem]:
    if depth > _NEST_LIMIT:
        raise TelemetryError(f"GPMF nested deeper than {_NEST_LIMIT} levels at byte {start}")
    items: list[KlvItem] = []
    type_def: str | None = None  # the last TYPE at this level describes later '?' items
    pos = start
    while pos < end:
        # GoPro pads fixed-size buffers (the udta GPMF box) with zeros and gpmf-parser stops
        # at a zero key; zeros followed by anything else are corruption, not padding.
        if data[pos : pos + 4] == b"\0\0\0\0" and not any(data[pos:end]):
            break
        if end - pos < 8:
            raise TelemetryError(f"truncated GPMF header at byte {pos}: {end - pos} of 8 bytes")
        raw_key = data[pos : pos + 4]
        if not _FOURCC.fullmatch(raw_key):
            raise TelemetryError(f"invalid GPMF key {raw_key!r} at byte {pos}")
        key, type_char, struct_size = raw_key.decode(), chr(data[pos + 4]), data[pos + 5]
        repeat = int.from_bytes(data[pos + 6 : pos + 8], "big")
        size, body = struct_size * repeat, pos + 8
        where = f"GPMF item {key} at byte {pos}"
        if body + size > end:
            raise TelemetryError(
                f"{where} claims {size} bytes but only {end - body} remain"
                " (truncated payload or bad length)"
            )
        value: object
        if type_char == "\0":
            value = _parse_level(data, body, body + size, depth + 1)
        else:
            raw = data[body : body + size]
            value = _decode(type_char, struct_size, repeat, raw, type_def, where)
        if key == "TYPE" and isinstance(value, str):
            type_def = value
        items.append(KlvItem(key, type_char, struct_size, repeat, value))
        pos = body + ((size + 3) & ~3)  # data is padded to 32-bit alignment
    return items


def _decode(
    tc: str, struct_size: int, repeat: int, raw: bytes, type_def: str | None, where: str
) -> object:
    if tc in _NUMERIC:
        dtype = np.dtype(_NUMERIC[tc])
        if struct_size % dtype.itemsize:
            raise TelemetryError(f"{where}: struct size {struct_size} does not fit type '{tc}'")
        arr = np.frombuffer(raw, dtype=dtype).reshape(repeat, struct_size // dtype.itemsize)
        if tc in _FIXED_POINT:
            return arr / _FIXED_POINT[tc]
        return arr.astype(dtype.newbyteorder("="))
    if tc in "cuFU":
        width = {"F": 4, "U": 16}.get(tc, struct_size)
        if tc in "FU" and struct_size % width:
            raise TelemetryError(f"{where}: struct size {struct_size} does not fit type '{tc}'")
        if tc in "cu" and (repeat <= 1 or struct_size <= 1):
            width = len(raw)  # 'c' of size 1: one string of `repeat` characters
        encoding = "utf-8" if tc == "u" else "latin-1"  # GoPro's 'c' has 0xB2 for ², 0xB5 for µ
        texts = tuple(
            raw[i : i + width].split(b"\0", 1)[0].decode(encoding, errors="replace")
            for i in range(0, len(raw), max(width, 1))
        )
        return texts[0] if len(texts) == 1 else (texts or "")
    if tc in "G#":  # GUIDs; compressed data is kept as bytes (no GoPro camera writes it)
        return np.frombuffer(raw, dtype=np.uint8).reshape(repeat, struct_size)
    if tc == "?":
        if type_def is None:
            raise TelemetryError(f"{where}: complex type '?' without a preceding TYPE")
        return _decode_complex(raw, repeat, struct_size, type_def, where)
    raise TelemetryError(f"{where}: unknown GPMF type {tc!r}")


def _decode_complex(raw: bytes, repeat: int, struct_size: int, type_def: str, where: str) -> object:
    chars = [c for m in _COMPLEX_PART.finditer(type_def) for c in m[1] * int(m[2] or 1)]
    bad = [c for c in chars if c not in _NUMERIC and c not in _BYTES_TYPES]
    if bad:
        raise TelemetryError(f"{where}: TYPE {type_def!r} has unknown field type {bad[0]!r}")
    dtype = np.dtype([(f"f{i}", _NUMERIC.get(c) or _BYTES_TYPES[c]) for i, c in enumerate(chars)])
    if dtype.itemsize != struct_size:
        raise TelemetryError(
            f"{where}: TYPE {type_def!r} needs {dtype.itemsize} bytes, not {struct_size}"
        )
    records = np.frombuffer(raw, dtype=dtype, count=repeat)
    if any(c in _BYTES_TYPES for c in chars):
        return records
    # All numeric (e.g. GPS9 "lllllllSS"): one float64 column per field (a loop over fields).
    out = np.empty((repeat, len(chars)), dtype=np.float64)
    for i, c in enumerate(chars):
        out[:, i] = records[f"f{i}"] / _FIXED_POINT.get(c, 1.0)
    return out


def _text(value: object) -> str | None:
    if isinstance(value, str):
        return value
    return ",".join(value) if isinstance(value, tuple) else None


def _scalar(value: object) -> int | float | None:
    if isinstance(value, np.ndarray) and value.size and value.dtype.kind in "iuf":
        return value.reshape(-1)[0].item()
    return None


def _orientation_matrix(meta: dict[str, object], k: int) -> np.ndarray | None:
    """The ``(k, k)`` matrix GPMF_ScaledData applies after SCAL, or None.

    A MTRX with an entry other than 0 and +-1 is a calibration and is used as is. A pure
    axis permutation (what cameras write) defers to ORIN -> ORIO: output axis ``y`` is
    input axis ``x`` where their letters match, negated where only the case differs
    (ORIN ``"XzY"``: the sensor's second axis is -Z). This maps sensor to camera axes.
    """
    mtrx = meta.get("MTRX")
    if isinstance(mtrx, np.ndarray) and mtrx.size == k * k:
        m = mtrx.astype(np.float64).reshape(k, k)
        if np.any((m != 0) & (np.abs(m) != 1)):
            return m
    orin, orio = _text(meta.get("ORIN")), _text(meta.get("ORIO"))
    if k < 2 or not orin or not orio or not len(orin) == len(orio) == k:
        return None
    a_in, a_out = np.array(list(orin))[None, :], np.array(list(orio))[:, None]
    flipped = (np.char.swapcase(a_out) == a_in) & (a_out != a_in)
    return np.where(a_out == a_in, 1.0, np.where(flipped, -1.0, 0.0))


def _strm_chunk(strm: list[KlvItem]) -> tuple[str, _Chunk] | None:
    """One STRM's samples, scaled; None when it holds no numeric (n, k) samples."""
    if not strm or strm[-1].type_char in "G#":
        return None
    fourcc = strm[-1].key  # GoPro writes the sample array last, after the sticky metadata
    arrays = [it.value for it in strm if it.key == fourcc]
    # Several instances of the key (SCEN, HUES: a list per video frame) are not an (n, k)
    # array of samples, and '?' structs with text fields cannot be scaled.
    raw = arrays[0]
    if len(arrays) != 1 or not isinstance(raw, np.ndarray) or raw.dtype.kind not in "iuf":
        return None
    values = raw.astype(np.float64)
    meta = {it.key: it.value for it in strm if it.key != fourcc}
    scal = meta.get("SCAL")
    if isinstance(scal, np.ndarray) and scal.size:
        divisor = scal.astype(np.float64).reshape(-1)
        if divisor.size not in (1, values.shape[1]) or np.any(divisor == 0):
            msg = f"SCAL {divisor.tolist()} for {values.shape[1]} elements"
            raise TelemetryError(f"GPMF stream {fourcc} has {msg}")
        values = values / divisor  # one divisor for all elements or one each
    matrix = None if strm[-1].type_char == "?" else _orientation_matrix(meta, values.shape[1])
    if matrix is not None:  # gpmf-parser orients plain arrays only, never '?' structs
        values = values @ matrix.T
    stmp, tsmp, timo = (_scalar(meta.get(k)) for k in ("STMP", "TSMP", "TIMO"))
    name, units = _text(meta.get("STNM")), _text(meta.get("SIUN")) or _text(meta.get("UNIT"))
    as_int = (None if stmp is None else int(stmp)), (None if tsmp is None else int(tsmp))
    return fourcc, _Chunk(values, name, units, *as_int, float(timo or 0.0))


def _iter_strms(
    items: list[KlvItem], device: str | None = None
) -> Iterator[tuple[str | None, list[KlvItem]]]:
    """Yield (device id, STRM items); a DEVC names its device by DVID, else DVNM."""
    for it in items:
        if not isinstance(it.value, list):
            continue
        if it.key == "STRM":
            yield device, it.value
            continue
        dev = device
        if it.key == "DEVC":
            meta = {c.key: c.value for c in it.value}
            dvid = _scalar(meta.get("DVID"))  # a number, or a FourCC such as "HLMT"
            dev = (
                str(dvid)
                if dvid is not None
                else _text(meta.get("DVID")) or _text(meta.get("DVNM"))
            )
        yield from _iter_strms(it.value, dev)


def _payload_chunks(buf: bytes) -> dict[str, list[_Chunk]]:
    """Per stream key, its chunks in order: one per DEVC block that carries it."""
    chunks: dict[str, list[_Chunk]] = {}
    owner: dict[str, str | None] = {}
    for device, strm in _iter_strms(parse_klv(buf)):
        found = _strm_chunk(strm)
        if found is None:
            continue
        fourcc, chunk = found
        # More DEVC blocks of one device (a raw dump of consecutive payloads, as in
        # hero11.raw) continue its streams; the same key from another device stays apart.
        key = fourcc if owner.setdefault(fourcc, device) == device else f"{fourcc}_{device}"
        chunks.setdefault(key, []).append(chunk)
    return chunks


def _concat(key: str, chunks: list[_Chunk]) -> np.ndarray:
    if len({c.values.shape[1] for c in chunks}) != 1:
        raise TelemetryError(f"GPMF stream {key} changes its element count between payloads")
    return np.concatenate([c.values for c in chunks])


def streams_from_payload(buf: bytes) -> dict[str, StreamSamples]:
    """Read the sample streams of one GPMF buffer.

    Args:
        buf: one ``gpmd`` payload, or a raw dump of consecutive payloads (the DEVC blocks
            of one device are concatenated, one ``payload_sample_counts`` entry each).

    Returns:
        ``{fourcc: StreamSamples}`` for every stream of numeric samples, ``values``
        ``(n_samples, n_elements) float64``.

    Raises:
        TelemetryError: when the buffer is malformed.
    """
    return {
        key: StreamSamples(
            fourcc=key,
            name=chunks[0].name,
            units=chunks[0].units,
            values=_concat(key, chunks),
            payload_sample_counts=tuple(c.values.shape[0] for c in chunks),
            stmp_us=tuple(c.stmp_us for c in chunks),
        )
        for key, chunks in _payload_chunks(buf).items()
    }


def _stmp_timing(
    counts: np.ndarray, c0: _Chunk, c1: _Chunk, base_us: int | None, span_s: float
) -> tuple[float, float] | None:
    """(rate, first-sample time relative to the base STMP) from STMP, as gpmf-parser has it.

    ``c0``/``c1``: the stream in the first/last payload carrying it; ``counts``: samples
    per payload from the first to the last; ``span_s``: payload time from first to last.
    """
    if not c0.stmp_us or not c1.stmp_us or c1.stmp_us <= c0.stmp_us or span_s <= 0:
        return None
    n0 = int(counts[0])
    start_samples = c0.tsmp - n0 if c0.tsmp is not None else 0
    end_samples = c1.tsmp if c1.tsmp is not None else int(counts.sum())
    stamped = end_samples - int(counts[-1]) - start_samples  # samples between the STMPs
    approx = (end_samples - start_samples if end_samples > start_samples else n0) / span_s
    # STMP is documented in microseconds; gpmf-parser still takes the power of ten that
    # makes the STMP rate agree with the payload-time rate within 10 % (same float steps).
    scale = 1000000000.0
    while scale >= 1:
        rate = stamped / (float(c1.stmp_us - c0.stmp_us) / scale)
        if rate * 0.9 < approx < rate * 1.1:
            break
        scale *= 0.1
    if scale < 1.0 or rate <= 0:
        return None
    intercept = ((float(base_us or c0.stmp_us) - float(c0.stmp_us)) / scale) * rate
    return rate, -intercept / rate - c1.timo_s


def _fit_timing(counts: np.ndarray, end_s: np.ndarray, timo_s: float) -> tuple[float, float] | None:
    """(rate, first-sample time): least-squares line of cumulative samples on payload end.

    ``counts``/``end_s``: the payloads that carry the stream. Sequential sums over payloads
    (not numpy's pairwise ones) keep it bit-identical to gpmf-parser; ~3600 per hour.
    """
    cum = np.cumsum(counts).tolist()
    xs = end_s.tolist()
    mean_y, mean_x = sum(float(y) for y in cum) / len(cum), sum(xs) / len(xs)
    top = bot = 0.0
    for x, y in zip(xs, cum, strict=True):
        if y:  # gpmf-parser leaves out payloads whose running total is still zero
            top += (x - mean_x) * (y - mean_y)
            bot += (x - mean_x) * (x - mean_x)
    if bot == 0.0 or top <= 0.0:
        return None
    rate = top / bot
    return rate, -(mean_y - rate * mean_x) / rate - timo_s


def _merge(key: str, chunks: list[_Chunk]) -> _Chunk:
    """One chunk per payload, even for a packet with several DEVC blocks of the device."""
    if len(chunks) == 1:
        return chunks[0]
    c0, c1 = chunks[0], chunks[-1]
    return _Chunk(_concat(key, chunks), c0.name, c0.units, c0.stmp_us, c1.tsmp, c1.timo_s)


def read_telemetry(
    payloads: Sequence[bytes],
    payload_start_s: Sequence[float],
    payload_end_s: Sequence[float],
    video_start_s: float = 0.0,
    dropped: list[str] | None = None,
) -> dict[str, ImuSeries]:
    """Concatenate the streams of a recording's payloads and time them on the video clock.

    With ``dropped`` given, a malformed payload is left out (its samples are missing, the
    later ones keep their times) and a one-line note is appended to ``dropped``;
    without, it raises.

    Args:
        payloads: the ``gpmd`` packets' bytes, in order.
        payload_start_s: each packet's pts in seconds (container clock).
        payload_end_s: each packet's pts + duration in seconds (container clock).
        video_start_s: container time of the first video frame, subtracted from all times.
        dropped: collects a note per malformed payload left out (see above).

    Returns:
        ``{fourcc: ImuSeries}`` for every stream with samples: ``values`` ``(n, k)
        float32``, ``time_s`` ``(n,) float64`` seconds on the video clock.

    Raises:
        TelemetryError: when a payload is malformed (and ``dropped`` is None) or a stream
            changes its element count.
        ConfigError: when the three sequences differ in length.
    """
    if not len(payloads) == len(payload_start_s) == len(payload_end_s):
        n = (len(payloads), len(payload_start_s), len(payload_end_s))
        raise ConfigError(f"{n[0]} payloads but {n[1]} start and {n[2]} end times")
    start_s = np.asarray(payload_start_s, dtype=np.float64)
    end_s = np.asarray(payload_end_s, dtype=np.float64)
    per_payload = _parse_payloads(payloads, start_s, dropped)
    lost = {i for i, chunks in enumerate(per_payload) if not chunks and payloads[i]}
    out: dict[str, ImuSeries] = {}
    for key in dict.fromkeys(k for chunks in per_payload for k in chunks):
        series = _series(key, per_payload, lost, start_s, end_s, video_start_s)
        if series is not None:
            out[key] = series
    return out


def _parse_payloads(
    payloads: Sequence[bytes], start_s: np.ndarray, dropped: list[str] | None
) -> list[dict[str, _Chunk]]:
    """Each payload's chunks by fourcc; ``{}`` for a malformed one when ``dropped`` collects
    notes (see :func:`read_telemetry`)."""
    per_payload: list[dict[str, _Chunk]] = []
    for i, buf in enumerate(payloads):
        try:
            per_payload.append({k: _merge(k, c) for k, c in _payload_chunks(buf).items()})
        except TelemetryError as err:
            if dropped is None:
                raise TelemetryError(f"gpmd payload {i}: {err.message}") from err
            # one damaged payload loses its second of telemetry, not the recording
            dropped.append(f"gpmd payload {i} at {start_s[i]:.3f} s dropped: {err.message}")
            per_payload.append({})
    return per_payload


def _series(
    key: str,
    per_payload: list[dict[str, _Chunk]],
    lost: set[int],
    start_s: np.ndarray,
    end_s: np.ndarray,
    video_start_s: float,
) -> ImuSeries | None:
    """Stream ``key`` of all payloads timed on the video clock; None without samples or time.

    The rate and first-sample time come from the STMP stamps as gpmf-parser reads them,
    else from a line fitted through the payload ends, else (one payload) from its duration.
    """
    idx = [i for i, chunks in enumerate(per_payload) if key in chunks]
    stream = [per_payload[i][key] for i in idx]
    counts = np.array([c.values.shape[0] for c in stream], dtype=np.int64)
    total, first, last = int(counts.sum()), idx[0], idx[-1]
    if total == 0:
        return None
    # Time base: the STMP of the SHUT (video frame) stream in the stream's first payload,
    # as py-gpmf-parser asks; without SHUT, that payload's earliest STMP (the C default).
    shut = per_payload[first].get("SHUT")
    stamps = [c.stmp_us for c in per_payload[first].values() if c.stmp_us]
    base_us = shut.stmp_us if shut and shut.stmp_us else min(stamps, default=None)
    span_s = end_s[last] - start_s[first]
    # dropped payloads: their samples are counted where they were, so that the rate
    # and the later samples' times are those of the undamaged recording
    missing = _missing_before(stream, idx, lost, start_s, end_s)
    all_counts = np.zeros(len(per_payload), dtype=np.int64)
    all_counts[idx] = counts + missing
    timing = _stmp_timing(all_counts[first : last + 1], stream[0], stream[-1], base_us, span_s)
    if timing is not None:
        # The reference adds the track's edit-list offset here; our payload times carry
        # it (and any start of the stream after the first payload).
        timing = (timing[0], timing[1] + start_s[first])
    else:
        timing = _fit_with_lost(counts, missing, idx, lost, end_s, stream[-1].timo_s)
    if timing is None:  # a single payload: its samples spread over its duration
        if span_s <= 0:
            return None
        timing = (total / span_s, start_s[first] - stream[-1].timo_s)
    rate_hz, first_s = timing
    return ImuSeries(
        fourcc=key,
        name=stream[0].name,
        units=stream[0].units,
        values=_concat(key, stream).astype(np.float32),
        time_s=(first_s - video_start_s) + _sample_index(counts, missing) / rate_hz,
        rate_hz=float(rate_hz),
    )


def _fit_with_lost(
    counts: np.ndarray,
    missing: np.ndarray,
    idx: list[int],
    lost: set[int],
    end_s: np.ndarray,
    timo_s: float,
) -> tuple[float, float] | None:
    """:func:`_fit_timing` over the stream's payloads (indices ``idx``), each dropped
    payload staying a point of the line with the samples it lost."""
    ends = [end_s[i] for i in idx]
    gaps = [(j, max(i for i in lost if idx[j - 1] < i < idx[j])) for j in np.flatnonzero(missing)]
    fit_counts = np.insert(counts, [j for j, _ in gaps], missing[missing > 0])
    fit_ends = np.insert(np.asarray(ends), [j for j, _ in gaps], [end_s[i] for _, i in gaps])
    return _fit_timing(fit_counts, fit_ends, timo_s)


def _missing_before(
    stream: list[_Chunk], idx: list[int], lost: set[int], start_s: np.ndarray, end_s: np.ndarray
) -> np.ndarray:
    """``(len(stream),) int64`` samples of the stream lost in dropped payloads just before
    each kept chunk: counted by TSMP where both neighbours have it, else estimated from
    the dropped payloads' time at the kept payloads' mean rate."""
    missing = np.zeros(len(stream), dtype=np.int64)
    kept_s = float(sum(end_s[i] - start_s[i] for i in idx))
    mean_rate = sum(c.values.shape[0] for c in stream) / kept_s if kept_s > 0 else 0.0
    for j in range(1, len(stream)):
        gone = [i for i in range(idx[j - 1] + 1, idx[j]) if i in lost]
        if not gone:
            continue
        c, prev, n = stream[j], stream[j - 1], stream[j].values.shape[0]
        if c.tsmp is not None and prev.tsmp is not None and c.tsmp - n >= prev.tsmp:
            missing[j] = c.tsmp - n - prev.tsmp
        else:
            missing[j] = round(mean_rate * sum(end_s[i] - start_s[i] for i in gone))
    return missing


def _sample_index(counts: np.ndarray, missing: np.ndarray) -> np.ndarray:
    """``(n,) float64`` index of each kept sample in the stream as recorded."""
    skipped = np.repeat(np.cumsum(missing), counts)  # samples lost before each kept one
    return (np.arange(int(counts.sum())) + skipped).astype(np.float64)


# Packets only, never decoded. FFmpeg's stream probing (avformat_find_stream_info) decodes
# H.264 frames until it has guessed the decode delay, ~0.05 s of CPU on a 2.7K file whatever
# the probesize; no decoder on the whitelist means it opens none and decodes nothing.
# Packets, time bases and track metadata all come from the MP4's header, read in full
# either way (the telemetry read is the same, tests/test_gpmf.py).
_DEMUX_ONLY = {"probesize": "32", "codec_whitelist": "none"}


def _is_gpmd(stream: object) -> bool:
    tag = getattr(stream, "codec_tag", None)  # PyAV does not expose it for data streams
    handler = getattr(stream, "metadata", {}).get("handler_name", "")
    return tag == "gpmd" or "GoPro MET" in handler


def read_telemetry_from_file(
    path: str | Path,
    video_start_s: float | None = None,
    container: Any = None,
    dropped: list[str] | None = None,
) -> dict[str, ImuSeries]:
    """Read all GPMF streams of a GoPro MP4, timed on its video clock.

    Args:
        path: the MP4, opened read-only; only its ``gpmd`` track is demuxed.
        video_start_s: container time of the first video frame when the caller knows it
            (ingest's probe does); otherwise it is read from the first video packets.
        container: the file already opened with PyAV and not yet read (left open).
        dropped: as for :func:`read_telemetry`: collects malformed payloads left out.

    Returns:
        As :func:`read_telemetry`; ``{}`` when the file has no ``gpmd`` track.

    Raises:
        MediaError: when the file cannot be opened or demuxed.
        TelemetryError: when a payload is malformed.
    """
    import av  # imported here: parsing buffers needs no FFmpeg

    from .demux import reading_only

    path = Path(path)
    payloads: list[bytes] = []
    starts: list[float] = []
    ends: list[float] = []
    try:
        with (
            nullcontext(container)
            if container is not None
            else av.open(
                str(path), mode="r", metadata_errors="replace", options=_DEMUX_ONLY
            ) as container
        ):
            gpmd = next((s for s in container.streams if s.type == "data" and _is_gpmd(s)), None)
            if gpmd is None:
                return {}
            tb = gpmd.time_base
            if tb is None:
                raise MediaError("gpmd track has no time base", path)
            with reading_only(container, gpmd):  # not the video's bytes
                for packet in container.demux(gpmd):
                    if packet.pts is None or packet.size == 0:
                        continue  # the demuxer's final flush packet
                    payloads.append(bytes(packet))
                    starts.append(float(packet.pts * tb))
                    ends.append(float((packet.pts + (packet.duration or 0)) * tb))
            _check_sample_table(int(gpmd.frames or 0), len(payloads), path, dropped)
        if video_start_s is not None:
            return _read_telemetry_named(payloads, starts, ends, video_start_s, path, dropped)
        # The first frame shown has the least pts; B-frame reordering is shallow, so the
        # first 32 packets hold it. A second container: the gpmd demux never seeks back.
        with av.open(
            str(path), mode="r", metadata_errors="replace", options=_DEMUX_ONLY
        ) as container:
            video = container.streams.video[0] if container.streams.video else None
            pts = []
            if video is not None and video.time_base is not None:
                with reading_only(container, video):
                    for vpacket in islice(container.demux(video), 32):
                        if vpacket.pts is not None and vpacket.size and not vpacket.is_discard:
                            pts.append(float(vpacket.pts * video.time_base))
        video_start_s = min(pts, default=0.0)
    except (av.FFmpegError, OSError) as err:
        raise MediaError(f"cannot demux telemetry: {err}", path) from err
    return _read_telemetry_named(payloads, starts, ends, video_start_s, path, dropped)


def _check_sample_table(listed: int, read: int, path: Path, dropped: list[str] | None) -> None:
    """Name the payloads the track's sample table lists but the demuxer could not read.

    A damaged ``stsz`` (a constant sample size larger than the file) makes FFmpeg return
    no packet at all for the track, which would otherwise read as a file without telemetry.
    """
    if read >= listed:
        return
    note = (
        f"gpmd track lists {listed} payloads but {read} could be read (damaged sample "
        f"table?): {listed - read} payloads dropped"
    )
    if dropped is None:
        raise TelemetryError(note, path)
    dropped.append(note)


def _read_telemetry_named(
    payloads: list[bytes],
    starts: list[float],
    ends: list[float],
    video_start_s: float,
    path: Path,
    dropped: list[str] | None,
) -> dict[str, ImuSeries]:
    try:
        return read_telemetry(payloads, starts, ends, video_start_s, dropped)
    except TelemetryError as err:
        raise TelemetryError(err.message, path) from err


def device_info(buf: bytes) -> dict[str, str]:
    """Camera identity from a GPMF buffer (the MP4's ``moov/udta/GPMF`` box or a payload).

    Args:
        buf: GPMF bytes.

    Returns:
        Those of ``serial`` (CASN), ``model`` (MINF), ``firmware`` (FIRM or FMWR) and
        ``device_name`` (the first DVNM) that are present.

    Raises:
        TelemetryError: when the buffer is malformed.
    """
    info: dict[str, str] = {}
    stack = parse_klv(buf)[::-1]
    while stack:  # depth first, in file order
        it = stack.pop()
        if isinstance(it.value, list):
            stack.extend(it.value[::-1])
        elif it.key in _DEVICE_KEYS and (text := (_text(it.value) or "").strip()):
            info.setdefault(_DEVICE_KEYS[it.key], text)
    return info
