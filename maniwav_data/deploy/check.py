"""``maniwav check-deploy``: replay a recording as live streams through the deployment
builder and compare each observation with the training sample of the same frame.

The recording (an MP4, ingested to a temporary workspace, or a workspace) is matched with
the export's episodes of it; each episode is replayed as a robot would deliver it
(:mod:`maniwav_data.deploy.replay`: audio in random blocks, arrival jitter, the camera
pipeline's delay) from the recording itself, decoded again: frames through the export's
crop and resize (or at full size through the builder's own resize), audio from the
recording's samples, poses from the export. The report is, per sampled frame, the largest
difference of each key between the observation and ``ManiwavDataset``'s sample. Images
differ by the export's JPEG (and, with ``full_size``, by resizing in RGB rather than in
the camera's YUV); audio, features and poses should be equal.
"""

from __future__ import annotations

import contextlib
import math
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from maniwav_data.config.deploy import DeployCheckConfig
from maniwav_data.errors import ExportError, InputError
from maniwav_data.progress import ProgressCallback, ProgressEvent, no_progress

from .replay import EpisodeStreams, ReplayConfig, max_differences, replay

if TYPE_CHECKING:
    from maniwav_data.store.workspace import Recording, Workspace
    from maniwav_data.torch import ExportReader

    from .builder import ObservationBuilder


@dataclass(frozen=True)
class CheckedTime:
    """One sampled observation: where, and the largest difference of each key."""

    episode_id: str
    frame: int
    time_s: float
    max_abs_diff: dict[str, float]


@dataclass(frozen=True)
class DeployCheck:
    """The result of :func:`check_deploy`.

    Attributes:
        recording: what was replayed.
        export: the training export compared with.
        audio_video_offset_s: the offset the builder applied (and where it came from).
        episodes: export episodes replayed.
        times: one row per sampled observation.
        max_abs_diff: the largest difference of each key over all rows (for
            ``camera0_rgb_psnr_db``, the images' PSNR against the training images, the
            lowest).
        options: the replay's settings and the builder's record.
    """

    recording: str
    export: str
    audio_video_offset_s: float
    offset_source: str
    episodes: tuple[str, ...]
    times: tuple[CheckedTime, ...]
    max_abs_diff: dict[str, float]
    options: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        """Plain JSON data (an infinite PSNR, identical images, is ``None``)."""

        def finite(d: dict[str, float]) -> dict[str, float | None]:
            return {k: (None if math.isinf(v) else v) for k, v in d.items()}

        return {
            "recording": self.recording,
            "export": self.export,
            "audio_video_offset_s": self.audio_video_offset_s,
            "offset_source": self.offset_source,
            "episodes": list(self.episodes),
            "max_abs_diff": finite(self.max_abs_diff),
            "times": [
                {
                    "episode_id": t.episode_id,
                    "frame": t.frame,
                    "time_s": t.time_s,
                    "max_abs_diff": finite(t.max_abs_diff),
                }
                for t in self.times
            ],
            "options": self.options,
        }


@dataclass(frozen=True)
class _ExportRows:
    """The export's per-frame rows every episode is cut from.

    Attributes:
        frame_time_s: ``(N,)`` each frame's time on its recording's clock.
        poses: ``(N, 6)`` end-effector position and axis-angle rotation.
        gripper_m: ``(N,)`` gripper width.
        image_size: the side of the export's square images, pixels.
        decode_skip_loop_filter: the export's decoding choice (None: its default).
    """

    frame_time_s: np.ndarray
    poses: np.ndarray
    gripper_m: np.ndarray
    image_size: int
    decode_skip_loop_filter: bool | None


def _matching(info: dict[str, Any], ws_ids: dict[str, str], wanted: str | None) -> list[int]:
    """Export episodes (not augmented variants) of the recording."""
    out = []
    for e, ep in enumerate(info["episodes"]):
        if ep["variant"]:
            continue
        rid = str(ep["recording_id"])
        if wanted is not None:
            if rid == wanted:
                out.append(e)
        elif rid in ws_ids or any(rid.endswith("-" + stem) for stem in ws_ids.values()):
            out.append(e)
    return out


def sample_rows(ds: Any, rows: np.ndarray, samples: int) -> np.ndarray:
    """``samples`` of an episode's dataset ``rows``, spread evenly over those whose
    training audio window holds audio throughout (else over those holding some, else all).

    A window wholly before (or after) the episode's audio is zeros on both sides whatever
    the latency, so a wrong offset could not show there: an episode's first frames, with
    the window ending at the frame, are such windows. ``ds`` is the ``ManiwavDataset``.
    """
    cur, episode = ds.index[rows, 0], ds.index[rows, 3]
    hi = ds.audio_start_index[cur] + ds.end_after_frame_samples
    lo = hi - ds.window_samples
    valid_lo, valid_hi = ds.audio_bounds[episode, 0], ds.audio_bounds[episode, 1]
    for holds in ((lo >= valid_lo) & (hi <= valid_hi), (hi > valid_lo) & (lo < valid_hi)):
        if holds.any():
            rows = rows[holds]
            break
    n = min(samples, len(rows))
    return rows[np.linspace(0, len(rows) - 1, n).round().astype(int)]


@contextlib.contextmanager
def _open_recording(source: str | Path) -> Iterator[Any]:
    """The workspace ``source`` is, or a temporary one an MP4 is ingested into."""
    from maniwav_data.ingestion import ingest
    from maniwav_data.store.workspace import Workspace

    path = Path(source)
    if path.is_dir():
        yield Workspace.open(path)
        return
    if not path.is_file():
        raise InputError("no such recording or workspace", path)
    with tempfile.TemporaryDirectory(prefix="maniwav-check-deploy-") as tmp:
        summary = ingest([path], Path(tmp) / "ws", workers=1)
        if summary.failed or not summary.ingested:
            reason = summary.failed[0][1] if summary.failed else "no recording found"
            raise InputError(f"cannot read the recording ({reason})", path)
        yield Workspace.open(Path(tmp) / "ws")


def check_deploy(
    recording: str | Path,
    export: str | Path,
    config: DeployCheckConfig | None = None,
    *,
    dataset: Any = None,
    latency: float | str | Path | None = None,
    recording_id: str | None = None,
    progress: ProgressCallback = no_progress,
) -> DeployCheck:
    """Replay ``recording`` through an :class:`~maniwav_data.deploy.ObservationBuilder`
    built for ``export`` and compare with the training samples.

    Args:
        recording: an MP4 (ingested to a temporary workspace) or a workspace.
        export: the umi-zarr export the policy was trained on.
        config: the observations sampled per episode (spread over the frames whose
            training audio window holds audio, :func:`sample_rows`, so that even one
            shows a wrong latency), the replay's block sizes, jitter and camera delay,
            full-size frames (the builder crops and resizes them) or frames decoded
            through the export's crop and resize, and the seed of the block sizes and
            jitter (:class:`DeployCheckConfig`; default: its defaults).
        dataset: the training's ``DatasetConfig``; default: the default one with
            ``config``'s audio features and window end.
        latency: the offset the builder applies (seconds or a ``calibration.json``);
            None: the one the training samples use (so the check isolates the stack).
        recording_id: the export's id of the recording, when its file name does not tell.

    Raises:
        ExportError: the export has no episode of this recording, or its frame times are
            not this recording's.
    """
    from maniwav_data.torch import DatasetConfig, ExportReader, ManiwavDataset, SamplerConfig

    from .builder import ObservationBuilder

    check = config or DeployCheckConfig()
    training = dataset or DatasetConfig(
        audio_features=check.audio_features,
        sampler=SamplerConfig(audio_end_after_frame_s=check.window_end_s),
    )
    opts, samples, full_size, seed = check.replay, check.samples, check.full_size, check.seed
    ds = ManiwavDataset(export, training)
    builder = ObservationBuilder.from_export(
        export, training, latency=ds.offset_s if latency is None else latency
    )
    rng = np.random.default_rng(seed)
    rows: list[CheckedTime] = []
    replayed: list[str] = []
    with ExportReader(export) as reader, _open_recording(recording) as ws:
        ws_ids = {r.recording_id: Path(str(r.sources[0])).stem for r in ws.recordings()}
        episodes = _episodes_of_recording(reader, ws_ids, recording_id, export)
        export_rows = _export_rows(reader)
        for n_done, e in enumerate(episodes):
            ep = reader.info["episodes"][e]
            lo = int(reader.episode_ends[e - 1]) if e else 0
            streams = _episode_streams(ws, reader, e, ws_ids, export_rows, full_size, export)
            rows_e = np.flatnonzero(ds.index[:, 3] == e)
            if not len(rows_e):
                continue
            anchors = {int(ds.index[i, 0]) - lo: int(i) for i in sample_rows(ds, rows_e, samples)}
            for anchor, obs in replay(builder, streams, sorted(anchors), rng, opts):
                diff = _differences(ds[anchors[anchor]]["obs"], obs)
                time_s = float(streams.frame_time_s[anchor])
                rows.append(CheckedTime(str(ep["episode_id"]), anchor, time_s, diff))
            replayed.append(str(ep["episode_id"]))
            progress(
                ProgressEvent("check-deploy", n_done + 1, len(episodes), str(ep["episode_id"]))
            )
    return DeployCheck(
        recording=str(recording),
        export=str(export),
        audio_video_offset_s=builder.latency.audio_video_offset_s,
        offset_source=builder.latency.source if latency is not None else "export",
        episodes=tuple(replayed),
        times=tuple(rows),
        max_abs_diff=_worst(rows),
        options=_options_record(opts, full_size, seed, builder),
    )


def _episodes_of_recording(
    reader: ExportReader, ws_ids: dict[str, str], wanted: str | None, export: str | Path
) -> list[int]:
    """The export's episodes of the workspace's recordings (``ws_ids``: id to file stem).

    Raises:
        ExportError: there is none, listing the recordings the export has.
    """
    episodes = _matching(reader.info, ws_ids, wanted)
    if not episodes:
        listed = sorted({str(e["recording_id"]) for e in reader.info["episodes"]})
        raise ExportError(
            f"the export has no episode of {', '.join(ws_ids) or 'this recording'} (it has "
            f"{', '.join(listed[:6])}{' ...' if len(listed) > 6 else ''}); name one with "
            "--recording-id",
            export,
        )
    return episodes


def _export_rows(reader: ExportReader) -> _ExportRows:
    """The export's frame times, poses, gripper widths and image settings."""
    return _ExportRows(
        frame_time_s=np.asarray(reader.rows("frame_time_s"), np.float64),
        poses=np.concatenate(
            [reader.rows("robot0_eef_pos"), reader.rows("robot0_eef_rot_axis_angle")], axis=1
        ),
        gripper_m=reader.rows("robot0_gripper_width").reshape(-1),
        image_size=int(reader.image_shape[0]),
        decode_skip_loop_filter=reader.info.get("images", {}).get("decode_skip_loop_filter"),
    )


def _episode_streams(
    ws: Workspace,
    reader: ExportReader,
    e: int,
    ws_ids: dict[str, str],
    rows: _ExportRows,
    full_size: bool,
    export: str | Path,
) -> EpisodeStreams:
    """Export episode ``e`` as a robot would deliver it, from the recording itself:
    frames decoded again, audio from half a second before the episode (the mic runs
    before), poses from the export.

    Raises:
        ExportError: the episode's frame times are not those of the recording's frames.
    """
    ep = reader.info["episodes"][e]
    rec_id = next(
        (r for r in ws_ids if r == ep["recording_id"]),
        next(iter(ws_ids)) if len(ws_ids) == 1 else str(ep["recording_id"]),
    )
    rec = ws.recording(rec_id)
    lo = int(reader.episode_ends[e - 1]) if e else 0
    hi = int(reader.episode_ends[e])
    start, stop = int(ep["start_frame"]), int(ep["stop_frame"])
    times = ws.frame_times_s(rec_id)[start:stop]
    if len(times) != hi - lo or not np.allclose(times, rows.frame_time_s[lo:hi], atol=1e-9):
        raise ExportError(
            f"episode {ep['episode_id']}'s frame times are not those of {rec_id} "
            f"frames {start}-{stop}: another recording",
            export,
        )
    rate = rec.sample_rate_hz
    a_lo = max(0, int(ep["audio_start_sample"]) - rate // 2)  # the mic runs before
    audio = np.asarray(ws.read_audio(rec_id, a_lo, int(ep["audio_stop_sample"])), np.float32)
    return EpisodeStreams(
        frame_time_s=times,
        frames=_frames(ws, rec, start, stop, _frame_request(rec, rows, full_size)),
        poses=rows.poses[lo:hi],
        gripper_m=rows.gripper_m[lo:hi],
        audio=audio,
        audio_t0_s=float(rec.audio_start_s) + a_lo / rate,
        sample_rate_hz=rate,
    )


def _frame_request(rec: Recording, rows: _ExportRows, full_size: bool) -> Any:
    """How frames are decoded: at full size, or through the export's crop and resize."""
    from maniwav_data.export import ExportConfig
    from maniwav_data.media.frames import FrameRequest

    if full_size:
        return FrameRequest()
    size = rows.image_size
    skip = ExportConfig(
        image_size=size, decode_skip_loop_filter=rows.decode_skip_loop_filter
    ).skips_loop_filter(rec.width, rec.height)
    return FrameRequest(size=(size, size), center_crop_square=True, skip_loop_filter=skip)


def _frames(
    ws: Workspace, rec: Recording, start: int, stop: int, request: Any
) -> Iterator[np.ndarray]:
    """Frames ``start:stop`` of ``rec``, decoded as they are consumed."""
    from maniwav_data.media.frames import iter_frames

    pts, _ = ws.frame_pts(rec.recording_id)
    for _, image in iter_frames(rec, pts, start, stop, request):
        yield image


def _differences(sample: dict[str, Any], obs: dict[str, Any]) -> dict[str, float]:
    """The largest difference of each key, and the images' PSNR (``camera0_rgb_psnr_db``)."""
    diff = max_differences(sample, obs)
    mse = float(((sample["camera0_rgb"] - obs["camera0_rgb"]) ** 2).mean())
    diff["camera0_rgb_psnr_db"] = 10 * np.log10(1 / mse) if mse > 0 else float("inf")
    return diff


def _worst(rows: list[CheckedTime]) -> dict[str, float]:
    """Each key's largest difference over ``rows`` (for a PSNR, the lowest)."""
    keys = list(rows[0].max_abs_diff) if rows else []
    return {
        k: (min if k.endswith("_psnr_db") else max)(r.max_abs_diff[k] for r in rows) for k in keys
    }


def _options_record(
    opts: ReplayConfig, full_size: bool, seed: int, builder: ObservationBuilder
) -> dict[str, Any]:
    """The replay's settings and the builder's record, for :attr:`DeployCheck.options`."""
    return {
        "min_block_samples": opts.min_block_samples,
        "max_block_samples": opts.max_block_samples,
        "jitter_s": opts.jitter_s,
        "camera_delivery_s": opts.camera_delivery_s,
        "full_size": full_size,
        "seed": seed,
        "builder": builder.record(),
    }
