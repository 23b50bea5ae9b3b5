"""``maniwav info``."""

from __future__ import annotations

from typing import Any

from .app import Done, command, workspace_argument
from .output import duration, plural, result


@command(
    "info",
    examples=[
        "maniwav info                    # ./workspace",
        "maniwav info ws --json | jq '.result.recordings[] | select(.missing_sources != [])'",
    ],
)
def info_command(workspace: str = workspace_argument("after maniwav ingest")) -> Done:
    """List what a workspace holds and which stage outputs are stale.

    Sessions, cameras (model, serial), recordings (duration, chapters, status, sources
    that are gone), episodes per split source, calibrations and the recordings each
    applies to, augmented variants, exports, and what is stale. --json gives the
    document of schemas/info.schema.json.
    """
    from maniwav_data.store.inventory import workspace_info

    from .paths import location

    doc = workspace_info(location(workspace))
    totals = doc["totals"]
    failed = totals["failed"]
    result(
        f"{doc['workspace']}: {plural(len(doc['sessions']), 'session')}, "
        f"{plural(len(doc['cameras']), 'camera')}, {plural(totals['ok'], 'recording')} "
        f"({duration(3600 * totals['hours'])}; "
        f"{totals['with_missing_sources']} with missing sources)"
        + (f"; {plural(failed, 'file')} failed to ingest" if failed else "")
    )
    for s in doc["sessions"]:
        gone = "" if s["exists"] else "  (folder gone)"
        result(f"  session {s['session_id']} [{s['layout']}] {s['root']}{gone}")
    for c in doc["cameras"]:
        result(f"  camera {c['label']}: {plural(len(c['recordings']), 'recording')}")
    # the failed files after the recordings: they are not recordings of any camera
    for r in sorted(doc["recordings"], key=lambda r: r["status"] != "ok"):
        result("  " + _recording_line(r))
    episodes = doc["episodes"]
    if episodes is None:
        result("  episodes: none (run maniwav split)")
    else:
        sources = ", ".join(f"{n} by {s}" for s, n in episodes["by_source"].items())
        excluded = episodes.get("excluded") or 0
        result(
            f"  episodes: {episodes['count']} ({sources}; {duration(episodes['duration_s'])})"
            + (f", {excluded} excluded" if excluded else "")
        )
    if not doc["calibrations"]:
        result("  calibration: none (exports use offset 0 s; run maniwav calibrate-latency)")
    for c in doc["calibrations"]:
        cameras = (
            "an unrecorded camera" if c["cameras"] is None else f"{len(c['cameras'])} camera(s)"
        )
        applies = ", ".join(c["applies_to"]) or "none known"
        result(
            f"  calibration {c['audio_video_offset_s']:+.4f} s on {cameras} "
            f"({', '.join(c['measured_on'])}); applies to: {applies}"
        )
    aug = doc["augmentations"]
    if aug is not None:
        result(f"  augmented: {aug['variants']} variants of {plural(aug['episodes'], 'episode')}")
    for e in doc["exports"]:
        gone = "" if e["exists"] else " (gone)"
        result(
            f"  export {e['format']} -> {e['output']}{gone}: {plural(e['episodes'], 'episode')}, "
            f"offset {e['offset_s']:+.4f} s "
            f"({'no calibration' if e['offset_source'] == 'none' else e['offset_source']})"
        )
    for s in doc["stale"]:
        result(f"  stale {s['what']} {s['path']}: {s['reason']}")
    return Done(doc)


def _recording_line(r: dict[str, Any]) -> str:
    if r["status"] != "ok":  # the error names the file: "<path>: <reason>"
        return f"failed {r['error'] or 'to ingest'} (id {r['recording_id']})"
    missing = r["missing_sources"]
    gone = f", {len(missing)} source(s) gone: {', '.join(missing)}" if missing else ""
    return (
        f"recording {r['recording_id']} [{r['role']}] {duration(r['duration_s'])}, "
        f"{plural(len(r['chapters']), 'chapter')}{gone}"
    )
