"""The observation a trained policy sees on the robot, built from live streams exactly as
training built its samples.

:class:`ObservationBuilder` is fed camera frames, audio blocks, robot poses and gripper
widths as they arrive (any thread, any block size) and :meth:`ObservationBuilder.observation`
returns the ``obs`` dict :class:`~maniwav_data.torch.ManiwavDataset` gives for a sample
whose current frame is the newest frame captured at or before the asked time: the same
keys, shapes, dtypes and features, computed by the same functions
(:mod:`maniwav_data.torch.observation`, :mod:`maniwav_data.torch.sampler`,
:mod:`maniwav_data.torch.poses`).

Timing, as in training. A frame's audio starts at the export's block rule applied to the
live clocks, ``round((t_frame + audio_video_offset_s - t_audio_0) * rate)`` samples after
the audio stream's first sample (``t_audio_0``), and the window is the
``audio_window_s`` ending ``audio_end_after_frame_s`` after it, zero before the episode's
first frame as training pads it. ``audio_video_offset_s`` is the deployment rig's (from
``maniwav calibrate-latency`` on a clip recorded with it, or given), ``t_frame`` the
frame's capture time: its stamp minus ``camera_latency_s``. The episode starts at the
first frame after construction or :meth:`ObservationBuilder.reset`.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, replace
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np
import torch

from maniwav_data.errors import ConfigError
from maniwav_data.torch import (
    DatasetConfig,
    Normalizer,
    assemble,
    audio_keys_of,
    fill_window,
    frame_audio_sample,
    image_steps,
    images_chw,
    lowdim_steps,
    obs_dict,
    window_features,
    window_span,
    window_valid,
)

from .streams import (
    AudioRing,
    FrameRing,
    SeriesRing,
    StreamError,
    StreamGapError,
    StreamLateError,
    StreamRateError,
)


@dataclass(frozen=True)
class TrainingSpec:
    """What the builder needs to know of the training data (all in the export's info).

    Attributes:
        sample_rate_hz: audio rate of the export.
        channel_names: its audio channels (``contact``, ``environment``).
        image_size: side of its square frames (pixels).
        frame_rate: its frame rate (all episodes share it).
        export_offset_s: the audio-video offset the export applied (for the record).
    """

    sample_rate_hz: int
    channel_names: tuple[str, ...]
    image_size: int
    frame_rate: Fraction
    export_offset_s: float = 0.0

    @classmethod
    def from_export(cls, path: str | Path) -> TrainingSpec:
        """Read the spec of a umi-zarr export (folder or ``.zarr.zip``)."""
        from maniwav_data.torch import ExportReader

        with ExportReader(path) as reader:
            rates = {str(e["frame_rate"]) for e in reader.info["episodes"]}
            if len(rates) != 1:
                raise ConfigError(
                    f"export's episodes have different frame rates {sorted(rates)}: a policy "
                    "trained on them has no single rate to deploy at"
                )
            return cls(
                sample_rate_hz=reader.sample_rate_hz,
                channel_names=reader.channel_names,
                image_size=int(reader.image_shape[0]),
                frame_rate=Fraction(rates.pop()),
                export_offset_s=reader.offset_s,
            )


@dataclass(frozen=True)
class DeployLatency:
    """The deployment rig's timing, applied as training applied the dataset's calibration.

    Attributes:
        audio_video_offset_s: how much later the rig's audio stamps record an event than
            its frame capture times (``maniwav calibrate-latency`` on a clip recorded with
            the rig's own stamps).
        camera_latency_s: subtracted from each frame's stamp to get its capture time (0
            when the stamps already are capture times).
        source: where the values came from.
    """

    audio_video_offset_s: float = 0.0
    camera_latency_s: float = 0.0
    source: str = "given"

    def __post_init__(self) -> None:
        for name in ("audio_video_offset_s", "camera_latency_s"):
            value = getattr(self, name)
            if not math.isfinite(value) or abs(value) > 5.0:
                raise ConfigError(f"{name} must be finite seconds within 5 s, got {value}")

    @classmethod
    def resolve(
        cls, latency: float | str | Path | DeployLatency | None, camera_latency_s: float | None
    ) -> DeployLatency:
        """From seconds or a ``calibration.json`` (whose ``image_latency_s`` is the camera
        latency unless ``camera_latency_s`` is given)."""
        if isinstance(latency, DeployLatency):
            return (
                latency
                if camera_latency_s is None
                else replace(latency, camera_latency_s=camera_latency_s)
            )
        from maniwav_data.store.offset import resolve_offset_s

        offset_s, source = resolve_offset_s(latency if latency is not None else 0.0)
        camera = 0.0
        if source != "given" and camera_latency_s is None:
            from maniwav_data.store.location import parent_and_name

            folder, name = parent_and_name(source)  # a path or URL, validated just above
            camera = float(folder.read_json(name, "calibration").get("image_latency_s") or 0.0)
        return cls(offset_s, camera if camera_latency_s is None else camera_latency_s, source)


@dataclass(frozen=True)
class ObservationInfo:
    """Where an observation came from (the deployment's counterpart of ``SampleInfo``).

    Attributes:
        current_frame: the anchor frame's index in the episode.
        frame_time_s: its capture time.
        image_frames, lowdim_frames: frame indices of the image and pose steps.
        lowdim_times_s: capture times of the pose steps (where poses were interpolated).
        audio_window: ``(lo, hi)`` samples of the audio stream the window spans.
        audio_valid_from: the episode's first audio sample (zero before it, as training).
    """

    current_frame: int
    frame_time_s: float
    image_frames: np.ndarray
    lowdim_frames: np.ndarray
    lowdim_times_s: np.ndarray
    audio_window: tuple[int, int]
    audio_valid_from: int


class ObservationBuilder:
    """Observations of live streams, as the training samples of an export.

    Args:
        spec: the training data's rates and sizes (:meth:`TrainingSpec.from_export`).
        config: the training's :class:`~maniwav_data.torch.DatasetConfig` (horizons,
            strides, audio window, channels, features, noise reduction, pose
            representation).
        latency: the rig's :class:`DeployLatency`, seconds of audio-video offset, or a
            ``calibration.json``.
        camera_latency_s: overrides the latency's camera latency.
        normalizer: the training's normalizer: with it, :meth:`observation` can return
            normalized observations, and an ``ast`` configuration takes its spectrogram
            range from ``normalizer.spec_stats`` (as training should be configured).
        history_s: how far back observations may be asked for (buffers hold this much
            beyond one observation's span).
        audio_gap_tolerance_s: largest disagreement between an audio block's stamp and the
            stream's sample clock before it counts as a gap (stamp jitter must stay below).
        pose_max_gap_s: largest interval between two pose (or gripper) samples to
            interpolate across.
        frame_late_s: how long after the newest frame an observation may be asked for
            before the camera counts as late (default: three frame periods).
        pose_capacity: samples held per pose/gripper stream.
        audio_clock: ``"first"``: the audio stream's clock starts at the first block's
            stamp (exact stamps: sounddevice's ``inputBufferAdcTime``); ``"earliest"``: at
            the earliest start any block's stamp implies (stamps taken a varying delay
            after capture, as ManiWAV's ``time.time()`` in its callback).
        audio_clock_follow_s: the sample-count clock is moved to the stamps when they have
            drifted this far from it (a microphone's sample clock some ppm off the
            host's: 100 ppm is 6 ms a minute); exact stamps on an exact clock never move it.
    """

    def __init__(
        self,
        spec: TrainingSpec,
        config: DatasetConfig | None = None,
        latency: float | str | Path | DeployLatency | None = None,
        *,
        camera_latency_s: float | None = None,
        normalizer: Normalizer | None = None,
        history_s: float = 2.0,
        audio_gap_tolerance_s: float = 0.010,
        pose_max_gap_s: float = 0.25,
        frame_late_s: float | None = None,
        pose_capacity: int = 4096,
        audio_clock: str = "first",
        audio_clock_follow_s: float = 0.001,
    ) -> None:
        config = config or DatasetConfig()
        if normalizer is not None and config.audio_features == "ast" and normalizer.spec_stats:
            stats = next(iter(normalizer.spec_stats.values()))
            config = replace(
                config, ast=replace(config.ast, spec_min=stats["min"], spec_max=stats["max"])
            )
        self.spec = spec
        self.config = config
        self.latency = DeployLatency.resolve(latency, camera_latency_s)
        self.normalizer = normalizer
        self.audio_keys = audio_keys_of(spec.channel_names, config.audio_channels)
        self.channel_index = [spec.channel_names.index(n) for n in config.audio_channels]
        self.fps = float(spec.frame_rate)
        rate = spec.sample_rate_hz
        s = config.sampler
        self.window_samples = s.audio_window_samples(rate)
        self.end_after_samples = s.audio_end_samples(rate)
        if history_s < 0:
            raise ConfigError(f"history_s must be >= 0, got {history_s}")
        span_frames = (s.obs_horizon - 1) * s.obs_stride + 1
        self._frame_capacity = span_frames + math.ceil(history_s * self.fps) + 2
        self._audio_capacity = (
            self.window_samples
            + abs(self.end_after_samples)
            + math.ceil((history_s + abs(self.latency.audio_video_offset_s) + 1.0) * rate)
        )
        self._audio_gap = audio_gap_tolerance_s
        self._pose_max_gap = pose_max_gap_s
        self._pose_capacity = pose_capacity
        if audio_clock not in ("first", "earliest"):
            raise ConfigError(f"audio_clock must be 'first' or 'earliest', got {audio_clock!r}")
        self._audio_clock = audio_clock
        self._audio_follow = audio_clock_follow_s
        self._frame_late = 3.0 / self.fps if frame_late_s is None else frame_late_s
        self._lock = threading.Lock()
        self._failure: StreamError | None = None
        self.reset()

    @classmethod
    def from_export(
        cls, export: str | Path, config: DatasetConfig | None = None, **kwargs: Any
    ) -> ObservationBuilder:
        """A builder for a policy trained on ``export`` with ``config``."""
        return cls(TrainingSpec.from_export(export), config, **kwargs)

    # ---- feeding -------------------------------------------------------------------------

    def reset(self) -> None:
        """Empty every buffer: the next frame starts a new episode."""
        size = self.spec.image_size
        with self._lock:
            self._frames = FrameRing(self._frame_capacity, (size, size, 3), self.fps)
            self._audio = AudioRing(
                self._audio_capacity,
                len(self.channel_index),
                self.spec.sample_rate_hz,
                self._audio_gap,
                clock=self._audio_clock,
                follow_s=self._audio_follow,
            )
            self._pose = SeriesRing("robot pose", self._pose_capacity, 6, self._pose_max_gap)
            self._gripper = SeriesRing("gripper width", self._pose_capacity, 1, self._pose_max_gap)
            self._failure = None

    def _feed(self, fn: Any, *args: Any) -> None:
        with self._lock:
            if self._failure is not None:
                raise self._failure
            try:
                fn(*args)
            except StreamError as err:
                self._failure = err  # the control loop sees it too, at its next observation
                raise

    def add_frame(self, t_capture_s: float, image: Any) -> None:
        """A camera frame: ``(S, S, 3) uint8`` RGB already cropped to the training size,
        a full-size ``(H, W, 3) uint8`` RGB frame, or a PyAV ``VideoFrame`` (centre square
        cropped and area-resized as the export does), stamped with its capture time (or
        receive time, with ``camera_latency_s``)."""
        size = self.spec.image_size
        if not (
            isinstance(image, np.ndarray)
            and image.dtype == np.uint8
            and image.shape == (size, size, 3)
        ):
            from .images import square_resize

            image = square_resize(image, size)
        t = float(t_capture_s) - self.latency.camera_latency_s
        self._feed(self._frames.add, t, image)

    def add_audio(
        self, t_first_sample_s: float, samples: np.ndarray, sample_rate_hz: int | None = None
    ) -> None:
        """An audio block ``(n,)`` or ``(n, channels)`` of any length, stamped with the
        capture time of its first sample (sounddevice: ``time.inputBufferAdcTime``).
        Channels are the device's, in the export's order (0: contact, 1: environment);
        ``sample_rate_hz``, when given, is the device's rate (checked at once; otherwise
        the stamps show a wrong rate after a quarter of a second)."""
        if sample_rate_hz is not None and int(sample_rate_hz) != self.spec.sample_rate_hz:
            err = StreamRateError(
                f"audio device runs at {sample_rate_hz} Hz but the training data is at "
                f"{self.spec.sample_rate_hz} Hz"
            )
            with self._lock:
                self._failure = err
            raise err
        block = np.asarray(samples, np.float32)
        if block.ndim == 2:
            if block.shape[1] <= max(self.channel_index):
                raise StreamRateError(
                    f"audio block has {block.shape[1]} channel(s); the observation reads "
                    f"channel(s) {self.channel_index}"
                )
            block = block[:, self.channel_index]
        self._feed(self._audio.add, float(t_first_sample_s), block)

    def add_pose(self, t_s: float, pose: np.ndarray) -> None:
        """An end-effector pose ``(6,)``: position (m) and rotation vector (rad), UMI's
        ``robot0_eef_pos`` and ``robot0_eef_rot_axis_angle`` side by side."""
        self._feed(self._pose.add, float(t_s), pose)

    def add_gripper(self, t_s: float, width_m: float) -> None:
        """A gripper width in metres."""
        self._feed(self._gripper.add, float(t_s), np.array([width_m], np.float64))

    # ---- observations -------------------------------------------------------------------

    def _anchor(self, t_s: float | None) -> int:
        frames = self._frames
        if frames.newest < 0:
            raise StreamLateError("no camera frame received yet")
        newest_t = frames.time(frames.newest)
        if t_s is None:
            return frames.newest
        if t_s - newest_t > self._frame_late:
            raise StreamLateError(
                f"camera is late: observation asked at {t_s:.4f} s, newest frame captured at "
                f"{newest_t:.4f} s ({1e3 * (t_s - newest_t):.0f} ms before)"
            )
        k = frames.latest_at(t_s)
        if k is None:
            raise StreamGapError(
                f"no camera frame captured at or before {t_s:.4f} s is held any more (the "
                f"buffers keep {self._frame_capacity / self.fps:.1f} s)"
            )
        return k

    def _gather(
        self, t_s: float | None
    ) -> tuple[ObservationInfo, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        if self._failure is not None:
            raise self._failure
        s = self.config.sampler
        frames, audio = self._frames, self._audio
        c = self._anchor(t_s)
        images = image_steps(c, 0, s.obs_horizon, s.obs_stride)
        lowdim = lowdim_steps(c, 0, c + 1, s.obs_horizon, s.obs_stride)
        rgb = frames.take(images)
        frames.take(lowdim)  # the pose steps' frames must exist too (their times are used)
        times = np.array([frames.time(int(k)) for k in lowdim], np.float64)
        pose_lo, pose_hi, pose_w = self._pose.around(times)
        grip_lo, grip_hi, grip_w = self._gripper.around(times)
        if audio.t0 is None:
            raise StreamLateError("no audio received yet")
        rate = self.spec.sample_rate_hz
        offset = self.latency.audio_video_offset_s
        assert frames.t0 is not None  # the episode's first frame, kept from its arrival
        # training's window is zero before the episode's first block, and so is this one
        valid_from = int(frame_audio_sample(frames.t0, offset, audio.t0, rate))
        a_c = int(frame_audio_sample(frames.time(c), offset, audio.t0, rate))
        lo, hi = window_span(a_c, self.end_after_samples, self.window_samples)
        window = fill_window(lo, hi, (valid_from, max(hi, valid_from)), audio.channels, audio.read)
        info = ObservationInfo(
            current_frame=c,
            frame_time_s=frames.time(c),
            image_frames=images,
            lowdim_frames=lowdim,
            lowdim_times_s=times,
            audio_window=(lo, hi),
            audio_valid_from=valid_from,
        )
        pose = _interpolate_pose(pose_lo, pose_hi, pose_w)
        grip = grip_lo + (grip_hi - grip_lo) * grip_w[:, None]
        return info, rgb, window, pose, grip

    def describe(self, t_s: float | None = None) -> ObservationInfo:
        """Which frames, poses and samples :meth:`observation` at ``t_s`` uses."""
        with self._lock:
            return self._gather(t_s)[0]

    def observation(
        self, t_s: float | None = None, *, normalize: bool = False
    ) -> dict[str, torch.Tensor]:
        """The ``obs`` dict of a training sample whose current frame is the newest frame
        captured at or before ``t_s`` (None: the newest frame).

        Args:
            t_s: observation time on the streams' clock.
            normalize: apply the normalizer given at construction (as the policy does).

        Returns:
            ``{"camera0_rgb": (To, 3, S, S), "robot0_eef_pos": (To, 3),
            "robot0_eef_rot_axis_angle": (To, 6), "robot0_gripper_width": (To, 1),
            "mic_<i>": features}``, float32 tensors as in ``ManiwavDataset``'s samples.

        Raises:
            StreamLateError: a stream has not yet delivered what this observation needs
                (see :meth:`ready_time_s`).
            StreamGapError: frames, samples or poses it needs were lost.
            StreamRateError: a stream runs at another rate than training (raised when
                fed, and again here).
        """
        with self._lock:
            info, frames, window, pose, grip = self._gather(t_s)
        c = self.config
        lo, hi = info.audio_window
        audio = window_features(
            window,
            self.spec.sample_rate_hz,
            c.audio_features,
            c.ast,
            c.log_mel,
            c.noise_reduction,
            valid=window_valid(lo, hi, (info.audio_valid_from, max(hi, info.audio_valid_from))),
        )
        eef_pos, eef_rot, gripper, _ = assemble(
            pose, grip, pose[-1:], grip[-1:], c.sampler.pose_repr
        )
        obs = obs_dict(
            images_chw(frames), eef_pos, eef_rot, gripper, list(self.audio_keys.values()), audio
        )
        if normalize:
            if self.normalizer is None:
                raise ConfigError("normalize=True needs the training normalizer (normalizer=)")
            obs = self.normalizer.normalize(obs)
        return obs

    def newest_frame_s(self) -> float | None:
        """Capture time of the newest frame received (None: none yet)."""
        with self._lock:
            f = self._frames
            return f.time(f.newest) if f.newest >= 0 else None

    def ready_time_s(self) -> float | None:
        """Capture time of the newest frame whose observation every stream has delivered
        (None: none yet). A control loop asks for ``observation(builder.ready_time_s())``:
        the audio of the newest frame arrives ``audio_video_offset_s`` (plus the window's
        end) after it."""
        with self._lock:
            frames, audio = self._frames, self._audio
            if audio.t0 is None:
                return None
            rate = self.spec.sample_rate_hz
            offset = self.latency.audio_video_offset_s
            newest_pose = min(self._pose.newest_time(), self._gripper.newest_time())
            for k in range(frames.newest, max(-1, frames.newest - frames.capacity), -1):
                if not frames.has(k):
                    continue
                t = frames.time(k)
                # the cheap part of "late" first (what arrives last: audio, poses), so that
                # a whole observation is gathered once, not once per frame looked at
                a_k = int(frame_audio_sample(t, offset, audio.t0, rate))
                if a_k + self.end_after_samples > audio.received or t > newest_pose:
                    continue
                try:
                    self._gather(t)
                except StreamLateError:
                    continue
                return t
            return None

    def record(self) -> dict[str, Any]:
        """What this builder applies, as plain data (to store beside a rollout)."""
        c = self.config
        return {
            "audio_video_offset_s": self.latency.audio_video_offset_s,
            "camera_latency_s": self.latency.camera_latency_s,
            "latency_source": self.latency.source,
            "sample_rate_hz": self.spec.sample_rate_hz,
            "frame_rate": str(self.spec.frame_rate),
            "image_size": self.spec.image_size,
            "audio_features": c.audio_features,
            "audio_channels": list(c.audio_channels),
            "audio_window_s": c.sampler.audio_window_s,
            "audio_end_after_frame_s": c.sampler.audio_end_after_frame_s,
            "noise_reduction": c.noise_reduction.as_dict() if c.noise_reduction else None,
        }


def _interpolate_pose(lo: np.ndarray, hi: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``(k, 6)`` poses between ``lo`` and ``hi`` at weights ``w``: position linear, rotation
    along the shortest arc (slerp); a weight of 0 returns ``lo`` itself, bit for bit."""
    out = lo.copy()
    between = w > 0
    if np.any(between):
        from scipy.spatial.transform import Rotation

        a = Rotation.from_rotvec(lo[between, 3:])
        b = Rotation.from_rotvec(hi[between, 3:])
        delta = (a.inv() * b).as_rotvec()
        wb = w[between][:, None]
        out[between, :3] = lo[between, :3] + (hi[between, :3] - lo[between, :3]) * wb
        out[between, 3:] = (a * Rotation.from_rotvec(delta * wb)).as_rotvec()
    return out
