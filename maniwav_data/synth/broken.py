"""Broken recordings for ingest's bad-input tests: MP4s that lack a track.

The other bad inputs (zero bytes, truncated, not media) are made from any file by the tests
themselves; a file without audio or video needs an encoder, so it is generated here.
"""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import av
import numpy as np

BROKEN_KINDS = ("no_audio", "no_video")


def write_broken(path: Path, kind: str, duration_s: float = 0.5) -> Path:
    """Write a small MP4 of ``kind``: ``no_audio`` (video only) or ``no_video`` (audio only).

    Raises:
        ValueError: for an unknown ``kind``.
    """
    if kind not in BROKEN_KINDS:
        raise ValueError(f"kind must be one of {BROKEN_KINDS}, got {kind!r}")
    path.parent.mkdir(parents=True, exist_ok=True)
    rate = Fraction(60000, 1001)
    with av.open(str(path), mode="w") as out:
        if kind == "no_audio":
            video = out.add_stream("libx264", rate=rate)
            video.width, video.height, video.pix_fmt = 160, 120, "yuv420p"
            for i in range(max(2, round(duration_s * rate))):
                frame = av.VideoFrame.from_ndarray(
                    np.full((120, 160, 3), (i * 7) % 255, np.uint8), format="rgb24"
                )
                frame.pts = i
                out.mux(video.encode(frame))
            out.mux(video.encode(None))
        else:
            audio = out.add_stream("aac", rate=48000, layout="stereo")
            n = 1024
            for k in range(max(1, round(duration_s * 48000 / n))):
                silence = av.AudioFrame.from_ndarray(
                    np.zeros((2, n), np.float32), format="fltp", layout="stereo"
                )
                silence.sample_rate = 48000
                silence.pts = k * n
                out.mux(audio.encode(silence))
            out.mux(audio.encode(None))
    return path
