"""``maniwav ingest``: discover recordings, probe them, extract audio and telemetry.

The work per recording is :func:`ingest_recording`, a pure task of (discovered recording,
workspace location, config) that probes the chapters, writes one zarr store
(:mod:`.arrays`) and returns the manifest record; it never raises for a bad file, it
returns a ``failed`` record that says why. :func:`ingest` plans those tasks against the
workspace (skipping unchanged sources, re-linking moved ones), runs them, and writes the
merged manifest atomically.
"""

from __future__ import annotations

import dataclasses
import hashlib
import time
from collections.abc import Sequence
from contextlib import ExitStack
from dataclasses import asdict, dataclass, field
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

from maniwav_data.config.ingest import IngestConfig
from maniwav_data.errors import InputError, ManiwavError, MediaError, StoredDataError
from maniwav_data.execution.executor import Executor, ExecutorConfig, run_tasks
from maniwav_data.media.probe import ProbeResult, open_media, probe
from maniwav_data.progress import ProgressCallback, ProgressEvent, no_progress
from maniwav_data.store.atomic import sweep_folder
from maniwav_data.store.checked import bind_chunks, check_store, open_group_checked
from maniwav_data.store.files import EPISODES_FILE
from maniwav_data.store.location import Location
from maniwav_data.store.workspace import MANIFEST, RECORDINGS_DIR, REPAIR, Workspace, new_manifest
from maniwav_data.store.writer_lock import workspace_lock
from maniwav_data.version import tool_record

from .arrays import ChapterClock, WrittenArrays, chapter_clock, pts_offsets, write_arrays
from .discover import DiscoveredRecording, Discovery, discover
from .identity import Matcher, split_by_camera

_FINGERPRINT_BYTES = 1 << 20


@dataclass(frozen=True)
class IngestSummary:
    """What one ingest did.

    Attributes:
        workspace: the workspace folder.
        ingested: recordings ingested ok in this run (failed ones are in ``failed``).
        skipped: recordings whose sources were unchanged since the last run.
        failed: ``(recording id, one-line reason)`` per failed recording.
        hours: total duration of the workspace's ok recordings, in hours.
        rebuilt: recordings whose store was damaged (a chunk missing) and was rebuilt.
        kept: recordings whose re-ingest failed and whose earlier, whole store was kept.
        warnings: ``(recording id, one line)`` per part of an ingested recording left out
            as damaged in this run (the recording is ok; the manifest keeps the notes);
            ``(session id, line)`` per GoPro chapter missing from a capture, and one per
            file number whose chapters came from different cameras (split apart).
        new: recordings the workspace did not have (by content, not path).
        moved: ``(recording id, old path, new path)`` of recordings found at other paths
            whose old paths are gone: re-linked under their id, not ingested again.
        duplicated: ``(path, recording id)`` of captures the workspace already has at
            paths that still exist (a second copy), or given twice: not ingested.
        split_needed: there is something for ``split`` to do: a recording was ingested
            in this run, or the workspace has ok recordings and no episodes table yet
            (False when nothing was new, changed or rebuilt since the last split).
    """

    workspace: Path | str
    ingested: tuple[str, ...]
    skipped: tuple[str, ...]
    failed: tuple[tuple[str, str], ...]
    hours: float
    recordings: int
    rebuilt: tuple[str, ...] = ()
    kept: tuple[str, ...] = ()
    warnings: tuple[tuple[str, str], ...] = ()
    new: tuple[str, ...] = ()
    moved: tuple[tuple[str, str, str], ...] = ()
    duplicated: tuple[tuple[str, str], ...] = ()
    split_needed: bool = True


def fingerprint(path: Path | str | Location) -> dict[str, Any]:
    """Size, mtime and a sha256 of the size, first and last MiB: cheap change detection."""
    where = Location.of(path)
    if where.remote:  # an object on storage: metadata and ranged reads, no download
        return where.fingerprint()
    path = Path(str(path))
    stat = path.stat()
    digest = hashlib.sha256(str(stat.st_size).encode())
    with path.open("rb") as fh:
        digest.update(fh.read(_FINGERPRINT_BYTES))
        if stat.st_size > _FINGERPRINT_BYTES:
            fh.seek(max(_FINGERPRINT_BYTES, stat.st_size - _FINGERPRINT_BYTES))
            digest.update(fh.read(_FINGERPRINT_BYTES))
    return {
        "path": str(path.resolve()),
        "size_bytes": stat.st_size,
        "mtime_ns": stat.st_mtime_ns,
        "fingerprint": digest.hexdigest(),
    }


def _start_time_utc(creation_time: str | None, seconds_of_day_s: float | None) -> str | None:
    """UMI's start time: the date of ``creation_time`` plus the timecode's time of day."""
    if not creation_time:
        return None
    try:
        created = datetime.fromisoformat(creation_time.replace("Z", "+00:00"))
    except ValueError:
        return None
    if seconds_of_day_s is None:
        return created.astimezone(UTC).isoformat()
    midnight = created.replace(hour=0, minute=0, second=0, microsecond=0)
    return (midnight + timedelta(seconds=seconds_of_day_s)).isoformat()


def _check_chapters(probes: list[ProbeResult]) -> None:
    first = probes[0]
    for p in probes[1:]:
        for attr in ("codec", "width", "height", "frame_rate", "time_base"):
            if getattr(p.video, attr) != getattr(first.video, attr):
                raise MediaError(
                    f"chapter {p.path.name} differs from {first.path.name} in video {attr}", p.path
                )
        if p.camera.serial and first.camera.serial and p.camera.serial != first.camera.serial:
            raise MediaError(  # discovery splits local files; this guards the rest
                f"chapter {p.path.name} is from another camera (serial {p.camera.serial}) "
                f"than {first.path.name} (serial {first.camera.serial})",
                p.path,
            )
        if (p.audio.sample_rate_hz, p.audio.channels) != (
            first.audio.sample_rate_hz,
            first.audio.channels,
        ):
            raise MediaError(f"chapter {p.path.name} differs in audio format", p.path)


def _record(
    rec: DiscoveredRecording, sources: list[dict[str, Any]], error: str | None = None
) -> dict[str, Any]:
    """A manifest record of ``rec``, failed with ``error`` until ingest fills it in."""
    return {
        "recording_id": rec.recording_id,
        "session_id": rec.session_id,
        "role": rec.role,
        "status": "failed",
        "error": error,
        "sources": sources,
        "arrays": None,
    }


def _ok_fields(
    rel: str, probes: list[ProbeResult], clock: ChapterClock, written: WrittenArrays
) -> dict[str, Any]:
    """The manifest fields of a recording ingested into the store ``rel``."""
    first = probes[0]
    chapter_start_s = clock.start_s
    duration_s = chapter_start_s[-1] + probes[-1].video.duration_s
    video = asdict(first.video)
    video.update(frame_count=sum(p.video.frame_count for p in probes), duration_s=duration_s)
    tc = first.timecode
    fields: dict[str, Any] = {
        "status": "ok",
        "arrays": rel,
        "container": {
            "format": first.format_name,
            "duration_s": duration_s,
            "chapters": len(probes),
            "chapter_start_s": chapter_start_s,
            "chapter_frame_counts": [p.video.frame_count for p in probes],
            # global frame_pts = local pts + offset (per chapter), for decoding by index
            "chapter_pts_offsets": pts_offsets(probes, clock),
        },
        "video": video,
        "audio": written.audio,
        "camera": asdict(first.camera),
        "timecode": None
        if tc is None
        else {
            "text": tc.text,
            "drop_frame": tc.drop_frame,
            "frame_number": tc.frame_number,
            "seconds_of_day_s": tc.seconds_of_day_s,
        },
        "creation_time": first.creation_time,
        "start_time_utc": _start_time_utc(first.creation_time, tc.seconds_of_day_s if tc else None),
        "imu": written.imu,
    }
    if written.warnings:
        fields["warnings"] = written.warnings
    return fields


def ingest_recording(
    rec: DiscoveredRecording,
    workspace: Location | str | Path,
    config: IngestConfig,
    sources: list[dict],
) -> dict[str, Any]:
    """Probe and extract one recording; return its manifest record (never raises for bad input).

    Args:
        rec: what discovery found.
        workspace: where the workspace is being built (it has no manifest yet on a first
            ingest, so there is no opened workspace to hand over); arrays go to
            ``recordings/<id>.zarr`` (built locally, then renamed into place or uploaded).
        config: ingest options.
        sources: fingerprints of ``rec.chapters`` (computed by the caller).
    """
    t0 = time.perf_counter()
    record = _record(rec, sources)
    local: list[Path] = []
    try:
        rel = f"{RECORDINGS_DIR}/{rec.recording_id}.zarr"
        with ExitStack() as stack:
            # an object on storage is fetched to a local file first: PyAV needs to seek
            local = [stack.enter_context(Location.of(c).as_local()) for c in rec.chapters]
            # one open per chapter: probing, audio and telemetry share it
            containers = [stack.enter_context(open_media(path)) for path in local]
            probes = [probe(path, c) for path, c in zip(local, containers, strict=True)]
            _check_chapters(probes)
            clock = chapter_clock(probes)
            with Location.of(workspace).output(rel, commit_keys=("zarr.json",)) as tmp:
                written = write_arrays(
                    tmp,
                    rec.recording_id,
                    probes,
                    containers,
                    clock,
                    audio_chunk_samples=config.audio_chunk_samples,
                    read_imu=config.read_imu,
                )
                bind_chunks(tmp, rec.recording_id)
        record.update(_ok_fields(rel, probes, clock, written))
    except ManiwavError as err:
        record["error"] = err.one_line()
    except Exception as err:
        name = rec.chapters[0]
        record["error"] = f"{name}: unexpected {type(err).__name__}: {err}"
    record["error"] = _source_names(record["error"], local, rec.chapters)  # URLs, not copies
    record["probe_seconds"] = time.perf_counter() - t0
    return record


def _source_names(
    text: str | None, local: Sequence[Path], sources: Sequence[str | Path]
) -> str | None:
    """``text`` (an error message) naming each source as given, not its local copy."""
    if text is None:
        return None
    for path, src in zip(local, sources, strict=False):
        if str(path) != str(src):
            text = text.replace(str(path), str(src))
    return text


def ingest(
    sources: Sequence[str | Path | Location],
    workspace: str | Path | Location,
    *,
    workers: int | None = None,
    config: IngestConfig | None = None,
    progress: ProgressCallback = no_progress,
    executor: ExecutorConfig | Executor | None = None,
) -> IngestSummary:
    """Ingest recordings from ``sources`` into the workspace folder ``workspace``.

    Re-running skips recordings whose sources are unchanged (size, mtime and a hash of the
    head and tail); ``config.force`` redoes them. Failed recordings are retried on every run.
    ``executor`` runs the per-recording tasks elsewhere (a Dask cluster, see
    docs/scale-out.md); its workers must reach the sources and the workspace folder.
    A source may be an fsspec URL (``s3://bucket/prefix``): each task fetches its objects
    to a temporary local file, and the manifest records the URL.

    Raises:
        InputError: when a source does not exist or no recording is found at all.
    """
    config = config or IngestConfig()
    loc = Location.of(workspace)
    discovery = discover(list(sources))
    if not discovery.recordings:
        where = ", ".join(str(s) for s in sources)
        if discovery.errors:
            raise discovery.errors[0]
        raise InputError("no recordings (.mp4) found", where)
    loc.makedirs()
    with workspace_lock(loc, "ingest"):
        return _ingest_locked(discovery, loc, workers, config, progress, executor)


def _read_manifest(loc: Location, force: bool) -> dict[str, Any] | None:
    try:
        return Workspace.open(loc).manifest if loc.exists(MANIFEST) else None
    except ManiwavError:
        if not force:
            raise
        return None


def _store_whole(loc: Location, rel: str) -> bool:
    """Whether the store ``rel`` is there with every chunk of every array."""
    if not loc.exists(f"{rel}/zarr.json"):
        return False
    try:
        group = open_group_checked(lambda: loc.open_group(rel), loc.child(rel), REPAIR)
        check_store(group, loc.child(rel), REPAIR)
    except StoredDataError:
        return False
    return True


@dataclass(frozen=True)
class _Plan:
    """What ingest does with each discovered recording, decided before any task runs
    (:func:`_plan` fills it in).

    Attributes:
        tasks: ``(recording id, ingest_recording's arguments)`` per recording to ingest.
        recordings: recording id -> the discovered recording, per task.
        sources: recording id -> the fingerprints of its chapters, per task.
        records: the manifest's records as they stand before the tasks run: the earlier
            ones, moved ones re-linked at their new paths, and a failed record per
            recording whose files could not be read (listed in ``unreadable``).
        skipped: ids whose sources are unchanged and whose stores are whole.
        rebuilt: ids whose sources are unchanged but whose stores are damaged (tasks).
        new: ids the workspace did not have.
        moved: ``(recording id, old first path, new first path)``.
        duplicated: ``(path, id of the recording it repeats)``.
        relinked_sessions: session id -> its new root, for sessions whose folder moved.
        final_id: discovered recording id -> the id it is kept under.
    """

    records: dict[str, dict[str, Any]]
    tasks: list[tuple[str, tuple[Any, ...]]] = field(default_factory=list)
    recordings: dict[str, DiscoveredRecording] = field(default_factory=dict)
    sources: dict[str, list[dict[str, Any]]] = field(default_factory=dict)
    unreadable: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    rebuilt: list[str] = field(default_factory=list)
    new: list[str] = field(default_factory=list)
    moved: list[tuple[str, str, str]] = field(default_factory=list)
    duplicated: list[tuple[str, str]] = field(default_factory=list)
    relinked_sessions: dict[str, str] = field(default_factory=dict)
    final_id: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class _Ran:
    """What running a plan's tasks gave.

    Attributes:
        records: the plan's records with each task's record in.
        attempted: ids ingested or failed in this run (the unreadable ones first).
        kept: ids whose re-ingest failed and whose earlier, whole store was kept.
        failures: id -> why, for the ``kept`` ones.
    """

    records: dict[str, dict[str, Any]]
    attempted: list[str]
    kept: list[str]
    failures: dict[str, str]


def _ingest_locked(
    discovery: Discovery,
    loc: Location,
    workers: int | None,
    config: IngestConfig,
    progress: ProgressCallback,
    executor: ExecutorConfig | Executor | None,
) -> IngestSummary:
    """:func:`ingest` under the workspace's writer lock: plan, run the tasks, write the
    merged manifest, remove the stores of failed recordings."""
    force = config.force
    if not loc.remote:  # leftovers of killed ingests, whether or not a store is redone
        for folder in (Path(loc.url), Path(loc.url) / RECORDINGS_DIR):
            sweep_folder(folder)
    manifest = _read_manifest(loc, force) or new_manifest()
    old = {r["recording_id"]: r for r in manifest["recordings"]}
    # every run: a workspace ingested before chapters were checked may hold a joined pair
    # of two cameras, which this splits (reading the moov's GPMF header is cheap)
    found, camera_notes = split_by_camera(discovery.recordings)
    session_ids = _session_ids(discovery, manifest["sessions"])
    plan = _plan(discovery, found, session_ids, manifest, loc, config)
    ran = _run_plan(plan, old, loc, workers, executor, progress)
    manifest = _merged_manifest(
        manifest,
        ran.records,
        set(ran.attempted) | set(plan.skipped),
        discovery,
        session_ids,
        plan.relinked_sessions,
        _read_manifest(loc, force),  # read again: as it is now, after the tasks
    )
    ws = Workspace.write_manifest(loc, manifest)
    for r in manifest["recordings"]:
        if r["status"] != "ok" and r.get("arrays") is None:
            loc.remove(f"{RECORDINGS_DIR}/{r['recording_id']}.zarr")
    return _summary(loc, ws.manifest, plan, ran, discovery, camera_notes)


def _plan(
    discovery: Discovery,
    found: Sequence[DiscoveredRecording],
    session_ids: dict[str, str],
    manifest: dict[str, Any],
    loc: Location,
    config: IngestConfig,
) -> _Plan:
    """Match each discovered recording to the workspace's by content: new, moved (re-linked
    at its new paths), a duplicate (left out), unchanged with a whole store (skipped), or
    to be ingested (new, changed, damaged or forced)."""
    matcher = Matcher(manifest["recordings"])
    plan = _Plan(records={r["recording_id"]: r for r in manifest["recordings"]})
    for found_rec in found:
        rec = dataclasses.replace(found_rec, session_id=session_ids[found_rec.session_id])
        try:
            fps = [fingerprint(p) for p in rec.chapters]
        except OSError as err:
            record = _unreadable_record(rec, matcher, err)
            plan.records[record["recording_id"]] = record
            plan.unreadable.append(record["recording_id"])
            continue
        match = matcher.resolve(rec, fps)
        plan.final_id[found_rec.recording_id] = match.recording_id
        if match.action == "duplicate":
            plan.duplicated.append((str(rec.chapters[0]), match.recording_id))
            continue
        rec = dataclasses.replace(rec, recording_id=match.recording_id, session_id=match.session_id)
        rid = rec.recording_id
        plan.recordings[rid] = rec
        prev = match.previous
        if match.action == "new":
            plan.new.append(rid)
        if match.action == "moved" and prev is not None:
            plan.moved.append((rid, prev["sources"][0]["path"], fps[0]["path"]))
            root = _relinked_root(
                manifest["sessions"], prev, fps[0]["path"], discovery, found_rec.session_id
            )
            if root is not None:
                plan.relinked_sessions[prev["session_id"]] = root
            # the same content at its new paths: re-linked, the store stays as it is
            prev = {**prev, "sources": fps}
            plan.records[rid] = prev
        if not config.force and (arrays := _unchanged_arrays(prev, fps)) is not None:
            if _store_whole(loc, arrays):
                plan.skipped.append(rid)
                continue
            plan.rebuilt.append(rid)  # damaged: a chunk would read as zeros
        plan.sources[rid] = fps
        plan.tasks.append((rid, (rec, loc, config, fps)))
    return plan


def _unreadable_record(rec: DiscoveredRecording, matcher: Matcher, err: OSError) -> dict[str, Any]:
    """The failed record of a recording whose files cannot be read, under its matched id."""
    unread = [
        {"path": str(p), "size_bytes": 0, "mtime_ns": 0, "fingerprint": ""} for p in rec.chapters
    ]
    rid = matcher.resolve(rec, unread).recording_id
    return _record(
        dataclasses.replace(rec, recording_id=rid),
        unread,
        f"{err.filename or rec.chapters[0]}: cannot read ({err.strerror})",
    )


def _unchanged_arrays(prev: dict[str, Any] | None, sources: list[dict[str, Any]]) -> str | None:
    """The store of an earlier ``ok`` record of the same ``sources``, else None."""
    if prev is None or prev["status"] != "ok" or prev["sources"] != sources:
        return None
    return prev.get("arrays") or None


def _relinked_root(
    sessions: list[dict[str, Any]],
    prev: dict[str, Any],
    new_path: str,
    discovery: Discovery,
    discovered_session_id: str,
) -> str | None:
    """The new root of the session of moved recording ``prev`` when its old root is gone,
    else None (the session keeps its root)."""
    session = next((s for s in sessions if s["session_id"] == prev["session_id"]), None)
    if session is None or _exists_root(Location(session["root"])):
        return None
    discovered = Location.of(_discovered_root(discovery, discovered_session_id))
    old_root, old_path = Location(session["root"]), Location(prev["sources"][0]["path"])
    return str(_moved_root(old_root, old_path, Location(new_path), discovered).path)


def _run_plan(
    plan: _Plan,
    old: dict[str, dict[str, Any]],
    loc: Location,
    workers: int | None,
    executor: ExecutorConfig | Executor | None,
    progress: ProgressCallback,
) -> _Ran:
    """Run the plan's tasks, reporting each to ``progress``; a failed re-ingest of an
    unchanged source keeps the earlier record when its store is still whole."""
    records = dict(plan.records)
    attempted = list(plan.unreadable)
    kept: list[str] = []
    failures: dict[str, str] = {}
    total = len(plan.tasks)
    progress(ProgressEvent("ingest", 0, total))
    for done, outcome in enumerate(
        run_tasks(ingest_recording, plan.tasks, workers, executor=executor), start=1
    ):
        if outcome.value is not None:
            record = outcome.value
        else:  # the worker itself died
            rec = plan.recordings[outcome.key]
            record = _record(
                rec,
                plan.sources[outcome.key],
                f"{rec.chapters[0]}: worker failed ({outcome.error})",
            )
        prev = old.get(outcome.key)
        if (
            record["status"] != "ok"
            and prev is not None
            and outcome.key not in plan.rebuilt
            and (arrays := _unchanged_arrays(prev, plan.sources[outcome.key])) is not None
            and _store_whole(loc, arrays)
        ):
            # --force of an unchanged source failed (disk full...): the new store was
            # never committed, so the earlier one is whole and still matches its source
            kept.append(outcome.key)
            failures[outcome.key] = f"{record['error']} (kept the earlier ingest)"
            record = prev
        records[record["recording_id"]] = record
        attempted.append(record["recording_id"])
        msg = None if record["status"] == "ok" else record["error"]
        progress(ProgressEvent("ingest", done, total, item=record["recording_id"], message=msg))
    return _Ran(records, attempted, kept, failures)


def _merged_manifest(
    manifest: dict[str, Any],
    records: dict[str, dict[str, Any]],
    mine: set[str],
    discovery: Discovery,
    session_ids: dict[str, str],
    relinked_sessions: dict[str, str],
    current: dict[str, Any] | None,
) -> dict[str, Any]:
    """``manifest`` with this run's records (``mine``) and their sessions, merged into
    ``current``, the manifest as it is now: on object storage (no lock) another ingest may
    have written since this one started."""
    sessions = {s["session_id"]: s for s in manifest["sessions"]}
    used_sessions = {records[rid]["session_id"] for rid in mine if rid in records}
    for s in discovery.sessions:
        sid = session_ids[s.session_id]
        if sid in used_sessions and sid not in relinked_sessions:
            sessions[sid] = {"session_id": sid, "root": str(s.root), "layout": s.layout}
    for sid, new_root in relinked_sessions.items():
        sessions[sid] = {**sessions[sid], "root": new_root}
    current = current or manifest
    for s in current["sessions"]:
        sessions.setdefault(s["session_id"], s)
    merged = {r["recording_id"]: r for r in current["recordings"]} | {
        k: v for k, v in records.items() if k in mine
    }
    return {
        **manifest,
        "sessions": sorted(sessions.values(), key=lambda s: s["session_id"]),
        "recordings": sorted(merged.values(), key=lambda r: r["recording_id"]),
        "errors": [e.one_line() for e in discovery.errors],
        "tool": tool_record(),
    }


def _summary(
    loc: Location,
    manifest: dict[str, Any],
    plan: _Plan,
    ran: _Ran,
    discovery: Discovery,
    camera_notes: Sequence[tuple[str, str]],
) -> IngestSummary:
    """The summary of one ingest from the manifest it wrote."""
    recordings = manifest["recordings"]
    failed = tuple(
        (r["recording_id"], r["error"])
        for r in recordings
        if r["status"] != "ok" and r["recording_id"] in ran.attempted
    ) + tuple(sorted(ran.failures.items()))
    hours = sum(r["container"]["duration_s"] for r in recordings if r["status"] == "ok") / 3600
    failed_ids = {rec_id for rec_id, _ in failed}
    moved_ids = {rid for rid, _, _ in plan.moved}
    ingested = tuple(r for r in ran.attempted if r not in failed_ids)
    has_ok = any(r["status"] == "ok" for r in recordings)
    return IngestSummary(
        split_needed=bool(ingested) or (has_ok and not loc.exists(EPISODES_FILE)),
        workspace=loc.path,
        ingested=ingested,
        skipped=tuple(r for r in plan.skipped if r not in moved_ids),
        new=tuple(r for r in plan.new if r not in failed_ids),
        moved=tuple(plan.moved),
        duplicated=tuple(plan.duplicated),
        failed=failed + tuple((e.path or "", e.one_line()) for e in discovery.errors),
        hours=hours,
        recordings=len(recordings),
        rebuilt=tuple(plan.rebuilt),
        kept=tuple(ran.kept),
        warnings=tuple(
            (r["recording_id"], w)
            for r in recordings
            if r["recording_id"] in ran.attempted
            for w in r.get("warnings", ())
        )
        + tuple(discovery.warnings)
        + tuple((plan.final_id.get(rid, rid), note) for rid, note in camera_notes),
    )


def _session_ids(discovery: Discovery, existing: list[dict[str, Any]]) -> dict[str, str]:
    """Discovered session id -> the id it is kept under: an existing session's of the same
    folder, else its own, made unique against sessions of other folders."""
    by_root = {str(s["root"]): s["session_id"] for s in existing}
    taken = {s["session_id"] for s in existing}
    out: dict[str, str] = {}
    for s in discovery.sessions:
        if str(s.root) in by_root:
            out[s.session_id] = by_root[str(s.root)]
            continue
        sid, n = s.session_id, 2
        while sid in taken:
            sid, n = f"{s.session_id}-{n}", n + 1
        taken.add(sid)
        out[s.session_id] = sid
    return out


def _discovered_root(discovery: Discovery, session_id: str) -> Path | str:
    return next(s.root for s in discovery.sessions if s.session_id == session_id)


def _moved_root(
    old_root: Location, old_path: Location, new_path: Location, discovered: Location
) -> Location:
    """Where a session's folder went: its old root moved as its first recording's file
    did (``card/100GOPRO`` -> ``backup/100GOPRO`` when ``card/100GOPRO/GX01.MP4`` is now
    ``backup/100GOPRO/GX01.MP4``), else the folder the moved copy was found in."""
    if old_root.remote or old_path.remote or new_path.remote:
        return discovered
    try:
        rel = old_path.local.relative_to(old_root.local)
    except ValueError:
        return discovered
    new = new_path.local
    if new.parts[-len(rel.parts) :] != rel.parts:
        return discovered
    return Location(Path(*new.parts[: -len(rel.parts)]))


def _exists_root(root: Location) -> bool:
    if root.remote:
        return True  # a prefix on object storage: re-linked only locally
    return root.exists()
