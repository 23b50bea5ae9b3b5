"""Write a calibration clip from the deployment's own streams, on the stamps the builder
is fed, so ``maniwav calibrate-latency`` measures the rig's offset as the builder applies
it.

The clip's timeline is the stamps: frame ``k`` is shown at ``t_k - t_ref`` and audio
sample ``i`` of the clip is the stream's sample at ``t_ref + i / rate`` (``t_ref``: the
first frame's stamp; the microphone must have started before it). An event the camera
stamps at ``t`` and the microphone at ``t + d`` is then ``d`` apart in the clip, and
calibrate-latency reports ``audio_video_offset_s = d``: the value to give the builder.
Video is H.264 (lossless constant-quality is not needed for tap detection), audio PCM.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from maniwav_data.errors import ConfigError

CLIP_TIME_BASE = Fraction(1, 90_000)
AUDIO_FRAME_SAMPLES = 1024


def write_clip(
    path: str | Path,
    frames: Iterable[tuple[float, np.ndarray]],
    audio: np.ndarray,
    audio_t0_s: float,
    sample_rate_hz: int,
) -> Path:
    """Write ``path`` (MP4) from stamped frames and an audio stream.

    Args:
        frames: ``(t_capture_s, (H, W, 3) uint8 RGB)`` in time order, stamped as the
            builder's ``add_frame`` is fed.
        audio: ``(n,)`` or ``(n, channels)`` float samples in ``[-1, 1]``.
        audio_t0_s: the stamp of ``audio[0]`` (as ``add_audio`` is fed).
        sample_rate_hz: audio rate.

    Returns:
        the path, written atomically (a ``.partial`` file renamed when complete).

    Raises:
        ConfigError: no frames, frames out of order, or audio that starts after the first
            frame.
    """
    import av

    path = Path(path)
    it = iter(frames)
    try:
        t_first, image0 = next(it)
    except StopIteration:
        raise ConfigError("a calibration clip needs frames") from None
    t_ref = float(t_first)
    pcm16, layout = _clip_audio(audio, round((t_ref - audio_t0_s) * sample_rate_hz), sample_rate_hz)
    h, w = np.asarray(image0).shape[0] & ~1, np.asarray(image0).shape[1] & ~1  # 4:2:0: even
    tmp = path.with_name(f".{path.name}.partial")
    try:
        with av.open(str(tmp), mode="w", format="mp4") as out:
            # every stream is added before the first packet (the header is written then)
            video = out.add_stream("libx264", rate=60)
            video.width, video.height, video.pix_fmt = w, h, "yuv420p"
            video.time_base = CLIP_TIME_BASE
            video.codec_context.time_base = CLIP_TIME_BASE
            video.options = {"crf": "18", "preset": "veryfast", "bframes": "0"}
            sound = out.add_stream("pcm_s16le", rate=sample_rate_hz)
            sound.layout = layout
            sound.time_base = Fraction(1, sample_rate_hz)
            _encode_frames(out, video, itertools.chain([(t_first, image0)], it), t_ref, (h, w))
            _encode_audio(out, sound, pcm16, layout, sample_rate_hz)
            for stream in (video, sound):
                for packet in stream.encode(None):
                    out.mux(packet)
        tmp.replace(path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def _clip_audio(audio: np.ndarray, first: int, sample_rate_hz: int) -> tuple[np.ndarray, str]:
    """The clip's ``(n, 1 or 2) int16`` samples from stream sample ``first`` on (the one at
    the first frame's stamp), and their layout.

    Raises:
        ConfigError: the audio starts after the first frame (``first < 0``).
    """
    if first < 0:
        raise ConfigError(
            f"audio starts {-first / sample_rate_hz:.3f} s after the first frame: "
            "start the microphone before the camera"
        )
    samples = np.asarray(audio, np.float32)
    if samples.ndim == 1:
        samples = samples[:, None]
    layout = "stereo" if samples.shape[1] >= 2 else "mono"
    pcm16 = np.clip(
        np.rint(samples[first:, : 2 if layout == "stereo" else 1] * 32767), -32768, 32767
    ).astype(np.int16)
    return pcm16, layout


def _encode_frames(
    out: Any,
    video: Any,
    frames: Iterable[tuple[float, np.ndarray]],
    t_ref: float,
    size_hw: tuple[int, int],
) -> None:
    """Each frame at ``t - t_ref`` on :data:`CLIP_TIME_BASE`, cropped to ``size_hw``.

    Raises:
        ConfigError: a frame is not stamped after the one before.
    """
    import av

    last_pts = -1
    for t_s, image in frames:
        pts = round((float(t_s) - t_ref) / CLIP_TIME_BASE)
        if pts <= last_pts:
            raise ConfigError(f"frame stamped {t_s:.4f} s is not after the one before")
        last_pts = pts
        rgb = np.ascontiguousarray(np.asarray(image, np.uint8)[: size_hw[0], : size_hw[1]])
        frame = av.VideoFrame.from_ndarray(rgb, format="rgb24")
        frame.pts, frame.time_base = pts, CLIP_TIME_BASE
        for packet in video.encode(frame):
            out.mux(packet)


def _encode_audio(
    out: Any, sound: Any, pcm16: np.ndarray, layout: str, sample_rate_hz: int
) -> None:
    """``pcm16`` in frames of :data:`AUDIO_FRAME_SAMPLES`, sample ``i`` at ``i / rate``."""
    import av

    for a in range(0, len(pcm16), AUDIO_FRAME_SAMPLES):
        chunk = pcm16[a : a + AUDIO_FRAME_SAMPLES]
        af = av.AudioFrame.from_ndarray(
            np.ascontiguousarray(chunk.reshape(1, -1)), format="s16", layout=layout
        )
        af.sample_rate, af.pts = sample_rate_hz, a
        af.time_base = sound.time_base
        for packet in sound.encode(af):
            out.mux(packet)
