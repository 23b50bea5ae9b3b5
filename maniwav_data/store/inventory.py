"""What a workspace holds, in one document: ``maniwav info`` (schemas/info.schema.json).

Sessions, cameras, recordings (duration, chapters, status, sources that are gone),
episodes per split source, calibrations and the recordings each applies to, augmented
variants, exports, and what is stale: a stage output older than what it was made from
(an export older than the episodes table or made before the last re-ingest, augmented
audio older than the episodes, a calibration older than a re-ingest of a recording it was
measured on). Nothing is decoded: it reads the manifest, the tables' metadata and the
small JSON files, and a file's modification time.
"""

from __future__ import annotations

from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from maniwav_data.errors import WorkspaceError

from .camera import camera_key, camera_label, camera_of, match_any
from .export_records import read_records
from .offset import CALIBRATION_FILE
from .remote import is_url, object_info
from .schema import validate
from .workspace import Workspace

INFO_FORMAT_VERSION = 1
EPISODES_FILE = "episodes.parquet"
AUGMENT_RUN = "augment/augment.json"


def _mtime_utc(ws: Workspace, rel: str) -> str | None:
    """When ``rel`` was last written (ISO UTC), None when it is not there."""
    where = ws.path(rel)
    try:
        if isinstance(where, Path):
            return datetime.fromtimestamp(where.stat().st_mtime, UTC).isoformat()
        modified = ws.location.fs.modified(str(where).split("://", 1)[1])
        return modified.astimezone(UTC).isoformat() if isinstance(modified, datetime) else None
    except (OSError, NotImplementedError, ValueError):
        return None


def _before(a: str | None, b: str | None) -> bool:
    """Whether time ``a`` is before ``b`` (ISO strings; False when either is unknown)."""
    if not a or not b:
        return False
    return datetime.fromisoformat(a) < datetime.fromisoformat(b)


def _exists(path: str) -> bool:
    if is_url(path):
        try:
            return object_info(path) is not None
        except Exception:  # unreachable storage: not known to be there
            return False
    return Path(path).exists()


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
            "path": str(ws.path(CALIBRATION_FILE)),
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


def _exports(ws: Workspace) -> list[dict[str, Any]]:
    out = []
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
    return out


def _stale(
    ws: Workspace,
    episodes: dict[str, Any] | None,
    calibrations: list[dict[str, Any]],
    augmentations: dict[str, Any] | None,
    exports: list[dict[str, Any]],
) -> list[dict[str, str]]:
    stale = []
    split_at = episodes["written_utc"] if episodes else None
    for e in exports:
        if not e["exists"]:
            continue
        if _before(e["recorded_utc"], split_at):
            stale.append(
                {
                    "what": "export",
                    "path": e["output"],
                    "reason": "older than the episodes table (split again since): export again",
                }
            )
    if augmentations and _before(augmentations["written_utc"], split_at):
        stale.append(
            {
                "what": "augmentation",
                "path": str(ws.path(AUGMENT_RUN)),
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


def workspace_info(workspace: Workspace | str | Path) -> dict[str, Any]:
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
    exports = _exports(ws)
    doc: dict[str, Any] = {
        "format_version": INFO_FORMAT_VERSION,
        "kind": "maniwav-info",
        "workspace": str(ws.root),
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
        "stale": _stale(ws, episodes, calibrations, augmentations, exports),
    }
    validate(doc, "info")
    return doc
