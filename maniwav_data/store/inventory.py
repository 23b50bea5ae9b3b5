"""What a workspace holds, in one document: ``maniwav info`` (schemas/info.schema.json).

Sessions, cameras, recordings (duration, chapters, status, sources that are gone),
episodes per split source, calibrations and the recordings each applies to, augmented
variants, exports, and what is stale: an export whose episodes are no longer those it
took (excluded, split again, re-ingested since: judged by what it depends on,
:func:`export_staleness`, not by file times), augmented audio older than the episodes,
a calibration older than a re-ingest of a recording it was measured on. Nothing is
decoded: it reads the manifest, the tables and the small JSON files, and a file's
modification time.
"""

from __future__ import annotations

from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from maniwav_data.errors import WorkspaceError

from .camera import camera_key, camera_label, camera_of, match_any
from .episodes import Episode
from .export_records import current_inputs, read_records
from .files import EPISODES_FILE
from .location import Location
from .offset import CALIBRATION_FILE
from .schema import validate
from .workspace import Workspace

INFO_FORMAT_VERSION = 1
AUGMENT_RUN = "augment/augment.json"


def _mtime_utc(ws: Workspace, rel: str) -> str | None:
    """When ``rel`` was last written (ISO UTC), None when it is not there."""
    where = ws.location / rel
    try:
        if not where.remote:
            return datetime.fromtimestamp(where.local.stat().st_mtime, UTC).isoformat()
        modified = ws.location.fs.modified(where.url.split("://", 1)[1])
        return modified.astimezone(UTC).isoformat() if isinstance(modified, datetime) else None
    except (OSError, NotImplementedError, ValueError):
        return None


def _before(a: str | None, b: str | None) -> bool:
    """Whether time ``a`` is before ``b`` (ISO strings; False when either is unknown)."""
    if not a or not b:
        return False
    return datetime.fromisoformat(a) < datetime.fromisoformat(b)


def _exists(path: str) -> bool:
    try:
        return Location.of(path).info() is not None
    except Exception:  # unreachable storage: not known to be there
        return False


def _recording(record: dict[str, Any]) -> dict[str, Any]:
    ok = record["status"] == "ok"
    sources = record.get("sources") or []
    chapters = [{"path": str(s["path"]), "exists": _exists(str(s["path"]))} for s in sources]
    return {
        "recording_id": record["recording_id"],
        "session_id": record["session_id"],
        "role": record["role"],
        "status": record["status"],
        "error": record.get("error"),
        "camera": camera_of(record),
        "duration_s": float(record["container"]["duration_s"]) if ok else None,
        "n_frames": int(record["video"]["frame_count"]) if ok else None,
        "chapters": chapters,
        "missing_sources": [c["path"] for c in chapters if not c["exists"]],
        "warnings": list(record.get("warnings") or []),
    }


def _episodes(ws: Workspace) -> dict[str, Any] | None:
    try:
        episodes = ws.episodes()
    except WorkspaceError:
        return None  # not split yet (a damaged table raises on)
    by_source: dict[str, int] = {}
    per_recording: dict[str, int] = {}
    for e in episodes:
        by_source[e.source] = by_source.get(e.source, 0) + 1
        per_recording[e.recording_id] = per_recording.get(e.recording_id, 0) + 1
    known = {r["recording_id"] for r in ws.manifest["recordings"] if r["status"] == "ok"}
    return {
        "count": len(episodes),
        "duration_s": sum(e.duration_s for e in episodes),
        "by_source": by_source,
        "per_recording": per_recording,
        "of_missing_recordings": sorted(set(per_recording) - known),
        "written_utc": _mtime_utc(ws, EPISODES_FILE),
        "excluded": sum(e.excluded for e in episodes),
    }


def _calibrations(ws: Workspace) -> list[dict[str, Any]]:
    if not ws.location.exists(CALIBRATION_FILE):
        return []
    doc = ws.location.read_json(CALIBRATION_FILE, "calibration")
    cameras = doc.get("cameras")
    oks = [r for r in ws.manifest["recordings"] if r["status"] == "ok"]
    applies = (
        []
        if cameras is None
        else [r["recording_id"] for r in oks if match_any(camera_of(r), cameras) == "same"]
    )
    return [
        {
            "path": str(ws.location / CALIBRATION_FILE),
            "format_version": doc["format_version"],
            "audio_video_offset_s": doc["audio_video_offset_s"],
            "cameras": cameras,
            "measured_on": list(doc.get("recording_ids") or []),
            "applies_to": applies,
            "written_utc": _mtime_utc(ws, CALIBRATION_FILE),
        }
    ]


def _augmentations(ws: Workspace) -> dict[str, Any] | None:
    if not ws.location.exists(AUGMENT_RUN):
        return None
    variants = ws.augmented()
    return {
        "variants": len(variants),
        "episodes": len({v.episode_id for v in variants}),
        "written_utc": _mtime_utc(ws, AUGMENT_RUN),
    }


def _ids(ids: list[str]) -> str:
    return ", ".join(ids[:3]) + (f" and {len(ids) - 3} more" if len(ids) > 3 else "")


def export_staleness(
    info: dict[str, Any], table: list[Episode] | None, records: dict[str, dict[str, Any]]
) -> str | None:
    """Why an export no longer matches the workspace, or None while it does.

    Judged on what the export depends on, never on file times: the episodes it took (ids,
    frame and audio bounds, tasks, poses) and their recordings' content. An exclusion that
    is only a mark, or one undone, changes nothing exported; a re-split that gives the
    same episodes neither. Exports recorded before ``inputs`` was (no selection known) are
    checked on the episodes they list alone.

    Args:
        info: the export's info (schemas/export.schema.json).
        table: the episodes table now (None: there is none).
        records: the manifest's records by recording id.
    """
    exported = {e["episode_id"]: e for e in info["episodes"] if e.get("variant") is None}
    if table is None:
        return "the workspace has no episodes table now: split and export again"
    inputs = info.get("inputs")
    selection = inputs["selection"] if inputs else list(exported)
    now, taken = current_inputs(table, records, selection)
    if inputs and now["fingerprint"] == inputs["fingerprint"]:
        return None
    by_id = {e.episode_id: e for e in table}
    excluded = [i for i in exported if i in by_id and by_id[i].excluded]
    gone = [i for i in exported if i not in by_id]
    moved = [
        i
        for i, e in exported.items()
        if i in by_id
        and (by_id[i].start_frame, by_id[i].stop_frame, by_id[i].recording_id)
        != (e["start_frame"], e["stop_frame"], e["recording_id"])
    ]
    added = [e.episode_id for e in taken if e.episode_id not in exported]
    before = inputs["recordings"] if inputs else {}
    reingested = [rid for rid, h in now["recordings"].items() if rid in before and before[rid] != h]
    reasons = []
    if excluded:
        notes = sorted({by_id[i].note for i in excluded if by_id[i].note})
        reasons.append(
            f"excluded since but still in it: {_ids(excluded)}"
            + (f" ({'; '.join(notes)})" if notes else "")
        )
    if gone or moved:
        reasons.append(
            f"split again since: {_ids(gone + moved)} "
            + (
                "gone or with other frames"
                if gone and moved
                else "gone"
                if gone
                else "with other frames"
            )
        )
    if added:
        reasons.append(f"{_ids(added)} not in it (split again, or an exclusion undone, since)")
    if reingested:
        reasons.append(f"recording {_ids(reingested)} re-ingested since")
    if not reasons:
        if inputs is None:
            return None  # an old record: its episodes are as they were
        reasons.append("its episodes' tasks or poses changed since")
    return "; ".join(reasons) + ": export again"


def _exports(ws: Workspace) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """The exports' entries of the document, and their export infos in the same order."""
    out, infos = [], []
    for record in read_records(ws.location):
        info = record["export"]
        out.append(
            {
                "output": record["output"],
                "format": info["format"],
                "recorded_utc": record["recorded_utc"],
                "episodes": len([e for e in info["episodes"] if e.get("variant") is None]),
                "variants": len([e for e in info["episodes"] if e.get("variant") is not None]),
                "offset_s": info["latency"]["audio_video_offset_s"],
                "offset_source": info["latency"]["source"],
                "manifest_updated_utc": info["source"].get("manifest_updated_utc"),
                "exists": _exists(str(record["output"])),
            }
        )
        infos.append(info)
    return out, infos


def _stale(
    ws: Workspace,
    episodes: dict[str, Any] | None,
    calibrations: list[dict[str, Any]],
    augmentations: dict[str, Any] | None,
    exports: list[dict[str, Any]],
    export_infos: list[dict[str, Any]],
) -> list[dict[str, str]]:
    stale = []
    split_at = episodes["written_utc"] if episodes else None
    table = ws.episodes() if episodes is not None else None
    records = {r["recording_id"]: r for r in ws.manifest["recordings"]}
    for e, info in zip(exports, export_infos, strict=True):
        if not e["exists"]:
            continue
        reason = export_staleness(info, table, records)
        if reason is not None:
            stale.append({"what": "export", "path": e["output"], "reason": reason})
    if augmentations and _before(augmentations["written_utc"], split_at):
        stale.append(
            {
                "what": "augmentation",
                "path": str(ws.location / AUGMENT_RUN),
                "reason": "older than the episodes table: run maniwav augment again",
            }
        )
    for c in calibrations:
        for rid in c["measured_on"]:
            record = next((r for r in ws.manifest["recordings"] if r["recording_id"] == rid), None)
            if record is None or record["status"] != "ok":
                stale.append(
                    {
                        "what": "calibration",
                        "path": c["path"],
                        "reason": f"measured on {rid}, which is no longer in the workspace",
                    }
                )
                continue
            ingested = _mtime_utc(ws, f"{record['arrays']}/zarr.json")
            if _before(c["written_utc"], ingested):
                stale.append(
                    {
                        "what": "calibration",
                        "path": c["path"],
                        "reason": f"older than the re-ingest of {rid}: calibrate again",
                    }
                )
    return stale


def workspace_info(workspace: Workspace | Location | str | Path) -> dict[str, Any]:
    """The inventory of a workspace (schemas/info.schema.json), validated.

    Raises:
        WorkspaceError: not a workspace. SchemaError: a stored file does not validate.
    """
    ws = Workspace.of(workspace)
    records = ws.manifest["recordings"]
    recordings = [_recording(r) for r in records]
    cameras: dict[str, dict[str, Any]] = {}
    for r in records:
        if r["status"] != "ok":  # a file that failed to ingest is no camera's recording
            continue
        camera = camera_of(r)
        key = camera_key(camera) or "unidentified"
        entry = cameras.setdefault(key, {**camera, "label": camera_label(camera), "recordings": []})
        entry["recordings"].append(r["recording_id"])
    sessions = [
        {
            "session_id": s["session_id"],
            "root": s["root"],
            "layout": s["layout"],
            "exists": _exists(str(s["root"])),
            "recordings": sum(r["session_id"] == s["session_id"] for r in records),
        }
        for s in ws.manifest["sessions"]
    ]
    episodes = _episodes(ws)
    calibrations = _calibrations(ws)
    augmentations = _augmentations(ws)
    exports, export_infos = _exports(ws)
    doc: dict[str, Any] = {
        "format_version": INFO_FORMAT_VERSION,
        "kind": "maniwav-info",
        "workspace": str(ws.location),
        "manifest_updated_utc": ws.manifest.get("updated_utc"),
        "sessions": sessions,
        "cameras": list(cameras.values()),
        "recordings": recordings,
        "totals": {
            "recordings": len(records),
            "ok": sum(r["status"] == "ok" for r in records),
            "failed": sum(r["status"] != "ok" for r in records),
            "hours": sum(r["duration_s"] or 0.0 for r in recordings) / 3600,
            "with_missing_sources": sum(bool(r["missing_sources"]) for r in recordings),
        },
        "episodes": episodes,
        "calibrations": calibrations,
        "augmentations": augmentations,
        "exports": exports,
        "stale": _stale(ws, episodes, calibrations, augmentations, exports, export_infos),
    }
    validate(doc, "info")
    return doc
