"""What an export may replace: only an earlier maniwav export, never a user's folder or file.

``--force`` must not replace whatever stands at the output path: ``-o datasets`` on a
folder of the user's own would delete it whole. An export is recognised by its own manifest,
the export info (schemas/export.schema.json) every format writes: ``export_info.json`` at
the root of a LeRobot, MCAP-folder or parquet export, the root attribute
``maniwav_export`` of a UMI zarr (folder or ``.zarr.zip``) and the ``maniwav.export``
metadata record of an MCAP file; the same mechanism as the report's ``report.json`` and
the demo's ``.maniwav-demo``. A folder must also hold nothing its format does not write
(a ``thesis.tex`` put inside an export is not deleted with it).
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Any

from maniwav_data.errors import ExportError, InputError
from maniwav_data.store.location import Location

from .zarr_v2 import CHUNK_TABLE

EXPORT_INFO_FILE = "export_info.json"
ZARR_ATTRS = ".zattrs"
ZARR_ATTR = "maniwav_export"
MCAP_METADATA = "maniwav.export"
MAX_MANIFEST_BYTES = 64 << 20  # an export info names every episode; bounded all the same

OWN_ENTRIES: dict[str, frozenset[str]] = {
    "umi-zarr": frozenset(
        {".zattrs", ".zgroup", ".zmetadata", CHUNK_TABLE, "audio", "data", "meta"}
    ),
    "lerobot": frozenset({"audio", "data", "meta", "videos", EXPORT_INFO_FILE}),
    "mcap": frozenset({EXPORT_INFO_FILE}),  # plus one NAME.mcap per episode
    "parquet": frozenset({"episodes.parquet", "frames.parquet", EXPORT_INFO_FILE}),
}
"""Top-level names of each format's folder."""


def _json_of(data: bytes) -> dict[str, Any] | None:
    try:
        doc = json.loads(data)
    except (ValueError, UnicodeDecodeError):
        return None
    return doc if isinstance(doc, dict) else None


def _read_small(path: Path) -> bytes | None:
    try:
        if path.stat().st_size > MAX_MANIFEST_BYTES:
            return None
        return path.read_bytes()
    except OSError:
        return None


def _ours(doc: Any) -> dict[str, Any] | None:
    """``doc`` when it is an export info (kind and a known format), else None."""
    if not isinstance(doc, dict) or doc.get("kind") != "maniwav-export":
        return None
    return doc if doc.get("format") in OWN_ENTRIES else None


def _folder_info(folder: Path) -> dict[str, Any] | None:
    info = _read_small(folder / EXPORT_INFO_FILE)
    if info is not None:
        return _ours(_json_of(info))
    attrs = _read_small(folder / ZARR_ATTRS)
    if attrs is not None:
        doc = _json_of(attrs)
        return _ours(doc.get(ZARR_ATTR) if isinstance(doc, dict) else None)
    return None


def _zip_info(path: Path) -> dict[str, Any] | None:
    try:
        with zipfile.ZipFile(path) as zf:
            entry = zf.getinfo(ZARR_ATTRS)
            if entry.file_size > MAX_MANIFEST_BYTES:
                return None
            doc = _json_of(zf.read(entry))
    except (OSError, KeyError, zipfile.BadZipFile, ValueError):
        return None
    return _ours(doc.get(ZARR_ATTR) if isinstance(doc, dict) else None)


def _mcap_info(path: Path) -> dict[str, Any] | None:
    from mcap.reader import make_reader

    try:
        with path.open("rb") as fh:
            for record in make_reader(fh).iter_metadata():
                if record.name == MCAP_METADATA:
                    return _ours(_json_of(record.metadata.get("export_info", "").encode()))
    except Exception:  # any file mcap cannot read is not our export
        return None
    return None


def read_export_info(target: Path) -> dict[str, Any] | None:
    """The export info of the export at ``target`` (a folder, ``.zarr.zip`` or ``.mcap``
    file), or None when ``target`` is not a maniwav export."""
    if target.is_symlink():
        return None
    if target.is_file():
        return _zip_info(target) if zipfile.is_zipfile(target) else _mcap_info(target)
    return _folder_info(target) if target.is_dir() else None


def remote_export_info(where: Location, fmt: str) -> dict[str, Any] | None:
    """The export info of a finished export on object storage (``export_info.json``, or
    the zarr root attributes of a umi-zarr folder store), or None."""
    try:
        if fmt == "umi-zarr":
            if where.name.endswith(".zip"):
                return None  # a ZIP store is read whole; its record is the plan's
            doc = _json_of(where.read_bytes(ZARR_ATTRS))
            return _ours(doc.get(ZARR_ATTR) if isinstance(doc, dict) else None)
        return _ours(_json_of(where.read_bytes(EXPORT_INFO_FILE)))
    except (OSError, ValueError, InputError):
        return None


def foreign_reason(target: Path) -> str | None:
    """Why ``target`` (which exists) is not an earlier maniwav export, or None when it is
    one that an export may replace."""
    if target.is_symlink():
        return "it is a symbolic link"
    if target.is_file():
        ours = _zip_info(target) if zipfile.is_zipfile(target) else _mcap_info(target)
        return None if ours is not None else "a file that no maniwav export wrote"
    if not target.is_dir():
        return "not a regular file or folder"
    entries = sorted(p.name for p in target.iterdir())
    if not entries:
        return None  # an empty folder holds nothing to lose
    info = _folder_info(target)
    if info is None:
        return f"a folder without a maniwav export's {EXPORT_INFO_FILE} or zarr attributes"
    fmt = str(info["format"])
    own = OWN_ENTRIES[fmt]
    others = [
        name
        for name in entries
        if name not in own and not (fmt == "mcap" and name.endswith(".mcap"))
    ]
    if others:
        shown = ", ".join(others[:3]) + (" ..." if len(others) > 3 else "")
        return f"a {fmt} export that also holds {shown}, which the export did not write"
    return None


def check_replaceable(target: Path, force: bool) -> None:
    """Refuse a local output that exists unless ``force`` is set and it is an earlier
    export. (An output on object storage is checked by its writer: it is replaced only
    where the format's commit keys are, the files an export writes last.)

    Raises:
        ExportError: naming ``target``: it exists and ``force`` is not set, or it is not
            something a maniwav export wrote (the message says what it is).
    """
    if not (target.exists() or target.is_symlink()):
        return
    reason = foreign_reason(target)
    if reason is not None:
        raise ExportError(
            f"output exists and is not an earlier maniwav export ({reason}); "
            "--force replaces only an export's own output: choose another --output",
            target,
        )
    if not force:
        raise ExportError("output already exists; pass --force to replace it", target)
