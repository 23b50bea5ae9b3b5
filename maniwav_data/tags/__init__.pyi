# The package's public names: the only list of them (see __init__.py).
from .config import GRIPPER_DETECTION_THRESHOLD as GRIPPER_DETECTION_THRESHOLD
from .gripper_range import checked_range as checked_range
from .plan import demo_widths as demo_widths
from .plan import detections_from_umi as detections_from_umi
from .store import TagReader as TagReader
from .width import gripper_probabilities as gripper_probabilities
from .width import gripper_width_m as gripper_width_m
