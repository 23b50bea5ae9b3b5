"""``--by imu-still``: episode boundaries where the gripper is held still.

A demonstrator who pauses between demos holds the gripper still; the GoPro's IMU shows it
as a gyro near zero and an accelerometer reading only gravity. A sample is *still* when,
over a centred window of ``window_s``, the mean gyro magnitude is below ``gyro_rad_s`` and
the accelerometer magnitude stays within ``accel_m_s2`` of its window mean (thresholds in
physical units, so they do not depend on the camera or its sample rate). Still intervals
of at least ``min_still_s`` are boundaries; the motion between two of them (and before the
first and after the last) is an episode. The window is centred, so it widens a transition
symmetrically and does not shift the boundaries.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import uniform_filter1d

from maniwav_data.config.split import StillConfig
from maniwav_data.errors import ConfigError
from maniwav_data.store.workspace import Recording, Workspace

from .common import Candidate, Dropped, Proposal, frames_for_times


def still_mask(
    time_s: np.ndarray, gyro: np.ndarray, accel: np.ndarray | None, config: StillConfig
) -> np.ndarray:
    """``(n,) bool``: which IMU samples are still.

    Args:
        time_s: ``(n,)`` sample times; gyro ``(n, 3)`` rad/s; accel ``(m, 3)`` m/s^2 (its own
            times are assumed to be the gyro's when ``m == n``, else it is interpolated).
    """
    if len(time_s) < 2:
        return np.zeros(len(time_s), bool)
    rate = (len(time_s) - 1) / max(float(time_s[-1] - time_s[0]), 1e-9)
    win = max(1, round(config.window_s * rate))
    gyro_mag = np.linalg.norm(np.asarray(gyro, np.float64), axis=1)
    still = uniform_filter1d(gyro_mag, win, mode="nearest") < config.gyro_rad_s
    if accel is not None and len(accel):
        acc_mag = np.linalg.norm(np.asarray(accel, np.float64), axis=1)
        mean = uniform_filter1d(acc_mag, win, mode="nearest")
        dev = uniform_filter1d(np.abs(acc_mag - mean), win, mode="nearest")
        still &= dev < config.accel_m_s2
    return still


def still_intervals(
    time_s: np.ndarray, still: np.ndarray, config: StillConfig
) -> list[tuple[float, float]]:
    """``[(start_s, end_s)]`` of still runs lasting at least ``min_still_s``."""
    padded = np.concatenate([[False], still, [False]])
    edges = np.diff(padded.astype(np.int8))
    out = []
    dt = float(np.median(np.diff(time_s))) if len(time_s) > 1 else 0.0
    for a, b in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True):
        start = float(time_s[a])
        end = float(time_s[b - 1]) + dt
        if end - start >= config.min_still_s:
            out.append((start, end))
    return out


def episode_spans(
    intervals: list[tuple[float, float]], start_s: float, end_s: float
) -> list[tuple[float, float]]:
    """The moving spans of ``[start_s, end_s)`` between still intervals."""
    spans = []
    t = start_s
    for a, b in sorted(intervals):
        if a > t:
            spans.append((t, a))
        t = max(t, b)
    if end_s > t:
        spans.append((t, end_s))
    return spans


def propose(ws: Workspace, recordings: list[Recording], config: StillConfig) -> Proposal:
    """Candidates between still intervals of each recording's IMU.

    Recordings without GYRO telemetry are dropped with that reason.

    Raises:
        ConfigError: on non-positive thresholds.
    """
    if min(config.min_still_s, config.gyro_rad_s, config.accel_m_s2, config.window_s) <= 0:
        raise ConfigError("imu-still thresholds must be positive")
    out = Proposal()
    for rec in recordings:
        imu = ws.imu(rec.recording_id)
        if "GYRO" not in imu or len(imu["GYRO"][0]) < 2:
            out.dropped.append(Dropped(rec.recording_id, None, None, "no GYRO telemetry"))
            continue
        t, gyro = imu["GYRO"]
        accel = None
        if "ACCL" in imu and len(imu["ACCL"][0]):
            ta, va = imu["ACCL"]
            accel = (
                va
                if len(ta) == len(t)
                else np.stack([np.interp(t, ta, va[:, j]) for j in range(3)], 1)
            )
        still = still_mask(t, gyro, accel, config)
        intervals = still_intervals(t, still, config)
        times = ws.frame_times_s(rec.recording_id)
        end = float(times[-1]) + float(1 / rec.frame_rate)
        for a, b in episode_spans(intervals, float(times[0]), end):
            f0, f1 = frames_for_times(times, a, b)
            out.candidates.append(
                Candidate(rec.recording_id, f0, f1, label=f"moving {a:.2f}-{b:.2f} s")
            )
    return out
