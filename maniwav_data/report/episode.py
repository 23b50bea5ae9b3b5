"""The report's pure task per episode: measure it and, for HTML, draw it.

:func:`episode_task` takes an :class:`EpisodeTask` (opened workspace, the episode, where
its files go, what the recording pass measured) and returns an :class:`EpisodeResult`;
it writes only inside ``task.assets_dir``. The log-mel image is computed by
:func:`maniwav_data.media.features.log_mel`, the training features themselves.
"""

from __future__ import annotations

import io
import os
import tempfile
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Protocol

import av
import numpy as np
import soundfile as sf

from maniwav_data.errors import ManiwavError, MediaError, StorageError
from maniwav_data.media.features import DEFAULT_PARAMS, LogMelConfig, log_mel
from maniwav_data.media.frames import FrameRequest, iter_frames
from maniwav_data.store.atomic import atomic_path
from maniwav_data.store.episodes import Episode
from maniwav_data.store.workspace import Recording, Workspace

from . import figures
from .checks import EpisodeMeasure
from .stats import ENVELOPE_HOP_S, contact_activity, window_rms_db


class AudioSource(Protocol):
    """Anything whose ``load()`` gives ``(n, channels) float32`` (an augmented variant)."""

    def load(self) -> np.ndarray: ...


@dataclass(frozen=True)
class AugmentVariant:
    """An augmented version of an episode's audio, to show beside the original.

    Attributes:
        name: a short label (``"copy 0"``).
        source: loads the variant's ``(n, channels)`` audio when the task runs (e.g. a
            :class:`maniwav_data.augment.AugmentedVariant`), so the report's main process
            never holds variant audio.
        sample_rate_hz: its rate.
        description: what was mixed in (shown under the image).
    """

    name: str
    source: AudioSource
    sample_rate_hz: int
    description: str = ""


@dataclass(frozen=True)
class EpisodeTask:
    """Inputs of one episode's report work.

    Attributes:
        workspace: the opened workspace (it travels to a worker without its open arrays).
        report_dir: the report folder; file paths in the result are relative to it.
        assets_dir: where this episode's PNG/FLAC files go (inside ``report_dir``).
        floor_db: the recording's contact-channel noise floor (10 ms RMS, dBFS).
        contact_unusable: whether channel 0 is not a working contact mic (dead/swapped).
        render: draw figures and write the audio file (HTML); False only measures.
        thumbnails: frames in the thumbnail strip.
        thumb_width: thumbnail width in pixels (height keeps the aspect ratio).
        variants: augmented versions to draw beside the original.
        return_files: write the files in a temporary folder of the worker and return their
            bytes in :attr:`EpisodeResult.files` instead of leaving them in ``assets_dir``
            (for workers that cannot reach ``report_dir``: a report uploaded to object
            storage from this machine).
    """

    workspace: Workspace
    episode: Episode
    report_dir: Path
    assets_dir: Path
    floor_db: float
    contact_unusable: bool
    render: bool = True
    thumbnails: int = 8
    thumb_width: int = 160
    params: LogMelConfig = DEFAULT_PARAMS
    variants: tuple[AugmentVariant, ...] = ()
    return_files: bool = False


@dataclass(frozen=True)
class VariantFiles:
    name: str
    description: str
    figure: str
    audio: str


@dataclass(frozen=True)
class EpisodeResult:
    """What one episode task measured and wrote.

    Attributes:
        audio_s: seconds of contact audio read (the benchmark's unit).
        contact_share: fraction of 10 ms windows in contact.
        onsets_s: contact onsets, seconds from the episode start.
        peak, rms_db: level of the episode's contact audio.
        figure, thumbnails, audio: paths relative to the report folder, None when not drawn.
        spectrogram: the small log-mel image of the index page (same folder).
        original, variants: log-mel images (and audio) of augmented copies beside the
            original's, when augment ran.
        thumbnail_times_s: episode-relative time of each thumbnail.
        problems: things that could not be drawn (e.g. a video that does not decode).
        files: ``(path relative to the report folder, bytes)`` of every file written, when
            the task was asked to return them (``EpisodeTask.return_files``).
    """

    episode_id: str
    recording_id: str
    duration_s: float
    n_frames: int
    audio_s: float
    contact_share: float
    onsets_s: tuple[float, ...]
    peak: float
    rms_db: float
    figure: str | None = None
    thumbnails: str | None = None
    thumbnail_times_s: tuple[float, ...] = ()
    audio: str | None = None
    spectrogram: str | None = None
    original: str | None = None
    variants: tuple[VariantFiles, ...] = ()
    problems: tuple[str, ...] = field(default=())
    files: tuple[tuple[str, bytes], ...] = field(default=(), repr=False)

    def measure(self, contact_unusable: bool) -> EpisodeMeasure:
        return EpisodeMeasure(
            episode_id=self.episode_id,
            recording_id=self.recording_id,
            duration_s=self.duration_s,
            contact_share=self.contact_share,
            onsets=len(self.onsets_s),
            contact_unusable=contact_unusable,
        )


def _rel(path: Path, root: Path) -> str:
    return Path(os.path.relpath(path, root)).as_posix()


def _imu_magnitudes(ws: Workspace, ep: Episode) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    out = {}
    for fourcc, (t, v) in ws.imu(ep.recording_id).items():
        if fourcc not in ("ACCL", "GYRO") or not len(t):
            continue
        keep = (t >= ep.start_s) & (t < ep.end_s)
        out[fourcc] = (t[keep] - ep.start_s, np.linalg.norm(v[keep][:, :3], axis=1))
    return out


def _chapter_of(rec: Recording, index: int) -> tuple[int, int]:
    """``(chapter, pts offset)`` of the chapter holding global frame ``index``."""
    container = rec.raw["container"]
    counts = container.get("chapter_frame_counts") or [rec.n_frames]
    offsets = container.get("chapter_pts_offsets") or [0]
    first = 0
    for k, (count, offset) in enumerate(zip(counts, offsets, strict=True)):
        if index < first + int(count):
            return k, int(offset)
        first += int(count)
    return len(rec.sources) - 1, int(offsets[-1])


def _keyframe_at_or_before(
    rec: Recording, pts: np.ndarray, index: int, size: tuple[int, int]
) -> tuple[int, np.ndarray] | None:
    """Decode only the keyframe at or before frame ``index``: ``(its index, RGB)``.

    A thumbnail does not need the exact frame, and a keyframe needs no other frame
    decoded: one packet instead of up to a whole GOP.
    """
    chapter, offset = _chapter_of(rec, index)
    path = rec.chapter_file(chapter)
    try:
        with av.open(str(path)) as container:
            stream = container.streams.video[0]
            stream.codec_context.skip_frame = "NONKEY"
            container.seek(int(pts[index]) - offset, stream=stream, backward=True, any_frame=False)
            for frame in container.decode(stream):
                if frame.pts is None:
                    continue
                k = int(np.searchsorted(pts, int(frame.pts) + offset))
                if k >= len(pts) or pts[k] != int(frame.pts) + offset or k > index:
                    return None
                rgb = frame.reformat(
                    width=size[0], height=size[1], format="rgb24", interpolation="AREA"
                ).to_ndarray()
                return k, rgb
    except (av.error.FFmpegError, OSError) as err:
        raise MediaError(f"cannot decode a thumbnail ({err})", rec.sources[chapter]) from err
    return None


def _thumbnails(ws: Workspace, task: EpisodeTask) -> tuple[list[np.ndarray], list[float]]:
    """Frames spread over the episode: the keyframe at or before each wanted frame, or the
    exact frame when that keyframe is outside the episode or already shown."""
    ep = task.episode
    rec = ws.recording(ep.recording_id)
    pts, _ = ws.frame_pts(ep.recording_id)
    times = ws.frame_times_s(ep.recording_id)
    count = max(1, min(task.thumbnails, ep.n_frames))
    wanted = np.unique(np.linspace(ep.start_frame, ep.stop_frame - 1, count).round().astype(int))
    height = max(2, round(task.thumb_width * rec.height / rec.width / 2) * 2)
    size = (task.thumb_width, height)
    shown: dict[int, np.ndarray] = {}
    for i in wanted:
        got = _keyframe_at_or_before(rec, pts, int(i), size)
        if got is not None and got[0] >= ep.start_frame and got[0] not in shown:
            shown[got[0]] = got[1]
            continue
        request = FrameRequest(size=size, threads=1)
        for k, rgb in iter_frames(rec, pts, int(i), int(i) + 1, request):
            shown[k] = rgb
    order = sorted(shown)
    return [shown[k] for k in order], [float(times[k] - ep.start_s) for k in order]


def _write_flac(path: Path, audio: np.ndarray, rate: int) -> Path:
    # 16-bit FLAC: lossless for what a person can hear, a third of the WAV size. Encoded
    # in memory (an episode's clip is small) and written by Python: libsndfile reports a
    # full disk as "System error", a plain write as ENOSPC, which names the problem.
    buf = io.BytesIO()
    sf.write(buf, np.clip(audio, -1.0, 1.0), rate, format="FLAC", subtype="PCM_16")
    with atomic_path(path) as tmp:
        tmp.write_bytes(buf.getvalue())
    return path


TIME_DECIMALS = 6
"""Episode-relative times in the report are rounded to the microsecond (a sample at
48 kHz is 21 us), so float noise never shows as ``4.3500000000000005`` or ``-2e-16``."""


def episode_time_s(t_s: float) -> float:
    """An episode-relative time, seconds: rounded to :data:`TIME_DECIMALS` and never
    negative (the first sample read sits at the episode start up to rounding)."""
    return max(0.0, round(float(t_s), TIME_DECIMALS))


def episode_task(task: EpisodeTask) -> EpisodeResult:
    """Measure one episode and (when ``task.render``) write its figure, thumbnails, audio.

    Raises:
        WorkspaceError: when the episode's recording is missing from the workspace.
    """
    if task.return_files and task.render:
        return _returning_files(task)
    ws = task.workspace
    ep = task.episode
    rec = ws.recording(ep.recording_id)
    audio = ws.read_audio(ep.recording_id, ep.audio_start_sample, ep.audio_stop_sample)
    contact = np.ascontiguousarray(audio[:, 0]) if audio.shape[1] else np.zeros(0, np.float32)
    # episode-relative video-clock time of the first sample read (0 up to rounding)
    t0_s = rec.audio_start_s + ep.audio_start_sample / rec.sample_rate_hz - ep.start_s
    result = _measure(task, contact, rec.sample_rate_hz, t0_s)
    if not task.render:
        return result
    return _draw(task, rec, contact, t0_s, result)


def _returning_files(task: EpisodeTask) -> EpisodeResult:
    """The task run in a temporary folder, the files it wrote returned as bytes."""
    with tempfile.TemporaryDirectory(prefix="maniwav-report-") as tmp:
        here = Path(tmp)
        result = episode_task(
            replace(
                task,
                report_dir=here,
                assets_dir=here / task.assets_dir.relative_to(task.report_dir),
                return_files=False,
            )
        )
        written = sorted(p for p in here.rglob("*") if p.is_file())
        files = tuple((p.relative_to(here).as_posix(), p.read_bytes()) for p in written)
    return replace(result, files=files)


def _measure(task: EpisodeTask, contact: np.ndarray, rate: int, t0_s: float) -> EpisodeResult:
    """The episode's contact share, onsets and level from its ``(n,)`` contact audio."""
    ep = task.episode
    window = max(1, round(rate * ENVELOPE_HOP_S))
    envelope = window_rms_db(contact[:, None], window)[0]
    activity = contact_activity(envelope, task.floor_db, window / rate)
    peak = float(np.abs(contact).max()) if contact.size else 0.0
    rms = float(np.sqrt(np.mean(contact.astype(np.float64) ** 2))) if contact.size else 0.0
    return EpisodeResult(
        episode_id=ep.episode_id,
        recording_id=ep.recording_id,
        duration_s=ep.duration_s,
        n_frames=ep.n_frames,
        audio_s=len(contact) / rate,
        contact_share=activity.share,
        onsets_s=tuple(episode_time_s(t0_s + o) for o in activity.onsets_s),
        peak=peak,
        rms_db=float(20 * np.log10(rms)) if rms > 0 else -120.0,
    )


def _draw(
    task: EpisodeTask, rec: Recording, contact: np.ndarray, t0_s: float, result: EpisodeResult
) -> EpisodeResult:
    """``result`` with the episode's figure, log-mel image, audio, thumbnails and
    variants written into ``task.assets_dir``."""
    ws, ep, rate = task.workspace, task.episode, rec.sample_rate_hz
    assets = task.assets_dir
    assets.mkdir(parents=True, exist_ok=True)
    features = log_mel(contact, rate, task.params)
    fig_path = figures.episode_figure(
        assets / "overview.png",
        contact,
        rate,
        features,
        result.onsets_s,
        _imu_magnitudes(ws, ep),
        f"{ep.episode_id}  ({rec.recording_id}, {ep.start_s:.2f}-{ep.end_s:.2f} s, contact channel)",
        task.params,
        audio_t0_s=t0_s,
    )
    spectrogram = figures.small_spectrogram(assets / "spectrogram.png", features, task.params)
    audio_path = _write_flac(assets / "contact.flac", contact, rate)
    thumbs_rel, thumb_times, problems = _thumbnail_strip(task)
    original = None
    if task.variants:
        original = _rel(
            figures.features_figure(assets / "original.png", features, "original", task.params),
            task.report_dir,
        )
    return replace(
        result,
        figure=_rel(fig_path, task.report_dir),
        thumbnails=thumbs_rel,
        thumbnail_times_s=thumb_times,
        audio=_rel(audio_path, task.report_dir),
        spectrogram=_rel(spectrogram, task.report_dir),
        original=original,
        variants=_variant_files(task),
        problems=problems,
    )


def _thumbnail_strip(task: EpisodeTask) -> tuple[str | None, tuple[float, ...], tuple[str, ...]]:
    """The thumbnail strip written: ``(its path relative to the report, the episode-relative
    time of each frame, problems)``; a video that does not decode is a problem, not a
    failure of the task."""
    try:
        frames, at = _thumbnails(task.workspace, task)
        if not frames:
            return None, (), ("no frames decoded for the thumbnail strip",)
        path = figures.thumbnail_strip(task.assets_dir / "thumbs.png", frames)
    except StorageError:
        raise  # a full disk is the report's failure, not a thumbnail the video lacks
    except ManiwavError as err:
        return None, (), (f"thumbnails: {err.one_line()}",)
    return _rel(path, task.report_dir), tuple(at), ()


def _variant_files(task: EpisodeTask) -> tuple[VariantFiles, ...]:
    """The log-mel image and audio of each augmented variant, written."""
    out = []
    for k, v in enumerate(task.variants):
        audio = np.ascontiguousarray(np.asarray(v.source.load(), np.float32)[:, 0])
        feats = log_mel(audio, v.sample_rate_hz, task.params)
        fig = figures.features_figure(
            task.assets_dir / f"variant-{k}.png", feats, v.name, task.params
        )
        flac = _write_flac(task.assets_dir / f"variant-{k}.flac", audio, v.sample_rate_hz)
        out.append(
            VariantFiles(
                v.name, v.description, _rel(fig, task.report_dir), _rel(flac, task.report_dir)
            )
        )
    return tuple(out)
