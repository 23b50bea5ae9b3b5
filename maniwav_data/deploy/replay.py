"""Replay a recorded episode as live streams through an :class:`ObservationBuilder`.

The streams arrive as on a robot: audio in blocks of random sizes, each stamped with its
first sample's time and delivered when its last sample has been captured; frames
delivered a camera latency after their capture; poses and gripper widths at the frames'
times; every delivery late by a random arrival jitter (each stream keeps its own order,
as a queue would). Observations are taken as soon as the builder says a sampled anchor
is ready. Used by ``maniwav check-deploy`` and the parity tests.
"""

from __future__ import annotations

import heapq
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from maniwav_data.config.deploy import ReplayConfig

from .builder import ObservationBuilder


@dataclass(frozen=True)
class EpisodeStreams:
    """One episode's streams on one clock.

    Attributes:
        frame_time_s: ``(n,)`` capture time of each frame.
        frames: the ``n`` frames in order (arrays or PyAV frames), any iterable.
        poses: ``(n, 6)`` end-effector pose at each frame.
        gripper_m: ``(n,)`` gripper width at each frame.
        audio: ``(m, C) float32`` samples; sample 0 captured at ``audio_t0_s``.
        audio_t0_s: capture time of ``audio[0]``.
        sample_rate_hz: audio rate.
    """

    frame_time_s: np.ndarray
    frames: Iterable[Any]
    poses: np.ndarray
    gripper_m: np.ndarray
    audio: np.ndarray
    audio_t0_s: float
    sample_rate_hz: int


def _stream_events(
    kind: int, nominal: Iterator[tuple[float, Any]], jitter_s: float, rng: np.random.Generator
) -> Iterator[tuple[float, int, int, Any]]:
    last = -np.inf
    for seq, (t, payload) in enumerate(nominal):
        last = max(last, t + float(rng.uniform(0.0, jitter_s)))
        yield last, kind, seq, payload


def replay(
    builder: ObservationBuilder,
    streams: EpisodeStreams,
    anchors: Iterable[int],
    rng: np.random.Generator,
    config: ReplayConfig | None = None,
) -> Iterator[tuple[int, dict[str, torch.Tensor]]]:
    """Feed ``streams`` to ``builder`` (after :meth:`~ObservationBuilder.reset`) and yield
    ``(anchor, observation)`` for each episode frame in ``anchors`` (ascending), taken
    at that frame's capture time as soon as every stream has delivered what it needs."""
    config = config or ReplayConfig()
    rate = streams.sample_rate_hz
    times = np.asarray(streams.frame_time_s, np.float64)
    cam = builder.latency.camera_latency_s

    def frames() -> Iterator[tuple[float, Any]]:
        for k, image in enumerate(streams.frames):
            t = float(times[k])
            yield t + config.camera_delivery_s, (t + cam, image)

    def blocks() -> Iterator[tuple[float, Any]]:
        pos, n = 0, len(streams.audio)
        while pos < n:
            size = int(rng.integers(config.min_block_samples, config.max_block_samples + 1))
            end = min(n, pos + size)
            t_first = streams.audio_t0_s + pos / rate
            yield streams.audio_t0_s + end / rate, (t_first, streams.audio[pos:end])
            pos = end

    def poses() -> Iterator[tuple[float, Any]]:
        for k, t in enumerate(times.tolist()):
            yield t, (t, streams.poses[k], float(streams.gripper_m[k]))

    builder.reset()
    pending = sorted(set(int(a) for a in anchors))
    events = heapq.merge(
        _stream_events(0, frames(), config.jitter_s, rng),
        _stream_events(1, blocks(), config.jitter_s, rng),
        _stream_events(2, poses(), config.jitter_s, rng),
    )
    for _, kind, _, payload in events:
        if kind == 0:
            builder.add_frame(*payload)
        elif kind == 1:
            builder.add_audio(*payload)
        else:
            builder.add_pose(payload[0], payload[1])
            builder.add_gripper(payload[0], payload[2])
            continue  # poses at a frame's time never complete an observation by themselves
        while pending:
            ready = builder.ready_time_s()
            t_anchor = float(times[pending[0]])
            if ready is None or ready < t_anchor:
                break
            yield pending[0], builder.observation(t_anchor)
            pending.pop(0)
    if pending:
        # the episode ended before these anchors' windows were complete: say which stream
        builder.observation(float(times[pending[0]]))


def max_differences(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> dict[str, float]:
    """``{key: max |a - b|}`` over the keys of ``a`` (inf where shapes differ)."""
    out = {}
    for key, x in a.items():
        y = b.get(key)
        if y is None or tuple(y.shape) != tuple(x.shape):
            out[key] = float("inf")
        else:
            out[key] = float((x.double() - y.double()).abs().max()) if x.numel() else 0.0
    return out


def export_streams(reader: Any, episode: int) -> EpisodeStreams:
    """Episode ``episode`` of an export as streams: the frames, audio, poses and gripper
    widths training reads (an :class:`~maniwav_data.torch.store.ExportReader`), on the
    recording's clock."""
    ends = reader.episode_ends
    lo, hi = (int(ends[episode - 1]) if episode else 0), int(ends[episode])
    a_ends = reader.audio_episode_ends
    a_lo, a_hi = (int(a_ends[episode - 1]) if episode else 0), int(a_ends[episode])
    ep = reader.info["episodes"][episode]
    rate = reader.sample_rate_hz
    pose = np.concatenate(
        [reader.rows("robot0_eef_pos"), reader.rows("robot0_eef_rot_axis_angle")], axis=1
    )
    audio = np.stack([reader.audio(n, a_lo, a_hi) for n in reader.channel_names], axis=1)

    def frames() -> Iterator[np.ndarray]:
        for k in range(lo, hi):  # decoded one at a time: memory stays one frame
            yield reader.frames(np.array([k]))[0]

    return EpisodeStreams(
        frame_time_s=np.asarray(reader.rows("frame_time_s"), np.float64)[lo:hi],
        frames=frames(),
        poses=pose[lo:hi],
        gripper_m=reader.rows("robot0_gripper_width").reshape(-1)[lo:hi],
        audio=audio,
        audio_t0_s=float(ep["audio_start_s"]) + int(ep["audio_start_sample"]) / rate,
        sample_rate_hz=rate,
    )
