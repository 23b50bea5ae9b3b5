"""Which exports were made from a workspace: one small record per output, in the workspace.

An export is written wherever ``-o`` says, so the workspace keeps a copy of each export's
info (schemas/export.schema.json) under ``export_records/<key>.json`` (the key hashes the
output's absolute path; an export to the same output again replaces its record). The
report's calibration check and ``maniwav info`` read them: which episodes were exported
without a calibration or with another camera's, and which exports are older than the
episodes they were made from. One file per output, each written atomically, so two
exports at once never lose each other's record.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable, Mapping, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from maniwav_data.errors import ManiwavError

from .content import content_key
from .episodes import Episode
from .location import Location
from .remote import filesystem
from .schema import validate

RECORDS_DIR = "export_records"
RECORD_FORMAT_VERSION = 1
MAX_RECORDS = 10_000  # a workspace's exports are counted in tens; bounded all the same


def _content_print(record: Mapping[str, Any] | None) -> str:
    """A short hash of a recording's content (its chapters' fingerprints), "" unknown."""
    key = content_key(list(record.get("sources") or [])) if record else None
    return hashlib.sha256("\n".join(key).encode()).hexdigest()[:16] if key else ""


def episode_row(e: Episode) -> list[Any]:
    """What an export takes from an episode: its id, recording, frame and audio bounds,
    task and whether it has poses (not its exclusion note: a marked episode is still
    exported)."""
    return [
        str(e.episode_id),
        str(e.recording_id),
        int(e.start_frame),
        int(e.stop_frame),
        int(e.audio_start_sample),
        int(e.audio_stop_sample),
        str(e.task),
        bool(e.has_poses),
    ]


def export_inputs(
    episodes: Iterable[Episode],
    records: Mapping[str, Mapping[str, Any]],
    selection: Sequence[str] | None,
) -> dict[str, Any]:
    """What an export depends on (its info's ``inputs``): the episode ids asked for
    (``selection``; None for every episode not excluded), a content fingerprint of the
    exported episodes and their recordings, and each recording's content hash.

    ``maniwav info`` computes the same of the workspace as it is now: an export is stale
    exactly when they differ, whatever files were rewritten in between (an exclusion
    that is only a mark, or excluded and undone, leaves it fresh).

    Args:
        episodes: the exported (not excluded) original episodes.
        records: manifest records by recording id (their sources' fingerprints).
        selection: the episode ids asked for, or None.
    """
    rows = sorted(episode_row(e) for e in episodes)
    recordings = {rid: _content_print(records.get(rid)) for rid in sorted({r[1] for r in rows})}
    payload = json.dumps([rows, sorted(recordings.items())], separators=(",", ":"))
    return {
        "selection": None if selection is None else list(selection),
        "fingerprint": hashlib.sha256(payload.encode()).hexdigest(),
        "recordings": recordings,
    }


def current_inputs(
    episodes: Sequence[Episode],
    records: Mapping[str, Mapping[str, Any]],
    selection: Sequence[str] | None,
) -> tuple[dict[str, Any], list[Episode]]:
    """:func:`export_inputs` of the same selection made again from the episodes table as
    it is now (ids that are gone are left out), and the episodes it takes."""
    if selection is None:
        chosen = list(episodes)
    else:
        wanted = set(selection)
        chosen = [e for e in episodes if e.episode_id in wanted]
    taken = [e for e in chosen if not e.excluded]
    return export_inputs(taken, records, selection), taken


def record_key(output: str) -> str:
    """The record's file stem for an output path or URL."""
    return hashlib.sha256(output.encode()).hexdigest()[:16]


def write_record(workspace: Location, output: str, info: dict[str, Any]) -> str:
    """Write the record of the export at ``output`` (its export info ``info``); returns
    the record's name in the workspace."""
    doc = {
        "format_version": RECORD_FORMAT_VERSION,
        "kind": "maniwav-export-record",
        "output": output,
        "recorded_utc": datetime.now(UTC).isoformat(),
        "export": info,
    }
    validate(doc, "export_record")
    validate(info, "export")
    name = f"{RECORDS_DIR}/{record_key(output)}.json"
    workspace.write_json(name, doc)
    return name


def read_records(workspace: Location) -> list[dict[str, Any]]:
    """Every export record of the workspace, oldest first (``[]`` before any export).

    Raises:
        SchemaError: a record does not validate (naming the file).
    """
    if not workspace.exists(RECORDS_DIR):
        return []
    records_dir = workspace / RECORDS_DIR
    if workspace.remote:
        fs, folder = filesystem(records_dir.url)
        names = sorted(Path(p).name for p in fs.ls(folder, detail=False))
    else:
        names = sorted(p.name for p in records_dir.local.glob("*.json"))
    records = []
    for name in names[:MAX_RECORDS]:
        if not name.endswith(".json") or name.startswith("."):
            continue
        rel = f"{RECORDS_DIR}/{name}"
        doc = workspace.read_json(rel, "export_record")
        validate(doc["export"], "export", workspace / rel)
        records.append(doc)
    return sorted(records, key=lambda d: str(d["recorded_utc"]))


def record_quietly(workspace: Location, output: str, info: dict[str, Any] | None) -> str | None:
    """:func:`write_record`, or a warning line when it cannot be written (a read-only
    workspace): the export itself is complete either way."""
    if info is None:
        return f"the export could not be recorded in the workspace: no export info at {output}"
    try:
        write_record(workspace, output, info)
    except (ManiwavError, OSError) as err:
        return f"the export could not be recorded in the workspace ({err})"
    return None
