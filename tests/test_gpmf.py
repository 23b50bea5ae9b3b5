"""Tests for maniwav_data.media.gpmf against GoPro's reference parser (py-gpmf-parser).

The real recordings live outside the repository (``../shared/fixtures``, or the folder in
``MANIWAV_FIXTURES``); the tests skip only when that folder is absent.
"""

from __future__ import annotations

import functools
import struct
from pathlib import Path

import av
import numpy as np
import py_gpmf_parser as pgfp
import pytest
from conftest import FIXTURES

from maniwav_data.errors import ConfigError, MediaError, TelemetryError
from maniwav_data.media import gpmf

MP4S = ["hero7.mp4", "max-heromode.mp4"]
RAWS = ["hero5.raw", "hero6.raw", "Fusion.raw", "hero11.raw"]
# Measured on the fixtures (and equal to py-gpmf-parser's numbers, checked below).
EXPECTED_ACCL = {  # file: (samples, rate_hz, first sample on the video clock in s)
    "hero7.mp4": (2175, 199.16447, 0.085),  # no STMP: least-squares fit
    "max-heromode.mp4": (2082, 197.45484, -0.005),  # STMP relative to SHUT
}


def fixture(*parts: str) -> Path:
    """Path of a fixture file; skips the test when the fixtures folder is absent."""
    if not FIXTURES.is_dir():
        pytest.skip(f"fixtures folder {FIXTURES} is absent")
    return FIXTURES.joinpath(*parts)


@functools.cache
def ours(name: str) -> dict[str, gpmf.ImuSeries]:
    return gpmf.read_telemetry_from_file(fixture("gopro", name))


@functools.cache
def reference(name: str, fourcc: str) -> tuple[np.ndarray, float, float, float]:
    """py-gpmf-parser's (scaled samples, rate_hz, first-sample s, end s) for one stream."""
    ex = pgfp.GoProTelemetryExtractor(str(fixture("gopro", name)))
    ex.open_source()
    try:
        fc, shut = pgfp.Str2FourCC(fourcc), pgfp.Str2FourCC("SHUT")
        rate, first, end = pgfp.GetGPMFSampleRate(ex.handle, fc, shut)
        data, _ = ex.extract_data(fourcc)
    finally:
        ex.close()
    return np.asarray(data, dtype=np.float64), rate, first, end


def reference_raw(raw: bytes, fourcc: str) -> np.ndarray:
    """py-gpmf-parser's scaled samples of one stream in a raw GPMF buffer, (n, k)."""
    ret, stream = pgfp.GPMF_Init(np.frombuffer(raw, dtype=np.uint32).copy(), len(raw))
    assert ret == pgfp.GPMF_ERROR.GPMF_OK
    parts = []
    key, levels = pgfp.Str2FourCC(fourcc), pgfp.GPMF_RECURSE_LEVELS_AND_TOLERANT
    while pgfp.GPMF_FindNext(stream, key, levels) == pgfp.GPMF_ERROR.GPMF_OK:
        n, k = pgfp.GPMF_Repeat(stream), pgfp.GPMF_ElementsInStruct(stream)
        ret, data = pgfp.GPMF_ScaledData(stream, n * k * 8, 0, n, pgfp.GPMF_SampleType.DOUBLE)
        assert ret == pgfp.GPMF_ERROR.GPMF_OK
        parts.append(np.reshape(data[: n * k], (n, k)))
    return np.concatenate(parts) if parts else np.zeros((0, 0))


def gpmd_packets(path: Path) -> tuple[list[bytes], list[float], list[float]]:
    """The gpmd payloads and their pts / pts + duration in seconds, read with PyAV."""
    with av.open(str(path)) as container:
        stream = next(s for s in container.streams if "GoPro MET" in s.metadata["handler_name"])
        packets = [p for p in container.demux(stream) if p.size]
        tb = stream.time_base
        assert tb is not None
        return (  # exact fractions, rounded once (as gpmf-parser's own payload times)
            [bytes(p) for p in packets],
            [float(p.pts * tb) for p in packets],
            [float((p.pts + p.duration) * tb) for p in packets],
        )


def udta_gpmf(path: Path) -> bytes:
    """The moov/udta/GPMF box body of an MP4 (32-bit box sizes suffice for the fixtures)."""
    data = path.read_bytes()
    start, end = 0, len(data)
    for name in (b"moov", b"udta", b"GPMF"):
        while start + 8 <= end:
            size, kind = struct.unpack(">I4s", data[start : start + 8])
            if kind == name:
                start, end = start + 8, start + size
                break
            start += size
        else:
            raise AssertionError(f"no {name!r} box")
    return data[start:end]


def klv(key: str, type_char: str, struct_size: int, repeat: int, data: bytes) -> bytes:
    """One KLV item, padded to 32 bits."""
    header = key.encode() + type_char.encode("latin-1") + bytes([struct_size])
    return header + repeat.to_bytes(2, "big") + data + b"\0" * (-len(data) % 4)


def nest(key: str, *children: bytes) -> bytes:
    body = b"".join(children)
    return klv(key, "\0", 1, len(body), body)


# --------------------------------------------------------------------------- MP4 fixtures


@pytest.mark.parametrize("name", MP4S)
def test_counts_rates_and_first_times_match_reference(name: str) -> None:
    series = ours(name)
    assert {"ACCL", "GYRO", "GPS5"} <= set(series)
    for fourcc, s in series.items():
        ref_data, ref_rate, ref_first, ref_end = reference(name, fourcc)
        assert s.values.shape == ref_data.shape, fourcc
        assert s.rate_hz == pytest.approx(ref_rate, rel=1e-9), fourcc
        assert s.time_s[0] == pytest.approx(ref_first, abs=1e-9), fourcc
        # The reference's end time is one sample period after the last sample.
        assert s.time_s[-1] + 1 / s.rate_hz == pytest.approx(ref_end, abs=1e-6), fourcc
        assert s.values.dtype == np.float32 and s.time_s.dtype == np.float64
        assert s.time_s.shape == (len(s.values),)
        np.testing.assert_allclose(np.diff(s.time_s), 1 / s.rate_hz, rtol=1e-9)


@pytest.mark.parametrize("name", MP4S)
def test_scaled_values_match_reference(name: str) -> None:
    for fourcc, s in ours(name).items():
        ref_data = reference(name, fourcc)[0]
        # float32 storage: relative 1e-6; ACCL/GYRO also checks the ORIN -> ORIO axes.
        np.testing.assert_allclose(s.values, ref_data, rtol=2e-6, atol=1e-6, err_msg=fourcc)


@pytest.mark.parametrize("name", MP4S)
def test_imu_facts_of_the_fixtures(name: str) -> None:
    count, rate_hz, first_s = EXPECTED_ACCL[name]
    series = ours(name)
    accl, gyro = series["ACCL"], series["GYRO"]
    assert accl.values.shape == gyro.values.shape == (count, 3)
    assert accl.rate_hz == pytest.approx(rate_hz, abs=1e-4)
    assert accl.time_s[0] == pytest.approx(first_s, abs=0.003)  # ANCHORS: +85 ms, -5 ms
    assert (accl.units, gyro.units) == ("m/s²", "rad/s")
    assert accl.name == "Accelerometer" and gyro.name == "Gyroscope"
    # Hand-held cameras: |ACCL| stays near g (m/s², so SCAL was applied once).
    assert np.median(np.linalg.norm(accl.values, axis=1)) == pytest.approx(9.8, abs=1.5)
    assert series["GPS5"].units == "deg,deg,m,m/s,m/s"


def test_max_has_orientation_streams() -> None:
    series = ours("max-heromode.mp4")
    assert {"CORI", "GRAV", "IORI", "MAGN"} <= set(series)
    assert series["CORI"].values.shape[1] == 4  # quaternions, SCAL 32767 applied
    np.testing.assert_allclose(np.linalg.norm(series["CORI"].values, axis=1), 1.0, atol=2e-3)


@pytest.mark.parametrize("name", MP4S)
def test_read_telemetry_puts_times_on_the_video_clock(name: str) -> None:
    payloads, starts, ends = gpmd_packets(fixture("gopro", name))
    assert len(payloads) == 11
    base = gpmf.read_telemetry(payloads, starts, ends)
    for key, s in ours(name).items():  # the file reader: same result, video starts at 0
        np.testing.assert_array_equal(base[key].time_s, s.time_s)
    later = gpmf.read_telemetry(payloads, starts, ends, video_start_s=0.5)
    # A container whose tracks all start 2 s late (an edit list): the video clock is unmoved.
    shifted = gpmf.read_telemetry(payloads, [t + 2 for t in starts], [t + 2 for t in ends], 2.0)
    for key, s in base.items():
        np.testing.assert_allclose(later[key].time_s, s.time_s - 0.5, atol=1e-9)
        np.testing.assert_allclose(shifted[key].time_s, s.time_s, atol=1e-9)
        assert shifted[key].rate_hz == pytest.approx(s.rate_hz, rel=1e-9)


def test_single_payload_spreads_samples_over_its_duration() -> None:
    raw = fixture("gpmf", "hero5.raw").read_bytes()
    accl = gpmf.read_telemetry([raw], [1.0], [2.001], video_start_s=1.0)["ACCL"]
    assert accl.rate_hz == pytest.approx(199 / 1.001)
    assert accl.time_s[0] == 0.0


def test_read_telemetry_argument_errors() -> None:
    assert gpmf.read_telemetry([], [], []) == {}
    with pytest.raises(ConfigError):
        gpmf.read_telemetry([b""], [0.0, 1.0], [1.0])


def test_file_without_gpmd_track_gives_nothing(tmp_path: Path) -> None:
    path = tmp_path / "plain.mp4"
    with av.open(str(path), "w") as out:
        stream = out.add_stream("libx264", rate=30)
        stream.width, stream.height, stream.pix_fmt = 320, 240, "yuv420p"
        for i in range(5):
            image = np.full((240, 320, 3), 40 * i, dtype=np.uint8)
            out.mux(stream.encode(av.VideoFrame.from_ndarray(image, format="rgb24")))
        out.mux(stream.encode())
    assert gpmf.read_telemetry_from_file(path) == {}


def test_file_that_is_not_media_raises(tmp_path: Path) -> None:
    path = tmp_path / "notes.mp4"
    path.write_bytes(b"not a video at all" * 100)
    with pytest.raises(MediaError) as err:
        gpmf.read_telemetry_from_file(path)
    assert err.value.path == str(path) and "\n" not in str(err.value)


def test_device_info_from_udta_and_payload() -> None:
    info = gpmf.device_info(udta_gpmf(fixture("gopro", "hero7.mp4")))
    assert info["serial"] == "C3281324500963"
    assert info["model"] == "HERO7 Black"
    assert info["firmware"] == "HD7.01.01.70.00"
    info = gpmf.device_info(udta_gpmf(fixture("gopro", "max-heromode.mp4")))
    assert (info["model"], info["firmware"]) == ("GoPro Max", "H19.03.01.30.00")
    # A telemetry payload names the device only: the other keys are simply absent.
    assert gpmf.device_info(fixture("gpmf", "hero5.raw").read_bytes()) == {"device_name": "Camera"}


# --------------------------------------------------------------------------- raw payloads


@pytest.mark.parametrize("name", RAWS)
def test_raw_payloads_match_reference(name: str) -> None:
    raw = fixture("gpmf", name).read_bytes()
    streams = gpmf.streams_from_payload(raw)
    assert {"ACCL", "GYRO"} <= set(streams)
    for fourcc in ("ACCL", "GYRO", "GPS5", "GPS9", "MAGN", "CORI", "GRAV", "SHUT"):
        ref = reference_raw(raw, fourcc)
        if fourcc not in streams:
            assert ref.size == 0, fourcc
            continue
        s = streams[fourcc]
        assert s.values.shape == ref.shape, fourcc
        assert sum(s.payload_sample_counts) == len(s.values)
        np.testing.assert_allclose(s.values, ref, rtol=1e-12, err_msg=fourcc)


def test_hero11_raw_holds_consecutive_payloads() -> None:
    raw = fixture("gpmf", "hero11.raw").read_bytes()
    n_devc = sum(item.key == "DEVC" for item in gpmf.parse_klv(raw))
    streams = gpmf.streams_from_payload(raw)
    for fourcc in ("ACCL", "GYRO"):
        s = streams[fourcc]
        assert s.values.shape == (2192, 3)  # as the fixture README and the reference say
        assert len(s.payload_sample_counts) == len(s.stmp_us) == n_devc > 1
        stmp = np.array(s.stmp_us, dtype=np.int64)
        assert np.all(np.diff(stmp) > 0)  # microseconds, ~1 s apart
        assert np.all(np.abs(np.diff(stmp) - 1_000_000) < 100_000)
    gps9 = streams["GPS9"]
    assert gps9.values.shape == (110, 9) and gps9.units is not None
    assert gps9.values[0, :2] == pytest.approx([42.4261529, -8.6499795])
    assert streams["CORI"].values.shape == (274, 4)


def test_parse_klv_tree_of_a_raw_payload() -> None:
    (devc,) = gpmf.parse_klv(fixture("gpmf", "hero5.raw").read_bytes())
    assert (devc.key, devc.type_char) == ("DEVC", "\0")
    assert isinstance(devc.value, list)
    by_key = {item.key: item for item in devc.value}
    assert by_key["DVNM"].value == "Camera"
    accl = next(s for s in devc.value if s.key == "STRM" and s.value[-1].key == "ACCL")
    meta = {item.key: item for item in accl.value}
    assert meta["SIUN"].value == "m/s²"
    assert meta["ACCL"].type_char == "s" and meta["ACCL"].struct_size == 6
    assert meta["ACCL"].value.shape == (199, 3) and meta["ACCL"].value.dtype == np.int16
    assert meta["SCAL"].value.tolist() == [[418]]


# --------------------------------------------------------------------------- synthetic KLV


@pytest.mark.parametrize(
    ("type_char", "fmt", "numbers", "dtype"),
    [
        ("b", ">3b", (-1, 2, -3), np.int8),
        ("B", ">3B", (1, 2, 255), np.uint8),
        ("s", ">3h", (-300, 2, 3), np.int16),
        ("S", ">3H", (65535, 2, 3), np.uint16),
        ("l", ">3i", (-70000, 2, 3), np.int32),
        ("L", ">3I", (4_000_000_000, 2, 3), np.uint32),
        ("j", ">3q", (-(2**40), 2, 3), np.int64),
        ("J", ">3Q", (2**63, 2, 3), np.uint64),
        ("f", ">3f", (1.5, -2.25, 3.0), np.float32),
        ("d", ">3d", (1e-300, -2.5, 3.0), np.float64),
    ],
)
def test_numeric_types(type_char: str, fmt: str, numbers: tuple, dtype: type) -> None:
    data = struct.pack(fmt, *numbers) * 2  # two structs of three elements
    (item,) = gpmf.parse_klv(klv("TEST", type_char, struct.calcsize(fmt), 2, data))
    assert item.value.dtype == dtype and item.value.shape == (2, 3)
    assert item.value.tolist() == [list(numbers)] * 2


def test_fixed_point_text_date_guid_and_complex_types() -> None:
    guid = bytes(range(16))
    buf = b"".join(
        [
            klv("QQQQ", "q", 4, 2, struct.pack(">2i", 98304, -32768)),  # Q15.16
            klv("QBIG", "Q", 8, 1, struct.pack(">q", -(2**31))),  # Q31.32
            klv("FOUR", "F", 4, 2, b"ABCDEFGH"),
            klv("SIUN", "c", 4, 1, b"m/s\xb2"),
            klv("UNIT", "c", 3, 2, b"degm\0\0"),
            klv("UTF8", "u", 1, 3, "µT".encode()),
            klv("GPSU", "U", 16, 1, b"190506181507.395"),
            klv("GUID", "G", 16, 1, guid),
            klv("TYPE", "c", 1, 2, b"lS"),
            klv("CPLX", "?", 6, 2, struct.pack(">lHlH", -5, 7, 1, 2)),
            klv("TYPE", "c", 1, 2, b"Ff"),
            klv("SCEN", "?", 8, 1, b"SNOW" + struct.pack(">f", 0.25)),
            klv("TYPE", "c", 1, 5, b"f[2]L"),
            klv("ARRY", "?", 12, 1, struct.pack(">2fL", 1.0, 2.0, 3)),
        ]
    )
    v = {item.key: item.value for item in gpmf.parse_klv(buf)}
    assert v["QQQQ"].tolist() == [[1.5], [-0.5]]
    assert v["QBIG"].tolist() == [[-0.5]]
    assert v["FOUR"] == ("ABCD", "EFGH")
    assert v["SIUN"] == "m/s²"
    assert v["UNIT"] == ("deg", "m")
    assert v["UTF8"] == "µT"
    assert v["GPSU"] == "190506181507.395"
    assert v["GUID"].tolist() == [list(guid)]
    assert v["CPLX"].tolist() == [[-5.0, 7.0], [1.0, 2.0]]
    assert v["SCEN"]["f0"].tolist() == [b"SNOW"] and v["SCEN"]["f1"].tolist() == [0.25]
    assert v["ARRY"].tolist() == [[1.0, 2.0, 3.0]]


def test_stream_scaling_orientation_and_zero_padding() -> None:
    strm = nest(
        "STRM",
        klv("STMP", "J", 8, 1, struct.pack(">Q", 123456)),
        klv("STNM", "c", 1, 4, b"Test"),
        klv("SCAL", "s", 2, 1, struct.pack(">h", 10)),
        klv("ORIN", "c", 1, 3, b"YxZ"),
        klv("ORIO", "c", 1, 3, b"ZXY"),
        klv("ACCL", "s", 6, 2, struct.pack(">6h", 10, 20, 30, -10, 0, 50)),
    )
    buf = nest("DEVC", klv("DVID", "L", 4, 1, struct.pack(">I", 1)), strm) + b"\0" * 16
    s = gpmf.streams_from_payload(buf)["ACCL"]
    assert s.name == "Test" and s.stmp_us == (123456,) and s.payload_sample_counts == (2,)
    # Input axes are (Y, -X, Z); output (Z, X, Y) = (in[2], -in[1], in[0]), after SCAL.
    assert s.values.tolist() == [[3.0, -2.0, 1.0], [5.0, 0.0, -1.0]]


def test_stream_with_per_element_scal() -> None:
    strm = nest(
        "STRM",
        klv("SCAL", "l", 4, 2, struct.pack(">2i", 10, 1000)),
        klv("GPS2", "l", 8, 1, struct.pack(">2i", 15, 2500)),
    )
    s = gpmf.streams_from_payload(nest("DEVC", strm))["GPS2"]
    assert s.values.tolist() == [[1.5, 2.5]]


# --------------------------------------------------------------------------- errors


def assert_one_line(err: pytest.ExceptionInfo[TelemetryError], *words: str) -> None:
    text = str(err.value)
    assert "\n" not in text and text
    for word in words:
        assert word in text


def test_truncated_payload_raises() -> None:
    raw = fixture("gpmf", "hero5.raw").read_bytes()
    with pytest.raises(TelemetryError) as err:
        gpmf.parse_klv(raw[: len(raw) // 2])
    assert_one_line(err, "DEVC", "truncated")
    with pytest.raises(TelemetryError) as err:
        gpmf.read_telemetry([raw, raw[:-8]], [0.0, 1.0], [1.0, 2.0])
    assert_one_line(err, "gpmd payload 1")


@pytest.mark.parametrize("seed", range(8))
def test_random_bytes_raise(seed: int) -> None:
    junk = np.random.default_rng(seed).bytes(4096)
    with pytest.raises(TelemetryError) as err:
        gpmf.streams_from_payload(junk)
    assert_one_line(err, "GPMF")


@pytest.mark.parametrize(
    ("buf", "words"),
    [
        (b"ACCL\x73\x06", ("truncated", "header")),
        (b"\x01\x02\x03\x04s\x02\x00\x01\x00\x00\x00\x00", ("invalid GPMF key",)),
        (klv("ACCL", "s", 3, 1, b"\0\0\0"), ("struct size 3", "'s'")),
        (klv("ABCD", "X", 1, 1, b"\0"), ("unknown GPMF type",)),
        (klv("CPLX", "?", 4, 1, b"\0" * 4), ("without a preceding TYPE",)),
        (klv("TYPE", "c", 1, 2, b"lS") + klv("CPLX", "?", 4, 1, b"\0" * 4), ("6 bytes",)),
        (nest("DEVC", b"STRM\x00\x01\x00\x40"), ("STRM", "claims 64 bytes")),
        (klv("GOOD", "L", 4, 1, b"\0\0\0\1") + b"\0" * 8 + b"JUNK", ("invalid GPMF key",)),
    ],
)
def test_malformed_klv_raises(buf: bytes, words: tuple[str, ...]) -> None:
    with pytest.raises(TelemetryError) as err:
        gpmf.parse_klv(buf)
    assert_one_line(err, *words)


def test_one_flipped_bit_drops_that_payload_only_and_keeps_the_others_times(
    tmp_path: Path,
) -> None:
    from maniwav_data.synth.broken import flip_packet_bit

    src = fixture("gopro", "hero7.mp4")
    bad = flip_packet_bit(src, tmp_path / "flip.mp4", "GoPro MET", 5, 0, 7)
    with pytest.raises(TelemetryError, match="gpmd payload 5"):
        gpmf.read_telemetry_from_file(bad)  # strict reading still refuses it
    dropped: list[str] = []
    got = gpmf.read_telemetry_from_file(bad, dropped=dropped)
    assert len(dropped) == 1 and dropped[0].startswith("gpmd payload 5 at 5.005 s dropped: ")
    assert "invalid GPMF key" in dropped[0]
    base = gpmf.read_telemetry_from_file(src)
    with av.open(str(src)) as container:
        stream = next(s for s in container.streams if gpmf._is_gpmd(s))
        payloads = [bytes(p) for p in container.demux(stream) if p.size]
    for key in ("ACCL", "GYRO", "SHUT"):
        counts = [gpmf.streams_from_payload(p)[key].values.shape[0] for p in payloads]
        lo = sum(counts[:5])
        keep = np.r_[0:lo, lo + counts[5] : sum(counts)]
        # exactly the undamaged recording's samples and times, less payload 5's
        assert got[key].rate_hz == base[key].rate_hz
        np.testing.assert_array_equal(got[key].values, base[key].values[keep])
        np.testing.assert_allclose(got[key].time_s, base[key].time_s[keep], rtol=0, atol=1e-9)
