"""Feed an :class:`~maniwav_data.deploy.ObservationBuilder` from ManiWAV's real-world
environment (``umi/real_world/umi_env.py`` in real-stanford/maniwav), without changing
its code.

``UmiEnv.get_obs()`` returns ``camera0_rgb`` (the frames nearest its target times),
``mic_0``/``mic_1`` (the last 120 received blocks of 800 samples), ``robot0_*`` and
``timestamp``; the blocks' stamps are not in the dict but in
``env.last_microphone_data["timestamp"]`` (``time.time()`` in sounddevice's callback, when
a block's last sample is in), and every recent frame with its own capture stamp is in
``env.last_camera_data[0]`` (``color``, ``timestamp``: the receive time less
``camera_obs_latency``). Both are set by ``get_obs()`` itself. :class:`UmiEnvFeeder`
hands what is new in them to the builder, each frame and block once::

    feeder = UmiEnvFeeder(builder)
    obs = env.get_obs()
    feeder.feed(obs, camera=env.last_camera_data[0], mic=env.last_microphone_data)
    policy_obs = feeder.observation()

Keep ``noise_cancellation=False`` in the env (its noise reduction is applied to the
returned dict only, after the blocks are recorded); give the training's
``DatasetConfig.noise_reduction`` to the builder instead, so the same call runs in both.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import torch

from maniwav_data.errors import ConfigError

from .builder import ObservationBuilder
from .streams import StreamLateError


def _uint8(images: np.ndarray) -> np.ndarray:
    """ManiWAV's ``obs_float32`` frames (``[0, 1]``) back to the ``uint8`` they came from."""
    images = np.asarray(images)
    if images.dtype == np.uint8:
        return images
    return np.clip(np.rint(images * 255.0), 0, 255).astype(np.uint8)


class UmiEnvFeeder:
    """Hands new frames, audio blocks and poses of ``UmiEnv.get_obs()`` to a builder.

    Args:
        builder: the observation builder (make it with ``audio_clock="earliest"``: the
            blocks are stamped by ``time.time()`` in the callback, late by a varying
            delay).
        camera_key: the frames' key in the obs dict.
        mic_keys: the audio keys in the obs dict, in the export's channel order (used when
            no ``mic`` dict is given).
    """

    def __init__(
        self,
        builder: ObservationBuilder,
        camera_key: str = "camera0_rgb",
        mic_keys: tuple[str, ...] = ("mic_0", "mic_1"),
    ) -> None:
        self.builder = builder
        self.camera_key = camera_key
        self.mic_keys = mic_keys
        self._last_frame = -np.inf
        self._last_block = -np.inf
        self._last_pose = -np.inf

    def feed(
        self,
        obs: Mapping[str, Any],
        camera: Mapping[str, Any] | None = None,
        mic: Mapping[str, Any] | None = None,
        robot_timestamps: np.ndarray | None = None,
    ) -> None:
        """Feed what is new since the last call.

        Args:
            obs: the dict ``UmiEnv.get_obs()`` returned.
            camera: ``env.last_camera_data[0]`` (every recent frame, ``color`` and
                ``timestamp``); None: the frames of ``obs`` at ``obs["timestamp"]``.
            mic: ``env.last_microphone_data`` (``audio_block (120, 800, C)`` and
                ``timestamp (120,)``). Required: the obs dict has no audio stamps.
            robot_timestamps: times of ``obs``'s ``robot0_*`` steps (None:
                ``obs["timestamp"]``, as when the robot and camera horizons are equal).

        Raises:
            ConfigError: no audio timestamps.
            StreamError: from the builder (late, gapped or wrong-rate streams).
        """
        if camera is not None:
            images, times = camera["color"], np.asarray(camera["timestamp"], np.float64)
        else:
            images, times = obs[self.camera_key], np.asarray(obs["timestamp"], np.float64)
        images = np.asarray(images)[..., :3]  # a mirror crop is stacked on the channels
        for k in np.argsort(times, kind="stable").tolist():
            if times[k] > self._last_frame:
                self.builder.add_frame(float(times[k]), _uint8(images[k]))
                self._last_frame = float(times[k])
        if mic is None or "timestamp" not in mic:
            raise ConfigError(
                "UmiEnv.get_obs() does not return the audio blocks' timestamps: pass "
                "mic=env.last_microphone_data"
            )
        blocks = np.asarray(mic["audio_block"], np.float32)
        if blocks.ndim == 2:
            blocks = blocks[..., None]
        stamps = np.asarray(mic["timestamp"], np.float64)
        rate = self.builder.spec.sample_rate_hz
        for j in np.argsort(stamps, kind="stable").tolist():
            if stamps[j] > self._last_block:
                # the stamp is when the block's last sample was in: its first is a block
                # earlier
                block = blocks[j]
                self.builder.add_audio(float(stamps[j]) - len(block) / rate, block)
                self._last_block = float(stamps[j])
        t_robot = np.asarray(
            obs["timestamp"] if robot_timestamps is None else robot_timestamps, np.float64
        ).reshape(-1)
        pos = np.asarray(obs["robot0_eef_pos"], np.float64).reshape(len(t_robot), 3)
        rot = np.asarray(obs["robot0_eef_rot_axis_angle"], np.float64).reshape(len(t_robot), 3)
        width = np.asarray(obs["robot0_gripper_width"], np.float64).reshape(len(t_robot))
        for k in np.argsort(t_robot, kind="stable").tolist():
            if t_robot[k] > self._last_pose:
                self.builder.add_pose(float(t_robot[k]), np.concatenate([pos[k], rot[k]]))
                self.builder.add_gripper(float(t_robot[k]), float(width[k]))
                self._last_pose = float(t_robot[k])

    def observation(self, normalize: bool = False) -> dict[str, torch.Tensor]:
        """The observation of the newest frame every stream has delivered.

        Raises:
            StreamLateError: no frame is complete yet.
        """
        t = self.builder.ready_time_s()
        if t is None:
            raise StreamLateError("no observation is complete yet (streams still starting)")
        return self.builder.observation(t, normalize=normalize)
