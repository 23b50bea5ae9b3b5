"""GPMF (GoPro Metadata Format) KLV encoder, and the telemetry payloads of a recording.

KLV layout (big-endian, as GoPro's reference parser reads it): a 4-character key, a 1-byte
type (``b B c s S l L f d F J j q Q U``, or 0 for a nested container), a 1-byte structure
size, a 2-byte repeat count, then ``size * repeat`` bytes of data padded with zeros to a
multiple of 4. Nested containers (``DEVC``, ``STRM``) have type 0, size 1 and repeat = the
byte length of their (already padded) children (size 4, repeat = length / 4 above 65535).

Each telemetry payload (one gpmd sample, 200 IMU samples, 1.001 s) is::

    DEVC
      DVID L  1            device id
      DVNM c  camera model
      STRM
        STMP J  microseconds of the payload's first sample since the recording's first
                IMU sample (5005 us per sample)
        TSMP L  total samples so far, including this payload
        STNM c  "Accelerometer"
        SIUN c  "m/s\\xb2"
        SCAL s  418            value = raw / SCAL
        TMPC f  42.5           temperature (deg C)
        ACCL s  size 6, repeat n   (n, 3) int16
      STRM  (same with STNM "Gyroscope", SIUN "rad/s", SCAL 374, GYRO)

The ``udta`` ``GPMF`` box holds ``DEVC > DVID, DVNM "Global Settings", FMWR (firmware),
CASN (camera serial), MINF (camera model)``, which is where exiftool finds
``CameraSerialNumber`` (UMI reads that to name demo folders).
"""

from __future__ import annotations

import struct
from collections.abc import Sequence

import numpy as np

from maniwav_data.errors import ConfigError

ACCL_SCALE = 418
GYRO_SCALE = 374
TEMPERATURE_C = 42.5

_NUMERIC_TYPES = {
    "b": ">i1",
    "B": ">u1",
    "s": ">i2",
    "S": ">u2",
    "l": ">i4",
    "L": ">u4",
    "f": ">f4",
    "d": ">f8",
    "j": ">i8",
    "J": ">u8",
}


def _pad(data: bytes) -> bytes:
    return data + b"\0" * (-len(data) % 4)


def _check_key(key: str) -> bytes:
    raw = key.encode("ascii")
    if len(raw) != 4:
        raise ConfigError(f"GPMF key {key!r} must be 4 ASCII characters")
    return raw


def klv(key: str, type_char: str, struct_size: int, repeat: int, data: bytes) -> bytes:
    """One KLV item with raw ``data`` (``struct_size * repeat`` bytes, padded here)."""
    if len(data) != struct_size * repeat:
        raise ConfigError(f"GPMF {key}: {len(data)} bytes != {struct_size} x {repeat}")
    if not (0 < struct_size < 256 and 0 <= repeat < 65536):
        raise ConfigError(f"GPMF {key}: size {struct_size} / repeat {repeat} out of range")
    header = _check_key(key) + type_char.encode("ascii") + struct.pack(">BH", struct_size, repeat)
    return header + _pad(data)


def numeric(key: str, type_char: str, values: np.ndarray | Sequence[float] | float) -> bytes:
    """Numeric KLV; ``values`` (repeat, elements) or (repeat,) or a scalar."""
    arr = np.asarray(values)
    if arr.ndim == 0:
        arr = arr.reshape(1, 1)
    elif arr.ndim == 1:
        arr = arr.reshape(-1, 1)
    dtype = np.dtype(_NUMERIC_TYPES[type_char])
    raw = np.ascontiguousarray(arr, dtype=dtype).tobytes()
    return klv(key, type_char, dtype.itemsize * arr.shape[1], arr.shape[0], raw)


def string(key: str, text: str) -> bytes:
    """``c`` (Latin-1 string) KLV, one structure of ``len(text)`` bytes."""
    raw = text.encode("latin-1")
    return klv(key, "c", len(raw), 1, raw)


def nest(key: str, children: Sequence[bytes]) -> bytes:
    """A nested container (type 0) of already-encoded KLV items."""
    body = b"".join(children)
    if len(body) < 65536:
        return _check_key(key) + b"\0" + struct.pack(">BH", 1, len(body)) + body
    return _check_key(key) + b"\0" + struct.pack(">BH", 4, len(body) // 4) + body


def quantize(values: np.ndarray, scale: int) -> np.ndarray:
    """``round(values * scale)`` as int16 (saturating)."""
    return np.clip(np.round(np.asarray(values) * scale), -32768, 32767).astype(np.int16)


def imu_payload(
    camera_model: str,
    first_sample: int,
    stmp_us: int,
    accl_raw: np.ndarray,
    gyro_raw: np.ndarray,
) -> bytes:
    """One telemetry payload.

    Args:
        camera_model: ``DVNM``.
        first_sample: index of the payload's first sample in the recording (for ``TSMP``).
        stmp_us: ``STMP`` of the payload's first sample.
        accl_raw: (n, 3) int16 accelerometer counts (value * :data:`ACCL_SCALE`).
        gyro_raw: (n, 3) int16 gyroscope counts (value * :data:`GYRO_SCALE`).
    """
    n = int(accl_raw.shape[0])

    def stream(name: str, unit: str, scale: int, key: str, raw: np.ndarray) -> bytes:
        return nest(
            "STRM",
            [
                numeric("STMP", "J", stmp_us),
                numeric("TSMP", "L", first_sample + n),
                string("STNM", name),
                string("SIUN", unit),
                numeric("SCAL", "s", scale),
                numeric("TMPC", "f", TEMPERATURE_C),
                numeric(key, "s", raw),
            ],
        )

    return nest(
        "DEVC",
        [
            numeric("DVID", "L", 1),
            string("DVNM", camera_model),
            stream("Accelerometer", "m/s\xb2", ACCL_SCALE, "ACCL", accl_raw),
            stream("Gyroscope", "rad/s", GYRO_SCALE, "GYRO", gyro_raw),
        ],
    )


def device_only(camera_model: str) -> bytes:
    """A payload without sensor streams (a window in which no IMU sample fell)."""
    return nest("DEVC", [numeric("DVID", "L", 1), string("DVNM", camera_model)])


def global_settings(camera_model: str, camera_serial: str, firmware: str) -> bytes:
    """Content of the ``moov/udta/GPMF`` box."""
    return nest(
        "DEVC",
        [
            numeric("DVID", "L", 1),
            string("DVNM", "Global Settings"),
            string("FMWR", firmware),
            string("CASN", camera_serial),
            string("MINF", camera_model),
        ],
    )
