"""Tag detections in the workspace: ``WORKSPACE/tags/<recording_id>.npz``.

One ``.npz`` per recording (no pickles: read with ``allow_pickle=False``), written whole
and atomically. Its ``meta`` entry is a JSON document (``schemas/tags.schema.json``,
validated on read) that also says what the arrays mean; the arrays are checked against it
(shapes, sizes bounded by the dictionary and the frame count), so a damaged file is an
error, never zeros.
"""

from __future__ import annotations

import io
import json
import zipfile
from typing import Any

import numpy as np

from maniwav_data.errors import SchemaError, WorkspaceError
from maniwav_data.store.schema import validate
from maniwav_data.store.workspace import Workspace
from maniwav_data.version import tool_record

from .config import DICTIONARY_SIZE, TagConfig
from .detect import TagDetections
from .fisheye import FisheyeIntrinsics

TAGS_DIR = "tags"
FORMAT_VERSION = 1
_ARRAYS = ("frame_index", "time_s", "tag_ids", "detected", "rvec", "tvec", "corners")
MAX_FRAMES = 50_000_000  # far beyond any recording; bounds what a damaged file can claim


def tags_rel(recording_id: str) -> str:
    """The workspace-relative path of a recording's detections."""
    return f"{TAGS_DIR}/{recording_id}.npz"


def encode(det: TagDetections, meta: dict[str, Any]) -> bytes:
    """The ``.npz`` bytes of ``det`` with its (already complete) ``meta`` document."""
    validate(meta, "tags")
    buf = io.BytesIO()
    np.savez_compressed(
        buf,
        meta=np.frombuffer(json.dumps(meta).encode(), np.uint8),
        **{name: getattr(det, name) for name in _ARRAYS},
    )
    return buf.getvalue()


def base_meta(det: TagDetections, recording_id: str) -> dict[str, Any]:
    """The parts of the ``meta`` document that come from the detections alone."""
    cfg = det.config
    return {
        "format_version": FORMAT_VERSION,
        "kind": "maniwav-tags",
        "tool": tool_record(),
        "recording_id": recording_id,
        "n_frames": det.n_frames,
        "dictionary": cfg.dictionary,
        "marker_size_m": {str(k): v for k, v in cfg.marker_size_m.items()},
        "refine_subpix": cfg.refine_subpix,
        "intrinsics": det.intrinsics.to_json(),
        "tag_ids": det.tag_ids.tolist(),
        "detection_rate": {str(t): det.detection_rate(int(t)) for t in det.tag_ids.tolist()},
    }


MAX_TAGS = DICTIONARY_SIZE * 20
# frames x tags: an hour at 60 fps with 150 tag ids; corners are then 1 GiB, no more
MAX_CELLS = 1 << 25
_MAX_META_BYTES = 16 << 20  # the meta document is a few kB
_TAIL = {"frame_index": (), "time_s": (), "detected": (), "rvec": (3,), "tvec": (3,),
         "corners": (4, 2)}  # fmt: skip


def _header_shapes(data: bytes, where: str) -> dict[str, tuple[int, ...]]:
    shapes = {}
    with zipfile.ZipFile(io.BytesIO(data)) as zf:
        for name in (*_ARRAYS, "meta"):
            with zf.open(f"{name}.npy") as fh:
                version = np.lib.format.read_magic(fh)
                if version == (1, 0):
                    shape, _fortran, dtype = np.lib.format.read_array_header_1_0(fh)
                elif version == (2, 0):
                    shape, _fortran, dtype = np.lib.format.read_array_header_2_0(fh)
                else:
                    raise SchemaError(f"tag detections array {name} is npy {version}", where)
            if dtype.hasobject:
                raise SchemaError(f"tag detections array {name} holds objects", where)
            shapes[name] = tuple(int(d) for d in shape)
    return shapes


def _check_headers(data: bytes, where: str) -> None:
    """Bound every member's shape from its ``.npy`` header, before any array is read: a
    damaged file's claimed size must not be allocated (np.load would, then fail)."""
    shapes = _header_shapes(data, where)
    n = shapes["frame_index"][0] if len(shapes["frame_index"]) == 1 else -1
    k = shapes["tag_ids"][0] if len(shapes["tag_ids"]) == 1 else -1
    if not (0 <= n <= MAX_FRAMES and 0 <= k <= MAX_TAGS and n * k <= MAX_CELLS):
        raise SchemaError(
            f"tag detections claim shapes {shapes['frame_index']} frames x "
            f"{shapes['tag_ids']} tags (at most {MAX_FRAMES} x {MAX_TAGS}, {MAX_CELLS} cells)",
            where,
        )
    if len(shapes["meta"]) != 1 or shapes["meta"][0] > _MAX_META_BYTES:
        raise SchemaError(f"tag detections meta claims shape {shapes['meta']}", where)
    for name, tail in _TAIL.items():
        expected = (n,) if name in ("frame_index", "time_s") else (n, k, *tail)
        if shapes[name] != expected:
            raise SchemaError(
                f"tag detections array {name} has shape {shapes[name]}, expected {expected}",
                where,
            )


def decode(data: bytes, where: str) -> tuple[TagDetections, dict[str, Any]]:
    """Parse ``.npz`` bytes written by :func:`encode`.

    Raises:
        SchemaError: when it is damaged or does not match its meta document.
    """
    try:
        _check_headers(data, where)
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            arrays = {name: z[name] for name in (*_ARRAYS, "meta")}
    except (OSError, ValueError, KeyError, zipfile.BadZipFile, EOFError) as err:
        raise SchemaError(f"not a readable tag detections file ({err})", where) from err
    try:
        meta = json.loads(arrays.pop("meta").tobytes())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise SchemaError(f"tag detections meta is not JSON ({err})", where) from err
    validate(meta, "tags", where)
    n, ids = int(meta["n_frames"]), np.asarray(arrays["tag_ids"])
    k = len(meta["tag_ids"])
    expected = {
        "frame_index": (n,), "time_s": (n,), "tag_ids": (k,), "detected": (n, k),
        "rvec": (n, k, 3), "tvec": (n, k, 3), "corners": (n, k, 4, 2),
    }  # fmt: skip
    if n > MAX_FRAMES or k > MAX_TAGS:
        raise SchemaError(f"tag detections claim {n} frames and {k} tags", where)
    for name, shape in expected.items():
        if arrays[name].shape != shape:
            raise SchemaError(
                f"tag detections array {name} has shape {arrays[name].shape}, expected {shape}",
                where,
            )
    if ids.tolist() != meta["tag_ids"]:
        raise SchemaError("tag detections tag_ids differ from their meta document", where)
    intr = meta["intrinsics"]
    det = TagDetections(
        frame_index=arrays["frame_index"].astype(np.int64),
        time_s=arrays["time_s"].astype(np.float64),
        tag_ids=ids.astype(np.int64),
        detected=arrays["detected"].astype(bool),
        rvec=arrays["rvec"].astype(np.float64),
        tvec=arrays["tvec"].astype(np.float64),
        corners=arrays["corners"].astype(np.float32),
        intrinsics=FisheyeIntrinsics(
            int(intr["width"]), int(intr["height"]),
            np.asarray(intr["K"], np.float64), np.asarray(intr["D"], np.float64).reshape(4, 1),
        ),
        config=TagConfig(
            dictionary=meta["dictionary"],
            marker_size_m={int(t): float(s) for t, s in meta["marker_size_m"].items()},
            refine_subpix=bool(meta.get("refine_subpix", True)),
        ),
    )  # fmt: skip
    return det, meta


def source_fingerprint(record: dict[str, Any]) -> str:
    """The fingerprint of a recording's sources (its manifest record) that its detections
    are stamped with: the chapters' fingerprints joined, so a changed chapter shows."""
    return "+".join(str(s.get("fingerprint", "")) for s in record.get("sources") or [{}])


class TagReader:
    """Each recording's current detections (:func:`read_tags`), decoded once: one export,
    report or split asks for a recording's widths once per episode."""

    def __init__(self, ws: Workspace) -> None:
        self.ws = ws
        self._got: dict[str, tuple[TagDetections, dict[str, Any]] | None] = {}

    def get(self, recording_id: str) -> tuple[TagDetections, dict[str, Any]] | None:
        """The recording's ``(detections, meta)``; None when detect-tags has not run on it.

        Raises:
            WorkspaceError: of an older ingest; SchemaError: damaged.
        """
        if recording_id not in self._got:
            self._got[recording_id] = (
                read_tags(self.ws, recording_id) if has_tags(self.ws, recording_id) else None
            )
        return self._got[recording_id]


def has_tags(ws: Workspace, recording_id: str) -> bool:
    """Whether ``detect-tags`` has been run on this recording (current or not: see
    :func:`read_tags`)."""
    return ws.location.exists(tags_rel(recording_id))


def read_tags(
    ws: Workspace, recording_id: str, current: bool = True
) -> tuple[TagDetections, dict[str, Any]]:
    """A recording's detections and meta document.

    With ``current`` (the default) they must be of the recording as the manifest has it
    now: the same source fingerprint and frame count. Detections of an older ingest would
    give another video's widths, frame by frame.

    Raises:
        WorkspaceError: when none were written, or (``current``) they are of an older
            ingest; SchemaError: when damaged.
    """
    rel = tags_rel(recording_id)
    try:
        data = ws.location.read_bytes(rel)
    except FileNotFoundError:
        raise WorkspaceError(
            f"no tag detections of {recording_id}; run `maniwav detect-tags` first", ws.location
        ) from None
    det, meta = decode(data, str(ws.location / rel))
    if current:
        record = ws.record(recording_id)
        frames = int(record["video"]["frame_count"])
        why = ""
        if det.n_frames != frames:
            why = f"{det.n_frames} frames, the recording has {frames}"
        elif meta.get("source_fingerprint") != source_fingerprint(record):
            why = "its source changed since"
        if why:
            raise WorkspaceError(
                f"tag detections of {recording_id} are of an older ingest ({why}); "
                "run maniwav detect-tags",
                str(ws.location / rel),
            )
    return det, meta
