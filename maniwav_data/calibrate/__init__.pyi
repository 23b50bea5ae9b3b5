# The package's public names: the only list of them (see __init__.py).
from .latency import CalibrationConfig as CalibrationConfig
from .latency import TapConfig as TapConfig
from .latency import VisualConfig as VisualConfig
from .result import RecordingCalibration as RecordingCalibration
from .run import CalibrationResult as CalibrationResult
from .run import calibrate_latency as calibrate_latency
from .run import calibrate_recording as calibrate_recording
