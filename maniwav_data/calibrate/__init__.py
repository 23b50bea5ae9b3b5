"""``maniwav calibrate-latency``: the audio-video latency from claps, knocks and taps.

:mod:`.latency` finds events in the audio and contacts in the video and pairs them;
:mod:`.run` calibrates each recording (a pure task) and writes ``calibration.json``;
:mod:`.result` is one recording's outcome, :mod:`.plot` draws it; :mod:`.align` aligns
two audio streams (two recordings, or two plain files) by GCC-PHAT, reading them by
windows (:mod:`.streams`). Python equivalent of the command::

    from maniwav_data import calibrate_latency
    result = calibrate_latency("./ws")

The names below are imported on first use: aligning two audio files needs neither the
video decoding of :mod:`.run` nor the scipy.signal/scipy.stats of the tap detector, and
importing them would add to the memory of a long alignment.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

_PUBLIC = {
    "CalibrationConfig": ".latency",
    "TapConfig": ".latency",
    "VisualConfig": ".latency",
    "RecordingCalibration": ".result",
    "CalibrationResult": ".run",
    "calibrate_latency": ".run",
    "calibrate_recording": ".run",
}

__all__ = [
    "CalibrationConfig",
    "CalibrationResult",
    "RecordingCalibration",
    "TapConfig",
    "VisualConfig",
    "calibrate_latency",
    "calibrate_recording",
]

if TYPE_CHECKING:
    from .latency import CalibrationConfig, TapConfig, VisualConfig
    from .result import RecordingCalibration
    from .run import CalibrationResult, calibrate_latency, calibrate_recording


def __getattr__(name: str) -> Any:
    module = _PUBLIC.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(module, __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_PUBLIC})
