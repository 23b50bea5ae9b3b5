"""Find recordings in plain folders, GoPro SD cards and UMI session folders.

A *recording* is one continuous capture: a single MP4, or the chapters GoPro splits a long
capture into (``GX01xxxx.MP4``, ``GX02xxxx.MP4``, ... share the file number ``xxxx``).
A *session* is the folder a set of recordings came from. Roles follow UMI's rules
(ANCHORS.md section 4): ``mapping``, ``gripper_calibration``, ``demo`` inside a UMI
session, ``unknown`` elsewhere. Nothing here opens a media file.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from pathlib import Path

from .errors import InputError
from .remote import is_url, list_recordings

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


def _safe_id(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", text).strip("_") or "recording"


def _is_mp4(path: Path) -> bool:
    return path.suffix.lower() in {".mp4", ".mov"}


def _walk_mp4s(root: Path, errors: list[InputError]) -> list[Path]:
    found: list[Path] = []

    def onerror(err: OSError) -> None:
        errors.append(InputError(f"cannot read folder ({err.strerror})", err.filename))

    for dirpath, dirnames, filenames in os.walk(root, onerror=onerror, followlinks=False):
        dirnames.sort()
        for name in sorted(filenames):
            candidate = Path(dirpath) / name
            if _is_mp4(candidate) and not name.startswith("."):
                found.append(candidate)
    return found


def chapter_key(path: Path) -> tuple[str, int] | None:
    """``(group key, chapter number)`` for a GoPro chapter file name, else None."""
    stem = path.stem
    if m := _CHAPTER.match(stem):
        return f"G{m.group(1).upper()}{m.group(3)}", int(m.group(2))
    if m := _LEGACY_FIRST.match(stem):
        return f"GOPR{m.group(1)}", 0
    if m := _LEGACY_NEXT.match(stem):
        return f"GOPR{m.group(2)}", int(m.group(1))
    return None


def group_chapters(files: list[Path]) -> list[tuple[str, tuple[Path, ...]]]:
    """Group GoPro chapters of one capture (same folder, same file number), in order."""
    groups: dict[tuple[Path, str], list[tuple[int, Path]]] = {}
    singles: list[tuple[str, tuple[Path, ...]]] = []
    for f in files:
        key = chapter_key(f)
        if key is None:
            singles.append((f.stem, (f,)))
        else:
            groups.setdefault((f.parent, key[0]), []).append((key[1], f))
    out = list(singles)
    for (_parent, group_key), members in groups.items():
        members.sort()
        first = members[0][1]
        name = first.stem if len(members) == 1 else group_key
        out.append((name, tuple(m[1] for m in members)))
    return sorted(out, key=lambda item: str(item[1][0]))


def _umi_role(path: Path, session_root: Path) -> str:
    rel = path.relative_to(session_root).as_posix().lower()
    name = path.name.lower()
    if "gripper_calibration" in rel or name.startswith("gripper_cal"):
        return "gripper_calibration"
    if name.startswith("mapping") or "/mapping" in rel:
        return "mapping"
    return "demo"


def _is_umi_session(folder: Path) -> bool:
    return (folder / "raw_videos").is_dir() or (folder / "demos").is_dir()


def _session_layout(folder: Path) -> str:
    if _is_umi_session(folder):
        return "umi"
    if (folder / "DCIM").is_dir() or _DCIM_FOLDER.match(folder.name):
        return "gopro_sd"
    return "plain"


def _sessions_under(src: Path) -> list[Path]:
    """Session roots: ``src`` itself, or its UMI sessions when it is a folder of sessions."""
    if _is_umi_session(src):
        return [src]
    try:
        children = sorted(p for p in src.iterdir() if p.is_dir())
    except OSError:
        return [src]
    umi_children = [c for c in children if _is_umi_session(c)]
    if umi_children:
        others = [c for c in children if c not in umi_children]
        return umi_children + [c for c in others if _walk_quick_has_mp4(c)] + [src]
    return [src]


def _walk_quick_has_mp4(folder: Path) -> bool:
    return any(_is_mp4(p) for p in folder.rglob("*"))


def discover(sources: list[str | Path]) -> Discovery:
    """Find every recording under ``sources`` (files or folders).

    UMI's pipeline moves raw videos into ``demos/*/raw_video.mp4`` and leaves links behind;
    files are de-duplicated by their resolved path so a capture is ingested once, under the
    most descriptive role. Mapping videos unnamed by the user are the largest in
    ``raw_videos/``, as UMI assumes. A source that is an fsspec URL (``s3://bucket/prefix``)
    is listed on object storage (:func:`maniwav_data.remote.list_recordings`).

    Raises:
        InputError: when a source does not exist. A source that exists but holds no
            recordings is not an error here; the caller decides.
    """
    sessions: list[DiscoveredSession] = []
    recordings: list[DiscoveredRecording] = []
    errors: list[InputError] = []
    seen_files: set[Path | str] = set()
    used_ids: set[str] = set()

    def add_session(root: Path | str, layout: str) -> str:
        base = _safe_id(Path(str(root)).name or "session")
        sid = base
        n = 2
        while any(s.session_id == sid for s in sessions):
            sid = f"{base}-{n}"
            n += 1
        sessions.append(DiscoveredSession(session_id=sid, root=root, layout=layout))
        return sid

    def add_recording(
        session_id: str, name: str, role: str, chapters: tuple[Path | str, ...]
    ) -> None:
        base = _safe_id(f"{session_id}-{name}")
        rid = base
        n = 2
        while rid in used_ids:
            rid = f"{base}-{n}"
            n += 1
        used_ids.add(rid)
        recordings.append(DiscoveredRecording(rid, session_id, role, chapters))

    for src_in in sources:
        if is_url(src_in):  # object storage: a listing instead of a walk, always "plain"
            url_root, groups = list_recordings(str(src_in))
            url_groups = [(n, ch) for n, ch in groups if not seen_files.intersection(ch)]
            if url_groups:
                sid = add_session(url_root, "plain")
                for name, url_chapters in url_groups:
                    seen_files.update(url_chapters)
                    add_recording(sid, name, "unknown", url_chapters)
            continue
        src = Path(src_in).expanduser()
        if not src.exists():
            raise InputError("no such file or folder", src)
        if src.is_file():
            real = src.resolve()
            if real in seen_files:
                continue
            seen_files.add(real)
            sid = add_session(src.parent.resolve(), "plain")
            add_recording(sid, src.stem, "unknown", (src,))
            continue
        for root in _sessions_under(src.resolve()):
            layout = _session_layout(root)
            files = [f for f in _walk_mp4s(root, errors) if f.resolve() not in seen_files]
            if layout != "umi":
                # a folder of sessions also contains the sessions themselves: skip them
                files = [
                    f
                    for f in files
                    if not any(s.layout == "umi" and f.is_relative_to(s.root) for s in sessions)
                ]
            if not files:
                continue
            sid = add_session(root, layout)
            if layout == "umi":
                files = _prefer_processed(files)
                roles = {f: _umi_role(f, root) for f in files}
                if "mapping" not in roles.values():
                    raw = [f for f in files if roles[f] == "demo" and "raw_videos" in f.parts]
                    if len(raw) > 1:
                        roles[max(raw, key=lambda f: f.stat().st_size)] = "mapping"
            for name, chapters in group_chapters(files):
                resolved = [c.resolve() for c in chapters]
                if any(r in seen_files for r in resolved):
                    continue
                seen_files.update(resolved)
                role = roles[chapters[0]] if layout == "umi" else "unknown"
                if layout == "umi" and chapters[0].name == "raw_video.mp4":
                    name = chapters[0].parent.name
                add_recording(sid, name, role, chapters)
    return Discovery(tuple(sessions), tuple(recordings), tuple(errors))


def _prefer_processed(files: list[Path]) -> list[Path]:
    """Drop ``raw_videos`` links whose target is a processed ``demos/*/raw_video.mp4``."""
    by_real: dict[Path, Path] = {}
    for f in files:
        real = f.resolve()
        keep = by_real.get(real)
        if keep is None or (f.name == "raw_video.mp4" and keep.name != "raw_video.mp4"):
            by_real[real] = f
    return sorted(by_real.values())
