"""Find recordings in plain folders, GoPro SD cards and UMI session folders.

A *recording* is one continuous capture: a single MP4, or the chapters GoPro splits a long
capture into (``GX01xxxx.MP4``, ``GX02xxxx.MP4``, ... share the file number ``xxxx``).
A *session* is the folder a set of recordings came from. Roles follow UMI's rules
(ANCHORS.md section 4): ``mapping``, ``gripper_calibration``, ``demo`` inside a UMI
session, ``unknown`` elsewhere. Nothing here opens a media file.

Every rule is applied to a :class:`~maniwav_data.store.listing.Listing` (relative POSIX paths),
the same for a local folder and an fsspec prefix, so a tree on object storage is
discovered as its local copy is.
"""

from __future__ import annotations

import errno
import hashlib
import posixpath
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path, PurePath, PurePosixPath
from typing import TypeVar

from maniwav_data.errors import InputError
from maniwav_data.store.listing import NOT_REGULAR, ListedFile, Listing, list_folder, list_prefix
from maniwav_data.store.location import Location

# GoPro names: G + encoding (H=AVC, X=HEVC) or GOPR/GP (HERO5-era); chapter then file number.
_CHAPTER = re.compile(r"^G([HXLP])(\d{2})(\d{4})$", re.IGNORECASE)
_LEGACY_FIRST = re.compile(r"^GOPR(\d{4})$", re.IGNORECASE)
_LEGACY_NEXT = re.compile(r"^GP(\d{2})(\d{4})$", re.IGNORECASE)
_DCIM_FOLDER = re.compile(r"^\d{3}GOPRO$", re.IGNORECASE)

ROLES = ("demo", "mapping", "gripper_calibration", "unknown")


@dataclass(frozen=True)
class DiscoveredRecording:
    """One recording to ingest.

    Attributes:
        recording_id: unique in the workspace, safe as a file name.
        session_id: the session it belongs to.
        role: one of :data:`ROLES`.
        chapters: source files in playback order (one unless GoPro chaptered it); an
            object on storage is its fsspec URL (``s3://bucket/key.mp4``, a str).
    """

    recording_id: str
    session_id: str
    role: str
    chapters: tuple[Path | str, ...]


@dataclass(frozen=True)
class DiscoveredSession:
    """A folder (or storage prefix URL) of recordings and how it is laid out (``plain``,
    ``gopro_sd``, ``umi``)."""

    session_id: str
    root: Path | str
    layout: str


@dataclass(frozen=True)
class Discovery:
    """What :func:`discover` found, and the folders it could not read."""

    sessions: tuple[DiscoveredSession, ...]
    recordings: tuple[DiscoveredRecording, ...]
    errors: tuple[InputError, ...] = field(default_factory=tuple)
    warnings: tuple[tuple[str, str], ...] = field(default_factory=tuple)
    """``(session id, line)``: GoPro chapters missing from a capture."""


# File systems allow 255 bytes per name; stages add suffixes to ids (".zarr", "-e000",
# variant and shard names), so an id stays well below that.
MAX_ID_CHARS = 150


def _safe_id(text: str) -> str:
    safe = re.sub(r"[^A-Za-z0-9._-]+", "_", text).strip("_") or "recording"
    if len(safe) <= MAX_ID_CHARS:
        return safe
    # a long name keeps its start and a hash of the whole, so ids stay unique and stable
    digest = hashlib.sha256(safe.encode()).hexdigest()[:8]
    return f"{safe[: MAX_ID_CHARS - 9]}-{digest}"


def recording_id(session_id: str, name: str) -> str:
    """The id of recording ``name`` (a file stem, a group key) of a session, before it is
    made unique: ``<session>-<name>``, safe as a file name and bounded in length."""
    return _safe_id(f"{session_id}-{name}")


P = TypeVar("P", bound=PurePath)


def chapter_key(path: PurePath) -> tuple[str, int] | None:
    """``(group key, chapter number)`` for a GoPro chapter file name, else None."""
    stem = path.stem
    if m := _CHAPTER.match(stem):
        return f"G{m.group(1).upper()}{m.group(3)}", int(m.group(2))
    if m := _LEGACY_FIRST.match(stem):
        return f"GOPR{m.group(1)}", 0
    if m := _LEGACY_NEXT.match(stem):
        return f"GOPR{m.group(2)}", int(m.group(1))
    return None


def chapter_name(group_key: str, number: int, suffix: str) -> str:
    """The file name of chapter ``number`` of a group (``GX020042.MP4``)."""
    if group_key.startswith("GOPR"):
        digits = group_key[4:]
        return f"GOPR{digits}{suffix}" if number == 0 else f"GP{number:02d}{digits}{suffix}"
    return f"{group_key[:2]}{number:02d}{group_key[2:]}{suffix}"


def group_chapters(
    files: list[P],
    missing: list[str] | None = None,
    where: Callable[[str], str] | None = None,
) -> list[tuple[str, tuple[P, ...]]]:
    """Group GoPro chapters of one capture (same folder, same file number), in order.

    Only names and parents are looked at: local paths and POSIX paths of a listing alike.
    A capture with a chapter missing in the middle (GX01 and GX03 of a number, no GX02)
    is not joined across the gap, which would put GX03 minutes early on the clock: each
    unbroken run is a recording of its own (named by its first chapter when it is not the
    first of the capture), and ``missing`` gets one line naming each absent chapter.
    """
    groups: dict[tuple[PurePath, str], list[tuple[int, P]]] = {}
    singles: list[tuple[str, tuple[P, ...]]] = []
    for f in files:
        key = chapter_key(f)
        if key is None:
            singles.append((f.stem, (f,)))
        else:
            groups.setdefault((f.parent, key[0]), []).append((key[1], f))
    out = list(singles)
    for (parent_dir, group_key), members in groups.items():
        members.sort()
        first_number = 0 if group_key.startswith("GOPR") else 1
        suffix = members[0][1].suffix
        runs: list[list[tuple[int, P]]] = []
        expected = first_number
        for number, f in members:
            absent = list(range(expected, number))
            if absent and missing is not None:
                names = ", ".join(chapter_name(group_key, n, suffix) for n in absent)
                rel = parent_dir.as_posix()
                folder = where(rel) if where is not None else rel
                missing.append(
                    f"chapter {names} of {group_key} is missing in {folder or '.'}"
                    + (
                        f"; {f.name} and later chapters are a recording of their own"
                        if runs
                        else ""
                    )
                )
            if (absent and runs) or not runs:
                runs.append([])
            runs[-1].append((number, f))
            expected = number + 1
        for k, run in enumerate(runs):
            first = run[0][1]
            name = first.stem if len(run) == 1 or k > 0 else group_key
            out.append((name, tuple(m[1] for m in run)))
    return sorted(out, key=lambda item: str(item[1][0]))


def _umi_role(rel: str) -> str:
    """A UMI session's role of the file at ``rel`` (POSIX, below the session root)."""
    rel = rel.lower()
    name = posixpath.basename(rel)
    if "gripper_calibration" in rel or name.startswith("gripper_cal"):
        return "gripper_calibration"
    if name.startswith("mapping") or "/mapping" in rel:
        return "mapping"
    return "demo"


def _under(rel: str, folder: str) -> bool:
    return not folder or rel.startswith(folder + "/")


def _below(rel: str, folder: str) -> str:
    return rel[len(folder) + 1 :] if folder else rel


def _is_umi_session(tree: Listing, folder: str) -> bool:
    return any(posixpath.join(folder, d) in tree.dirs for d in ("raw_videos", "demos"))


def _session_layout(tree: Listing, folder: str) -> str:
    if _is_umi_session(tree, folder):
        return "umi"
    name = posixpath.basename(folder) if folder else _root_name(tree.root)
    if posixpath.join(folder, "DCIM") in tree.dirs or _DCIM_FOLDER.match(name):
        return "gopro_sd"
    return "plain"


def _root_name(root: Path | str) -> str:
    return Path(str(root)).name


def _sessions_under(tree: Listing) -> list[str]:
    """Session roots below the listing's root (``""``: the root itself, or a top-level
    child): the root, or its UMI sessions when it is a folder of sessions."""
    if _is_umi_session(tree, ""):
        return [""]
    children = sorted(d for d in tree.dirs if "/" not in d)
    umi_children = [c for c in children if _is_umi_session(tree, c)]
    if umi_children:
        with_videos = {f.rel.split("/", 1)[0] for f in tree.files if "/" in f.rel}
        others = [c for c in children if c not in umi_children and c in with_videos]
        return umi_children + others + [""]
    return [""]


def discover(sources: list[str | Path | Location]) -> Discovery:
    """Find every recording under ``sources`` (files, folders or fsspec URLs).

    A file is discovered once, by its resolved path (a URL: itself), under its most
    descriptive role: UMI's pipeline moves raw videos into ``demos/*/raw_video.mp4`` and
    leaves links behind (on object storage, an uploaded link is a ``raw_videos/`` object
    with the size and ETag of the processed one, see :mod:`maniwav_data.store.listing`).
    Mapping videos unnamed by the user are the largest in ``raw_videos/``, as UMI assumes.
    A prefix on object storage is discovered as a local copy of that tree would be, with
    URLs for paths.

    Raises:
        InputError: when a source does not exist (or a URL cannot be listed). A source that
            exists but holds no recordings is not an error here; the caller decides.
    """
    found = _Found()
    for item in _sources_in_order(sources):
        if item.files is not None:
            _add_files(found, item.where, item.files)
        elif item.remote:
            _add_tree(found, list_prefix(str(item.where)))
        elif not Path(item.where).is_dir():
            found.errors.append(InputError(NOT_REGULAR, item.where))
        else:
            _add_tree(found, list_folder(Path(item.where).resolve(), found.errors))
    return Discovery(
        tuple(found.sessions), tuple(found.recordings), tuple(found.errors), tuple(found.warnings)
    )


@dataclass(frozen=True)
class _Work:
    """One thing to discover: a folder or prefix (``files`` None), or the files of
    ``where`` that were given one by one; ``remote``: ``where`` is a prefix URL (as its
    :class:`Location` says), else a local path as given."""

    where: Path | str
    files: list[Path | str] | None = None
    remote: bool = False


def _sources_in_order(sources: list[str | Path | Location]) -> list[_Work]:
    """What to discover, in the order given, every source checked first; files given one
    by one are taken together per folder, where the first of them is."""
    work: list[_Work] = []
    files_in: dict[Path | str, list[Path | str]] = {}

    def add_to_folder(folder: Path | str, location: Path | str) -> None:
        if folder not in files_in:
            files_in[folder] = []
            work.append(_Work(folder, files_in[folder]))
        files_in[folder].append(location)

    for src_in in sources:
        given = Location.of(src_in)
        if given.remote:
            url = str(src_in)
            info = given.info()
            if info is None:
                raise InputError("no such object or prefix", url)
            if info.get("type") != "directory":
                add_to_folder(given.parent.url, url)
            else:
                work.append(_Work(url, remote=True))
            continue
        src = Path(str(src_in).removeprefix("file://")).expanduser()
        if not src.exists():
            raise InputError(_missing(src), src)
        if src.is_file():  # absolute, for workers in another folder; a link keeps its name
            add_to_folder(src.parent.resolve(), src.absolute())
            continue
        work.append(_Work(src))
    return work


@dataclass(frozen=True)
class _Found:
    """What discovery has found so far. ``seen`` holds the identity (resolved path, URL)
    of every file taken, so a file reached twice (a link, a source given twice) is
    discovered once; ``used_ids`` the recording ids given."""

    sessions: list[DiscoveredSession] = field(default_factory=list)
    recordings: list[DiscoveredRecording] = field(default_factory=list)
    errors: list[InputError] = field(default_factory=list)
    warnings: list[tuple[str, str]] = field(default_factory=list)
    seen: set[Path | str] = field(default_factory=set)
    used_ids: set[str] = field(default_factory=set)

    def add_session(self, root: Path | str, layout: str) -> str:
        """Add a session of ``root``; return its id, made unique."""
        base = _safe_id(_root_name(root) or "session")
        sid = base
        n = 2
        while any(s.session_id == sid for s in self.sessions):
            sid = f"{base}-{n}"
            n += 1
        self.sessions.append(DiscoveredSession(session_id=sid, root=root, layout=layout))
        return sid

    def add_recording(
        self, session_id: str, name: str, role: str, chapters: tuple[Path | str, ...]
    ) -> None:
        """Add a recording, its id made unique."""
        base = recording_id(session_id, name)
        rid = base
        n = 2
        while rid in self.used_ids:
            rid = f"{base}-{n}"
            n += 1
        self.used_ids.add(rid)
        self.recordings.append(DiscoveredRecording(rid, session_id, role, chapters))


def _add_files(found: _Found, folder: Path | str, files: list[Path | str]) -> None:
    """Files (or objects) given one by one (``100GOPRO/*.MP4``): one ``plain`` session
    per folder, with the chapters of a capture joined, as when the folder is given."""
    fresh: dict[PurePosixPath, Path | str] = {}
    for f in files:
        identity = Location.of(f).resolved().path
        if identity not in found.seen:
            found.seen.add(identity)
            fresh[PurePosixPath(Location.of(f).name)] = f
    if not fresh:
        return
    sid = found.add_session(folder, "plain")
    missing: list[str] = []
    for name, chapters in group_chapters(list(fresh), missing, lambda _: str(folder)):
        found.add_recording(sid, name, "unknown", tuple(fresh[c] for c in chapters))
    found.warnings.extend((sid, line) for line in missing)


def _add_tree(found: _Found, tree: Listing) -> None:
    """The sessions of a listed folder or prefix: the root, or each UMI session in it."""
    roots = _sessions_under(tree)
    umi_children = [c for c in roots if c and _is_umi_session(tree, c)]
    for folder in roots:
        layout = _session_layout(tree, folder)
        files = [
            f
            for f in tree.files
            if _under(f.rel, folder)
            and f.identity not in found.seen
            and (folder or not f.via_link)  # os.walk follows a link only at its top
        ]
        if layout != "umi":
            # a folder of sessions also contains the sessions themselves: skip them
            files = [f for f in files if not any(_under(f.rel, c) for c in umi_children)]
        if not files:
            continue
        sid = found.add_session(tree.location(folder), layout)
        umi_roles = None
        if layout == "umi":
            kept = _prefer_processed(files, folder)
            # an uploaded link is a name of its target: a later source skips it too
            kept_ids = {f.identity for f in kept}
            found.seen.update(f.identity for f in files if f.identity not in kept_ids)
            files = kept
            umi_roles = _umi_roles(files, folder)
        _add_captures(found, tree, sid, files, umi_roles)


def _umi_roles(files: list[ListedFile], folder: str) -> dict[str, str]:
    """The role of each file of the UMI session at ``folder``, by ``rel``; without a
    video named as mapping, the largest in ``raw_videos/`` is taken for it."""
    rel = {f.rel: _below(f.rel, folder) for f in files}
    roles = {f.rel: _umi_role(rel[f.rel]) for f in files}
    if "mapping" not in roles.values():
        raw = [
            f
            for f in files
            if roles[f.rel] == "demo" and "raw_videos" in PurePosixPath(rel[f.rel]).parts
        ]
        if len(raw) > 1:
            roles[max(raw, key=lambda f: f.size_bytes).rel] = "mapping"
    return roles


def _add_captures(
    found: _Found,
    tree: Listing,
    sid: str,
    files: list[ListedFile],
    umi_roles: dict[str, str] | None,
) -> None:
    """A recording per capture among ``files`` of session ``sid`` (GoPro chapters
    joined); ``umi_roles`` gives a UMI session's roles, else every role is ``unknown``."""
    by_rel = {f.rel: f for f in files}
    missing: list[str] = []

    def shown(rel: str) -> str:
        return str(tree.location("" if rel == "." else rel))

    grouped = group_chapters([PurePosixPath(f.rel) for f in files], missing, shown)
    found.warnings.extend((sid, line) for line in missing)
    for name, chapters in grouped:
        members = [by_rel[c.as_posix()] for c in chapters]
        if any(m.identity in found.seen for m in members):
            continue
        found.seen.update(m.identity for m in members)
        role = "unknown" if umi_roles is None else umi_roles[members[0].rel]
        if umi_roles is not None and chapters[0].name == "raw_video.mp4":
            name = chapters[0].parent.name  # the demo's folder names it
        found.add_recording(sid, name, role, tuple(m.location for m in members))


def _prefer_processed(files: list[ListedFile], folder: str) -> list[ListedFile]:
    """Drop ``raw_videos`` names of a processed ``demos/*/raw_video.mp4``: links to it
    (same resolved path) or, on object storage, the upload of such a link (an object in
    ``raw_videos/`` with the same size and ETag as the processed one)."""
    by_identity: dict[Path | str, ListedFile] = {}
    for f in files:
        keep = by_identity.get(f.identity)
        name = posixpath.basename(f.rel)
        if keep is None or (
            name == "raw_video.mp4" and posixpath.basename(keep.rel) != "raw_video.mp4"
        ):
            by_identity[f.identity] = f
    kept = list(by_identity.values())
    processed = {
        f.content
        for f in kept
        if f.content
        and posixpath.basename(f.rel) == "raw_video.mp4"
        and _below(f.rel, folder).startswith("demos/")
    }
    return sorted(
        (
            f
            for f in kept
            if not (f.content in processed and _below(f.rel, folder).startswith("raw_videos/"))
        ),
        key=lambda f: f.rel,
    )


def _missing(src: Path) -> str:
    """Why ``src`` (which does not exist as far as ``exists()`` can tell) cannot be read."""
    if not src.is_symlink():
        return "no such file or folder"
    try:
        src.resolve(strict=True)
    except RuntimeError:  # Python < 3.13 reports a loop so
        return "a symbolic link loop"
    except OSError as err:
        if err.errno == errno.ELOOP:
            return "a symbolic link loop"
    return f"a symbolic link to {src.readlink()}, which does not exist"
