"""Editing a workspace: remove recordings, exclude or mark episodes, merge workspaces.

Each edit holds the workspace's writer lock, decides every change before writing any (so
``dry_run`` lists exactly what a real run does), and writes file by file atomically, in
an order that leaves a readable workspace at every step: the episodes table first (it
may only name recordings the manifest has), then the manifest, then the stores that
nothing names any more are deleted. Episode ids and indices are kept (augmented variants
and user scripts refer to them); an excluded episode stays in the table with its reason.
"""

from __future__ import annotations

import shutil
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from maniwav_data.errors import ConfigError, WorkspaceError

from .atomic import atomic_path
from .checked import rebind_chunks
from .content import content_key
from .episodes import EPISODES_FILE, Episode, EpisodePoses, _write_episodes, select
from .location import Location
from .workspace import RECORDINGS_DIR, Workspace
from .writer_lock import workspace_lock

TAGS_DIR = "tags"
GRIPPER_RANGE_DIR = "tags/gripper_range"


@dataclass(frozen=True)
class EditSummary:
    """What an edit changed (or, with ``dry_run``, would change).

    Attributes:
        workspace: the workspace edited.
        dry_run: nothing was written.
        changes: one line per change, in the order they are (or would be) made.
        recordings: recording ids removed, or added by a merge.
        episodes: episode ids removed, excluded, marked or added.
        skipped: ``(id, why)`` of what was left alone (a merge's duplicate recordings).
    """

    workspace: Path | str
    dry_run: bool
    changes: tuple[str, ...]
    recordings: tuple[str, ...] = ()
    episodes: tuple[str, ...] = ()
    skipped: tuple[tuple[str, str], ...] = ()


def _table(ws: Workspace) -> tuple[list[Episode], dict[str, EpisodePoses], dict[str, Any]] | None:
    """The episodes, their poses and the split summary, or None before a split."""
    if not ws.location.exists(EPISODES_FILE):
        return None
    return ws.episodes(), ws.poses(), ws.split_summary()


def _store_rel(ws: Workspace, recording_id: str) -> str:
    return str(ws.record(recording_id).get("arrays") or f"{RECORDINGS_DIR}/{recording_id}.zarr")


def _remove_tree(loc: Location, rel: str) -> None:
    if loc.remote:
        loc.remove(rel)
        return
    where = (loc / rel).local
    if where.is_dir():
        shutil.rmtree(where)
    else:
        where.unlink(missing_ok=True)


def remove_recordings(
    workspace: Workspace | Location | str | Path, recording_ids: list[str], *, dry_run: bool = False
) -> EditSummary:
    """Remove recordings from the workspace: their manifest records, their episodes (and
    poses), their stores and finger-tag files; a session left without recordings goes too.
    Source files are never touched.

    Raises:
        WorkspaceError: an unknown id (the message names the valid ones), or another
            stage is writing the workspace.
    """
    if not recording_ids:
        raise ConfigError("name the recordings to remove (-r ID)")
    ws = Workspace.of(workspace)
    with workspace_lock(ws.location, "remove"):
        ws = Workspace.open(ws.location)  # as it is now, under the lock
        gone = list(dict.fromkeys(recording_ids))
        for rid in gone:
            ws.record(rid)
        table = _table(ws)
        changes: list[str] = []
        removed_episodes: list[str] = []
        if table is not None:
            episodes, poses, summary = table
            removed_episodes = [e.episode_id for e in episodes if e.recording_id in gone]
            if removed_episodes:
                changes.append(
                    f"episodes.parquet: remove {len(removed_episodes)} episode(s) "
                    f"({', '.join(removed_episodes[:5])}{' ...' if len(removed_episodes) > 5 else ''})"
                )
        records = [r for r in ws.manifest["recordings"] if r["recording_id"] not in gone]
        left = {r["session_id"] for r in records}
        sessions = [s for s in ws.manifest["sessions"] if s["session_id"] in left]
        changes += [f"manifest.json: remove recording {rid}" for rid in gone]
        changes += [
            f"manifest.json: remove session {s['session_id']} (no recordings left)"
            for s in ws.manifest["sessions"]
            if s["session_id"] not in left
        ]
        files = []
        for rid in gone:
            files.append(_store_rel(ws, rid))
            for rel in (f"{TAGS_DIR}/{rid}.npz", f"{GRIPPER_RANGE_DIR}/{rid}.json"):
                if ws.location.exists(rel):
                    files.append(rel)
        changes += [f"delete {rel}" for rel in files if ws.location.exists(rel)]
        if not dry_run:
            if table is not None and removed_episodes:
                episodes, poses, summary = table
                kept = [e for e in episodes if e.recording_id not in gone]
                _write_episodes(
                    ws.location,
                    kept,
                    [poses[e.episode_id] for e in kept if e.episode_id in poses] or None,
                    summary,
                )
            Workspace.write_manifest(
                ws.location, {**ws.manifest, "recordings": records, "sessions": sessions}
            )
            for rel in files:
                _remove_tree(ws.location, rel)
    return EditSummary(
        ws.location.path, dry_run, tuple(changes), tuple(gone), tuple(removed_episodes)
    )


def exclude_episodes(
    workspace: Workspace | Location | str | Path,
    episode_ids: list[str],
    reason: str = "",
    *,
    exclude: bool = True,
    undo: bool = False,
    dry_run: bool = False,
) -> EditSummary:
    """Exclude episodes (left out of exports, listed by the report) or only mark them
    with a note (``exclude=False``), or ``undo`` both; they stay in the episodes table.

    Args:
        episode_ids: ids or indices.
        reason: why (required to exclude or mark: a bad episode should say why).

    Raises:
        ConfigError: no episodes named, or no reason. WorkspaceError: an unknown id (the
            message names the valid ones), no split yet, or another writer.
    """
    if not episode_ids:
        raise ConfigError("name the episodes (-e ID)")
    if not undo and not reason.strip():
        raise ConfigError("say why with --reason (kept with the episode)")
    ws = Workspace.of(workspace)
    with workspace_lock(ws.location, "exclude"):
        ws = Workspace.open(ws.location)
        table = _table(ws)
        if table is None:
            raise WorkspaceError("no episodes yet; run `maniwav split` first", ws.location)
        episodes, poses, summary = table
        chosen = {e.episode_id for e in select(episodes, list(episode_ids))}
        verb = "clear" if undo else "exclude" if exclude else "mark"
        after = [
            (
                replace(e, excluded=False, note="")
                if undo
                else replace(e, excluded=exclude, note=reason.strip())
            )
            if e.episode_id in chosen
            else e
            for e in episodes
        ]
        changed = [b.episode_id for a, b in zip(episodes, after, strict=True) if a != b]
        changes = [
            f"episodes.parquet: {verb} {eid}" + ("" if undo else f" ({reason.strip()})")
            for eid in changed
        ]
        if not dry_run and changed:
            _write_episodes(ws.location, after, list(poses.values()) or None, summary)
    return EditSummary(ws.location.path, dry_run, tuple(changes), (), tuple(changed))


def _unique(base: str, taken: set[str]) -> str:
    name, n = base, 2
    while name in taken:
        name, n = f"{base}-{n}", n + 1
    return name


def _add_episodes(
    src_table: tuple[list[Episode], dict[str, EpisodePoses], dict[str, Any]] | None,
    rid: str,
    new_id: str,
    episodes: list[Episode],
    poses: dict[str, EpisodePoses],
    added: list[str],
    next_index: int,
) -> int:
    """Append the source's episodes of recording ``rid`` as episodes of ``new_id`` (ids
    renamed with it, the next free indices, poses along); returns the next free index."""
    for e in src_table[0] if src_table else []:
        if e.recording_id != rid:
            continue
        suffix = e.episode_id[len(rid) :] if e.episode_id.startswith(rid) else f"-{e.episode_id}"
        eid = new_id + suffix
        episodes.append(replace(e, episode_id=eid, episode_index=next_index, recording_id=new_id))
        next_index += 1
        if src_table and e.episode_id in src_table[1]:
            poses[eid] = replace(src_table[1][e.episode_id], episode_id=eid)
        added.append(eid)
    return next_index


def merge_workspaces(
    workspace: Workspace | Location | str | Path,
    others: Sequence[str | Path | Location],
    *,
    dry_run: bool = False,
) -> EditSummary:
    """Merge the recordings and episodes of ``others`` into ``workspace`` (local folders).

    A recording is known by its content (:func:`.content.content_key`): one the
    workspace has already is left out with its episodes (listed in ``skipped``); the
    others are copied with their stores, finger tags and episodes (with poses) under ids
    and session ids the workspace does not use yet (``-2``...). Calibrations and
    augmented audio are not merged: the report and ``maniwav info`` list what to redo.

    Raises:
        WorkspaceError: a folder is not a workspace, or one is being written.
        ConfigError: a workspace on object storage (merge copies folders locally).
    """
    ws = Workspace.of(workspace)
    if ws.location.remote:
        raise ConfigError("merge works on local workspaces; copy it here first", ws.location)
    sources = [Workspace.open(Location.of(o)) for o in others]
    for src in sources:
        if src.location.local.resolve() == ws.location.local.resolve():
            raise ConfigError("a workspace cannot be merged into itself", src.location)
    with workspace_lock(ws.location, "merge"):
        ws = Workspace.open(ws.location)
        manifest = {**ws.manifest}
        records = list(manifest["recordings"])
        sessions = list(manifest["sessions"])
        have = {
            key: r["recording_id"]
            for r in records
            if (key := content_key(r.get("sources") or [])) is not None
        }
        taken_ids = {r["recording_id"] for r in records}
        taken_sessions = {s["session_id"] for s in sessions}
        table = _table(ws)
        episodes = list(table[0]) if table else []
        poses = dict(table[1]) if table else {}
        summary = dict(table[2]) if table else {}
        next_index = max((e.episode_index for e in episodes), default=-1) + 1
        changes: list[str] = []
        added: list[str] = []
        added_episodes: list[str] = []
        skipped: list[tuple[str, str]] = []
        copies: list[tuple[Path, str]] = []  # (source path, workspace rel)
        # a recording store copied under another id: (its rel, old id, new id); its
        # chunks are bound to the id it is read by (store.checked)
        renamed: dict[str, tuple[str, str]] = {}
        for src in sources:
            session_map: dict[str, str] = {}
            src_table = _table(src)
            for record in src.manifest["recordings"]:
                key = content_key(record.get("sources") or [])
                rid = record["recording_id"]
                with_episodes = {e.recording_id for e in episodes}
                if key is not None and key in have:
                    mine = have[key]
                    if mine in with_episodes or not any(
                        e.recording_id == rid for e in (src_table[0] if src_table else [])
                    ):
                        skipped.append(
                            (f"{src.location}:{rid}", "the workspace has this recording")
                        )
                        continue
                    # the workspace has the recording but none of its episodes (a merge cut
                    # off between the manifest and the episodes table, or never split there)
                    skipped.append(
                        (
                            f"{src.location}:{rid}",
                            f"the workspace has this recording as {mine}; its episodes are added",
                        )
                    )
                    next_index = _add_episodes(
                        src_table, rid, mine, episodes, poses, added_episodes, next_index
                    )
                    continue
                if key is not None:
                    have[key] = rid
                sid = record["session_id"]
                if sid not in session_map:
                    session_map[sid] = _unique(sid, taken_sessions)
                    taken_sessions.add(session_map[sid])
                    session = next(s for s in src.manifest["sessions"] if s["session_id"] == sid)
                    sessions.append({**session, "session_id": session_map[sid]})
                    changes.append(
                        f"manifest.json: add session {session_map[sid]} ({session['root']})"
                    )
                new_id = _unique(rid, taken_ids)
                taken_ids.add(new_id)
                rel = f"{RECORDINGS_DIR}/{new_id}.zarr"
                new_record = {**record, "recording_id": new_id, "session_id": session_map[sid]}
                if record.get("arrays"):
                    new_record["arrays"] = rel
                    copies.append((src.location.local / record["arrays"], rel))
                    if new_id != rid:
                        renamed[rel] = (rid, new_id)
                for name in (f"{TAGS_DIR}/{rid}.npz", f"{GRIPPER_RANGE_DIR}/{rid}.json"):
                    if (src.location.local / name).exists():
                        copies.append((src.location.local / name, name.replace(rid, new_id)))
                records.append(new_record)
                added.append(new_id)
                changes.append(
                    f"manifest.json: add recording {new_id}"
                    + ("" if new_id == rid else f" (was {rid} in {src.location})")
                )
                next_index = _add_episodes(
                    src_table, rid, new_id, episodes, poses, added_episodes, next_index
                )
        if added_episodes:
            changes.append(f"episodes.parquet: add {len(added_episodes)} episode(s)")
        changes += [f"copy {path} -> {rel}" for path, rel in copies]
        if not dry_run and (added or added_episodes):
            root = ws.location.local
            for path, rel in copies:  # nothing names them until the manifest does
                with atomic_path(root / rel) as tmp:
                    if path.is_dir():
                        shutil.copytree(path, tmp)
                        if rel in renamed:
                            rebind_chunks(Path(tmp), *renamed[rel], source=path)
                    else:
                        shutil.copy2(path, tmp)
            Workspace.write_manifest(
                ws.location,
                {
                    **manifest,
                    "recordings": sorted(records, key=lambda r: r["recording_id"]),
                    "sessions": sorted(sessions, key=lambda s: s["session_id"]),
                },
            )
            if added_episodes:
                _write_episodes(ws.location, episodes, list(poses.values()) or None, summary)
    return EditSummary(
        ws.location.path,
        dry_run,
        tuple(changes),
        tuple(added),
        tuple(added_episodes),
        tuple(skipped),
    )
