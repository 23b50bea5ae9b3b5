"""The settings of ``maniwav ingest`` (:class:`IngestConfig`).

A field the command line sets is declared with :func:`~maniwav_data.config.setting` and
carries its help there; the docstring describes the others."""

from __future__ import annotations

from dataclasses import dataclass

from . import setting


@dataclass(frozen=True)
class IngestConfig:
    """Options of one ingest.

    Attributes:
        audio_chunk_samples: zarr chunk length of the audio array (10 s at 48 kHz), the
            unit later stages read.
        read_imu: extract GPMF telemetry when the file has it.
    """

    audio_chunk_samples: int = 480_000
    read_imu: bool = True
    force: bool = setting(False, "Re-ingest recordings even when their sources are unchanged.")
