"""Deployment: the observation a trained policy sees on the robot, built from live camera,
microphone and robot streams by the same code as the training samples.

Usage::

    from maniwav_data.deploy import ObservationBuilder
    from maniwav_data.torch import DatasetConfig

    builder = ObservationBuilder.from_export(
        "dataset.zarr.zip", DatasetConfig(audio_features="ast"), latency="rig/calibration.json"
    )
    # from the capture threads:
    builder.add_frame(t_capture_s, rgb)            # any size; cropped and resized as exported
    builder.add_audio(t_first_sample_s, block)     # any block size
    builder.add_pose(t_s, pose6); builder.add_gripper(t_s, width_m)
    # in the control loop:
    obs = builder.observation(builder.ready_time_s())

See docs/deploy.md. Needs the torch extra (the observation is torch tensors, as training's).
"""

from __future__ import annotations

from .builder import DeployLatency, ObservationBuilder, ObservationInfo, TrainingSpec
from .streams import StreamError, StreamGapError, StreamLateError, StreamRateError

__all__ = [
    "DeployLatency",
    "ObservationBuilder",
    "ObservationInfo",
    "StreamError",
    "StreamGapError",
    "StreamLateError",
    "StreamRateError",
    "TrainingSpec",
]
