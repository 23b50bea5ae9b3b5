"""Shared by the export tests: a generated, ingested and split workspace with known content.

The recording is written by :mod:`maniwav_data.synth` (59.94 fps, PCM audio so samples are
exact, an audio start offset, a known audio latency and taps whose onset sample and contact
frame are known); poses are drawn from a seeded generator and written with the episodes,
so every test can compare what an export wrote against what the generator and the plan put
in, not against the exporter's own arithmetic.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import av
import numpy as np

from maniwav_data import Workspace, ingest
from maniwav_data.export import ExportConfig, ExportPlan, ExportRequest, build_plan
from maniwav_data.store.episodes import Episode, EpisodePoses, write_episodes
from maniwav_data.synth import RecordingSpec, RecordingTruth, Tap, expected_frame, write_recording

LATENCY_S = 0.05
SPEC = RecordingSpec(
    duration_s=4.0,
    width=320,
    height=240,
    audio_codec="pcm_s16le",
    audio_offset_s=0.0125,
    audio_latency_s=LATENCY_S,
    taps=(Tap(1.2, 0.6), Tap(2.8, 0.6)),
    seed=3,
)
EPISODE_FRAMES = ((6, 110), (120, 232))


@dataclass(frozen=True)
class Generated:
    """A workspace and everything known about its content."""

    root: Path
    truth: RecordingTruth
    episodes: tuple[Episode, ...]
    poses: dict[str, EpisodePoses]

    @property
    def recording_id(self) -> str:
        return self.episodes[0].recording_id


def make_workspace(
    folder: Path,
    spec: RecordingSpec = SPEC,
    frames: tuple[tuple[int, int], ...] = EPISODE_FRAMES,
    with_poses: bool = True,
    task: str = "tap the mic",
) -> Generated:
    """Generate one recording, ingest it and write its episodes (and poses)."""
    truth = write_recording(folder / "src" / "GX010001.MP4", spec)
    summary = ingest([folder / "src"], folder / "ws", workers=1)
    assert not summary.failed, summary.failed
    ws = Workspace.open(folder / "ws")
    rec = ws.recordings()[0]
    times = ws.frame_times_s(rec.recording_id)
    frame_s = float(1 / rec.frame_rate)
    rng = np.random.default_rng(7)
    episodes, poses = [], []
    for i, (a, b) in enumerate(frames):
        episode_id = f"{rec.recording_id}-e{i:03d}"
        start_s, end_s = float(times[a]), float(times[b - 1]) + frame_s
        episodes.append(
            Episode(
                episode_id=episode_id,
                episode_index=i,
                recording_id=rec.recording_id,
                start_s=start_s,
                end_s=end_s,
                start_frame=a,
                stop_frame=b,
                audio_start_sample=int(ws.sample_index(rec.recording_id, start_s)),
                audio_stop_sample=int(ws.sample_index(rec.recording_id, end_s)),
                source="file",
                task=task,
                has_poses=with_poses,
            )
        )
        n = b - a
        offset = np.array([0.1 * i, 0.2, 0.3, 0.0, 0.1, 0.2])
        pose = np.cumsum(rng.normal(0, 0.01, (n, 6)), axis=0) + offset
        poses.append(
            EpisodePoses(
                episode_id=episode_id,
                frame_index=np.arange(a, b),
                time_s=times[a:b],
                pose=pose,
                gripper_width_m=rng.uniform(0.01, 0.08, n),
                demo_start_pose=pose[0],
                demo_end_pose=pose[-1],
            )
        )
    write_episodes(ws.location, episodes, poses if with_poses else None)
    return Generated(
        folder / "ws",
        truth,
        tuple(episodes),
        {p.episode_id: p for p in poses} if with_poses else {},
    )


def plan_of(
    root: Path,
    fmt: str,
    out: Path | None = None,
    *,
    episodes: list[str] | None = None,
    latency: float | str | Path | None = None,
    options: ExportConfig | None = None,
) -> ExportPlan:
    """The export plan of the workspace at ``root``, opened here as a stage entry would."""
    request = ExportRequest(
        fmt,
        out,
        episodes=tuple(episodes) if episodes else None,
        latency=latency,
        options=options or ExportConfig(),
    )
    return build_plan(Workspace.open(root), request)


def expected_starts(gen: Generated, episode: Episode, latency_s: float = LATENCY_S) -> np.ndarray:
    """Block starts from the generator's frame times and audio start (the documented rule)."""
    t = gen.truth.frame_time_s[episode.start_frame : episode.stop_frame]
    rate = gen.truth.audio_rate_hz
    return np.round((t + latency_s - gen.truth.audio_start_s) * rate).astype(np.int64)


def truth_audio(gen: Generated, start: int, stop: int) -> np.ndarray:
    """``(stop - start, channels)`` of the PCM the generator encoded, zero outside."""
    clean = gen.truth.audio_clean
    out = np.zeros((stop - start, clean.shape[1]), np.float32)
    lo, hi = max(0, start), min(len(clean), stop)
    if hi > lo:
        out[lo - start : hi - start] = clean[lo:hi]
    return out


def reference_square(spec: RecordingSpec, index: int, size: int = 224) -> np.ndarray:
    """The generator's frame ``index``, centre-cropped square and area-resized."""
    rgb = expected_frame(spec, index)
    h, w, _ = rgb.shape
    s = min(h, w)
    crop = np.ascontiguousarray(
        rgb[(h - s) // 2 : (h - s) // 2 + s, (w - s) // 2 : (w - s) // 2 + s]
    )
    frame = av.VideoFrame.from_ndarray(crop, format="rgb24")
    return np.asarray(frame.reformat(width=size, height=size, interpolation="AREA").to_ndarray())


def reference_resized(spec: RecordingSpec, index: int, width: int, height: int) -> np.ndarray:
    """The generator's full frame ``index`` area-resized to ``width x height``."""
    frame = av.VideoFrame.from_ndarray(expected_frame(spec, index), format="rgb24")
    return np.asarray(frame.reformat(width=width, height=height, interpolation="AREA").to_ndarray())


def psnr_db(a: np.ndarray, b: np.ndarray) -> float:
    mse = float(np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2))
    return float("inf") if mse == 0 else 10 * np.log10(255.0**2 / mse)
