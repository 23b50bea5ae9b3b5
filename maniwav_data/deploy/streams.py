"""Bounded ring buffers of the live streams an observation is built from, and their errors.

Each buffer has a fixed capacity chosen at construction (memory is flat however long the
streams run) and checks what it is fed: frames and audio blocks must come in time order,
without gaps, at the training rate. A problem is raised once as a :class:`StreamError`
naming the stream; no buffer ever stands zeros in for samples it did not receive.
"""

from __future__ import annotations

import numpy as np

from maniwav_data.errors import ManiwavError


class StreamError(ManiwavError):
    """A live stream cannot give the observation training would have seen."""

    exit_code = 8


class StreamLateError(StreamError):
    """A stream has not yet delivered what the observation needs (or never started)."""


class StreamGapError(StreamError):
    """A stream skipped data (dropped frames, a lost audio block), or data is out of order
    or no longer held."""


class StreamRateError(StreamError):
    """A stream runs at another rate than the training data."""


class FrameRing:
    """The last ``capacity`` frames, by frame index.

    A frame's index is the previous frame's plus the frame periods between them, rounded
    (``round((t - t_prev) * fps)``): the training sampler's steps are frame indices, so a
    dropped frame leaves its index empty rather than shifting the later ones.
    """

    def __init__(self, capacity: int, shape: tuple[int, int, int], fps: float) -> None:
        self.capacity = int(capacity)
        self.fps = float(fps)
        self.images = np.zeros((self.capacity, *shape), np.uint8)
        self.times = np.zeros(self.capacity, np.float64)
        self.index = np.full(self.capacity, -1, np.int64)
        self.t0: float | None = None
        self.newest = -1
        self._intervals: list[float] = []

    def add(self, t_s: float, image: np.ndarray) -> int:
        """Store a frame captured at ``t_s``; returns its index.

        Raises:
            StreamGapError: the frame is older than the newest one (out of order).
            StreamRateError: two frames fall in one training frame period, or the recent
                frame intervals say another rate.
        """
        if self.t0 is None:
            self.t0 = t_s
        k = 0
        if self.newest >= 0:
            last_t = float(self.times[self.newest % self.capacity])
            # counted from the previous frame, not from the first: a camera clock some ppm
            # off the training's rate would otherwise drift into a wrong index within
            # minutes (100 ppm: half a frame after 80 s)
            k = self.newest + round((t_s - last_t) * self.fps)
            if t_s <= last_t:
                raise StreamGapError(
                    f"camera frame at {t_s:.4f} s is not after the previous one at {last_t:.4f} s "
                    "(frames out of order)"
                )
            if k <= self.newest:
                raise StreamRateError(
                    f"camera frames {1e3 * (t_s - last_t):.1f} ms apart: faster than the "
                    f"training data's {self.fps:.3f} fps"
                )
            # raw intervals: a dropped frame is one long interval, which the median
            # ignores, while a camera at half the rate makes every interval long
            self._intervals.append(t_s - last_t)
            del self._intervals[:-32]
            if len(self._intervals) >= 8:
                measured = 1.0 / float(np.median(self._intervals))
                if abs(measured / self.fps - 1.0) > 0.05:
                    raise StreamRateError(
                        f"camera runs at {measured:.2f} fps but the training data is at "
                        f"{self.fps:.3f} fps"
                    )
        slot = k % self.capacity
        self.images[slot] = image
        self.times[slot] = t_s
        self.index[slot] = k
        self.newest = k
        return k

    def has(self, k: int) -> bool:
        return k >= 0 and int(self.index[k % self.capacity]) == k

    def time(self, k: int) -> float:
        return float(self.times[k % self.capacity])

    def latest_at(self, t_s: float) -> int | None:
        """Index of the newest held frame captured at or before ``t_s`` (None: none)."""
        for k in range(self.newest, max(-1, self.newest - self.capacity), -1):
            if self.has(k) and self.time(k) <= t_s:
                return k
        return None

    def take(self, steps: np.ndarray) -> np.ndarray:
        """``(len(steps), S, S, 3) uint8`` copies of the frames ``steps``.

        Raises:
            StreamGapError: a step's frame was dropped or is no longer held.
        """
        for k in steps.tolist():
            if not self.has(int(k)):
                held = "no longer held" if k <= self.newest - self.capacity else "was dropped"
                raise StreamGapError(
                    f"camera frame {k} (of the episode) is needed for the observation but {held}"
                )
        return self.images[np.asarray(steps, np.int64) % self.capacity]


class AudioRing:
    """The last ``capacity`` samples of an audio stream, by sample index since its first.

    Sample ``i`` of the stream is at ``t_0 + i / rate`` (``t_0``: the first block's first
    sample; with ``clock="earliest"``, the earliest start any block's stamp implies, for
    stamps taken a varying delay after capture), moved to follow the stamps when they
    drift more than ``follow_s`` from it (a device clock some ppm off). Every later block's
    stamp is checked against that clock: a block more than
    ``gap_tolerance_s`` late means samples were lost, and a clock that drifts away
    by more than ``rate_tolerance`` means another sample rate.
    """

    def __init__(
        self,
        capacity: int,
        channels: int,
        sample_rate_hz: int,
        gap_tolerance_s: float,
        rate_tolerance: float = 0.03,
        clock: str = "first",
        follow_s: float = 0.001,
    ) -> None:
        if clock not in ("first", "earliest"):
            raise ValueError(f"clock must be 'first' or 'earliest', got {clock!r}")
        self.clock = clock
        self.follow_s = float(follow_s)
        self.capacity = int(capacity)
        self.channels = int(channels)
        self.rate = int(sample_rate_hz)
        self.gap_tolerance_s = float(gap_tolerance_s)
        self.rate_tolerance = float(rate_tolerance)
        self.buffer = np.zeros((self.capacity, self.channels), np.float32)
        self.t0: float | None = None
        self.received = 0
        self._drifts: list[float] = []
        self._last: tuple[float, int] | None = None
        self._t_first = 0.0

    def add(self, t_first_sample_s: float, samples: np.ndarray) -> None:
        """Append a block ``(n,)`` or ``(n, channels_in)`` whose first sample was captured at
        ``t_first_sample_s``.

        Raises:
            StreamRateError: the stamps say another sample rate.
            StreamGapError: samples were lost before this block, or it overlaps the last.
        """
        block = np.asarray(samples, np.float32)
        if block.ndim == 1:
            block = block[:, None]
        if block.ndim != 2 or block.shape[1] < self.channels:
            raise StreamRateError(
                f"audio block of shape {block.shape}: the observation needs {self.channels} "
                "channel(s), samples along the first axis"
            )
        if self.t0 is None:
            self.t0 = self._t_first = float(t_first_sample_s)
        else:
            elapsed = float(t_first_sample_s) - self.t0
            # the rate the stream ran at up to the previous block (this block's own stamp
            # left out, so that a gap before it does not read as a slow clock)
            # (from the first stamp: the clock itself may have moved to follow the stamps)
            if self._last is not None and self._last[0] - self._t_first >= 0.25:
                measured = self._last[1] / (self._last[0] - self._t_first)
                if abs(measured / self.rate - 1.0) > self.rate_tolerance:
                    raise StreamRateError(
                        f"audio arrives at about {measured:.0f} Hz but the training data is "
                        f"at {self.rate} Hz"
                    )
            drift = elapsed - self.received / self.rate
            # the stamps' jitter is taken out by comparing with the recent drifts' median:
            # lost samples make the drift jump
            baseline = float(np.median(self._drifts)) if self._drifts else 0.0
            if drift - baseline > self.gap_tolerance_s:
                raise StreamGapError(
                    f"audio has a gap: the block at {t_first_sample_s:.4f} s starts "
                    f"{1e3 * (drift - baseline):.1f} ms after the previous block's end "
                    "(samples lost)"
                )
            if drift - baseline < -self.gap_tolerance_s:
                raise StreamGapError(
                    f"audio block at {t_first_sample_s:.4f} s overlaps the previous one by "
                    f"{-1e3 * (drift - baseline):.1f} ms (blocks out of order or stamped on "
                    "another clock)"
                )
            if self.clock == "earliest" and drift < 0:
                # stamps taken after capture (a callback's time.time()) are late by a
                # varying delay: the earliest stamp-implied start is the best clock
                self._shift(drift)
                drift = 0.0
            self._drifts.append(drift)
            del self._drifts[:-8]
            # the device's sample clock and the stamps' clock differ by some ppm: follow
            # the stamps once they have moved more than follow_s (exact stamps on an exact
            # clock never move it, so the sample-count clock is kept bit for bit)
            if len(self._drifts) == 8:
                moved = (
                    min(self._drifts)
                    if self.clock == "earliest"
                    else float(np.median(self._drifts))
                )
                if abs(moved) > self.follow_s:
                    self._shift(moved)
        self._last = (float(t_first_sample_s), self.received)
        n = len(block)
        if n > self.capacity:
            block, skipped = block[-self.capacity :], n - self.capacity
        else:
            skipped = 0
        start = (self.received + skipped) % self.capacity
        first = min(len(block), self.capacity - start)
        self.buffer[start : start + first] = block[:first, : self.channels]
        self.buffer[: len(block) - first] = block[first:, : self.channels]
        self.received += n

    def _shift(self, seconds: float) -> None:
        """Move the clock: sample ``i`` is now at ``t_0 + seconds + i / rate``."""
        assert self.t0 is not None
        self.t0 += seconds
        self._drifts = [d - seconds for d in self._drifts]

    def time_of(self, sample: int) -> float:
        assert self.t0 is not None
        return self.t0 + sample / self.rate

    def read(self, channel: int, lo: int, hi: int) -> np.ndarray:
        """``(hi - lo,) float32`` samples ``[lo, hi)`` of ``channel``.

        Raises:
            StreamLateError: samples not received yet.
            StreamGapError: samples before the stream's start or no longer held.
        """
        if hi <= lo:
            return np.zeros(0, np.float32)
        if hi > self.received:
            raise StreamLateError(
                f"audio is late: the window needs samples up to {self.time_of(hi):.4f} s, "
                f"received up to {self.time_of(self.received):.4f} s"
            )
        if lo < 0:
            raise StreamGapError(
                f"audio stream started at {self.time_of(0):.4f} s, after the start of the "
                f"window at {self.time_of(lo):.4f} s (start the microphone before the episode)"
            )
        if lo < self.received - self.capacity:
            raise StreamGapError(
                f"audio at {self.time_of(lo):.4f} s is no longer held (the buffer keeps "
                f"{self.capacity / self.rate:.1f} s)"
            )
        idx = np.arange(lo, hi) % self.capacity
        return self.buffer[idx, channel]


class SeriesRing:
    """The last ``capacity`` samples of a low-rate series (robot poses, gripper widths),
    read at any time by interpolation between the two samples around it."""

    def __init__(self, name: str, capacity: int, width: int, max_gap_s: float) -> None:
        self.name = name
        self.capacity = int(capacity)
        self.values = np.zeros((self.capacity, width), np.float64)
        self.times = np.zeros(self.capacity, np.float64)
        self.count = 0
        self.max_gap_s = float(max_gap_s)

    def add(self, t_s: float, value: np.ndarray) -> None:
        v = np.asarray(value, np.float64).reshape(-1)
        if v.shape != (self.values.shape[1],):
            raise StreamRateError(
                f"{self.name} has {v.shape[0]} values, expected {self.values.shape[1]}"
            )
        if self.count and t_s <= self.times[(self.count - 1) % self.capacity]:
            raise StreamGapError(
                f"{self.name} sample at {t_s:.4f} s is not after the previous one (out of order)"
            )
        slot = self.count % self.capacity
        self.times[slot] = t_s
        self.values[slot] = v
        self.count += 1

    def newest_time(self) -> float:
        """Time of the newest sample (-inf: none yet)."""
        return float(self.times[(self.count - 1) % self.capacity]) if self.count else -np.inf

    def ordered(self) -> tuple[np.ndarray, np.ndarray]:
        n = min(self.count, self.capacity)
        order = (np.arange(self.count - n, self.count)) % self.capacity
        return self.times[order], self.values[order]

    def around(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For each time: the samples before and after it and the weight of the later one
        (``(k, width)``, ``(k, width)``, ``(k,)``; weight 0 where a sample is at the time).

        Raises:
            StreamLateError: a time after the newest sample (no extrapolation).
            StreamGapError: a time before the oldest held sample, or between two samples
                further apart than ``max_gap_s``.
        """
        times, values = self.ordered()
        if not len(times):
            raise StreamLateError(f"no {self.name} received yet")
        t = np.asarray(t_s, np.float64)
        if t.max() > times[-1]:
            raise StreamLateError(
                f"{self.name} is late: needed at {t.max():.4f} s, newest at {times[-1]:.4f} s"
            )
        if t.min() < times[0]:
            raise StreamGapError(
                f"{self.name} at {t.min():.4f} s is no longer held (oldest {times[0]:.4f} s)"
            )
        hi = np.searchsorted(times, t, side="left")
        exact = times[hi] == t
        lo = np.where(exact, hi, hi - 1)
        span = times[hi] - times[lo]
        if np.any(span > self.max_gap_s):
            raise StreamGapError(
                f"{self.name} has a gap of {1e3 * float(span.max()):.0f} ms around the "
                "observation time"
            )
        w = np.where(exact, 0.0, (t - times[lo]) / np.where(span > 0, span, 1.0))
        return values[lo], values[hi], w
