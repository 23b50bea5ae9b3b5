"""The settings of ``maniwav check-deploy``: how a recording is replayed as live streams
(:class:`ReplayConfig`), what a check compares (:class:`DeployCheckConfig`), and the audio
features a training sample can hold."""

from __future__ import annotations

from dataclasses import dataclass, field

from maniwav_data.errors import ConfigError

from . import setting

AUDIO_FEATURES = ("log_mel", "ast", "raw")
"""``maniwav_data.torch.DatasetConfig.audio_features``: the paper's log-mel, ManiWAV's AST
fbank, or the raw window."""


@dataclass(frozen=True)
class ReplayConfig:
    """How the streams are delivered.

    Attributes:
        min_block_samples, max_block_samples: audio block sizes, drawn uniformly.
        jitter_s: uniform in ``[0, jitter_s]`` on top of a delivery's nominal time
            (``-jitter`` would deliver data before it exists).
        camera_delivery_s: the camera pipeline's latency; frame stamps stay capture times.
    """

    min_block_samples: int = 1
    max_block_samples: int = setting(
        4800, "Largest audio block, samples (sizes are drawn from 1 up)."
    )
    jitter_s: float = setting(0.005, "Arrival jitter of every delivery, seconds.")
    camera_delivery_s: float = setting(
        0.125,
        "Frames reach the builder this long after capture, seconds. Default: 0.125 (ManiWAV's).",
    )

    def __post_init__(self) -> None:
        if not 1 <= self.min_block_samples <= self.max_block_samples:
            raise ConfigError(
                f"block sizes must satisfy 1 <= min <= max, got {self.min_block_samples}, "
                f"{self.max_block_samples}"
            )
        if self.jitter_s < 0 or self.camera_delivery_s < 0:
            raise ConfigError("jitter_s and camera_delivery_s must be >= 0")


@dataclass(frozen=True)
class DeployCheckConfig:
    """Options of :func:`maniwav_data.deploy.check.check_deploy`.

    Attributes:
        audio_features, window_end_s: the training's audio features and where its audio
            window ends after the frame (``SamplerConfig.audio_end_after_frame_s``), for
            the ``DatasetConfig`` built when the check is given none.
        replay: block sizes, jitter and camera delay of the replayed streams.
    """

    audio_features: str = setting(
        "log_mel",
        "Audio features: log_mel (mel spectrogram), ast (the AST encoder's fbank) or raw "
        "(the window's samples).",
        choices=AUDIO_FEATURES,
    )
    window_end_s: float = setting(
        0.0, "Audio window end after the frame, seconds (1/60 = 0.016667 is ManiWAV's)."
    )
    samples: int = setting(8, "Observations compared per episode.")
    replay: ReplayConfig = field(default_factory=ReplayConfig)
    full_size: bool = setting(
        False,
        "Feed full-size frames (the builder crops and resizes them) instead of frames "
        "decoded through the export's crop and resize.",
    )
    seed: int = setting(0, "Seed of block sizes and jitter.")

    def __post_init__(self) -> None:
        if self.samples < 1:
            raise ConfigError(f"samples must be >= 1, got {self.samples}")
