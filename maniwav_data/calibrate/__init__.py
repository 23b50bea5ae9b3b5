"""``maniwav calibrate-latency``: the audio-video latency from claps, knocks and taps.

:mod:`.latency` finds events in the audio and contacts in the video and pairs them;
:mod:`.run` calibrates each recording (a pure task) and writes ``calibration.json``;
:mod:`.result` is one recording's outcome, :mod:`.plot` draws it; :mod:`.align` aligns
two audio streams (two recordings, or two plain files) by GCC-PHAT. Python equivalent of
the command::

    from maniwav_data import calibrate_latency
    result = calibrate_latency("./ws")
"""

from .latency import CalibrationConfig, TapConfig, VisualConfig
from .result import RecordingCalibration
from .run import CalibrationResult, calibrate_latency, calibrate_recording

__all__ = [
    "CalibrationConfig",
    "CalibrationResult",
    "RecordingCalibration",
    "TapConfig",
    "VisualConfig",
    "calibrate_latency",
    "calibrate_recording",
]
