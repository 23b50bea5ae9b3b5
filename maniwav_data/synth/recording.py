"""Write synthetic GoPro recordings: single files, chaptered recordings and SD cards.

A recording is first *planned* for its whole length (frame numbers, clean PCM, IMU samples,
taps), then cut into files (one, or one per chapter) and each file is muxed with PyAV:
video (libx264/libx265, time base :func:`~maniwav_data.synth.spec.video_time_base`), audio (AAC or PCM), a
``gpmd`` telemetry track ("GoPro MET"), and FFmpeg's ``tmcd`` timecode track. Every track
is muxed starting at its own time 0; the exact start offsets are then written as empty
edits into the edit lists (:mod:`maniwav_data.synth.mp4edit`).
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from fractions import Fraction
from pathlib import Path
from typing import Protocol

import av
import numpy as np

from maniwav_data.errors import ConfigError, MediaError
from maniwav_data.synth import gpmf_writer
from maniwav_data.synth.audio import synthesize_audio, to_int16
from maniwav_data.synth.motion import CameraMotion
from maniwav_data.synth.mp4edit import Box, patch_moov
from maniwav_data.synth.spec import (
    IMU_PAYLOAD_S,
    IMU_SAMPLE_PERIOD_S,
    STMP_TICKS_US,
    RecordingSpec,
    RecordingTruth,
    Timing,
    advance_timecode,
    contact_frame,
    plan_timing,
    still_intervals,
    tap_frames,
    tap_onset_sample,
    video_time_base,
)
from maniwav_data.synth.video import FrameRenderer, expected_frame

AUDIO_FRAME_SAMPLES = 1024
_HANDLER_VIDEO = {"h264": "GoPro AVC", "hevc": "GoPro H.265"}


class PictureSource(Protocol):
    """What :func:`write_recording` encodes: a yuv420p frame per nominal frame number."""

    def video_frame(self, number: int) -> av.VideoFrame: ...


@dataclass(frozen=True, eq=False)
class _Plan:
    """A whole recording, before it is cut into files."""

    spec: RecordingSpec
    timing: Timing
    frame_numbers: np.ndarray  # (n,) int64 nominal numbers of the frames present
    dropped: np.ndarray  # nominal numbers dropped
    audio: np.ndarray  # (n_samples, ch) float32
    tap_contact_numbers: tuple[int, ...]
    tap_onsets: tuple[int, ...]
    imu_time_s: np.ndarray  # (n_imu,) video clock
    accl_raw: np.ndarray  # (n_imu, 3) int16
    gyro_raw: np.ndarray
    boundaries: tuple[int, ...]  # nominal frame numbers where files start (first is 0)


@dataclass(frozen=True, eq=False)
class _Part:
    """One file's share of a plan."""

    frames: slice  # into plan.frame_numbers
    origin: int  # nominal number at the file's video-clock 0
    end: int  # nominal number after the file's last frame (its video lasts end - origin)
    audio: slice
    imu: slice
    timecode: str | None
    creation_time: datetime | None


def chapter_unit_frames(spec: RecordingSpec) -> int:
    """Smallest frame count that lasts a whole number of audio samples; chapters start at
    multiples of it (5 frames = 4004 samples at 59.94 fps / 48 kHz)."""
    fd = Fraction(spec.frame_rate.denominator, spec.frame_rate.numerator)
    return (fd * spec.audio_rate_hz).denominator


def data_time_base(spec: RecordingSpec) -> Fraction:
    """Time base of the gpmd track: whole ticks for both frames and 1.001 s payloads."""
    video_tb, _ = video_time_base(spec.frame_rate)
    return Fraction(1, math.lcm(video_tb.denominator, IMU_PAYLOAD_S.denominator))


def _first_imu_sample_at(timing: Timing, t: Fraction) -> int:
    """Index of the first IMU sample at or after video-clock time ``t``."""
    return max(0, math.ceil((t - timing.imu_offset_s) / IMU_SAMPLE_PERIOD_S))


def _chapter_boundaries(spec: RecordingSpec, n_chapters: int) -> tuple[int, ...]:
    if n_chapters < 1:
        raise ConfigError(f"n_chapters must be >= 1, got {n_chapters}")
    u = chapter_unit_frames(spec)
    n = spec.n_frames
    bounds = [0]
    for c in range(1, n_chapters):
        b = round(c * n / n_chapters / u) * u
        if b <= bounds[-1] + 2 * u or b >= n - 2 * u:
            raise ConfigError(
                f"{spec.duration_s} s at {float(spec.frame_rate):.3f} fps is too short for "
                f"{n_chapters} chapters (chapters start at multiples of {u} frames)"
            )
        bounds.append(b)
    approach, hold, retract = tap_frames(spec)
    for tap in spec.taps:
        f = contact_frame(spec, tap)
        for b in bounds[1:]:
            if f - approach - 2 <= b <= f + hold + retract + 2:
                raise ConfigError(f"the tap at frame {f} straddles the chapter boundary at {b}")
    return tuple(bounds)


def _choose_dropped(spec: RecordingSpec, boundaries: tuple[int, ...]) -> np.ndarray:
    if "dropped_frames" not in spec.defects:
        return np.zeros(0, np.int64)
    n = spec.n_frames
    approach, hold, retract = tap_frames(spec)
    ok = np.ones(n, bool)
    ok[:6] = False
    ok[-6:] = False
    for tap in spec.taps:
        f = contact_frame(spec, tap)
        ok[max(0, f - approach - 3) : f + hold + retract + 4] = False
    for b in boundaries:
        ok[max(0, b - 4) : b + 5] = False
    rng = np.random.default_rng([spec.seed, 41])
    dropped: list[int] = []
    for length in (1, 2, 1):
        cand = [i for i in range(n - length) if ok[i : i + length + 2].all() and ok[max(0, i - 2)]]
        if not cand:
            break
        start = int(rng.choice(cand))
        dropped.extend(range(start, start + length))
        ok[max(0, start - 4) : start + length + 4] = False
    if not dropped:
        raise ConfigError("no room for the 'dropped_frames' defect in this recording")
    return np.array(sorted(dropped), np.int64)


def _make_plan(spec: RecordingSpec, n_chapters: int = 1) -> _Plan:
    timing = plan_timing(spec)
    boundaries = _chapter_boundaries(spec, n_chapters)
    dropped = _choose_dropped(spec, boundaries)
    numbers = np.setdiff1d(np.arange(spec.n_frames, dtype=np.int64), dropped)
    motion = CameraMotion.from_spec(spec)
    audio_start = float(timing.audio_start_s(spec.audio_rate_hz))
    taps = sorted(spec.taps, key=lambda t: t.contact_time_s)
    contacts = tuple(contact_frame(spec, t) for t in taps)
    onsets = tuple(tap_onset_sample(spec, timing, f) for f in contacts)
    audio = synthesize_audio(
        spec, audio_start, [(o, t.amplitude) for o, t in zip(onsets, taps, strict=True)], motion
    )
    if spec.imu:
        # Samples from the IMU's first one until the end of the last frame.
        n_imu = _first_imu_sample_at(timing, spec.n_frames * timing.frame_duration_s)
        times = float(timing.imu_offset_s) + np.arange(n_imu) * float(IMU_SAMPLE_PERIOD_S)
        accl, gyro = motion.imu(times, np.random.default_rng([spec.seed, 51]))
        accl_raw = gpmf_writer.quantize(accl, gpmf_writer.ACCL_SCALE)
        gyro_raw = gpmf_writer.quantize(gyro, gpmf_writer.GYRO_SCALE)
    else:
        times = np.zeros(0)
        accl_raw = gyro_raw = np.zeros((0, 3), np.int16)
    return _Plan(
        spec=spec,
        timing=timing,
        frame_numbers=numbers,
        dropped=dropped,
        audio=audio,
        tap_contact_numbers=contacts,
        tap_onsets=onsets,
        imu_time_s=times,
        accl_raw=accl_raw,
        gyro_raw=gyro_raw,
        boundaries=boundaries,
    )


def _parts(plan: _Plan) -> list[_Part]:
    spec, timing = plan.spec, plan.timing
    fd = timing.frame_duration_s
    edges = [*plan.boundaries, spec.n_frames]
    parts = []
    for c in range(len(plan.boundaries)):
        f0, f1 = edges[c], edges[c + 1]
        i0, i1 = np.searchsorted(plan.frame_numbers, [f0, f1])
        a0 = int(f0 * fd * spec.audio_rate_hz)
        a1 = (
            spec.n_audio_samples
            if c == len(plan.boundaries) - 1
            else int(f1 * fd * spec.audio_rate_hz)
        )
        last = c == len(plan.boundaries) - 1
        n_imu = len(plan.imu_time_s)
        j0 = 0 if c == 0 else min(n_imu, _first_imu_sample_at(timing, f0 * fd))
        j1 = n_imu if last else min(n_imu, _first_imu_sample_at(timing, f1 * fd))
        parts.append(
            _Part(
                frames=slice(int(i0), int(i1)),
                origin=f0,
                end=f1,
                audio=slice(a0, a1),
                imu=slice(j0, j1),
                timecode=None
                if spec.timecode is None
                else advance_timecode(spec.timecode, f0, spec.frame_rate),
                creation_time=None
                if spec.creation_time is None
                else spec.creation_time + timedelta(seconds=float(f0 * fd)),
            )
        )
    return parts


def _truth(plan: _Plan, part: _Part, path: Path) -> RecordingTruth:
    spec, timing = plan.spec, plan.timing
    numbers = plan.frame_numbers[part.frames]
    local = numbers - part.origin
    frame_pts = timing.video_delay_ticks + local * timing.frame_ticks
    frame_time_s = (local * timing.frame_ticks).astype(np.float64) * float(timing.video_time_base)
    taps_here = [
        (k, f) for k, f in enumerate(plan.tap_contact_numbers) if numbers[0] <= f <= numbers[-1]
    ]
    tap_frames_idx = tuple(int(np.searchsorted(numbers, f)) for _, f in taps_here)
    tap_samples = tuple(plan.tap_onsets[k] - part.audio.start for k, _ in taps_here)
    origin_s = float(part.origin * timing.frame_duration_s)
    imu_t = plan.imu_time_s[part.imu] - origin_s
    fd = 1.0 / float(spec.frame_rate)
    still = tuple(
        (a - origin_s, b - origin_s)
        for a, b in still_intervals(spec)
        if b - origin_s > 0 and a - origin_s < len(numbers) * fd + 1.0
    )
    return RecordingTruth(
        path=path,
        frame_pts=frame_pts.astype(np.int64),
        video_time_base=timing.video_time_base,
        frame_time_s=frame_time_s,
        audio_start_s=float(timing.audio_start_s(spec.audio_rate_hz)),
        audio_rate_hz=spec.audio_rate_hz,
        n_audio_samples=part.audio.stop - part.audio.start,
        tap_sample_indices=tap_samples,
        tap_contact_frames=tap_frames_idx,
        audio_clean=plan.audio[part.audio],
        spec=spec,
        imu_time_s=imu_t,
        accl=plan.accl_raw[part.imu].astype(np.float64) / gpmf_writer.ACCL_SCALE,
        gyro=plan.gyro_raw[part.imu].astype(np.float64) / gpmf_writer.GYRO_SCALE,
        frame_numbers=numbers.copy(),
        still_intervals_s=still,
        timecode=part.timecode,
    )


def _payloads(plan: _Plan, part: _Part) -> list[tuple[int, int, bytes]]:
    """``(pts, duration, KLV bytes)`` of each gpmd payload of a part, in
    :func:`data_time_base` ticks from the part's video-clock 0.

    As on a GoPro, payload ``k`` covers the window ``[k, k+1) x 1.001 s`` of the file's video
    clock (the last one ends with the last frame) and holds the IMU samples measured in it
    (samples before the first frame go into the first payload). The IMU's own start offset
    is therefore only implicit: in the sample counts per window (``TSMP``) and ``STMP``.
    """
    spec, timing = plan.spec, plan.timing
    tb = data_time_base(spec)
    origin_s = part.origin * timing.frame_duration_s
    length_ticks = int((part.end - part.origin) * timing.frame_duration_s / tb)
    window = int(IMU_PAYLOAD_S / tb)
    n_windows = max(1, math.ceil(length_ticks / window))
    j = np.arange(part.imu.start, part.imu.stop)
    local_s = (timing.imu_offset_s - origin_s) + j * IMU_SAMPLE_PERIOD_S if len(j) else j
    # Exact window of each sample: floor(local / 1.001 s), clipped to the file's windows.
    k_of = np.array(
        [min(max(math.floor(t / IMU_PAYLOAD_S), 0), n_windows - 1) for t in local_s], np.int64
    )
    out = []
    for k in range(n_windows):
        idx = j[k_of == k] if len(j) else j
        if len(idx):
            s, e = int(idx[0]), int(idx[-1]) + 1
            payload = gpmf_writer.imu_payload(
                spec.camera_model, s, s * STMP_TICKS_US, plan.accl_raw[s:e], plan.gyro_raw[s:e]
            )
        else:
            payload = gpmf_writer.device_only(spec.camera_model)
        start = k * window
        out.append((start, min(window, length_ticks - start), payload))
    return out


def _iso(dt: datetime) -> str:
    return dt.astimezone(UTC).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


def _add_video_stream(
    out: av.container.OutputContainer, spec: RecordingSpec, timing: Timing, part: _Part
) -> av.video.stream.VideoStream:
    """The video track: fixed GOP without scene cuts, so keyframes fall where GoPro puts them."""
    gop, bf, crf = spec.gop, spec.b_frames, spec.video_crf
    if spec.video_codec == "h264":
        vs = out.add_stream("libx264", rate=spec.frame_rate)
        vs.options = {
            "preset": spec.video_preset,
            "crf": str(crf),
            "x264-params": f"keyint={gop}:min-keyint={gop}:scenecut=0:bframes={bf}",
        }
    else:
        vs = out.add_stream("libx265", rate=spec.frame_rate)
        vs.options = {
            "preset": spec.video_preset,
            "crf": str(crf),
            "x265-params": (
                f"log-level=error:keyint={gop}:min-keyint={gop}:scenecut=0:bframes={bf}:open-gop=0"
            ),
        }
        vs.codec_tag = "hvc1"
    vs.width, vs.height = spec.width, spec.height
    vs.pix_fmt = "yuv420p"
    vs.time_base = timing.video_time_base
    vs.codec_context.time_base = timing.video_time_base
    vs.codec_context.gop_size = gop
    vs.codec_context.max_b_frames = bf
    vs.metadata["handler_name"] = _HANDLER_VIDEO[spec.video_codec]
    if part.timecode is not None:
        vs.metadata["timecode"] = part.timecode
    return vs


def _add_audio_stream(
    out: av.container.OutputContainer, spec: RecordingSpec
) -> av.audio.stream.AudioStream:
    """The audio track, in samples as its time base."""
    as_ = out.add_stream(spec.audio_codec, rate=spec.audio_rate_hz)
    assert isinstance(as_, av.audio.stream.AudioStream)
    as_.layout = _layout(spec)
    as_.time_base = Fraction(1, spec.audio_rate_hz)
    if spec.audio_codec == "aac":
        as_.bit_rate = 96_000 * spec.audio_channels
    as_.metadata["handler_name"] = "GoPro AAC"
    return as_


def _layout(spec: RecordingSpec) -> str:
    return "stereo" if spec.audio_channels == 2 else "mono"


class _SideTracks:
    """Muxes the audio frames and gpmd payloads of a part in step with its video.

    Each :meth:`mux_until` writes whatever audio and telemetry starts by a time, so the
    container interleaves the tracks as a camera does rather than appending them.
    """

    def __init__(
        self,
        out: av.container.OutputContainer,
        plan: _Plan,
        part: _Part,
        audio_stream: av.audio.stream.AudioStream,
    ) -> None:
        spec = plan.spec
        self.out = out
        self.audio_stream = audio_stream
        self.data_stream = None
        self.payloads: list[tuple[int, int, bytes]] = []
        if spec.imu:
            self.data_stream = out.add_data_stream("bin_data")
            self.data_stream.time_base = data_time_base(spec)
            self.data_stream.metadata["handler_name"] = "GoPro MET"
            self.payloads = _payloads(plan, part)
        self.audio = plan.audio[part.audio]
        self.pcm16 = to_int16(self.audio) if spec.audio_codec == "pcm_s16le" else None
        self.layout = _layout(spec)
        self.rate = spec.audio_rate_hz
        self.audio_off = float(plan.timing.audio_start_s(self.rate))
        self.data_tb = data_time_base(spec)
        self.a_pos = 0
        self.p_idx = 0

    def mux_until(self, t_s: float) -> None:
        """Mux the audio frames and payloads that start by ``t_s`` (video clock)."""
        self._mux_audio_until(t_s)
        self._mux_payloads_until(t_s)

    def _mux_audio_until(self, t_s: float) -> None:
        n_audio = self.audio.shape[0]
        while self.a_pos < n_audio and self.audio_off + self.a_pos / self.rate <= t_s:
            a_pos = self.a_pos
            e = min(a_pos + AUDIO_FRAME_SAMPLES, n_audio)
            if self.pcm16 is not None:
                frame = av.AudioFrame.from_ndarray(
                    np.ascontiguousarray(self.pcm16[a_pos:e].reshape(1, -1)),
                    format="s16",
                    layout=self.layout,
                )
            else:
                frame = av.AudioFrame.from_ndarray(
                    np.ascontiguousarray(self.audio[a_pos:e].T), format="fltp", layout=self.layout
                )
            frame.sample_rate = self.rate
            frame.pts = a_pos
            frame.time_base = self.audio_stream.time_base
            for packet in self.audio_stream.encode(frame):
                self.out.mux(packet)
            self.a_pos = e

    def _mux_payloads_until(self, t_s: float) -> None:
        while self.data_stream is not None and self.p_idx < len(self.payloads):
            pts, duration, data = self.payloads[self.p_idx]
            if float(pts * self.data_tb) > t_s:
                break
            packet = av.Packet(data)
            packet.stream = self.data_stream
            packet.time_base = self.data_tb
            packet.pts = packet.dts = pts
            packet.duration = duration
            self.out.mux(packet)
            self.p_idx += 1


def _encode(path: Path, plan: _Plan, part: _Part, renderer: PictureSource) -> None:
    """Mux one part into an MP4 at ``path``, then write its track delays and GoPro boxes."""
    spec, timing = plan.spec, plan.timing
    options = {"movie_timescale": str(timing.movie_timescale), "movflags": "use_metadata_tags"}
    try:
        out = av.open(str(path), mode="w", format="mp4", options=options)
    except av.FFmpegError as err:
        raise MediaError(f"cannot create MP4: {err}", path) from err
    with out:
        if part.creation_time is not None:
            out.metadata["creation_time"] = _iso(part.creation_time)
        out.metadata["camera_model"] = spec.camera_model
        out.metadata["camera_serial"] = spec.camera_serial
        out.metadata["firmware"] = spec.firmware
        vs = _add_video_stream(out, spec, timing, part)
        as_ = _add_audio_stream(out, spec)
        side = _SideTracks(out, plan, part, as_)
        fd = float(timing.frame_duration_s)
        tb = timing.video_time_base
        for number in plan.frame_numbers[part.frames]:
            local = int(number) - part.origin
            side.mux_until(local * fd + 0.1)
            frame = renderer.video_frame(int(number))
            frame.pts = local * timing.frame_ticks
            frame.time_base = tb
            for packet in vs.encode(frame):
                out.mux(packet)
        side.mux_until(float("inf"))
        for packet in vs.encode(None):
            out.mux(packet)
        for packet in as_.encode(None):
            out.mux(packet)
    _patch_delays(path, spec, timing)


def _patch_delays(path: Path, spec: RecordingSpec, timing: Timing) -> None:
    """Write each track's start offset as an empty edit, plus GoPro's ``FIRM``/``GPMF`` boxes."""
    ts = timing.movie_timescale
    delays = {
        b"vide": timing.video_delay_s * ts,
        b"tmcd": timing.video_delay_s * ts,
        b"soun": Fraction(timing.audio_delay_samples, spec.audio_rate_hz) * ts,
        b"meta": timing.video_delay_s * ts,
    }
    for value in delays.values():
        if value.denominator != 1:  # pragma: no cover - guaranteed by plan_timing
            raise MediaError(f"track delay {value} is not a whole movie tick", path)
    udta = [
        Box(b"FIRM", payload=spec.firmware.encode("ascii")),
        Box(
            b"GPMF",
            payload=gpmf_writer.global_settings(
                spec.camera_model, spec.camera_serial, spec.firmware
            ),
        ),
    ]
    patch_moov(path, {k: int(v) for k, v in delays.items()}, udta, {b"tmcd": "GoPro TCD"})


def _tmp_path(path: Path) -> Path:
    return path.with_name(f".{path.name}.partial")


def _write_parts(
    plan: _Plan, paths: Sequence[Path], renderer: PictureSource | None = None
) -> list[RecordingTruth]:
    renderer = renderer or FrameRenderer(plan.spec)
    truths = []
    for part, path in zip(_parts(plan), paths, strict=True):
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = _tmp_path(path)
        try:
            _encode(tmp, plan, part, renderer)
            tmp.replace(path)
        finally:
            if tmp.exists():
                tmp.unlink()
        truths.append(_truth(plan, part, path))
    return truths


def write_recording(
    path: Path, spec: RecordingSpec, renderer: PictureSource | None = None
) -> RecordingTruth:
    """Write one MP4 recording; returns what it contains.

    ``renderer`` gives other pictures (e.g. :class:`~maniwav_data.synth.tags.TagRenderer`)
    than the default :class:`~maniwav_data.synth.video.FrameRenderer`."""
    plan = _make_plan(spec)
    return _write_parts(plan, [Path(path)], renderer)[0]


def gopro_name(chapter: int, file_number: int, prefix: str = "GX", ext: str = "MP4") -> str:
    """GoPro file name, e.g. ``GX010042.MP4`` (chapter 1 of recording 42)."""
    if not 1 <= chapter <= 99 or not 1 <= file_number <= 9999:
        raise ConfigError(
            f"GoPro names need chapter 1..99 and number 1..9999, got {chapter}, {file_number}"
        )
    return f"{prefix}{chapter:02d}{file_number:04d}.{ext}"


def write_chaptered_recording(
    folder: Path, spec: RecordingSpec, n_chapters: int, file_number: int = 42
) -> tuple[list[Path], RecordingTruth]:
    """One continuous recording cut into GoPro chapters ``GX01nnnn.MP4, GX02nnnn.MP4, ...``.

    Each chapter starts at a keyframe (it is a separate encode) at a multiple of
    :func:`chapter_unit_frames`; audio and IMU are continuous across chapters, and every
    chapter carries the same audio/IMU start offsets on its own video clock. Returns the
    paths and the truth of the joined whole (its ``path`` is the first chapter, its
    ``chapters`` the per-file truths, its timestamps on the first chapter's clock).
    """
    plan = _make_plan(spec, n_chapters)
    folder = Path(folder)
    paths = [folder / gopro_name(c + 1, file_number) for c in range(n_chapters)]
    chapters = _write_parts(plan, paths)
    whole_part = _Part(
        frames=slice(0, len(plan.frame_numbers)),
        origin=0,
        end=spec.n_frames,
        audio=slice(0, spec.n_audio_samples),
        imu=slice(0, len(plan.imu_time_s)),
        timecode=spec.timecode,
        creation_time=spec.creation_time,
    )
    whole = dataclasses.replace(_truth(plan, whole_part, paths[0]), chapters=tuple(chapters))
    return paths, whole


def gpmf_payloads(spec: RecordingSpec) -> list[bytes]:
    """The GPMF KLV payloads (one per gpmd sample, in order) of ``write_recording(path, spec)``."""
    plan = _make_plan(spec)
    return [data for _, _, data in _payloads(plan, _parts(plan)[0])]


def _write_thumbnail(path: Path, spec: RecordingSpec) -> None:
    rgb = expected_frame(spec, 0)
    frame = av.VideoFrame.from_ndarray(rgb, format="rgb24").reformat(
        width=160, height=120, format="yuvj420p"
    )
    cc = av.CodecContext.create("mjpeg", "w")
    cc.width, cc.height = 160, 120
    cc.pix_fmt = "yuvj420p"
    cc.time_base = Fraction(1, 1)
    data = b"".join(bytes(p) for p in [*cc.encode(frame), *cc.encode(None)])
    tmp = _tmp_path(path)
    tmp.write_bytes(data)
    tmp.replace(path)


def write_gopro_sd_card(
    root: Path, specs: Sequence[RecordingSpec], proxies: bool = True
) -> list[RecordingTruth]:
    """Write an SD card: ``DCIM/100GOPRO/GX01nnnn.MP4`` (nnnn = 0001, 0002, ...).

    With ``proxies`` each recording also gets GoPro's side files, which discovery must
    ignore: a low-resolution proxy ``GL01nnnn.LRV`` (an MP4, 240x180) and a JPEG thumbnail
    ``GX01nnnn.THM``; plus ``MISC/version.txt``. Returns the truths of the MP4s.
    """
    root = Path(root)
    folder = root / "DCIM" / "100GOPRO"
    truths = []
    for i, spec in enumerate(specs):
        number = i + 1
        truths.append(write_recording(folder / gopro_name(1, number), spec))
        if proxies:
            lrv = dataclasses.replace(spec, width=240, height=180, video_crf=28)
            write_recording(folder / gopro_name(1, number, prefix="GL", ext="LRV"), lrv)
            _write_thumbnail(folder / gopro_name(1, number, ext="THM"), spec)
    if proxies and specs:
        misc = root / "MISC"
        misc.mkdir(parents=True, exist_ok=True)
        first = specs[0]
        info = {
            "info version": "1.1",
            "firmware version": first.firmware,
            "camera type": first.camera_model,
            "camera serial number": first.camera_serial,
        }
        (misc / "version.txt").write_text(json.dumps(info, indent=1) + "\n")
    return truths


def write_recording_with_audio(
    path: Path, spec: RecordingSpec, make_audio: Callable[[tuple[int, ...]], np.ndarray]
) -> RecordingTruth:
    """Write one MP4 like :func:`write_recording`, with PCM of the caller's making.

    ``make_audio(tap_onsets)`` gets the decoded-audio sample of each tap's onset (the
    spec's taps in time order, ``audio_latency_s`` after their contact frames) and returns
    ``(spec.n_audio_samples, spec.audio_channels)`` float PCM: real sounds placed there
    (:mod:`maniwav_data.synth.impulses`). Video, telemetry and timing are the spec's.

    Raises:
        ConfigError: when the PCM has the wrong shape.
    """
    plan = _make_plan(spec)
    audio = np.asarray(make_audio(plan.tap_onsets), np.float32)
    want = (spec.n_audio_samples, spec.audio_channels)
    if audio.shape != want:
        raise ConfigError(f"make_audio returned PCM of shape {audio.shape}, need {want}")
    plan = dataclasses.replace(plan, audio=np.clip(audio, -1.0, 1.0))
    return _write_parts(plan, [Path(path)])[0]
