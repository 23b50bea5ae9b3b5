"""The workspace: what ingest builds and every later stage reads.

Layout (see docs/workspace.md)::

    WORKSPACE/
      manifest.json              sessions, recordings, probe results (schemas/manifest)
      recordings/<id>.zarr/      one zarr v3 store per recording:
        frame_pts                (n_frames,) int64, video time base in attrs
        frame_time_s             (n_frames,) float64 on the video clock
        audio                    (n_samples, n_channels) float32 at the native rate;
                                 attrs sample_rate_hz, start_s, channel_names
        imu/<FOURCC>/time_s      (n,) float64 on the video clock
        imu/<FOURCC>/values      (n, k) float32, SI units in attrs
      episodes.parquet           from ``split``
      calibration.json           from ``calibrate-latency``
      augment/                   from ``augment``
      tags/<id>.npz              from ``detect-tags``: finger-tag poses per frame
      tags/gripper_range/<id>.json   gripper range of a calibration recording
      .cache/sources/            remote (URL) sources fetched for decoding, by fingerprint

The folder may be an fsspec URL (``s3://bucket/ws``): files are then read and written
through :class:`maniwav_data.store.location.Location`, arrays are read chunk by chunk from the
object store, and sources fetched for decoding are cached on this machine instead
(:func:`maniwav_data.store.location.user_cache_dir`, shared by workspaces: it is keyed by content).

Later stages read arrays through :class:`Workspace`, never the MP4s, except to decode
frames (:mod:`maniwav_data.media.frames`).
"""

from __future__ import annotations

from contextlib import AbstractContextManager
from dataclasses import dataclass
from datetime import UTC, datetime
from fractions import Fraction
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import zarr

from maniwav_data.errors import SchemaError, Where, WorkspaceError
from maniwav_data.media.chapters import VideoChapter
from maniwav_data.media.timebase import parse_fraction
from maniwav_data.version import tool_record

from .checked import CheckedArray, open_checked, open_group_checked
from .location import Location, user_cache_dir
from .remote import local_source
from .schema import validate

MANIFEST = "manifest.json"
RECORDINGS_DIR = "recordings"
SOURCE_CACHE_DIR = ".cache/sources"
if TYPE_CHECKING:
    from .augmented import AugmentedVariant
    from .episodes import Episode, EpisodePoses

FORMAT_VERSION = 1
REPAIR = "re-run `maniwav ingest`, which rebuilds it"


def new_manifest() -> dict[str, Any]:
    """An empty manifest of the current format version."""
    return {
        "format_version": FORMAT_VERSION,
        "kind": "maniwav-workspace",
        "tool": tool_record(),
        "updated_utc": datetime.now(UTC).isoformat(),
        "sessions": [],
        "recordings": [],
        "errors": [],
    }


@dataclass(frozen=True)
class Recording:
    """Typed view of one ``ok`` recording of the manifest.

    Attributes:
        frame_rate: exact nominal rate (``Fraction(60000, 1001)``); frames still carry their
            own timestamps, use :meth:`Workspace.frame_times_s` for time.
        audio_start_s: video-clock time of audio sample 0.
        sources: the MP4 chapters in order: local ``Path``s, or ``str`` URLs (``s3://...``)
            for remote sources, as results show them; stages name them by
            :attr:`locations` and decode through :meth:`chapter_file`.
        raw: the manifest record itself.
        source_cache_dir: where remote sources are fetched to (the workspace's cache).
    """

    recording_id: str
    session_id: str
    role: str
    sources: tuple[Path | str, ...]
    frame_rate: Fraction
    n_frames: int
    width: int
    height: int
    duration_s: float
    sample_rate_hz: int
    channels: int
    n_samples: int
    audio_start_s: float
    chapter_start_s: tuple[float, ...]
    raw: dict[str, Any]
    source_cache_dir: Path | None = None

    @classmethod
    def from_record(cls, record: dict[str, Any], source_cache_dir: Path | None = None) -> Recording:
        video, audio = record["video"], record["audio"]
        return cls(
            recording_id=record["recording_id"],
            session_id=record["session_id"],
            role=record["role"],
            sources=tuple(Location(s["path"]).path for s in record["sources"]),
            frame_rate=parse_fraction(video["frame_rate"]),
            n_frames=int(video["frame_count"]),
            width=int(video["width"]),
            height=int(video["height"]),
            duration_s=float(record["container"]["duration_s"]),
            sample_rate_hz=int(audio["sample_rate_hz"]),
            channels=int(audio["channels"]),
            n_samples=int(audio["n_samples"]),
            audio_start_s=float(audio["start_offset_s"]),
            chapter_start_s=tuple(record["container"].get("chapter_start_s", [0.0])),
            raw=record,
            source_cache_dir=source_cache_dir,
        )

    @property
    def locations(self) -> tuple[Location, ...]:
        """The MP4 chapters in order, as :class:`Location`s."""
        return tuple(Location.of(s) for s in self.sources)

    def video_chapters(self) -> list[VideoChapter]:
        """The chapters with their first global frame, frame count and pts offset (what
        :func:`maniwav_data.media.frames.iter_frames` decodes by)."""
        container = self.raw["container"]
        counts = container.get("chapter_frame_counts") or [self.n_frames]
        offsets = container.get("chapter_pts_offsets") or [0]
        out = []
        first = 0
        for path, count, offset in zip(self.sources, counts, offsets, strict=True):
            out.append(VideoChapter(path, first, int(count), int(offset)))
            first += int(count)
        return out

    def chapter_file(self, chapter: int) -> Path:
        """A local file of chapter ``chapter`` to decode: the path itself for a local
        source, the workspace's cached copy (fetched on first use) for a URL.

        Raises:
            InputError: a remote source cannot be fetched; MediaError: it changed since
            ingest.
        """
        records = self.raw.get("sources") or []
        fingerprint = str(records[chapter].get("fingerprint", "")) if chapter < len(records) else ""
        return local_source(self.sources[chapter], fingerprint, self.source_cache_dir)


def _positive_fraction(value: Any) -> bool:
    try:
        rate = parse_fraction(value)
    except (ValueError, ZeroDivisionError, TypeError, OverflowError):
        return False
    return rate > 0


def check_manifest(manifest: dict[str, Any], path: Where) -> None:
    """What the schema cannot say: every ``ok`` record has the parts later stages divide
    by and index with (a rate of ``"0/1"`` or ``"30000/0"`` passes a string pattern).

    Raises:
        SchemaError: naming the manifest, the recording and the field.
    """
    for r in manifest["recordings"]:
        if r.get("status") != "ok":
            continue
        rid = r.get("recording_id")

        def bad(what: str, rid: Any = rid) -> SchemaError:
            return SchemaError(f"recording {rid!r}: {what}", path)

        for part in ("video", "audio", "container"):
            if not isinstance(r.get(part), dict):
                raise bad(f"is ok but has no {part} record")
        video, audio, container = r["video"], r["audio"], r["container"]
        for key in ("frame_rate", "time_base"):
            if not _positive_fraction(video.get(key)):
                raise bad(f"video {key} {video.get(key)!r} is not a positive fraction")
        rate = audio.get("sample_rate_hz")
        if not isinstance(rate, int) or rate <= 0:
            raise bad(f"audio sample_rate_hz {rate!r} is not a positive integer")
        counts = container.get("chapter_frame_counts") or [video.get("frame_count")]
        if not all(isinstance(c, int) for c in counts) or sum(counts) != video.get("frame_count"):
            raise bad(f"chapter frame counts {counts} do not add up to the frame count")
        for key in ("chapter_start_s", "chapter_frame_counts", "chapter_pts_offsets"):
            if key in container and len(container[key]) != len(r.get("sources") or []):
                raise bad(
                    f"{key} has {len(container[key])} entries for {len(r['sources'])} sources"
                )
        if not r.get("arrays"):
            raise bad("is ok but names no arrays store")


class Workspace:
    """A validated workspace: a local folder or a prefix on object storage.

    Use :meth:`open` for an existing workspace. Reads are lazy: arrays are zarr arrays
    that read only the chunks a slice touches.

    Attributes:
        location: where the workspace is; read and write its files through it
            (``ws.location / "episodes.parquet"``).
    """

    def __init__(self, workspace: str | Path | Location, manifest: dict[str, Any]) -> None:
        self.location = Location.of(workspace)
        self.manifest = manifest
        self._by_id = {r["recording_id"]: r for r in manifest["recordings"]}
        # arrays checked complete once (one listing each), then read chunk by chunk
        self._checked: dict[tuple[str, str], CheckedArray] = {}

    def __getstate__(self) -> dict[str, Any]:
        return {**self.__dict__, "_checked": {}}  # open arrays stay in their process

    @classmethod
    def of(cls, workspace: Workspace | str | Path | Location) -> Workspace:
        """``workspace`` itself when it is opened already (what a stage hands down), else
        :meth:`open` of the folder or URL a caller gave (a public call's argument)."""
        return workspace if isinstance(workspace, Workspace) else cls.open(workspace)

    @classmethod
    def open(cls, workspace: str | Path | Location) -> Workspace:
        """Open and validate a workspace.

        Raises:
            WorkspaceError: when the folder or its manifest is missing.
            SchemaError: when the manifest does not validate.
        """
        location = Location.of(workspace)
        try:
            manifest = location.read_json(MANIFEST, "manifest")
        except (FileNotFoundError, IsADirectoryError, NotADirectoryError):
            raise WorkspaceError(
                "not a workspace (no manifest.json); run `maniwav ingest` first", location
            ) from None
        check_manifest(manifest, location.child(MANIFEST))
        return cls(location, manifest)

    @classmethod
    def write_manifest(
        cls, workspace: str | Path | Location, manifest: dict[str, Any]
    ) -> Workspace:
        """Validate and atomically write ``manifest`` into ``workspace``; return it opened."""
        location = Location.of(workspace)
        manifest = dict(manifest)
        manifest["updated_utc"] = datetime.now(UTC).isoformat()
        validate(manifest, "manifest", location.child(MANIFEST))
        location.write_json(MANIFEST, manifest)
        return cls(location, manifest)

    @property
    def source_cache_dir(self) -> Path:
        """Where remote sources are fetched to for decoding: inside a local workspace, in
        this machine's cache for one on object storage."""
        if self.location.remote:
            return user_cache_dir() / "sources"
        return Path(self.location.url) / SOURCE_CACHE_DIR

    def record(self, recording_id: str) -> dict[str, Any]:
        """The manifest record of ``recording_id`` (any status)."""
        try:
            return self._by_id[recording_id]
        except KeyError:
            from .known_ids import valid_ids_hint

            raise WorkspaceError(
                f"no recording {recording_id!r} in this workspace"
                + valid_ids_hint(recording_id, sorted(self._by_id)),
                self.location,
            ) from None

    def recordings(self, role: str | None = None) -> list[Recording]:
        """The ``ok`` recordings, optionally of one role, in id order."""
        return [
            Recording.from_record(r, self.source_cache_dir)
            for r in self.manifest["recordings"]
            if r["status"] == "ok" and (role is None or r["role"] == role)
        ]

    def recording(self, recording_id: str) -> Recording:
        """The typed view of an ``ok`` recording.

        Raises:
            WorkspaceError: when it does not exist or failed to ingest.
        """
        record = self.record(recording_id)
        if record["status"] != "ok":
            raise WorkspaceError(
                f"recording {recording_id} failed to ingest: {record.get('error')}", self.location
            )
        return Recording.from_record(record, self.source_cache_dir)

    def failed(self) -> list[dict[str, Any]]:
        """Manifest records of recordings that failed to ingest."""
        return [r for r in self.manifest["recordings"] if r["status"] != "ok"]

    def arrays(self, recording_id: str) -> zarr.Group:
        """The recording's zarr group, opened read-only (read its arrays through
        :meth:`array`, which checks them whole)."""
        rel = self.record(recording_id).get("arrays")
        if not rel or not self.location.exists(f"{rel}/zarr.json"):
            raise WorkspaceError(
                f"arrays of {recording_id} are missing; re-run `maniwav ingest`", self.location
            )
        return open_group_checked(
            lambda: self.location.open_group(rel), self.location.child(rel), REPAIR
        )

    def array(self, recording_id: str, name: str) -> CheckedArray:
        """The array ``name`` (``audio``, ``imu/ACCL/values``) of a recording's store.

        Raises:
            StoredDataError: the array or one of its chunks is missing (zarr would read it
                as zeros), or, when read, a chunk cannot be decoded.
        """
        key = (recording_id, name)
        if key not in self._checked:
            rel = self.record(recording_id)["arrays"]
            group = self.arrays(recording_id)
            self._checked[key] = open_checked(
                group, name, self.location.child(rel), REPAIR, recording_id
            )
        return self._checked[key]

    def frame_times_s(self, recording_id: str) -> np.ndarray:
        """``(n_frames,) float64`` presentation time of every frame on the video clock."""
        return self.array(recording_id, "frame_time_s")[:]

    def frame_pts(self, recording_id: str) -> tuple[np.ndarray, Fraction]:
        """``(n_frames,) int64`` frame timestamps and their time base."""
        arr = self.array(recording_id, "frame_pts")
        return arr[:], parse_fraction(str(arr.attrs["time_base"]))

    def audio(self, recording_id: str) -> CheckedArray:
        """The ``(n_samples, n_channels) float32`` audio array (lazy, checked)."""
        return self.array(recording_id, "audio")

    def read_audio(
        self, recording_id: str, start_sample: int = 0, stop_sample: int | None = None
    ) -> np.ndarray:
        """Audio samples ``[start, stop)`` as ``(n, n_channels) float32``; out-of-range
        parts are zero-filled so a window at a recording's edge keeps its length."""
        arr = self.audio(recording_id)
        n = arr.shape[0]
        stop = n if stop_sample is None else stop_sample
        out = np.zeros((max(0, stop - start_sample), arr.shape[1]), np.float32)
        lo, hi = max(0, start_sample), min(n, stop)
        if hi > lo:
            out[lo - start_sample : hi - start_sample] = arr[lo:hi]
        return out

    # What later stages wrote, read through the one opened workspace. The readers live in
    # their own modules and are imported on use (pyarrow and pandas for the tables), so
    # opening a workspace stays cheap.

    def episodes(self) -> list[Episode]:
        """The episodes of ``episodes.parquet``.

        Raises:
            WorkspaceError: the workspace has not been split yet.
            SchemaError, StoredDataError: the table is not ours, or damaged.
        """
        from .episodes import read_episodes

        return read_episodes(self.location)

    def split_summary(self) -> dict[str, Any]:
        """What the split stored with the episodes (counts, dropped episodes and why)."""
        from .episodes import read_split_summary

        return read_split_summary(self.location)

    def poses(self) -> dict[str, EpisodePoses]:
        """Per-episode poses of ``episode_poses.parquet``, ``{}`` when the split had none."""
        from .episodes import read_poses

        return read_poses(self.location)

    def latency_offset(self, latency: float | str | Path | None = None) -> tuple[float, str]:
        """``(audio_video_offset_s, source)``: ``latency`` when given (seconds, or a
        calibration file), else this workspace's ``calibration.json``, else 0
        (:func:`maniwav_data.store.offset.resolve_offset_s`)."""
        from .offset import resolve_offset_s

        return resolve_offset_s(latency, self.location)

    def augment_run(self) -> dict[str, Any]:
        """The validated ``augment/augment.json``.

        Raises:
            WorkspaceError: the workspace has not been augmented.
        """
        from .augmented import read_run

        return read_run(self.location)

    def augmented(self) -> list[AugmentedVariant]:
        """Every augmented variant, by episode index then copy index (``[]`` before
        ``maniwav augment``)."""
        from .augmented import read_augmented

        return read_augmented(self)

    def lock(self, stage: str) -> AbstractContextManager[None]:
        """The workspace's writer lock for ``stage`` (:mod:`.writer_lock`)."""
        from .writer_lock import workspace_lock

        return workspace_lock(self.location, stage)

    def sample_index(self, recording_id: str, time_s: np.ndarray | float) -> np.ndarray:
        """Audio sample index (rounded) at video-clock ``time_s``."""
        rec = self.recording(recording_id)
        return np.round((np.asarray(time_s) - rec.audio_start_s) * rec.sample_rate_hz).astype(
            np.int64
        )

    def imu(self, recording_id: str) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """``{fourcc: (time_s (n,), values (n, k))}`` of the recording's telemetry."""
        group = self.arrays(recording_id)
        if "imu" not in group:
            return {}
        imu = group["imu"]
        assert isinstance(imu, zarr.Group)
        out = {}
        for fourcc, _ in sorted(imu.groups(), key=lambda item: item[0]):  # listing order varies
            out[fourcc] = (
                self.array(recording_id, f"imu/{fourcc}/time_s")[:],
                self.array(recording_id, f"imu/{fourcc}/values")[:],
            )
        return out
