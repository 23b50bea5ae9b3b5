"""Which recording of a workspace a discovered capture is: identity by content, not path.

Discovery names recordings by where they are (``SESSION-GX0042``), so by name alone the
same card ingested again from a copy, another mount or a glob of its files would become
new recordings beside the old ones (duplicate episodes in train and validation). A recording
is known by the fingerprints of its chapters (size and a sha256 of the first and last MiB,
:func:`~maniwav_data.ingestion.run.fingerprint`), which do not depend on the path:

- the same paths as a recording's are that recording: ``unchanged``, or ``changed`` in
  place (re-ingested under its id);
- the same content at other paths is ``moved`` when the old paths are gone (the record
  keeps its id and is re-linked to the new paths) and ``duplicate`` when they are still
  there (a second copy: not ingested again);
- a capture whose first chapter is a recording's first chapter is that recording, updated
  (more chapters found);
- anything else is ``new``, under an id no other recording has.

GoPro numbers captures per camera, so two cameras' ``GX010042`` and ``GX020042`` are not one
capture: :func:`split_by_camera` keeps chapters of different camera serials apart.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Any, Literal

from maniwav_data.errors import ManiwavError
from maniwav_data.media.probe import CameraInfo, read_camera
from maniwav_data.store.content import content_key
from maniwav_data.store.location import Location

from .discover import DiscoveredRecording, recording_id

Action = Literal["new", "unchanged", "moved", "changed", "duplicate"]


def _camera_key(camera: CameraInfo | None) -> str | None:
    if camera is None:
        return None
    return camera.serial or camera.model or None


def _label(camera: CameraInfo | None) -> str:
    if camera is None or not (camera.model or camera.serial):
        return "unidentified camera"
    return " ".join(
        x for x in (camera.model, f"serial {camera.serial}" if camera.serial else None) if x
    )


def split_by_camera(
    recordings: Iterable[DiscoveredRecording],
    read: Callable[[Path], CameraInfo] = read_camera,
) -> tuple[list[DiscoveredRecording], list[tuple[str, str]]]:
    """Split chapter groups whose files come from different cameras.

    Only groups of local files with more than one chapter are read (the GPMF header in
    their moov, else their tags; no frames). A chapter that cannot be read stays in its
    group (ingest then fails it with the reason). Returns the recordings and
    ``(recording id, line)`` per split, naming the files and their cameras.
    """
    out: list[DiscoveredRecording] = []
    notes: list[tuple[str, str]] = []
    recordings = list(recordings)
    taken = {r.recording_id for r in recordings}
    for rec in recordings:
        if len(rec.chapters) < 2 or any(Location.of(c).remote for c in rec.chapters):
            out.append(rec)
            continue
        cameras = [_read_or_none(read, Path(chapter)) for chapter in rec.chapters]
        runs = _camera_runs(cameras)
        if len(runs) == 1:
            out.append(rec)
            continue
        first_of = [run[0] for run in runs]
        shown = "; ".join(
            f"{Location.of(rec.chapters[k]).name} from {_label(cameras[k])}" for k in first_of
        )
        taken.discard(rec.recording_id)
        ids: list[str] = []
        for i, run in enumerate(runs):
            # discovery's rule for a run of chapters: the capture's group key (GX0042)
            # for a run of several that starts the capture, else its first chapter's
            # stem, as a single file is named; so GX010042 from one camera and GX020042
            # from another are SESSION-GX010042 and SESSION-GX020042
            if i == 0 and len(run) > 1:
                rid = rec.recording_id
            else:
                stem = PurePosixPath(Location.of(rec.chapters[run[0]]).name).stem
                rid = _unique(recording_id(rec.session_id, stem), taken)
            taken.add(rid)
            ids.append(rid)
            out.append(
                dataclasses.replace(
                    rec, recording_id=rid, chapters=tuple(rec.chapters[k] for k in run)
                )
            )
        notes.append(
            (
                ids[0],
                f"chapters of one file number come from different cameras ({shown}): "
                f"ingested as {len(runs)} recordings, never joined across cameras",
            )
        )
    return out, notes


def _read_or_none(read: Callable[[Path], CameraInfo], path: Path) -> CameraInfo | None:
    try:
        return read(path)
    except ManiwavError:
        return None


def _camera_runs(cameras: list[CameraInfo | None]) -> list[list[int]]:
    """Indices of the chapters, in runs from one camera; a chapter whose camera is unknown
    stays in the run it is in."""
    runs: list[list[int]] = []
    last: str | None = None
    for k, camera in enumerate(cameras):
        key = _camera_key(camera)
        if runs and (key is None or last is None or key == last):
            runs[-1].append(k)
        else:
            runs.append([k])
        last = key or last
    return runs


def _unique(base: str, taken: set[str]) -> str:
    rid, n = base, 2
    while rid in taken:
        rid, n = f"{base}-{n}", n + 1
    return rid


def _paths(sources: list[dict[str, Any]]) -> list[str]:
    return [str(s["path"]) for s in sources]


def _exists(path: str) -> bool:
    try:
        return Location.of(path).info() is not None
    except ManiwavError:  # unreachable storage: not known to be there
        return False


@dataclass(frozen=True)
class Resolution:
    """What a discovered capture is to the workspace.

    Attributes:
        action: ``new``, ``unchanged``, ``moved``, ``changed`` or ``duplicate``.
        recording_id: the id it is kept under (an existing record's for all but ``new``).
        session_id: the session it belongs to (the existing record's, when there is one).
        previous: the existing record it matched, or None.
    """

    action: Action
    recording_id: str
    session_id: str
    previous: dict[str, Any] | None = None


class Matcher:
    """Resolve discovered captures against a manifest's records, one after another (a
    capture seen twice in one run is a ``duplicate`` the second time)."""

    def __init__(self, records: Iterable[dict[str, Any]]) -> None:
        self.records = {r["recording_id"]: r for r in records}
        self.by_content: dict[tuple[str, ...], str] = {}
        self.by_first: dict[str, str] = {}
        for rid, r in self.records.items():
            key = content_key(r.get("sources") or [])
            if key is not None:
                self.by_content.setdefault(key, rid)
                self.by_first.setdefault(key[0], rid)
        self.by_paths = {
            tuple(_paths(r.get("sources") or [])): rid for rid, r in self.records.items()
        }
        self.taken = set(self.records)
        self.claimed: dict[tuple[str, ...], str] = {}  # content seen in this run

    def resolve(self, rec: DiscoveredRecording, sources: list[dict[str, Any]]) -> Resolution:
        key = content_key(sources)
        action: Action
        prev_id = self.by_paths.get(tuple(_paths(sources)))
        if prev_id is None and key is not None and key in self.claimed:
            rid = self.claimed[key]
            session = self.records.get(rid, {}).get("session_id", rec.session_id)
            return Resolution("duplicate", rid, session)
        if prev_id is not None:  # its own paths: unchanged, or changed in place
            same = content_key(self.records[prev_id]["sources"]) == key
            action = "unchanged" if same else "changed"
        elif key is not None and key in self.by_content:
            prev_id = self.by_content[key]
            prev = self.records[prev_id]
            if any(_exists(p) for p in _paths(prev["sources"])):
                self.claimed[key] = prev_id
                return Resolution("duplicate", prev_id, prev["session_id"], prev)
            action = "moved"
        elif key is not None and key[0] in self.by_first:
            prev_id = self.by_first[key[0]]  # the same capture, with other chapters now
            action = "changed"
        else:
            rid = _unique(rec.recording_id, self.taken)
            self.taken.add(rid)
            if key is not None:
                self.claimed[key] = rid
            return Resolution("new", rid, rec.session_id)
        if key is not None:
            self.claimed.setdefault(key, prev_id)
        prev = self.records[prev_id]
        return Resolution(action, prev_id, prev["session_id"], prev)
