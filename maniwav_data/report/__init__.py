"""``maniwav report``: a spectrogram and data-quality report of a workspace.

:func:`build_report` measures every recording (:func:`.stats.recording_stats`, a pure task
per recording), runs the checks (:mod:`.checks`), measures and draws every episode
(:func:`.episode.episode_task`, a pure task per episode) and writes ``report.json``
(``schemas/report.schema.json``) and, for HTML, ``index.html`` with episode pages, all into
one folder (default ``WORKSPACE/report``) that is built beside the target and renamed
into place when complete. Both passes run through one executor (``executor=``: local by
default, or a Dask cluster, see docs/scale-out.md); the checks, ``report.json`` and the
pages are assembled here from what the tasks return, in manifest and episode order.

Example::

    from maniwav_data.report import build_report
    summary = build_report("./ws")
    print(summary.counts, summary.html_path)
"""

from __future__ import annotations

import itertools
import re
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Literal, TypeVar

from maniwav_data import __version__
from maniwav_data.errors import (
    ConfigError,
    ManiwavError,
    SchemaError,
    StorageError,
    StoredDataError,
    WorkspaceError,
)
from maniwav_data.execution.executor import (
    Executor,
    ExecutorConfig,
    LocalExecutor,
    Task,
    TaskOutcome,
    open_executor,
)
from maniwav_data.progress import ProgressCallback, ProgressEvent, no_progress
from maniwav_data.store.atomic import write_json_atomic
from maniwav_data.store.episodes import Episode, select
from maniwav_data.store.export_records import read_records
from maniwav_data.store.location import Location, parent_and_name
from maniwav_data.store.remote import REPLACING_SUFFIX
from maniwav_data.store.schema import validate
from maniwav_data.store.workspace import Workspace
from maniwav_data.tags import TagReader

from . import html as html_out
from .augmentation import read_augmentation
from .checks import (
    CHECKS,
    SEVERITIES,
    CheckConfig,
    Finding,
    Severity,
    check_excluded,
    check_export_calibration,
    check_failed,
    contact_unusable,
    damaged,
    run_episode_checks,
    run_recording_checks,
    severity_rank,
    threshold_of,
    unreadable,
)
from .episode import EpisodeResult, EpisodeTask, episode_task
from .stats import RecordingStats, recording_stats
from .tags import episode_gripper, tag_section

__all__ = [
    "CHECKS",
    "CheckConfig",
    "Finding",
    "ReportSummary",
    "build_report",
    "episode_task",
    "recording_stats",
]

FORMAT_VERSION = 1
REPORT_DIR = "report"
REPORT_JSON = "report.json"
CALIBRATION_FILE = "calibration.json"
CALIBRATION_PLOT = "calibration.png"
# Fewer drawn episodes than this are drawn in this process. Drawing one costs about 1 s;
# a spawned worker costs 5-8 s before its first episode (imports, librosa's first call),
# so on 2 cores 5 episodes took 19 s in a pool and 5 s in-process (bench_report.py).
_POOL_MIN_TASKS = 24


@dataclass(frozen=True)
class ReportSummary:
    """What one report run found and wrote.

    Attributes:
        out_dir: the report folder.
        json_path: ``report.json``.
        html_path: ``index.html``, None for ``fmt="json"``.
        findings: every finding, recording checks first.
        counts: findings per severity.
        episode_audio_s: seconds of episode audio measured (the benchmark's unit).
        seconds: wall time of the run.
        problems: episodes that could not be drawn, with why.
        notes: what the run did to the folder beyond writing the report (the HTML pages
            of an earlier run removed by a JSON report).
    """

    out_dir: Path | str
    json_path: Path | str
    html_path: Path | str | None
    findings: tuple[Finding, ...]
    counts: dict[str, int]
    recordings: int
    episodes: int
    episode_audio_s: float
    seconds: float
    problems: tuple[str, ...] = field(default=())
    notes: tuple[str, ...] = field(default=())

    def at_least(self, severity: Severity) -> tuple[Finding, ...]:
        """Findings of ``severity`` or worse."""
        rank = severity_rank(severity)
        return tuple(f for f in self.findings if severity_rank(f.severity) >= rank)


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]", "_", name)[:80]


def _pseudo_episodes(ws: Workspace) -> list[Episode]:
    """One episode per recording (all but mapping/calibration videos), for unsplit workspaces."""
    out: list[Episode] = []
    for rec in ws.recordings():
        if rec.role in ("mapping", "gripper_calibration"):
            continue
        out.append(
            Episode(
                episode_id=rec.recording_id,
                episode_index=len(out),
                recording_id=rec.recording_id,
                start_s=0.0,
                end_s=rec.duration_s,
                start_frame=0,
                stop_frame=rec.n_frames,
                # the samples at video-clock 0 and at the end (zero-filled where the audio
                # stream starts late), as split computes them
                audio_start_sample=round(-rec.audio_start_s * rec.sample_rate_hz),
                audio_stop_sample=round((rec.duration_s - rec.audio_start_s) * rec.sample_rate_hz),
                source="file",
            )
        )
    return out


def _calibration(ws: Workspace, out_dir: Path, copy_plot: bool) -> dict[str, Any] | None:
    """The workspace's calibration, its plot copied into the report (HTML only); None
    when the workspace has none."""
    path = ws.path(CALIBRATION_FILE)
    if not ws.location.exists(CALIBRATION_FILE):
        return None
    try:
        doc = ws.location.read_json(CALIBRATION_FILE, "calibration")
    except (SchemaError, OSError) as err:
        return {"file": str(path), "error": str(err)}
    out: dict[str, Any] = {
        "file": str(path),
        "audio_video_offset_s": float(doc["audio_video_offset_s"]),
        "image_latency_s": float(doc["image_latency_s"]),
        "audio_latency_s": float(doc["audio_latency_s"]),
        "plot": None,
        "extra": _calibration_extra(doc),
    }
    # the plot the calibration names (calibrate-latency writes calibration.png beside it)
    named = doc.get("plot")
    plot = Path(named if isinstance(named, str) else CALIBRATION_PLOT).name
    if copy_plot and ws.location.exists(plot):
        (out_dir / CALIBRATION_PLOT).write_bytes(ws.location.read_bytes(plot))
        out["plot"] = CALIBRATION_PLOT
    return out


def _calibration_extra(doc: dict[str, Any]) -> dict[str, Any]:
    """The calibration's other plain facts (method, spread, taps used, recordings)."""
    skip = ("format_version", "kind", "audio_video_offset_s", "image_latency_s",
            "audio_latency_s", "plot")  # fmt: skip
    out: dict[str, Any] = {}
    for key, value in doc.items():
        if key in skip:
            continue
        if key in ("spread_s", "std_s") and isinstance(value, int | float):
            out[f"{key[:-2]}_ms"] = 1e3 * value  # a spread reads in milliseconds
        elif isinstance(value, str | int | float | bool):
            out[key] = value
        elif isinstance(value, list) and value and all(isinstance(v, str) for v in value):
            out[key] = ", ".join(value)
    return out


def _stats_json(s: RecordingStats) -> dict[str, Any]:
    names = ["contact", "environment"] + [f"ch{i}" for i in range(2, s.n_channels)]
    return {
        "audio_duration_s": s.audio_duration_s,
        "video_duration_s": s.video_duration_s,
        "audio_start_s": s.audio_start_s,
        "channels": [{"name": names[c], **ch.__dict__} for c, ch in enumerate(s.channels)],
        "channel_correlation": s.channel_correlation,
        "frames": dict(s.frames.__dict__),
        "imu": [dict(i.__dict__) for i in s.imu],
    }


def _recording_json(record: dict[str, Any], stats: RecordingStats | None) -> dict[str, Any]:
    video = record.get("video") or {}
    audio = record.get("audio") or {}
    return {
        "recording_id": record["recording_id"],
        "session_id": record["session_id"],
        "role": record["role"],
        "status": record["status"],
        "error": record.get("error"),
        "duration_s": (record.get("container") or {}).get("duration_s"),
        "frame_rate": video.get("frame_rate"),
        "n_frames": video.get("frame_count"),
        "width": video.get("width"),
        "height": video.get("height"),
        "sample_rate_hz": audio.get("sample_rate_hz"),
        "channels": audio.get("channels"),
        "camera": record.get("camera") or {},
        "stats": None if stats is None else _stats_json(stats),
    }


def _count(values: list[Any]) -> dict[str, int]:
    out: dict[str, int] = {}
    for v in values:
        if v is not None:
            out[str(v)] = out.get(str(v), 0) + 1
    return dict(sorted(out.items()))


def _dataset(
    ws: Workspace, episodes: list[Episode], source: str, stats: dict[str, RecordingStats]
) -> dict[str, Any]:
    records = ws.manifest["recordings"]
    ok = [r for r in records if r["status"] == "ok"]
    per_session = _count([r["session_id"] for r in records])
    cameras: dict[tuple[Any, ...], int] = {}
    for r in ok:
        cam = r.get("camera") or {}
        key = (cam.get("model"), cam.get("serial"), cam.get("firmware"))
        cameras[key] = cameras.get(key, 0) + 1
    imu: list[str] = [f for r in ok for f in (r.get("imu") or {}) if f in ("ACCL", "GYRO")]
    return {
        "sessions": [
            {
                "session_id": s["session_id"],
                "layout": s["layout"],
                "recordings": per_session.get(s["session_id"], 0),
            }
            for s in ws.manifest["sessions"]
        ],
        "recordings_ok": len(ok),
        "recordings_failed": len(records) - len(ok),
        "episodes": len(episodes),
        "episodes_source": source,
        "recording_hours": sum(r["container"]["duration_s"] for r in ok) / 3600,
        "episode_hours": sum(e.duration_s for e in episodes) / 3600,
        "sample_rates_hz": _count([r["audio"]["sample_rate_hz"] for r in ok]),
        "channels": _count([r["audio"]["channels"] for r in ok]),
        # the rate the camera ran at (median frame interval); the container's own rate
        # can be an average that counts dropped frames
        "frame_rates": _count(
            [
                stats[r["recording_id"]].frames.typical_rate
                if r["recording_id"] in stats
                else r["video"]["frame_rate"]
                for r in ok
            ]
        ),
        "resolutions": _count([f"{r['video']['width']}x{r['video']['height']}" for r in ok]),
        "imu_streams": _count(imu),
        "cameras": [
            {"model": m, "serial": s, "firmware": f, "recordings": n}
            for (m, s, f), n in sorted(cameras.items(), key=lambda kv: str(kv[0]))
        ],
    }


def _episode_json(e: Episode, r: EpisodeResult | None, error: str | None) -> dict[str, Any]:
    doc: dict[str, Any] = {
        "episode_id": e.episode_id,
        "episode_index": e.episode_index,
        "recording_id": e.recording_id,
        "task": e.task,
        "start_s": e.start_s,
        "end_s": e.end_s,
        "duration_s": e.duration_s,
        "start_frame": e.start_frame,
        "stop_frame": e.stop_frame,
        "n_frames": e.n_frames,
        "contact_share": 0.0,
        "onsets_s": [],
        "peak": None,
        "rms_db": None,
        "files": None,
        "thumbnail_times_s": [],
        "variants": [],
        "problems": [] if error is None else [error],
    }
    if r is None:
        return doc
    doc.update(
        contact_share=r.contact_share,
        onsets_s=list(r.onsets_s),
        peak=r.peak,
        rms_db=r.rms_db,
        thumbnail_times_s=list(r.thumbnail_times_s),
        variants=[v.__dict__ for v in r.variants],
        problems=list(r.problems),
    )
    if r.figure is not None:
        files = {"figure": r.figure, "thumbnails": r.thumbnails, "audio": r.audio}
        if r.spectrogram is not None:
            files["spectrogram"] = r.spectrogram
        if r.original is not None:
            files["original"] = r.original
        doc["files"] = files
    return doc


def _check_table(findings: list[Finding], t: CheckConfig) -> list[dict[str, Any]]:
    out = []
    for spec in CHECKS:
        hits = [f for f in findings if f.check == spec.name]
        out.append(
            {
                "check": spec.name,
                "severity": spec.severity,
                "scope": spec.scope,
                "unit": spec.unit,
                "threshold": threshold_of(spec, t),
                "description": spec.description,
                "fired": len(hits),
                "recordings": sorted({f.recording_id for f in hits if f.episode_id is None}),
                "episodes": sorted({f.episode_id for f in hits if f.episode_id is not None}),
            }
        )
    return out


def _prepare_out_dir(parent: Location, name: str) -> None:
    """Refuse to replace a folder that is not an earlier report."""
    out_dir = parent.child(name)
    if isinstance(out_dir, Path):
        is_other = out_dir.exists() and (
            not out_dir.is_dir()
            or (any(out_dir.iterdir()) and not (out_dir / REPORT_JSON).exists())
        )
    else:
        # an upload or replacement cut off half-way leaves a report's own files (or a
        # complete one beside it, under .replacing) without report.json: still ours
        ours = (f"{name}/{REPORT_JSON}", f"{name}/index.html", f"{name}/assets")
        is_other = parent.exists(name) and not (
            any(parent.exists(key) for key in ours)
            or parent.exists(f"{name}{REPLACING_SUFFIX}/{REPORT_JSON}")
        )
    if is_other:
        raise ConfigError(
            "output exists and is not a maniwav report (no report.json); choose another folder",
            out_dir,
        )


def build_report(
    ws_root: str | Path | Workspace,
    out_dir: str | Path | None = None,
    episodes: list[str] | None = None,
    fmt: Literal["html", "json"] = "html",
    *,
    thresholds: CheckConfig | None = None,
    workers: int | None = None,
    executor: ExecutorConfig | Executor | None = None,
    thumbnails: int = 8,
    episodes_per_page: int = html_out.EPISODES_PER_PAGE,
    progress: ProgressCallback = no_progress,
) -> ReportSummary:
    """Build the report of a workspace.

    Args:
        ws_root: the workspace folder or URL, or an opened :class:`Workspace`; it is
            opened once here and handed to every task.
        out_dir: the report folder (default ``WORKSPACE/report``); replaced as a whole
            when complete (``fmt="json"``: only its report.json is replaced, an HTML
            report there is kept). An existing folder that is not a report is refused.
        episodes: episode ids or indices to draw (default all); the checks always cover
            the whole workspace.
        fmt: ``"html"`` (figures, pages and report.json) or ``"json"`` (report.json only,
            no figures: fast, for scripts and CI).
        thresholds: check thresholds (defaults: :class:`CheckConfig`).
        workers: processes drawing episodes (None: one per core; fewer than 24 drawn
            episodes are drawn in this process, where they are faster). With a Dask
            ``executor`` config and no scheduler address: its local cluster's size.
        executor: where the per-recording and per-episode tasks run: None (local, as
            ``workers`` says), an :class:`ExecutorConfig` (opened for this call) or an
            open :class:`Executor` the caller keeps (a Dask client shared with other
            stages). On a cluster every task runs on the workers, which must see the
            workspace (a shared folder or object storage) and, for HTML, the report
            folder's parent (a shared folder) at the same paths, except for a report on
            object storage, whose episode files the workers send back; ``report.json``
            and the pages are assembled here.
        thumbnails: frames per episode in the thumbnail strip.
        episodes_per_page: episodes per HTML page (each page loads its images lazily).

    Raises:
        WorkspaceError: when ``ws_root`` is not a workspace, or an episode id is unknown.
        ConfigError: for a bad ``fmt``, an output folder that is not a report, or an
            executor that cannot be started (no Dask installed, no scheduler there).
    """
    t0 = time.perf_counter()
    if fmt not in ("html", "json"):
        raise ConfigError(f"unknown report format {fmt!r}; use 'html' or 'json'")
    if thumbnails < 1 or episodes_per_page < 1:
        raise ConfigError("thumbnails and episodes_per_page must be at least 1")
    ws = Workspace.of(ws_root)
    t = thresholds or CheckConfig()
    out_parent, out_name = (
        (ws.location, REPORT_DIR) if out_dir is None else parent_and_name(out_dir)
    )
    out = out_parent.child(out_name)
    remote_tasks = not (
        executor is None
        or isinstance(executor, LocalExecutor)
        or (isinstance(executor, ExecutorConfig) and executor.kind == "local")
    )
    # A report on object storage is built in a temporary folder here and uploaded; workers
    # elsewhere cannot write into it, so they send each episode's files back instead.
    return_files = remote_tasks and out_parent.remote
    _prepare_out_dir(out_parent, out_name)
    try:
        all_episodes = ws.episodes()
        source = "episodes.parquet"
    except StoredDataError:
        raise  # a damaged table is not "no split yet"
    except WorkspaceError:
        all_episodes = _pseudo_episodes(ws)
        source = "recordings"
    selected = select(all_episodes, episodes)  # unknown ids fail here, whatever the format
    drawn = {e.episode_id for e in selected} if fmt == "html" else set()

    records = ws.manifest["recordings"]
    ok_ids = [r["recording_id"] for r in records if r["status"] == "ok"]
    total = len(ok_ids) + len(all_episodes)
    done = 0
    progress(ProgressEvent("report", 0, total))
    findings: list[Finding] = [f for r in records for f in check_failed(r)]
    findings += check_export_calibration(read_records(ws.location))
    findings += [
        f
        for e in all_episodes
        for f in check_excluded(e.episode_id, e.recording_id, e.excluded, e.note)
    ]
    problems: list[str] = []
    stats: dict[str, RecordingStats] = {}
    with open_executor(executor, workers) as run_on:
        local = isinstance(run_on, LocalExecutor)
        # the recording pass reads audio once, sequentially: I/O bound, so locally no
        # process pool; on a cluster the reading is what the workers are there for
        failed: dict[str, str] = {}
        damaged_ids: set[str] = set()
        stat_tasks = [(i, (ws, i)) for i in ok_ids]
        for outcome in _run(run_on, recording_stats, stat_tasks, 1):
            done += 1
            msg = None
            if outcome.value is not None:
                stats[outcome.key] = outcome.value
            else:
                msg = failed[outcome.key] = _one_line(outcome.error)
                if isinstance(outcome.error, StoredDataError):
                    damaged_ids.add(outcome.key)
            progress(ProgressEvent("report", done, total, item=outcome.key, message=msg))
        # checks in manifest order, whatever order the tasks finished in
        for rec_id in ok_ids:
            if rec_id in stats:
                findings += run_recording_checks(stats[rec_id], t)
            elif rec_id in damaged_ids:
                findings.append(damaged(rec_id, failed[rec_id]))
            else:
                findings.append(unreadable(rec_id, failed[rec_id]))

        # built here and renamed into place (or uploaded) as a whole in both formats: a
        # JSON report next to pages of an older run would contradict them
        notes: list[str] = []
        if fmt == "json" and out_parent.exists(f"{out_name}/index.html"):
            notes.append(
                "removed the HTML pages of an earlier report from the folder (they showed "
                "an older run than this report.json); run the report without -f json to "
                "draw them again"
            )
        commit = out_parent.output(
            out_name, commit_keys=("index.html", REPORT_JSON) if fmt == "html" else (REPORT_JSON,)
        )
        with commit as tmp:
            tmp.mkdir(parents=True)
            variants, aug_summary = read_augmentation(ws, all_episodes, drawn)
            results: dict[str, EpisodeResult] = {}
            errors: dict[str, str] = {}
            tasks = []
            for e in all_episodes:
                s = stats.get(e.recording_id)
                if s is None:
                    errors[e.episode_id] = f"recording {e.recording_id} could not be measured"
                    done += 1  # nothing to run: its recording's failure was reported above
                    progress(ProgressEvent("report", done, total, item=e.episode_id))
                    continue
                task = EpisodeTask(
                    workspace=ws,
                    episode=e,
                    report_dir=tmp,
                    assets_dir=tmp / "assets" / f"{e.episode_index:05d}-{_safe(e.episode_id)}",
                    floor_db=s.channels[0].floor_db if s.channels else -120.0,
                    contact_unusable=contact_unusable(s, t),
                    render=e.episode_id in drawn,
                    thumbnails=thumbnails,
                    variants=tuple(variants.get(e.episode_id, ())),
                    return_files=return_files,
                )
                tasks.append((e.episode_id, (task,)))
            # Locally: measuring an episode only reads its audio, cheaper than starting a
            # process; drawing decodes video and renders PNGs, worth a pool once there are
            # a few. A cluster's workers are running already: every task goes there.
            light = [item for item in tasks if not item[1][0].render]
            heavy = [item for item in tasks if item[1][0].render]
            pool = None if len(heavy) >= _POOL_MIN_TASKS else 1
            if local:
                outcomes: Iterator[TaskOutcome[EpisodeResult]] = itertools.chain(
                    _run(run_on, episode_task, light, 1), _run(run_on, episode_task, heavy, pool)
                )
            else:
                outcomes = run_on.map_unordered(episode_task, tasks)
            for ep_outcome in outcomes:
                if isinstance(ep_outcome.error, StorageError):
                    # a full disk is no episode's fault: stop, so that the report being
                    # replaced is kept whole instead of one with episodes "not drawn"
                    raise ep_outcome.error
                done += 1
                msg = None
                if ep_outcome.value is not None:
                    for rel, data in ep_outcome.value.files:  # sent back by a worker
                        (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
                        (tmp / rel).write_bytes(data)
                    results[ep_outcome.key] = replace(ep_outcome.value, files=())
                else:
                    msg = errors[ep_outcome.key] = _one_line(ep_outcome.error)
                progress(ProgressEvent("report", done, total, item=ep_outcome.key, message=msg))
            # results, problems and checks in episode order, not completion order
            by_id = {e.episode_id: e for e in all_episodes}
            results = dict(sorted(results.items(), key=lambda kv: by_id[kv[0]].episode_index))
            for e in all_episodes:
                if e.episode_id in errors and stats.get(e.recording_id) is not None:
                    problems.append(f"{e.episode_id}: {errors[e.episode_id]}")
            for key, result in results.items():
                s = stats[by_id[key].recording_id]
                findings += run_episode_checks(result.measure(contact_unusable(s, t)), t)

            tags = TagReader(ws)  # each recording's detections decoded once for the report
            tag_rows, tag_findings = tag_section(ws, ok_ids, tags)
            findings += tag_findings
            all_poses = ws.poses()  # widths of umi-plan episodes
            counts: dict[str, int] = {
                sev: sum(f.severity == sev for f in findings) for sev in SEVERITIES
            }
            doc: dict[str, Any] = {
                "format_version": FORMAT_VERSION,
                "kind": "maniwav-report",
                "tool": {"name": "maniwav-data", "version": __version__},
                "created_utc": datetime.now(UTC).isoformat(timespec="seconds"),
                "workspace": str(ws.location),
                "format": fmt,
                "dataset": _dataset(ws, all_episodes, source, stats),
                "thresholds": dict(t.__dict__),
                "checks": _check_table(findings, t),
                "findings": [f.to_json() for f in findings],
                "counts": counts,
                "recordings": [_recording_json(r, stats.get(r["recording_id"])) for r in records],
                "episodes": [
                    {
                        **_episode_json(e, results.get(e.episode_id), errors.get(e.episode_id)),
                        "gripper_width": episode_gripper(ws, e, all_poses.get(e.episode_id), tags),
                    }
                    for e in all_episodes
                ],
                "tags": tag_rows,
                "calibration": _calibration(ws, tmp, copy_plot=fmt == "html"),
                "augmentation": aug_summary,
                "html": "index.html" if fmt == "html" else None,
            }
            doc = _finite(doc)
            validate(doc, "report", tmp / REPORT_JSON)
            write_json_atomic(tmp / REPORT_JSON, doc)
            if fmt == "html":
                html_out.write_html(tmp, doc, episodes_per_page)
    return ReportSummary(
        out_dir=out,
        json_path=out_parent.child(f"{out_name}/{REPORT_JSON}"),
        html_path=out_parent.child(f"{out_name}/index.html") if fmt == "html" else None,
        findings=tuple(findings),
        counts=counts,
        recordings=len(records),
        episodes=len(all_episodes),
        episode_audio_s=sum(r.audio_s for r in results.values()),
        seconds=time.perf_counter() - t0,
        problems=tuple(problems),
        notes=tuple(notes),
    )


T = TypeVar("T")


def _run(
    run_on: Executor, fn: Callable[..., T], tasks: Sequence[Task], local_workers: int | None
) -> Iterator[TaskOutcome[T]]:
    """``tasks`` on ``run_on``; on a local executor with ``local_workers`` processes
    (1: in this process; None: the executor's own count)."""
    if isinstance(run_on, LocalExecutor):
        return LocalExecutor(local_workers or run_on.workers).map_unordered(fn, tasks)
    return run_on.map_unordered(fn, tasks)


def _one_line(err: BaseException | None) -> str:
    if isinstance(err, ManiwavError):
        return err.one_line()
    return f"{type(err).__name__}: {err}"


def _finite(value: Any) -> Any:
    """JSON has no NaN/inf: replace them with None, recursively."""
    if isinstance(value, float):
        return value if value == value and abs(value) != float("inf") else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value
