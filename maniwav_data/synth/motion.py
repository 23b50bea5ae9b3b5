"""The hand-held camera's motion, shared by the video (background shift) and the IMU.

The camera's orientation is ``(pitch, yaw, roll)`` = sums of sinusoids of a *motion phase*
``phi(t) = integral of e(t) dt``, where the envelope ``e`` is 0 inside the still intervals
(the spec's ``still_intervals_s`` plus the windows around taps) and rises to 1 over
:data:`RAMP_S` outside them. So inside a still interval the camera does not move at all: the
background image is frozen, the gyro reads 0 (+ noise) and the accelerometer reads gravity
(+ noise).

Body axes (documented convention of this generator): x right, y up, z backwards (out of the
lens). ``gyro = (pitch rate, yaw rate, roll rate)`` about (x, y, z); the accelerometer reads
specific force, ``R^T (0, +g, 0) + linear acceleration``, so a level camera at rest reads
``(0, +9.80665, 0)``. The background image is shifted by ``(focal * yaw, focal * pitch)`` px.
The values are stored in this order (no ``ORIN`` key is written).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from maniwav_data.synth.spec import RecordingSpec, still_intervals

RAMP_S = 0.15
GRAVITY_M_S2 = 9.80665
# Orientation amplitudes (rad) of (pitch, yaw, roll) and the angular frequencies of their two
# components (rad per second of motion phase).
_ANGLE_AMPLITUDE = np.array([0.10, 0.22, 0.08])
_ANGLE_OMEGA = 2 * np.pi * np.array([[0.45, 1.05], [0.35, 0.9], [0.6, 1.3]])
_ANGLE_WEIGHT = np.array([0.6, 0.4])
# Translation amplitude (m) and angular frequencies.
_POS_AMPLITUDE = np.array([0.04, 0.03, 0.05])
_POS_OMEGA = 2 * np.pi * np.array([0.5, 0.7, 0.4])
FOCAL_FRACTION = 0.35
"""Focal length of the background shift, as a fraction of the frame width."""


@dataclass(frozen=True, eq=False)
class CameraMotion:
    """Deterministic camera motion of one recording (see module docstring)."""

    intervals: tuple[tuple[float, float], ...]
    phases: np.ndarray  # (3, 2) angle component phases
    pos_phases: np.ndarray  # (3,)
    grid_t: np.ndarray  # fine grid for the motion phase
    grid_phi: np.ndarray

    @classmethod
    def from_spec(cls, spec: RecordingSpec) -> CameraMotion:
        rng = np.random.default_rng([spec.seed, 11])
        intervals = still_intervals(spec)
        t0 = -3.0
        t1 = spec.duration_s + 3.0
        grid = np.arange(t0, t1, 1e-3)
        e = _envelope(grid, intervals)
        phi = np.concatenate([[0.0], np.cumsum(0.5 * (e[1:] + e[:-1]) * np.diff(grid))])
        return cls(
            intervals=intervals,
            phases=rng.uniform(0, 2 * np.pi, size=(3, 2)),
            pos_phases=rng.uniform(0, 2 * np.pi, size=3),
            grid_t=grid,
            grid_phi=phi,
        )

    def envelope(self, t: np.ndarray) -> np.ndarray:
        """Motion envelope in [0, 1] at video-clock times ``t`` (0 = still)."""
        return _envelope(np.asarray(t, dtype=np.float64), self.intervals)

    def phase(self, t: np.ndarray) -> np.ndarray:
        return np.interp(np.asarray(t, dtype=np.float64), self.grid_t, self.grid_phi)

    def angles(self, t: np.ndarray) -> np.ndarray:
        """(n, 3) ``(pitch, yaw, roll)`` in rad at times ``t``."""
        phi = self.phase(t)[:, None, None]
        s = np.sin(_ANGLE_OMEGA[None] * phi + self.phases[None])
        return _ANGLE_AMPLITUDE * (s * _ANGLE_WEIGHT).sum(axis=2)

    def angular_rate(self, t: np.ndarray) -> np.ndarray:
        """(n, 3) time derivative of :meth:`angles` in rad/s."""
        t = np.asarray(t, dtype=np.float64)
        phi = self.phase(t)[:, None, None]
        c = _ANGLE_OMEGA[None] * np.cos(_ANGLE_OMEGA[None] * phi + self.phases[None])
        return _ANGLE_AMPLITUDE * (c * _ANGLE_WEIGHT).sum(axis=2) * self.envelope(t)[:, None]

    def position(self, t: np.ndarray) -> np.ndarray:
        """(n, 3) camera translation in metres."""
        phi = self.phase(t)[:, None]
        return _POS_AMPLITUDE * np.sin(_POS_OMEGA * phi + self.pos_phases)

    def image_shift_px(self, t: np.ndarray, width: int) -> np.ndarray:
        """(n, 2) background shift ``(dx, dy)`` in pixels, rounded to even integers."""
        ang = self.angles(t)
        focal = FOCAL_FRACTION * width
        shift = np.stack([focal * ang[:, 1], focal * ang[:, 0]], axis=1)
        return (2 * np.round(shift / 2)).astype(np.int64)

    def imu(self, t: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Ideal ``(accl (n,3) m/s^2, gyro (n,3) rad/s)`` at times ``t`` plus sensor noise."""
        t = np.asarray(t, dtype=np.float64)
        gyro = self.angular_rate(t)
        ang = self.angles(t)
        # Linear acceleration: second derivative of the position, by central differences.
        h = 1e-3
        pos_m, pos_0, pos_p = self.position(t - h), self.position(t), self.position(t + h)
        lin = (pos_p - 2 * pos_0 + pos_m) / (h * h)
        g_body = _gravity_in_body(ang)
        accl = g_body + lin
        gyro = gyro + rng.normal(0.0, 0.002, size=gyro.shape)
        accl = accl + rng.normal(0.0, 0.02, size=accl.shape)
        return accl, gyro


def max_image_shift_px(width: int) -> tuple[int, int]:
    """Bound on ``|dx|, |dy|`` of :meth:`CameraMotion.image_shift_px` at frame ``width``."""
    focal = FOCAL_FRACTION * width
    return (int(focal * _ANGLE_AMPLITUDE[1]) + 2, int(focal * _ANGLE_AMPLITUDE[0]) + 2)


def _envelope(t: np.ndarray, intervals: tuple[tuple[float, float], ...]) -> np.ndarray:
    e = np.ones_like(t, dtype=np.float64)
    for a, b in intervals:
        d = np.maximum(a - t, t - b)  # > 0 outside, <= 0 inside
        g = np.where(
            d <= 0, 0.0, np.where(d >= RAMP_S, 1.0, 0.5 - 0.5 * np.cos(np.pi * d / RAMP_S))
        )
        e *= g
    return e


def _gravity_in_body(ang: np.ndarray) -> np.ndarray:
    """Specific force of gravity ``R^T (0, g, 0)`` for orientations ``(pitch, yaw, roll)``."""
    p, y, r = ang[:, 0], ang[:, 1], ang[:, 2]
    # R = Ry(yaw) @ Rx(pitch) @ Rz(roll); R^T e_y is the second row of R.
    cp, sp, cy, sy, cr, sr = np.cos(p), np.sin(p), np.cos(y), np.sin(y), np.cos(r), np.sin(r)
    del cy, sy  # a rotation about the vertical axis does not change the gravity reading
    row_y = np.stack([cp * sr, cp * cr, -sp], axis=1)
    return GRAVITY_M_S2 * row_y
