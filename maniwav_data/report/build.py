"""``build_report``: the report of a workspace, built in a folder beside the target and
renamed (or uploaded) into place when complete.

It runs the recording and episode passes (:mod:`.passes`) through one executor, collects
the findings of the checks (:mod:`.checks`) in manifest and episode order, and writes
``report.json`` (:mod:`.document`) and, for HTML, the pages (:mod:`.html`).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from maniwav_data.config.report import ReportConfig
from maniwav_data.errors import ConfigError, StoredDataError, WorkspaceError
from maniwav_data.execution.executor import (
    Executor,
    ExecutorConfig,
    LocalExecutor,
    open_executor,
)
from maniwav_data.progress import ProgressCallback, no_progress
from maniwav_data.store.atomic import write_json_atomic
from maniwav_data.store.episodes import Episode, select
from maniwav_data.store.export_records import read_records
from maniwav_data.store.location import Location, parent_and_name
from maniwav_data.store.schema import validate
from maniwav_data.store.workspace import Workspace
from maniwav_data.tags import TagReader
from maniwav_data.version import tool_record

from . import html as html_out
from .augmentation import read_augmentation
from .calibration import calibration_section
from .checks import (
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
    unreadable,
)
from .document import (
    FORMAT_VERSION,
    check_table,
    dataset_json,
    episode_json,
    finite,
    recording_json,
    severity_counts,
)
from .episode import EpisodeResult
from .passes import EpisodePass, EpisodePlan, RecordingPass, Steps, measure_recordings, run_episodes
from .stats import RecordingStats
from .tags import episode_gripper, tag_section

REPORT_DIR = "report"
REPORT_JSON = "report.json"


@dataclass(frozen=True)
class ReportSummary:
    """What one report run found and wrote.

    Attributes:
        out_dir: the report folder.
        json_path: ``report.json``.
        html_path: ``index.html``, None for ``format="json"``.
        findings: every finding, recording checks first.
        counts: findings per severity.
        episode_audio_s: seconds of episode audio measured (the benchmark's unit).
        seconds: wall time of the run.
        problems: episodes that could not be drawn, with why.
        notes: what the run did to the folder beyond writing the report (the HTML pages
            of an earlier run removed by a JSON report).
        failing: the findings at ``config.fail_on`` or worse, which fail the run (none
            without ``fail_on``).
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
    failing: tuple[Finding, ...] = field(default=())

    def at_least(self, severity: Severity) -> tuple[Finding, ...]:
        """Findings of ``severity`` or worse."""
        return _at_least(self.findings, severity)


def _at_least(findings: Sequence[Finding], severity: str | None) -> tuple[Finding, ...]:
    """The findings of ``severity`` or worse; none for None."""
    if severity is None:
        return ()
    rank = severity_rank(severity)
    return tuple(f for f in findings if severity_rank(f.severity) >= rank)


def build_report(
    workspace: str | Path | Location | Workspace,
    out_dir: str | Path | Location | None = None,
    config: ReportConfig | None = None,
    *,
    episodes: list[str] | None = None,
    workers: int | None = None,
    executor: ExecutorConfig | Executor | None = None,
    progress: ProgressCallback = no_progress,
) -> ReportSummary:
    """Build the report of a workspace.

    Args:
        workspace: the workspace folder or URL, or an opened :class:`Workspace`; it is
            opened once here and handed to every task.
        out_dir: the report folder (default ``WORKSPACE/report``); replaced as a whole
            when complete (``format="json"``: only its report.json is replaced, an HTML
            report there is kept). An existing folder that is not a report is refused.
        config: the format (``"html"``: figures, pages and report.json; ``"json"``:
            report.json only, no figures: fast, for scripts and CI), the thumbnails and
            episodes per page, the check thresholds and the severity that fails the run
            (:class:`ReportConfig`; default: its defaults).
        episodes: episode ids or indices to draw (default all); the checks always cover
            the whole workspace.
        workers: processes drawing episodes (None: one per core; fewer than 24 drawn
            episodes are drawn in this process, where they are faster). With a Dask
            ``executor`` config and no scheduler address: its local cluster's size.
        executor: where the per-recording and per-episode tasks run: None (local, as
            ``workers`` says), an :class:`ExecutorConfig` (opened for this call) or an
            open :class:`Executor` the caller keeps. Workers of a cluster must see the
            workspace and, for HTML, the report folder's parent at the same paths (for
            a report on object storage they send its files back); ``report.json`` and
            the pages are assembled here (docs/scale-out.md).

    Raises:
        WorkspaceError: when ``workspace`` is not a workspace, or an episode id is unknown.
        ConfigError: for an output folder that is not a report, or an executor that
            cannot be started (no Dask installed, no scheduler there).
    """
    t0 = time.perf_counter()
    config = config or ReportConfig()
    fmt, t = config.format, config.checks
    ws = Workspace.of(workspace)
    default = (ws.location, REPORT_DIR)
    out_parent, out_name = default if out_dir is None else parent_and_name(out_dir)
    _prepare_out_dir(out_parent, out_name)
    all_episodes, source = _episodes_of(ws)
    selected = select(all_episodes, episodes)  # unknown ids fail here, whatever the format
    drawn = {e.episode_id for e in selected} if fmt == "html" else set()
    records = ws.manifest["recordings"]
    ok_ids = [r["recording_id"] for r in records if r["status"] == "ok"]
    steps = Steps(progress, len(ok_ids) + len(all_episodes))
    findings = _workspace_findings(ws, records, all_episodes)
    with open_executor(executor, workers) as run_on:
        measured = measure_recordings(run_on, ws, ok_ids, steps)
        findings += _recording_findings(ok_ids, measured, t)
        # built here and renamed into place (or uploaded) as a whole in both formats: a
        # JSON report next to pages of an older run would contradict them
        notes = _replaced_pages_note(out_parent, out_name, fmt)
        commit_keys = ("index.html", REPORT_JSON) if fmt == "html" else (REPORT_JSON,)
        with out_parent.output(out_name, commit_keys=commit_keys) as tmp:
            tmp.mkdir(parents=True)
            variants, aug_summary = read_augmentation(ws, all_episodes, drawn)
            return_files = _workers_send_files(executor, out_parent)
            plan = EpisodePlan(tmp, t, drawn, config.thumbnails, variants, return_files)
            passed = run_episodes(run_on, ws, all_episodes, measured.stats, plan, steps)
            findings += _episode_findings(passed.results, measured.stats, t)
            tags = TagReader(ws)  # each recording's detections decoded once for the report
            tag_rows, tag_findings = tag_section(ws, ok_ids, tags)
            findings += tag_findings
            dataset = dataset_json(ws, all_episodes, source, measured.stats)
            sections = {
                "recordings": _recording_rows(records, measured.stats),
                "episodes": _episode_rows(ws, all_episodes, passed, tags),
                "tags": tag_rows,
                "calibration": calibration_section(ws, tmp, copy_plot=fmt == "html"),
                "augmentation": aug_summary,
            }
            doc = _document(ws, fmt, t, findings, dataset, sections)
            _write_report(tmp, doc, fmt, config.episodes_per_page)
    return ReportSummary(
        out_dir=(out_parent / out_name).path,
        json_path=(out_parent / f"{out_name}/{REPORT_JSON}").path,
        html_path=(out_parent / f"{out_name}/index.html").path if fmt == "html" else None,
        findings=tuple(findings),
        counts=doc["counts"],
        recordings=len(records),
        episodes=len(all_episodes),
        episode_audio_s=sum(r.audio_s for r in passed.results.values()),
        seconds=time.perf_counter() - t0,
        problems=passed.failed,
        notes=tuple(notes),
        failing=_at_least(findings, config.fail_on),
    )


def _workers_send_files(executor: ExecutorConfig | Executor | None, parent: Location) -> bool:
    """Whether episode tasks send their files back instead of writing them: a report on
    object storage is built in a temporary folder here and uploaded, and workers on other
    machines cannot write into it."""
    runs_here = (
        executor is None
        or isinstance(executor, LocalExecutor)
        or (isinstance(executor, ExecutorConfig) and executor.kind == "local")
    )
    return not runs_here and parent.remote


def _prepare_out_dir(parent: Location, name: str) -> None:
    """Refuse to replace a folder that is not an earlier report."""
    out_dir = parent / name
    if not out_dir.remote:
        local = out_dir.local
        is_other = local.exists() and (
            not local.is_dir() or (any(local.iterdir()) and not (local / REPORT_JSON).exists())
        )
    else:
        # an upload or replacement cut off half-way leaves a report's own files (or a
        # complete one beside it, under .replacing) without report.json: still ours
        ours = (f"{name}/{REPORT_JSON}", f"{name}/index.html", f"{name}/assets")
        is_other = parent.exists(name) and not (
            any(parent.exists(key) for key in ours) or out_dir.replacing.exists(REPORT_JSON)
        )
    if is_other:
        raise ConfigError(
            "output exists and is not a maniwav report (no report.json); choose another folder",
            out_dir,
        )


def _replaced_pages_note(parent: Location, name: str, fmt: str) -> list[str]:
    """What a JSON report tells about the HTML pages of an earlier run it replaces."""
    if fmt == "json" and parent.exists(f"{name}/index.html"):
        return [
            "removed the HTML pages of an earlier report from the folder (they showed "
            "an older run than this report.json); run the report without -f json to "
            "draw them again"
        ]
    return []


def _episodes_of(ws: Workspace) -> tuple[list[Episode], str]:
    """The workspace's episodes and where they come from: its episodes table, or one per
    recording when it is not split yet."""
    try:
        return ws.episodes(), "episodes.parquet"
    except StoredDataError:
        raise  # a damaged table is not "no split yet"
    except WorkspaceError:
        return _pseudo_episodes(ws), "recordings"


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


def _workspace_findings(
    ws: Workspace, records: list[dict[str, Any]], episodes: list[Episode]
) -> list[Finding]:
    """Findings that need no measurement: failed ingests, exports made with another
    calibration, excluded episodes."""
    findings: list[Finding] = [f for r in records for f in check_failed(r)]
    findings += check_export_calibration(read_records(ws.location))
    findings += [
        f
        for e in episodes
        for f in check_excluded(e.episode_id, e.recording_id, e.excluded, e.note)
    ]
    return findings


def _recording_findings(
    recording_ids: list[str], measured: RecordingPass, t: CheckConfig
) -> list[Finding]:
    """The recording checks, in manifest order whatever order the tasks finished in."""
    findings: list[Finding] = []
    for rec_id in recording_ids:
        if rec_id in measured.stats:
            findings += run_recording_checks(measured.stats[rec_id], t)
        elif rec_id in measured.damaged:
            findings.append(damaged(rec_id, measured.failed[rec_id]))
        else:
            findings.append(unreadable(rec_id, measured.failed[rec_id]))
    return findings


def _episode_findings(
    results: dict[str, EpisodeResult], stats: dict[str, RecordingStats], t: CheckConfig
) -> list[Finding]:
    """The episode checks, in episode order."""
    findings: list[Finding] = []
    for result in results.values():
        unusable = contact_unusable(stats[result.recording_id], t)
        findings += run_episode_checks(result.measure(unusable), t)
    return findings


def _recording_rows(
    records: list[dict[str, Any]], stats: dict[str, RecordingStats]
) -> list[dict[str, Any]]:
    """The ``recordings`` section, in manifest order."""
    return [recording_json(r, stats.get(r["recording_id"])) for r in records]


def _episode_rows(
    ws: Workspace, episodes: list[Episode], passed: EpisodePass, tags: TagReader
) -> list[dict[str, Any]]:
    """The ``episodes`` section, with each episode's gripper width."""
    all_poses = ws.poses()  # widths of umi-plan episodes
    return [
        {
            **episode_json(e, passed.results.get(e.episode_id), passed.errors.get(e.episode_id)),
            "gripper_width": episode_gripper(ws, e, all_poses.get(e.episode_id), tags),
        }
        for e in episodes
    ]


def _document(
    ws: Workspace,
    fmt: str,
    t: CheckConfig,
    findings: list[Finding],
    dataset: dict[str, Any],
    sections: dict[str, Any],
) -> dict[str, Any]:
    """``report.json``: the run's header, ``dataset``, the checks and findings, and the
    other ``sections`` (recordings, episodes, tags, calibration, augmentation)."""
    doc: dict[str, Any] = {
        "format_version": FORMAT_VERSION,
        "kind": "maniwav-report",
        "tool": tool_record(),
        "created_utc": datetime.now(UTC).isoformat(timespec="seconds"),
        "workspace": str(ws.location),
        "format": fmt,
        "dataset": dataset,
        "thresholds": dict(t.__dict__),
        "checks": check_table(findings, t),
        "findings": [f.to_json() for f in findings],
        "counts": severity_counts(findings),
        **sections,
        "html": "index.html" if fmt == "html" else None,
    }
    out: dict[str, Any] = finite(doc)
    return out


def _write_report(folder: Path, doc: dict[str, Any], fmt: str, episodes_per_page: int) -> None:
    """Validate and write ``report.json`` into ``folder``, and the pages for HTML."""
    validate(doc, "report", folder / REPORT_JSON)
    write_json_atomic(folder / REPORT_JSON, doc)
    if fmt == "html":
        html_out.write_html(folder, doc, episodes_per_page)
