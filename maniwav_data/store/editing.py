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
from dataclasses import dataclass, field, replace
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


@dataclass
class _MergePlan:
    """A merge decided before anything is written, built source by source: the manifest's
    records and sessions and the episodes table as they will be, the files to copy, and
    the lines of the summary.

    Attributes:
        have: ``{content key: recording id}`` of the recordings the workspace will have.
        copies: ``(source path, workspace-relative path)`` of stores and finger tags.
        renamed: ``{store rel: (old id, new id)}`` of the stores copied under another id;
            their chunks are bound to the id they are read by (:mod:`.checked`).
    """

    manifest: dict[str, Any]
    records: list[dict[str, Any]]
    sessions: list[dict[str, Any]]
    episodes: list[Episode]
    poses: dict[str, EpisodePoses]
    summary: dict[str, Any]
    have: dict[tuple[str, ...], str]
    taken_ids: set[str]
    taken_sessions: set[str]
    next_index: int
    changes: list[str] = field(default_factory=list)
    added: list[str] = field(default_factory=list)
    added_episodes: list[str] = field(default_factory=list)
    skipped: list[tuple[str, str]] = field(default_factory=list)
    copies: list[tuple[Path, str]] = field(default_factory=list)
    renamed: dict[str, tuple[str, str]] = field(default_factory=dict)

    @classmethod
    def of(cls, ws: Workspace) -> _MergePlan:
        """A plan that adds nothing yet to ``ws`` (opened under its writer lock)."""
        manifest = {**ws.manifest}
        records = list(manifest["recordings"])
        sessions = list(manifest["sessions"])
        table = _table(ws)
        episodes = list(table[0]) if table else []
        return cls(
            manifest=manifest,
            records=records,
            sessions=sessions,
            episodes=episodes,
            poses=dict(table[1]) if table else {},
            summary=dict(table[2]) if table else {},
            have={
                key: r["recording_id"]
                for r in records
                if (key := content_key(r.get("sources") or [])) is not None
            },
            taken_ids={r["recording_id"] for r in records},
            taken_sessions={s["session_id"] for s in sessions},
            next_index=max((e.episode_index for e in episodes), default=-1) + 1,
        )

    def add_source(self, src: Workspace) -> None:
        """Add what ``src`` brings: the recordings the workspace does not have (with their
        sessions, stores, finger tags and episodes), the episodes of those it has without."""
        session_map: dict[str, str] = {}  # source session id -> the workspace's
        src_table = _table(src)
        for record in src.manifest["recordings"]:
            key = content_key(record.get("sources") or [])
            rid = record["recording_id"]
            if key is not None and key in self.have:
                self._add_known(src, src_table, rid, self.have[key])
                continue
            if key is not None:
                self.have[key] = rid
            session_id = self._add_session(src, record["session_id"], session_map)
            new_id = self._add_recording(src, record, session_id)
            self._add_episodes(src_table, rid, new_id)

    def _add_known(
        self,
        src: Workspace,
        src_table: tuple[list[Episode], dict[str, EpisodePoses], dict[str, Any]] | None,
        rid: str,
        mine: str,
    ) -> None:
        """Source recording ``rid``, which the workspace has as ``mine``: skipped, and its
        episodes added when the workspace has none of ``mine``'s."""
        with_episodes = {e.recording_id for e in self.episodes}
        src_episodes = src_table[0] if src_table else []
        if mine in with_episodes or not any(e.recording_id == rid for e in src_episodes):
            self.skipped.append((f"{src.location}:{rid}", "the workspace has this recording"))
            return
        # the workspace has the recording but none of its episodes (a merge cut off
        # between the manifest and the episodes table, or never split there)
        self.skipped.append(
            (
                f"{src.location}:{rid}",
                f"the workspace has this recording as {mine}; its episodes are added",
            )
        )
        self._add_episodes(src_table, rid, mine)

    def _add_session(self, src: Workspace, sid: str, session_map: dict[str, str]) -> str:
        """The workspace's id of source session ``sid``, the session added on first use."""
        if sid not in session_map:
            session_map[sid] = _unique(sid, self.taken_sessions)
            self.taken_sessions.add(session_map[sid])
            session = next(s for s in src.manifest["sessions"] if s["session_id"] == sid)
            self.sessions.append({**session, "session_id": session_map[sid]})
            self.changes.append(
                f"manifest.json: add session {session_map[sid]} ({session['root']})"
            )
        return session_map[sid]

    def _add_recording(self, src: Workspace, record: dict[str, Any], session_id: str) -> str:
        """Add source ``record`` under a free id in session ``session_id``, its store and
        finger tags to copy; returns the new id."""
        rid = record["recording_id"]
        new_id = _unique(rid, self.taken_ids)
        self.taken_ids.add(new_id)
        rel = f"{RECORDINGS_DIR}/{new_id}.zarr"
        new_record = {**record, "recording_id": new_id, "session_id": session_id}
        if record.get("arrays"):
            new_record["arrays"] = rel
            self.copies.append((src.location.local / record["arrays"], rel))
            if new_id != rid:
                self.renamed[rel] = (rid, new_id)
        for name in (f"{TAGS_DIR}/{rid}.npz", f"{GRIPPER_RANGE_DIR}/{rid}.json"):
            if (src.location.local / name).exists():
                self.copies.append((src.location.local / name, name.replace(rid, new_id)))
        self.records.append(new_record)
        self.added.append(new_id)
        self.changes.append(
            f"manifest.json: add recording {new_id}"
            + ("" if new_id == rid else f" (was {rid} in {src.location})")
        )
        return new_id

    def _add_episodes(
        self,
        src_table: tuple[list[Episode], dict[str, EpisodePoses], dict[str, Any]] | None,
        rid: str,
        new_id: str,
    ) -> None:
        """Append the source's episodes of recording ``rid`` as episodes of ``new_id`` (ids
        renamed with it, the next free indices, poses along)."""
        for e in src_table[0] if src_table else []:
            if e.recording_id != rid:
                continue
            suffix = (
                e.episode_id[len(rid) :] if e.episode_id.startswith(rid) else f"-{e.episode_id}"
            )
            eid = new_id + suffix
            self.episodes.append(
                replace(e, episode_id=eid, episode_index=self.next_index, recording_id=new_id)
            )
            self.next_index += 1
            if src_table and e.episode_id in src_table[1]:
                self.poses[eid] = replace(src_table[1][e.episode_id], episode_id=eid)
            self.added_episodes.append(eid)

    def write(self, ws: Workspace) -> None:
        """Copy the files, then write the manifest, then the episodes table: nothing names
        a copied store until the manifest does."""
        root = ws.location.local
        for path, rel in self.copies:
            with atomic_path(root / rel) as tmp:
                if path.is_dir():
                    shutil.copytree(path, tmp)
                    if rel in self.renamed:
                        rebind_chunks(Path(tmp), *self.renamed[rel], source=path)
                else:
                    shutil.copy2(path, tmp)
        Workspace.write_manifest(
            ws.location,
            {
                **self.manifest,
                "recordings": sorted(self.records, key=lambda r: r["recording_id"]),
                "sessions": sorted(self.sessions, key=lambda s: s["session_id"]),
            },
        )
        if self.added_episodes:
            _write_episodes(
                ws.location, self.episodes, list(self.poses.values()) or None, self.summary
            )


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
        plan = _MergePlan.of(ws)
        for src in sources:
            plan.add_source(src)
        if plan.added_episodes:
            plan.changes.append(f"episodes.parquet: add {len(plan.added_episodes)} episode(s)")
        plan.changes += [f"copy {path} -> {rel}" for path, rel in plan.copies]
        if not dry_run and (plan.added or plan.added_episodes):
            plan.write(ws)
    return EditSummary(
        ws.location.path,
        dry_run,
        tuple(plan.changes),
        tuple(plan.added),
        tuple(plan.added_episodes),
        tuple(plan.skipped),
    )
