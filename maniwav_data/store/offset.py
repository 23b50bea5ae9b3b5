"""The audio-video offset that export and training apply, and its sign.

Convention (used everywhere): ``audio_video_offset_s`` is how much *later* an event is
recorded in the audio than in the video, on the recording's video clock. The paper's
clapperboard measured +0.06 s (audio arrives after the image). To align, the audio for
video frame ``k`` at time ``t_k`` is read at ``t_k + audio_video_offset_s``.

The total audio latency of the paper (0.23 s) is ``image_latency_s + audio_video_offset_s``;
it matters at deployment, the offset matters for training data.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from maniwav_data.errors import ConfigError

from .location import Location, parent_and_name

CALIBRATION_FILE = "calibration.json"


@dataclass(frozen=True)
class AppliedOffset:
    """The offset to apply, where it came from and which cameras it was measured on.

    Attributes:
        offset_s: ``audio_video_offset_s``.
        source: ``"given"`` (seconds), ``"none"`` (no calibration: 0 s) or the path of
            the calibration file.
        cameras: ``[{"model", "serial"}]`` the calibration was measured on; None for a
            given offset, no calibration, or a file written before calibrations recorded
            their camera (format 1).
    """

    offset_s: float
    source: str
    cameras: tuple[dict[str, Any], ...] | None = None


def resolve_offset_s(
    latency: float | str | Path | None, workspace: Location | str | Path | None = None
) -> tuple[float, str]:
    """``(offset_s, source)`` of :func:`resolve_offset`."""
    applied = resolve_offset(latency, workspace)
    return applied.offset_s, applied.source


def resolve_offset(
    latency: float | str | Path | None, workspace: Location | str | Path | None = None
) -> AppliedOffset:
    """The offset to apply and where it came from.

    Args:
        latency: a number of seconds (or its string), a path or URL of a
            ``calibration.json``, or None to use the workspace's ``calibration.json`` when
            there is one, else 0.

    Returns:
        the :class:`AppliedOffset`: its source is ``"given"``, the calibration file's
        path, or ``"none"``.

    Raises:
        ConfigError: when ``latency`` is neither a number nor an existing file.
        SchemaError: when the calibration file does not validate.
    """
    if latency is None:
        if workspace is None:
            return AppliedOffset(0.0, "none")
        ws = Location.of(workspace)
        if not ws.exists(CALIBRATION_FILE):
            return AppliedOffset(0.0, "none")
        latency = (ws / CALIBRATION_FILE).path
    if isinstance(latency, bool):
        raise ConfigError(f"--latency must be seconds or a calibration file, got {latency!r}")
    try:
        value = float(latency) if isinstance(latency, int | float) else float(str(latency))
    except ValueError:
        value = None
    if value is not None:
        if not math.isfinite(value):
            raise ConfigError(f"--latency must be a finite number of seconds, got {latency}")
        return AppliedOffset(value, "given")
    folder, name = parent_and_name(latency if isinstance(latency, Path) else str(latency))
    try:
        doc = folder.read_json(name, "calibration")
    except (FileNotFoundError, IsADirectoryError, NotADirectoryError):
        raise ConfigError(
            f"--latency is neither seconds nor a calibration file: {latency}"
        ) from None
    cameras = doc.get("cameras")
    return AppliedOffset(
        float(doc["audio_video_offset_s"]),
        str(folder.child(name)),
        None if cameras is None else tuple(dict(c) for c in cameras),
    )
