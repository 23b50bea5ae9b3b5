"""What every export format shares: the plan, episodes as exported, audio blocks, frames.

An export is planned before anything is written (:func:`build_plan`): episodes are read and
selected, the audio-video offset is resolved once (:func:`maniwav_data.store.offset.resolve_offset_s`),
poses are checked against the episodes' frames, and every problem that would make the
output wrong is raised here, naming the file. The format writers then stream episode by
episode and batch by batch, so memory depends on the batch size, never on the dataset.

The audio block rule (the same in every format)::

    block k of an episode starts at recording sample
        s_k = round((t_k + audio_video_offset_s - audio_start_s) * sample_rate_hz)
    and holds samples [s_k, s_k + samples_per_block), zero-filled outside the recording.

``t_k`` is frame k's own presentation time on the video clock, so neither 59.94 fps nor the
audio stream's start offset can make blocks drift. ``round`` is numpy's (half to even),
the same as :meth:`maniwav_data.store.workspace.Workspace.sample_index`.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from maniwav_data.config.export import (
    DEFAULT_OUTPUTS,
    FORMATS,
    SKIP_LOOP_FILTER_MIN_REDUCTION,
    ExportConfig,
)
from maniwav_data.errors import ConfigError, ExportError, MediaError, Where, WorkspaceError
from maniwav_data.media.allocator import keep_large_blocks_mapped
from maniwav_data.media.frames import FrameRequest, iter_frames
from maniwav_data.media.timebase import fraction_str
from maniwav_data.store.camera import camera_label, camera_of, match_any
from maniwav_data.store.episodes import (
    POSES_FILE,
    Episode,
    EpisodePoses,
    select,
)
from maniwav_data.store.export_records import export_inputs
from maniwav_data.store.location import Location, parent_and_name
from maniwav_data.store.offset import AppliedOffset, resolve_offset
from maniwav_data.store.schema import validate
from maniwav_data.store.workspace import Recording, Workspace
from maniwav_data.tags import TagReader
from maniwav_data.version import tool_record

from .ownership import EXPORT_INFO_FILE, check_replaceable

EXPORT_FORMAT_VERSION = 1
COMMIT_KEYS: dict[str, tuple[str, ...]] = {
    "umi-zarr": (".zattrs", ".zmetadata", ".zgroup"),
    "lerobot": ("meta/info.json",),
    "mcap": (EXPORT_INFO_FILE,),
    "parquet": (EXPORT_INFO_FILE,),
}
"""Per format, the files readers open first, written last (in order) on object storage:
until they are there, no dataset is."""
BLOCK_RULE = (
    "block k starts at recording sample round((t_k + audio_video_offset_s - audio_start_s)"
    " * sample_rate_hz) and holds samples_per_block samples, zero-filled outside the audio"
)

AudioReader = Callable[[int, int], np.ndarray]
"""``read(start_sample, stop_sample) -> (stop - start, n_channels) float32``, zero-filled
outside the recorded range."""
_Variant = tuple[str, AudioReader, tuple[int, int]]
"""An augmented variant of an episode: ``(variant id, audio reader, augmented sample range)``."""


@dataclass(frozen=True)
class ExportRequest:
    """What to export, as one object: :func:`maniwav_data.export.export_workspace` builds it
    once and hands it to the plan (:func:`build_plan`) and, for a sharded export, to every
    shard task (it is plain and picklable).

    Attributes:
        format: one of :data:`FORMATS`.
        out: output path or URL; None for the format's default inside the workspace.
        episodes: episode ids or indices; None or empty exports all.
        latency: audio-video offset in seconds, a calibration.json, or None for the
            workspace's calibration.json (0 when there is none).
        include_augmented: also export the augmented variants.
        require_poses: fail when an episode has no poses instead of exporting without.
        force: replace an existing output.
        options: tuning (block length, image size, codecs).
        allow_other_camera: apply a calibration to recordings of a camera other than
            the one it was measured on (with a warning) instead of refusing.
    """

    format: str = "umi-zarr"
    out: str | Path | Location | None = None
    episodes: tuple[str, ...] | None = None
    latency: float | str | Path | None = None
    include_augmented: bool = False
    require_poses: bool = False
    force: bool = False
    options: ExportConfig = field(default_factory=ExportConfig)
    allow_other_camera: bool = False

    def check(self) -> None:
        """Raise :class:`ConfigError` for an unknown format or options out of range
        (before any workspace is opened)."""
        self.options.check()
        if self.format not in FORMATS:
            raise ConfigError(
                f"unknown export format {self.format!r}; choose one of {', '.join(FORMATS)}"
            )


@dataclass(frozen=True)
class ExportEpisode:
    """One episode as it is exported.

    Attributes:
        export_index: position in the export (0-based, the order episodes are written).
        episode: the workspace episode (for a variant: the episode it was made from).
        recording: the episode's recording.
        variant: None for the original, else the augmented variant's id.
        frame_time_s: ``(n_frames,) float64`` video-clock time of each frame.
        block_start_sample: ``(n_frames,) int64`` recording sample where block k starts.
        audio_start_sample, audio_stop_sample: the continuous audio exported for the
            episode, ``[block_start_sample[0], max(end, last block end))`` in recording
            samples, so every block is a slice of it.
        poses: per-frame poses aligned with the frames, or None.
        gripper_width_m: ``(n_frames,) float64`` width per frame: the poses' own, else
            from the recording's finger-tag detections (``maniwav detect-tags``), else None.
        read_audio: reads ``(n, n_channels) float32`` recording samples (the variant's
            audio for a variant).
    """

    export_index: int
    episode: Episode
    recording: Recording
    variant: str | None
    frame_time_s: np.ndarray
    block_start_sample: np.ndarray
    audio_start_sample: int
    audio_stop_sample: int
    poses: EpisodePoses | None
    read_audio: AudioReader = field(repr=False, compare=False)
    gripper_width_m: np.ndarray | None = field(default=None, repr=False, compare=False)

    @property
    def export_id(self) -> str:
        """The episode id, with ``+<variant>`` for an augmented variant."""
        return (
            self.episode.episode_id
            if self.variant is None
            else (f"{self.episode.episode_id}+{self.variant}")
        )

    @property
    def n_frames(self) -> int:
        return len(self.frame_time_s)

    @property
    def n_audio_samples(self) -> int:
        return self.audio_stop_sample - self.audio_start_sample


@dataclass(frozen=True)
class ExportPlan:
    """Everything an export writes, decided before writing.

    Attributes:
        workspace: the source workspace.
        format: one of :data:`FORMATS`.
        output: where the writer writes (a local path).
        destination: for an output on object storage, where the finished ``output`` is
            uploaded (``output`` is then a local temporary of the same name).
        episodes: in export order; variants directly follow their original.
        offset_s: the audio-video offset applied (audio for frame k read at t_k + offset).
        offset_source: ``"given"``, a calibration file path, or ``"none"``.
        sample_rate_hz: the audio rate shared by all exported recordings.
        channel_names: audio channels exported (``contact``, then ``environment``).
        has_poses: every exported episode has poses for every frame.
        has_gripper_width: every exported episode has a gripper width per frame (from its
            poses or its finger tags), so ``robot0_gripper_width`` is exported even
            without poses.
        warnings: what the export could not include and why (one line each).
        options: the tuning in effect.
        calibration_cameras: the cameras the applied calibration was measured on (None:
            a given offset, no calibration, or a calibration from before it said).
        calibration_match: ``{recording_id: same|other|unknown|none|given}``, the offset
            against each exported recording's camera (:mod:`maniwav_data.store.camera`).
        other_camera_allowed: ``allow_other_camera`` was asked for.
        selection: the ids of the episodes asked for (excluded ones too), None for all.
    """

    workspace: Workspace
    format: str
    output: Path
    episodes: tuple[ExportEpisode, ...]
    offset_s: float
    offset_source: str
    sample_rate_hz: int
    channel_names: tuple[str, ...]
    has_poses: bool
    warnings: tuple[str, ...]
    options: ExportConfig
    destination: Location | None = None
    has_gripper_width: bool = False
    calibration_cameras: tuple[dict[str, Any], ...] | None = None
    calibration_match: dict[str, str] = field(default_factory=dict)
    other_camera_allowed: bool = False
    selection: tuple[str, ...] | None = None

    @property
    def n_frames(self) -> int:
        return sum(e.n_frames for e in self.episodes)

    @property
    def n_audio_samples(self) -> int:
        return sum(e.n_audio_samples for e in self.episodes)


def shard_groups(plan: ExportPlan) -> list[tuple[str, tuple[int, ...]]]:
    """``[(episode id, indices into plan.episodes)]``: each original with its variants
    (which share its frames), the unit of a sharded export's tasks."""
    groups: list[tuple[str, list[int]]] = []
    for i, ep in enumerate(plan.episodes):
        if ep.variant is None or not groups:
            groups.append((ep.episode.episode_id, [i]))
        else:
            groups[-1][1].append(i)
    return [(g, tuple(idx)) for g, idx in groups]


def block_starts(
    frame_time_s: np.ndarray, offset_s: float, audio_start_s: float, sample_rate_hz: int
) -> np.ndarray:
    """``(n,) int64`` first recording sample of each frame's audio block (the block rule)."""
    t = np.asarray(frame_time_s, np.float64)
    return np.round((t + offset_s - audio_start_s) * sample_rate_hz).astype(np.int64)


def cut_blocks(
    segment: np.ndarray, segment_start: int, starts: np.ndarray, samples_per_block: int
) -> np.ndarray:
    """Blocks ``[s, s + samples_per_block)`` for each ``s`` in ``starts``, from ``segment``.

    Args:
        segment: ``(m, n_channels)`` audio holding recording samples
            ``[segment_start, segment_start + m)``.
        starts: ``(n,) int64`` recording sample of each block's first sample.

    Returns:
        ``(n, samples_per_block, n_channels)`` float32; samples the segment lacks are 0.
    """
    rel = np.asarray(starts, np.int64) - segment_start
    out = np.zeros((len(rel), samples_per_block, segment.shape[1]), np.float32)
    # one slice copy per block: cheaper for the export's main thread (which shares the
    # cores with the decoder) than an index array and a mask (docs/performance.md, Export)
    m = len(segment)
    for i, s in enumerate(rel.tolist()):
        a, b = max(0, s), min(m, s + samples_per_block)
        if b > a:
            out[i, a - s : b - s] = segment[a:b]
    return out


class AudioCursor:
    """Sequential reads of one episode's audio through a chunk-sized read-ahead window.

    The workspace stores audio in 10 s zarr chunks; reading a 1 s batch at a time would
    decompress each chunk ten times. The cursor keeps one window (``window_samples`` plus
    the request) in memory, so memory stays bounded and each chunk is read about once.
    """

    def __init__(self, read: AudioReader, window_samples: int = 480_000) -> None:
        self._read = read
        self._window = window_samples
        self._lo = 0
        self._data: np.ndarray | None = None

    def read(self, start: int, stop: int) -> np.ndarray:
        """``(stop - start, n_channels) float32`` recording samples, zero-filled outside."""
        data = self._data
        if data is None or start < self._lo or stop > self._lo + len(data):
            self._lo = start
            data = self._data = self._read(start, max(stop, start + self._window))
        return data[start - self._lo : stop - self._lo]


def episode_blocks(
    ep: ExportEpisode, cursor: AudioCursor, lo: int, hi: int, samples_per_block: int
) -> np.ndarray:
    """``(hi - lo, samples_per_block, n_channels)`` blocks of frames ``lo..hi`` of ``ep``."""
    starts = ep.block_start_sample[lo:hi]
    first, last = int(starts.min()), int(starts.max()) + samples_per_block
    return cut_blocks(cursor.read(first, last), first, starts, samples_per_block)


def iter_audio_segment(
    ep: ExportEpisode, step_samples: int = 480_000
) -> Iterator[tuple[int, np.ndarray]]:
    """Yield ``(offset in the episode's segment, (n, n_channels) float32)`` pieces of the
    episode's continuous audio ``[audio_start_sample, audio_stop_sample)``."""
    pos = ep.audio_start_sample
    while pos < ep.audio_stop_sample:
        stop = min(pos + step_samples, ep.audio_stop_sample)
        yield pos - ep.audio_start_sample, ep.read_audio(pos, stop)
        pos = stop


def iter_frame_batches(
    ws: Workspace, ep: ExportEpisode, request: FrameRequest, batch_frames: int
) -> Iterator[tuple[int, np.ndarray]]:
    """Yield ``(first episode frame, (b, H, W, 3) uint8 RGB)`` over the episode's frames.

    Every frame index is checked: a frame the decoder does not deliver raises instead of
    shifting the rest of the episode. Every export decodes through here, in one process or
    on a worker, so this is where the process's large blocks are kept out of glibc's
    heaps (:func:`~maniwav_data.media.allocator.keep_large_blocks_mapped`), and peak
    memory stays flat in the number of episodes.

    Raises:
        MediaError: naming the source file when a frame is missing or undecodable.
    """
    keep_large_blocks_mapped()
    pts, _ = ws.frame_pts(ep.recording.recording_id)
    start, stop = ep.episode.start_frame, ep.episode.stop_frame
    expected = start
    batch: list[np.ndarray] = []
    batch_lo = 0
    for index, rgb in iter_frames(ep.recording, pts, start, stop, request):
        if index != expected:
            raise MediaError(
                f"frame {expected} of episode {ep.episode.episode_id} could not be decoded "
                f"(decoder gave frame {index})",
                ep.recording.sources[0],
            )
        expected += 1
        batch.append(rgb)
        if len(batch) == batch_frames:
            yield batch_lo, np.stack(batch)
            batch_lo += len(batch)
            batch = []
    if batch:
        yield batch_lo, np.stack(batch)
        batch_lo += len(batch)
    if expected != stop:
        raise MediaError(
            f"episode {ep.episode.episode_id} has {stop - start} frames but only "
            f"{expected - start} could be decoded",
            ep.recording.sources[0],
        )


def square_request(options: ExportConfig, rec: Recording) -> FrameRequest:
    """UMI's frames of ``rec``: centre square crop, area-averaging resize to ``image_size``."""
    size = options.image_size
    return FrameRequest(
        size=(size, size),
        center_crop_square=True,
        threads=options.decode_threads,
        skip_loop_filter=options.skips_loop_filter(rec.width, rec.height),
        segment_decoders=options.decode_threads if options.decode_pieces else 1,
    )


def _aligned_poses(ep: Episode, poses: EpisodePoses | None, path: Where) -> EpisodePoses | None:
    if poses is None:
        return None
    expected = np.arange(ep.start_frame, ep.stop_frame, dtype=np.int64)
    got = np.asarray(poses.frame_index, np.int64)
    if len(got) != len(expected) or not np.array_equal(got, expected):
        raise WorkspaceError(
            f"poses of episode {ep.episode_id} cover {np.isin(expected, got).sum()} of its "
            f"{len(expected)} frames; re-run `maniwav split`",
            path,
        )
    return poses


def _augmented_variants(ws: Workspace) -> dict[str, list[_Variant]]:
    """``{episode_id: [(variant id, audio reader, augmented sample range)]}`` of what
    ``maniwav augment`` wrote."""
    out: dict[str, list[_Variant]] = {}
    for variant in ws.augmented():
        span = (int(variant.audio_start_sample), int(variant.audio_stop_sample))
        out.setdefault(str(variant.episode_id), []).append(
            (f"aug{variant.copy_index:02d}", _variant_reader(ws, variant), span)
        )
    return out


def _variant_reader(ws: Workspace, variant: Any) -> AudioReader:
    """Read recording samples with the variant's mixed channels where it has them.

    A variant covers its episode's audio range ``[audio_start_sample, audio_stop_sample)``;
    the export window is shifted by the offset, so samples outside that range come from the
    original recording (never invented). The variant's zarr array ``audio`` has shape
    ``(copies, n, len(mix_channels))`` and is read one slice at a time.
    """
    rec_id = str(variant.recording_id)
    lo, hi = int(variant.audio_start_sample), int(variant.audio_stop_sample)
    channels = list(variant.mix_channels)
    copy = int(variant.copy_index)
    mixed = variant.audio_array()

    def read(start: int, stop: int) -> np.ndarray:
        out = ws.read_audio(rec_id, start, stop)
        a, b = max(start, lo), min(stop, hi)
        if b > a:
            out[a - start : b - start, channels] = mixed[copy, a - lo : b - lo]
        return out

    return read


def resolve_output(
    ws: Workspace, fmt: str, out: str | Path | Location | None, force: bool
) -> Location:
    """The output: ``out`` or the format's default inside the workspace.

    Raises:
        ExportError: when it exists and ``force`` is not set, or it is not an earlier
            maniwav export (:func:`~.ownership.check_replaceable`: ``--force`` never
            replaces a folder or file of the user's own).
    """
    target = Location.of(out) if out is not None else ws.location / DEFAULT_OUTPUTS[fmt]
    folder, name = parent_and_name(target)
    if target.remote:
        if folder.exists(name) and not force:
            raise ExportError("output already exists; pass --force to replace it", target)
    else:
        check_replaceable(target.local, force)
    return target


def _calibration_match(
    recordings: list[Recording], applied: AppliedOffset, allow_other_camera: bool
) -> tuple[dict[str, str], list[str]]:
    """``({recording_id: match}, warnings)`` of the offset against each recording's camera.

    Raises:
        ExportError: the calibration was measured on another camera than some of the
            recordings and ``allow_other_camera`` is not set.
    """
    if applied.source in ("none", "given"):
        warnings = (
            [
                "no latency calibration: audio is exported at offset 0 s, unaligned by the "
                "camera's audio-video latency; run `maniwav calibrate-latency` on a tap "
                "recording of each camera, or pass --latency"
            ]
            if applied.source == "none"
            else []
        )
        return {r.recording_id: applied.source for r in recordings}, warnings
    if applied.cameras is None:
        return {r.recording_id: "unknown" for r in recordings}, [
            f"{applied.source} does not say which camera it was measured on (written before "
            "calibrations recorded it); re-run `maniwav calibrate-latency` to check it "
            "applies to these recordings"
        ]
    calibrated = list(applied.cameras)
    match: dict[str, str] = {
        r.recording_id: match_any(camera_of(r.raw), calibrated) for r in recordings
    }
    others = [r for r in recordings if match[r.recording_id] == "other"]
    if not others:
        return match, []
    measured = ", ".join(camera_label(c) for c in calibrated)
    shown = ", ".join(f"{r.recording_id} ({camera_label(camera_of(r.raw))})" for r in others[:3])
    shown += " ..." if len(others) > 3 else ""
    if not allow_other_camera:
        raise ExportError(
            f"the calibration was measured on {measured}, but {len(others)} recording(s) to "
            f"export are from another camera: {shown}; calibrate each camera (`maniwav "
            "calibrate-latency WS -r REC -o cal.json`, then export them with --latency "
            "cal.json), or pass --allow-other-camera to apply it anyway",
            applied.source,
        )
    return match, [
        f"calibration measured on {measured} applied to {len(others)} recording(s) of "
        f"another camera (--allow-other-camera): {shown}"
    ]


def _gripper_width(
    ws: Workspace, rec: Recording, ep: Episode, poses: EpisodePoses | None, tags: TagReader
) -> np.ndarray | None:
    """The episode's width per frame: its poses', else its recording's finger tags'."""
    if poses is not None:
        return np.asarray(poses.gripper_width_m, np.float64)
    from maniwav_data.tags import demo_widths

    got = demo_widths(ws, rec, np.arange(ep.start_frame, ep.stop_frame), None, tags=tags)
    if got is None or got.width_m is None or np.isnan(got.width_m).any():
        return None
    return got.width_m


def build_plan(workspace: Workspace | Location | str | Path, request: ExportRequest) -> ExportPlan:
    """Decide everything an export writes; raise every problem before writing.

    Raises:
        ConfigError: unknown format or bad options.
        WorkspaceError: no workspace, no episodes, unknown episode ids.
        ExportError: output exists, mixed sample rates, missing poses with
            ``require_poses``, augmented variants requested but unavailable.
    """
    request.check()
    ws = Workspace.of(workspace)
    chosen, excluded, selection = _selected_episodes(ws, request.episodes)
    target = resolve_output(ws, request.format, request.out, request.force)
    # an output on object storage is written locally and uploaded when complete
    output = Path(target.name) if target.remote else target.local
    applied = resolve_offset(request.latency, ws.location)
    poses = ws.poses()
    variants = _augmented_variants(ws) if request.include_augmented else {}

    warnings = [_excluded_warning(excluded)] if excluded else []
    recordings = _episode_recordings(ws, chosen)
    match, calibration_warnings = _calibration_match(
        list(recordings.values()), applied, request.allow_other_camera
    )
    warnings += calibration_warnings
    rate, names = _shared_audio(recordings, ws.location)
    if len(names) < 2:
        warnings.append("mono audio: only the contact channel (mic_0) is exported")
    missing = [e.episode_id for e in chosen if e.episode_id not in poses]
    warnings += _poses_warnings(ws, missing, len(chosen), request.require_poses)
    if request.include_augmented and not any(e.episode_id in variants for e in chosen):
        warnings.append("no augmented variants exist for the chosen episodes")

    planned, episode_warnings = _planned_episodes(
        ws, chosen, recordings, poses, variants, applied, rate, request.options
    )
    warnings += episode_warnings
    return ExportPlan(
        workspace=ws,
        format=request.format,
        output=output,
        destination=target if target.remote else None,
        episodes=tuple(planned),
        offset_s=applied.offset_s,
        offset_source=applied.source,
        sample_rate_hz=rate,
        channel_names=names,
        has_poses=not missing,
        has_gripper_width=all(e.gripper_width_m is not None for e in planned),
        warnings=tuple(warnings),
        options=request.options,
        calibration_cameras=applied.cameras,
        calibration_match=match,
        other_camera_allowed=request.allow_other_camera,
        selection=selection,
    )


def _selected_episodes(
    ws: Workspace, asked: tuple[str, ...] | None
) -> tuple[list[Episode], list[Episode], tuple[str, ...] | None]:
    """``(to export, excluded, selection)``: the episodes asked for (all for None), split
    by ``maniwav exclude``, and the ids asked for (None for all).

    Raises:
        WorkspaceError: unknown ids, or nothing left to export.
    """
    chosen = select(ws.episodes(), list(asked) if asked else None)
    selection = tuple(e.episode_id for e in chosen) if asked else None
    excluded = [e for e in chosen if e.excluded]
    chosen = [e for e in chosen if not e.excluded]
    if not chosen:
        raise WorkspaceError(
            "no episodes to export"
            + (f" ({len(excluded)} excluded: `maniwav exclude --undo`)" if excluded else ""),
            ws.location,
        )
    return chosen, excluded, selection


def _excluded_warning(excluded: list[Episode]) -> str:
    return (
        f"{len(excluded)} excluded episode(s) left out: "
        + "; ".join(f"{e.episode_id} ({e.note})" for e in excluded[:3])
        + (" ..." if len(excluded) > 3 else "")
    )


def _episode_recordings(ws: Workspace, chosen: list[Episode]) -> dict[str, Recording]:
    """``{recording_id: recording}`` of the episodes, in first-use order.

    Raises:
        WorkspaceError: an episode with no frames or past its recording's end.
    """
    recordings: dict[str, Recording] = {}
    for ep in chosen:
        if ep.recording_id not in recordings:
            recordings[ep.recording_id] = ws.recording(ep.recording_id)
        if ep.stop_frame <= ep.start_frame:
            raise WorkspaceError(f"episode {ep.episode_id} has no frames", ws.location)
        if ep.stop_frame > recordings[ep.recording_id].n_frames:
            raise WorkspaceError(
                f"episode {ep.episode_id} ends at frame {ep.stop_frame} but "
                f"{ep.recording_id} has {recordings[ep.recording_id].n_frames}",
                ws.location,
            )
    return recordings


def _shared_audio(recordings: dict[str, Recording], root: Location) -> tuple[int, tuple[str, ...]]:
    """``(sample_rate_hz, channel names)`` every recording has: ``contact``, then
    ``environment`` where all recordings have two channels.

    Raises:
        ExportError: the recordings' sample rates differ.
    """
    rates = {r.sample_rate_hz for r in recordings.values()}
    if len(rates) != 1:
        raise ExportError(
            f"recordings have different audio sample rates {sorted(rates)} Hz; export them "
            "separately (--episodes)",
            root,
        )
    n_channels = min(r.channels for r in recordings.values())
    return rates.pop(), ("contact", "environment")[: min(2, n_channels)]


def _poses_warnings(ws: Workspace, missing: list[str], n_chosen: int, required: bool) -> list[str]:
    """The warning for episodes without poses (none when all have them).

    Raises:
        ExportError: some have none and ``required`` is set.
    """
    if missing and required:
        raise ExportError(
            f"{len(missing)} episode(s) have no poses: {', '.join(missing[:5])}"
            + (" ..." if len(missing) > 5 else ""),
            ws.location / POSES_FILE,
        )
    if not missing:
        return []
    return [
        f"{len(missing)} of {n_chosen} episode(s) have no poses "
        f"({', '.join(missing[:3])}{' ...' if len(missing) > 3 else ''}): "
        "robot0_*/observation.state/action are not exported"
    ]


def _planned_episodes(
    ws: Workspace,
    chosen: list[Episode],
    recordings: dict[str, Recording],
    poses: dict[str, EpisodePoses],
    variants: dict[str, list[_Variant]],
    applied: AppliedOffset,
    rate: int,
    options: ExportConfig,
) -> tuple[list[ExportEpisode], list[str]]:
    """``(episodes as exported, warnings)``: each chosen episode (its frames, audio window,
    poses and width) followed by its augmented variants.

    Raises:
        ConfigError: an episode's audio window lies outside its recording.
        WorkspaceError: poses that do not cover an episode's frames.
    """
    planned: list[ExportEpisode] = []
    tags = TagReader(ws)  # a recording's detections are decoded once, not per episode
    edge_samples: list[int] = []  # per variant: samples outside its augmented range
    zero_filled: list[int] = []  # per episode: window samples outside its recording's audio
    for ep in chosen:
        rec = recordings[ep.recording_id]
        window = _audio_window(ws, ep, rec, applied, rate, options.samples_per_block)
        zero_filled.append(window.zero_filled_samples)
        aligned = _aligned_poses(ep, poses.get(ep.episode_id), ws.location / POSES_FILE)
        width = _gripper_width(ws, rec, ep, aligned, tags)
        sources = _audio_sources(ws, rec, variants.get(ep.episode_id, []))
        for variant_id, reader, span in sources:
            if span is not None:
                edge_samples.append(
                    max(0, span[0] - window.start_sample) + max(0, window.stop_sample - span[1])
                )
            planned.append(
                ExportEpisode(
                    export_index=len(planned),
                    episode=ep,
                    recording=rec,
                    variant=variant_id,
                    frame_time_s=window.frame_time_s,
                    block_start_sample=window.block_start_sample,
                    audio_start_sample=window.start_sample,
                    audio_stop_sample=window.stop_sample,
                    poses=aligned,
                    read_audio=reader,
                    gripper_width_m=width,
                )
            )
    return planned, _window_warnings(planned, zero_filled, edge_samples)


@dataclass(frozen=True)
class _AudioWindow:
    """One episode's frames and the audio exported with them (the block rule).

    Attributes:
        frame_time_s: ``(n_frames,) float64`` video-clock time of each frame.
        block_start_sample: ``(n_frames,) int64`` recording sample where block k starts.
        start_sample, stop_sample: the continuous audio exported, in recording samples.
        zero_filled_samples: how many of them lie outside the recording's audio.
    """

    frame_time_s: np.ndarray
    block_start_sample: np.ndarray
    start_sample: int
    stop_sample: int
    zero_filled_samples: int


def _audio_window(
    ws: Workspace,
    ep: Episode,
    rec: Recording,
    applied: AppliedOffset,
    rate: int,
    samples_per_block: int,
) -> _AudioWindow:
    """The episode's frame times and audio window at the applied offset.

    Raises:
        ConfigError: the whole window lies outside the recording's audio (zero-filling
            is for a few samples at a recording's ends, not a whole episode).
    """
    offset_s = applied.offset_s
    times = ws.frame_times_s(rec.recording_id)[ep.start_frame : ep.stop_frame]
    starts = block_starts(times, offset_s, rec.audio_start_s, rate)
    first = int(starts[0])
    end = int(np.round((ep.end_s + offset_s - rec.audio_start_s) * rate))
    stop = max(end, int(starts[-1]) + samples_per_block)
    outside = max(0, min(stop, 0) - first) + max(0, stop - max(rec.n_samples, first))
    if outside >= stop - first:
        given = (
            f"--latency {offset_s}"
            if applied.source == "given"
            else f"the offset {offset_s} s of {applied.source}"
        )
        raise ConfigError(
            f"with {given} episode {ep.episode_id}'s audio window "
            f"[{first}, {stop}) lies outside its recording's {rec.n_samples} "
            "samples (it would be all zeros)"
        )
    return _AudioWindow(times, starts, first, stop, outside)


def _audio_sources(
    ws: Workspace, rec: Recording, variants: list[_Variant]
) -> list[tuple[str | None, AudioReader, tuple[int, int] | None]]:
    """``[(variant id, reader, augmented sample range)]``: the recording's own audio
    (variant None, no range) followed by the episode's augmented variants."""
    rec_id = rec.recording_id

    def base_reader(a: int, b: int) -> np.ndarray:
        return ws.read_audio(rec_id, a, b)

    return [(None, base_reader, None), *variants]


def _window_warnings(
    planned: list[ExportEpisode], zero_filled: list[int], edge_samples: list[int]
) -> list[str]:
    """Warnings for zero-filled window samples, variants not covering the window and
    widths taken from finger tags."""
    warnings = []
    if any(zero_filled):
        warnings.append(
            f"{sum(1 for n in zero_filled if n)} episode(s) have audio window samples outside "
            f"their recording's audio, zero-filled (up to {max(zero_filled)} samples)"
        )
    if any(edge_samples):
        warnings.append(
            f"{sum(1 for n in edge_samples if n)} augmented variant(s) cover their episode's "
            f"audio but not all of the offset-shifted export window (up to {max(edge_samples)} "
            "samples at the edges come from the original audio)"
        )
    from_tags = sum(1 for e in planned if e.poses is None and e.gripper_width_m is not None)
    if from_tags:
        warnings.append(
            f"{from_tags} episode(s) without poses carry robot0_gripper_width from their "
            "finger tags (maniwav detect-tags)"
        )
    return warnings


def export_info(plan: ExportPlan, extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """The ``export_info`` document (schemas/export.schema.json) describing ``plan``."""
    ws = plan.workspace
    doc: dict[str, Any] = {
        "format_version": EXPORT_FORMAT_VERSION,
        "kind": "maniwav-export",
        "format": plan.format,
        "created_utc": datetime.now(UTC).isoformat(),
        "tool": tool_record(),
        "source": {
            "workspace": str(ws.location),
            "manifest_updated_utc": ws.manifest.get("updated_utc"),
        },
        "latency": {
            "audio_video_offset_s": plan.offset_s,
            "source": plan.offset_source,
            "calibration_cameras": None
            if plan.calibration_cameras is None
            else [dict(c) for c in plan.calibration_cameras],
            "other_camera_allowed": plan.other_camera_allowed,
        },
        "audio": {
            "sample_rate_hz": plan.sample_rate_hz,
            "channel_names": list(plan.channel_names),
            "samples_per_block": plan.options.samples_per_block,
            "block_rule": BLOCK_RULE,
        },
        "images": {
            "size_px": plan.options.image_size,
            "decode_skip_loop_filter": plan.options.decode_skip_loop_filter,
            "min_reduction_to_skip": SKIP_LOOP_FILTER_MIN_REDUCTION,
        },
        "has_poses": plan.has_poses,
        "has_gripper_width": plan.has_gripper_width,
        "n_frames": plan.n_frames,
        "n_audio_samples": plan.n_audio_samples,
        "episodes": [_episode_info(plan, e) for e in plan.episodes],
        "warnings": list(plan.warnings),
        # what maniwav info judges staleness by (store.export_records.export_inputs)
        "inputs": export_inputs(
            [e.episode for e in plan.episodes if e.variant is None],
            {r["recording_id"]: r for r in ws.manifest["recordings"]},
            plan.selection,
        ),
    }
    if extra:
        doc["format_details"] = extra
    validate(doc, "export")
    return doc


def _episode_info(plan: ExportPlan, e: ExportEpisode) -> dict[str, Any]:
    """One entry of the export info's ``episodes``."""
    return {
        "export_index": e.export_index,
        "episode_id": e.episode.episode_id,
        "variant": e.variant,
        "episode_index": e.episode.episode_index,
        "recording_id": e.recording.recording_id,
        "task": e.episode.task,
        "start_frame": e.episode.start_frame,
        "stop_frame": e.episode.stop_frame,
        "n_frames": e.n_frames,
        "start_s": e.episode.start_s,
        "end_s": e.episode.end_s,
        "frame_rate": fraction_str(e.recording.frame_rate),
        "audio_start_s": e.recording.audio_start_s,
        "audio_start_sample": e.audio_start_sample,
        "audio_stop_sample": e.audio_stop_sample,
        "has_poses": e.poses is not None,
        "has_gripper_width": e.gripper_width_m is not None,
        "camera": camera_of(e.recording.raw),
        "calibration_match": plan.calibration_match.get(e.recording.recording_id, "unknown"),
    }
