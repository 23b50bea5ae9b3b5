"""The settings of ``maniwav export`` (:class:`ExportConfig`), grouped per format.

The defaults are what UMI/ManiWAV training code expects; docs/export.md gives the measured
trade of each (codec speed and PSNR, decoding threads, deblocking).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from maniwav_data.errors import ConfigError

from . import setting

FORMATS = ("umi-zarr", "lerobot", "mcap", "parquet")
SHARDED_FORMATS = ("umi-zarr", "lerobot")
"""Formats that can be written as parallel episode shards (``maniwav_data.export.sharded``)."""
CAMERA_CODECS = ("jpeg", "jpegxl")
MCAP_VIDEO = ("jpeg", "h264")
DEFAULT_OUTPUTS = {
    "umi-zarr": "export/dataset.zarr.zip",
    "lerobot": "export/lerobot",
    "mcap": "export/mcap",
    "parquet": "export/tables",
}
"""Where each format is written in the workspace when no output is given."""
SKIP_LOOP_FILTER_MIN_REDUCTION = 4
"""The smallest centre-square-to-image-size ratio at which the automatic default skips the
decoder's deblocking: its error drifts until the next keyframe, and only a strong area
reduction averages it away (docs/export.md)."""


def _in_range(name: str, value: int, low: int, high: int | None = None) -> None:
    if value < low or (high is not None and value > high):
        bound = f"in {low}..{high}" if high is not None else f">= {low}"
        raise ConfigError(f"{name} must be {bound}, got {value}")


@dataclass(frozen=True)
class UmiZarrConfig:
    """The ``camera0_rgb`` images of a UMI/ManiWAV zarr. Both codecs open in UMI's and
    ManiWAV's readers (their ``register_codecs`` registers both ids); JPEG is the default
    because every training epoch decodes each frame again."""

    camera_codec: str = setting(
        "jpeg",
        "Image codec of umi-zarr's camera0_rgb: 'jpeg' (imagecodecs_jpeg 4:4:4; cheaper to "
        "encode and to decode in training, slightly lower PSNR) or 'jpegxl' (level 99, "
        "UMI's own codec). UMI's and ManiWAV's readers open both.",
        choices=CAMERA_CODECS,
    )
    camera_jpeg_quality: int = setting(97, "JPEG quality 1-100 of camera0_rgb (umi-zarr, jpeg).")
    jpegxl_level: int = setting(99, "JPEG XL level of camera0_rgb (99 as UMI, lossy).")
    jpegxl_effort: int = setting(2, "JPEG XL encoder effort 1-9 of camera0_rgb (umi-zarr, jpegxl).")

    def check(self) -> None:
        """Raise :class:`ConfigError` for values out of range."""
        if self.camera_codec not in CAMERA_CODECS:
            raise ConfigError(
                f"umi_zarr.camera_codec must be one of {', '.join(CAMERA_CODECS)}, "
                f"got {self.camera_codec!r}"
            )
        _in_range("umi_zarr.camera_jpeg_quality", self.camera_jpeg_quality, 1, 100)
        _in_range("umi_zarr.jpegxl_effort", self.jpegxl_effort, 1, 9)


@dataclass(frozen=True)
class McapConfig:
    """The MCAP files for Foxglove."""

    video: str = setting(
        "jpeg",
        "MCAP camera encoding: jpeg (CompressedImage) or h264.",
        choices=MCAP_VIDEO,
    )
    image_height: int = setting(480, "MCAP image height, pixels (aspect ratio kept).")
    jpeg_quality: int = setting(90, "JPEG quality 1-100 of MCAP images.")
    audio_block_samples: int = setting(2400, "Samples per foxglove.RawAudio message.")

    def check(self) -> None:
        """Raise :class:`ConfigError` for values out of range."""
        if self.video not in MCAP_VIDEO:
            raise ConfigError(f"mcap.video must be jpeg or h264, got {self.video!r}")
        _in_range("mcap.jpeg_quality", self.jpeg_quality, 1, 100)
        _in_range("mcap.audio_block_samples", self.audio_block_samples, 1)


@dataclass(frozen=True)
class LeRobotConfig:
    """The LeRobot v3.0 dataset."""

    fps: int | None = setting(
        None, "The integer fps LeRobot declares; None rounds the recording's."
    )
    crf: int = setting(18, "x264 CRF of LeRobot videos (lower is better quality).")
    gop: int = setting(4, "Keyframe interval of LeRobot videos, frames (small keeps seeks cheap).")
    x264_threads: int = setting(
        1,
        "libx264 threads of LeRobot videos; 0 lets x264 choose. One thread makes the same "
        "bytes on machines with any number of cores, and the export already runs the "
        "encoder beside the decoding threads.",
    )
    audio_in_features: bool = setting(
        False,
        "Declare audio as dtype 'audio' features (LeRobot's audio branch); off keeps "
        "meta/info.json loadable by lerobot 0.4.x.",
    )
    audio_blocks: bool = setting(
        False,
        "Also store each channel's per-frame blocks as a float32 feature "
        "observation.audio.mic_<k> (samples-per-block long), which lerobot 0.4.x loads as is.",
    )

    def check(self) -> None:
        """Raise :class:`ConfigError` for values out of range."""
        _in_range("lerobot.x264_threads", self.x264_threads, 0)
        if self.fps is not None:
            _in_range("lerobot.fps", self.fps, 1)


@dataclass(frozen=True)
class ExportConfig:
    """Tuning of an export: what every format shares, then one group per format."""

    samples_per_block: int = setting(
        800, "Samples in each per-frame audio block (umi-zarr mic_0/mic_1, parquet ranges)."
    )
    image_size: int = setting(
        224, "Side of the square centre-crop frames, pixels (umi-zarr, lerobot)."
    )
    encode_threads: int = setting(
        0, "Image encoder threads (umi-zarr camera0_rgb, mcap); 0 = one per core."
    )
    decode_threads: int = setting(
        0,
        "Decoder threads of the square frames (umi-zarr, lerobot): with decode_pieces, that "
        "many single-threaded decoders (0: one per core, at most "
        "media.frames.MAX_SEGMENT_DECODERS); otherwise one FFmpeg decoder's frame threads "
        "(0: FFmpeg chooses).",
    )
    decode_pieces: bool = setting(
        True,
        "Decode each episode's square frames in keyframe-aligned pieces at once "
        "(FrameRequest.segment_decoders): the same frames, but independent pieces keep every "
        "core busy where FFmpeg's frame threads wait on each other's reference rows.",
    )
    decode_skip_loop_filter: bool | None = setting(
        None,
        "Frame decoding of umi-zarr and lerobot: 'exact'; 'fast' skips FFmpeg's in-loop "
        "deblocking (less decoding, a small error that drifts until the next keyframe); "
        "'auto' skips it only when the source's centre square is >= "
        f"{SKIP_LOOP_FILTER_MIN_REDUCTION}x the image size, where the area resize hides it.",
    )
    batch_frames: int = setting(32, "Frames decoded and written per step (bounds memory).")
    umi_zarr: UmiZarrConfig = field(default_factory=UmiZarrConfig)
    mcap: McapConfig = field(default_factory=McapConfig)
    lerobot: LeRobotConfig = field(default_factory=LeRobotConfig)

    def check(self) -> None:
        """Raise :class:`ConfigError` for values out of range."""
        _in_range("samples_per_block", self.samples_per_block, 1)
        if not 16 <= self.image_size <= 4096 or self.image_size % 2:
            raise ConfigError(
                f"image_size must be even and in 16..4096 pixels (H.264 4:2:0), got {self.image_size}"
            )
        _in_range("batch_frames", self.batch_frames, 1)
        if self.decode_threads < 0:
            raise ConfigError(
                f"decode_threads must be >= 0 (0: automatic), got {self.decode_threads}"
            )
        self.umi_zarr.check()
        self.mcap.check()
        self.lerobot.check()

    def skips_loop_filter(self, width: int, height: int) -> bool:
        """Whether the square frames of a ``width`` x ``height`` source are decoded
        without in-loop deblocking (:attr:`decode_skip_loop_filter`)."""
        if self.decode_skip_loop_filter is not None:
            return self.decode_skip_loop_filter
        return min(width, height) >= SKIP_LOOP_FILTER_MIN_REDUCTION * self.image_size
