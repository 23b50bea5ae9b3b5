"""What calibrating one recording gives: its pairs, offset, motion curve and envelope.

Its own module so that :mod:`.run` (which computes it) and :mod:`.plot` (which draws it)
both import it without importing each other.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .latency import OffsetEstimate, RejectedHit, TapPair


@dataclass(frozen=True)
class MotionTrace:
    """The motion curve over the decoded frames (for the plot)."""

    frame_index: np.ndarray  # (n,) int64
    time_s: np.ndarray  # (n,) float64
    motion: np.ndarray  # (n,) float64, NaN where the previous frame was not decoded


@dataclass(frozen=True)
class RecordingCalibration:
    """What one recording's taps say.

    Attributes:
        estimate: the recording's offset, or None when it failed (``error`` says why).
        envelope_time_s, envelope_db: the audio envelope (for the plot), ``(n,)``.
    """

    recording_id: str
    sample_rate_hz: int
    frame_period_s: float
    pairs: tuple[TapPair, ...]
    estimate: OffsetEstimate | None
    method: str
    motion: MotionTrace
    envelope_time_s: np.ndarray
    envelope_db: np.ndarray
    error: str | None = None
    runner_up_offset_s: float | None = None
    channel: int = 0
    channel_note: str = ""
    rejected: tuple[RejectedHit, ...] = ()
    threshold_db: np.ndarray | None = None
    warning: str = ""

    @property
    def dropped(self) -> dict[str, int]:
        """Why events were dropped: ``{reason: count}`` over the events that are not used
        and the hits that were not events (sustained sounds)."""
        out: dict[str, int] = {}
        for p in self.pairs:
            if not p.used:
                key = p.reason.split(":")[0] or "not used"
                out[key] = out.get(key, 0) + 1
        for h in self.rejected:
            key = h.reason.split(":")[0]
            out[key] = out.get(key, 0) + 1
        return out
