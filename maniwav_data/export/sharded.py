"""Sharded, resumable ``umi-zarr`` export: episode shards written in parallel, then one
assembly step.

The expensive work of an export is per episode (decode its frames, encode them as JPEG XL,
cut its audio blocks). Here each episode (with its augmented variants, which share its
frames) is a pure task: :func:`export_shard` rebuilds the export plan from the workspace
and the options, writes that episode with the ordinary writer
(:func:`maniwav_data.export.umi_zarr.export_umi_zarr`) into ``OUT.shards/<episode>.zarr``,
and marks it complete by writing ``<episode>.done.json`` last (schemas/export_shard). Tasks
run through :func:`maniwav_data.execution.executor.run_tasks`, so on a process pool or a Dask cluster.

:func:`assemble` then concatenates the shards into the final store: encoded frame chunks
are copied byte for byte (no re-encoding), frame-axis and audio arrays are re-chunked as
the ordinary writer chunks them, and sample indices into the continuous audio are shifted
by the audio that precedes the episode. The result is identical, array for array and
attribute for attribute, to a one-process export (``created_utc`` aside).

Atomicity: a local output is built under a temporary name and renamed. On object storage
(no rename) the root metadata (``.zgroup``, ``.zattrs``, ``.zmetadata``) is written last,
so a reader finds no dataset until every chunk is there; a ``.zip`` output is uploaded as
one object. A failed shard leaves no output at all, and a re-run reuses every shard whose
marker matches the episode's fingerprint (its frames, audio, poses, sources and options).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from maniwav_data.config.export import SHARDED_FORMATS, ExportConfig
from maniwav_data.errors import ConfigError, ExportError, InputError, ManiwavError, SchemaError
from maniwav_data.execution.executor import Executor, ExecutorConfig, run_tasks
from maniwav_data.progress import ProgressCallback, ProgressEvent, no_progress
from maniwav_data.store.atomic import atomic_path
from maniwav_data.store.location import Location
from maniwav_data.store.schema import validate
from maniwav_data.store.workspace import MANIFEST, Workspace

from .common import (
    COMMIT_KEYS,
    DEFAULT_OUTPUTS,
    ExportPlan,
    ExportRequest,
    build_plan,
    export_info,
    shard_groups,
)
from .ownership import check_replaceable
from .umi_zarr import _AUDIO_CHUNK_SAMPLES, _CHUNK_BYTES, export_umi_zarr
from .zarr_v2 import RowStream, V2Store, rows_per_chunk

SHARD_FORMAT_VERSION = 1
SHARDS_SUFFIX = ".shards"
MARKER_SUFFIX = ".done.json"
_ROOT_KEYS = (".zgroup", ".zattrs", ".zmetadata")
_ROOT_COMMIT = COMMIT_KEYS["umi-zarr"]  # write order on object storage: .zgroup last
_PUT_BATCH = 64  # keys per concurrent write batch on object storage


def _shard_plan(ws: Workspace, request: ExportRequest) -> ExportPlan:
    # The output checked here is a placeholder: shards and the final store are handled by
    # this module, which checks the real output itself (it may be a URL).
    # (locally a name nothing has, so that what stands at the format's default output
    # inside the workspace is not judged: it is not the output of this export)
    out = None if ws.location.remote else ws.location.local / "export" / ".maniwav-shard-plan"
    return build_plan(ws, dataclasses.replace(request, out=out, force=True))


@dataclass(frozen=True)
class ShardResult:
    """What one shard task did: ``group`` (the episode id), frames, and whether it was reused."""

    group: str
    n_frames: int
    reused: bool


@dataclass(frozen=True)
class ShardedExportSummary:
    """What :func:`export_sharded` did.

    Attributes:
        output: the dataset written (a path or URL).
        shards: where the shards were (removed after success unless ``keep_shards``).
        written: episodes whose shard was written in this run.
        reused: episodes whose finished shard was reused (a resumed run).
        n_frames: frames in the dataset.
        seconds: wall time.
        episodes: exported episode ids (``<id>+<variant>`` for augmented variants).
        n_audio_samples: continuous audio samples per channel in the dataset.
        offset_s, offset_source: the audio-video offset applied and where it came from.
        warnings: what could not be exported and why (one line each).
    """

    output: str
    shards: str
    written: tuple[str, ...]
    reused: tuple[str, ...]
    n_frames: int
    seconds: float
    episodes: tuple[str, ...] = ()
    n_audio_samples: int = 0
    offset_s: float = 0.0
    offset_source: str = "none"
    warnings: tuple[str, ...] = ()
    has_poses: bool = False

    @property
    def frames_per_s(self) -> float:
        return self.n_frames / self.seconds if self.seconds > 0 else 0.0


def _flat_options(options: ExportConfig) -> dict[str, Any]:
    """The options as one flat dict under the names the fields had before they were
    grouped per format (``mcap.video`` as ``mcap_video``), so that a shard's fingerprint,
    and with it the reuse of shards an earlier run wrote, does not depend on the grouping."""
    doc = dataclasses.asdict(options)
    flat = {k: v for k, v in doc.items() if k not in ("umi_zarr", "mcap", "lerobot")}
    flat.update(doc["umi_zarr"])
    flat.update({k if k == "jpeg_quality" else f"mcap_{k}": v for k, v in doc["mcap"].items()})
    flat.update({f"lerobot_{k}": v for k, v in doc["lerobot"].items()})
    return flat


def group_fingerprint(plan: ExportPlan, indices: tuple[int, ...]) -> str:
    """sha256 over what a shard's contents depend on; a changed input means a new shard."""
    digest = hashlib.sha256()
    doc = {
        "format_version": SHARD_FORMAT_VERSION,
        "options": _flat_options(plan.options),
        "offset_s": plan.offset_s,
        "sample_rate_hz": plan.sample_rate_hz,
        "channel_names": list(plan.channel_names),
        "has_poses": plan.has_poses,
    }
    if plan.format != "umi-zarr":  # umi-zarr fingerprints stay those of older markers
        doc["format"] = plan.format
    if plan.has_gripper_width and not plan.has_poses:  # widths from the finger tags
        doc["has_gripper_width"] = True
    digest.update(json.dumps(doc, sort_keys=True).encode())
    for i in indices:
        ep = plan.episodes[i]
        digest.update(
            json.dumps(
                [
                    ep.export_id,
                    dataclasses.asdict(ep.episode),
                    ep.recording.raw.get("sources"),
                    ep.recording.raw.get("arrays"),
                    ep.audio_start_sample,
                    ep.audio_stop_sample,
                ],
                sort_keys=True,
                default=str,
            ).encode()
        )
        digest.update(np.ascontiguousarray(ep.frame_time_s).tobytes())
        digest.update(np.ascontiguousarray(ep.block_start_sample).tobytes())
        if ep.poses is not None:
            for arr in (ep.poses.pose, ep.poses.gripper_width_m):
                digest.update(np.ascontiguousarray(arr, np.float64).tobytes())
            for arr in (ep.poses.demo_start_pose, ep.poses.demo_end_pose):
                digest.update(np.ascontiguousarray(arr, np.float64).tobytes())
        elif ep.gripper_width_m is not None:
            digest.update(np.ascontiguousarray(ep.gripper_width_m, np.float64).tobytes())
    return digest.hexdigest()


def shards_location(output: Location) -> Location:
    """``OUT.shards``: the folder (or prefix) beside the output that holds the shards."""
    return output.with_name(output.name + SHARDS_SUFFIX)


def _read_marker(marker: Location, fingerprint: str) -> dict[str, Any] | None:
    """The marker document when the shard is finished for ``fingerprint``, else None."""
    if not marker.exists():
        return None
    try:
        doc = marker.read_json("", "export_shard")
    except (OSError, InputError, SchemaError):  # unreadable or invalid: not finished
        return None
    return doc if doc.get("fingerprint") == fingerprint else None


def _marker_ok(marker: Location, fingerprint: str) -> bool:
    return _read_marker(marker, fingerprint) is not None


def shard_store(group: str, format: str) -> str:
    """Name of a group's shard inside the shards folder."""
    return group + (".zarr" if format == "umi-zarr" else "")


def _check_not_reingested(ws: Workspace) -> None:
    """The task's copy of the manifest is the one the export began with: an ingest since
    then (a re-ingested recording's arrays rebuilt) fails the shard instead of pairing the
    old manifest with the new arrays."""
    try:
        now = json.loads(ws.location.read_bytes(MANIFEST))
    except (OSError, ValueError) as err:
        raise ExportError(
            f"the manifest cannot be read again ({err})", ws.location / MANIFEST
        ) from err
    if not isinstance(now, dict) or now.get("updated_utc") != ws.manifest.get("updated_utc"):
        raise ExportError(
            "the workspace was re-ingested while exporting; run the export again", ws.location
        )


def export_shard(
    ws: Workspace, request: ExportRequest, group_index: int, shards: Location, fingerprint: str
) -> ShardResult:
    """Write the shard of group ``group_index`` of the plan into ``shards`` (the task).

    ``ws`` is the workspace the export opened (sent to the worker with its manifest); the
    plan is decided again here from the episodes table as it is now, so a re-split since
    the export began is caught by the fingerprint, and a re-ingest by the manifest's
    ``updated_utc``, read again here.

    The shard store is complete before its marker is written, so a worker killed at any
    point leaves either a finished shard or one that the next run rewrites.
    """
    _check_not_reingested(ws)
    plan = _shard_plan(ws, request)
    group, indices = shard_groups(plan)[group_index]
    if group_fingerprint(plan, indices) != fingerprint:
        raise ExportError(
            f"episode {group} changed while exporting (workspace re-split or re-ingested)",
            ws.location,
        )
    marker = shards / (group + MARKER_SUFFIX)
    frames = sum(plan.episodes[i].n_frames for i in indices)
    if _marker_ok(marker, fingerprint):
        return ShardResult(group, frames, reused=True)
    sub = dataclasses.replace(plan, episodes=tuple(plan.episodes[i] for i in indices))
    details: dict[str, Any] = {}

    def write(local: Path) -> None:
        if plan.format == "lerobot":
            from .lerobot import write_lerobot_shard

            with atomic_path(local) as tmp:
                details["image_stats"] = write_lerobot_shard(plan, indices, tmp)
        else:
            export_umi_zarr(dataclasses.replace(sub, output=local))  # renamed when complete

    # the store is built locally and committed (renamed, or uploaded) before its marker
    with (shards / shard_store(group, plan.format)).output(
        commit_keys=_commit_keys(plan.format)
    ) as local:
        write(local)
    doc = _shard_marker(sub, group, fingerprint, details)
    validate(doc, "export_shard", marker)
    marker.write_json("", doc)
    return ShardResult(group, frames, reused=False)


def _shard_marker(
    sub: ExportPlan, group: str, fingerprint: str, details: dict[str, Any]
) -> dict[str, Any]:
    """The marker (schemas/export_shard) of the finished shard of ``sub``'s episodes;
    ``details`` are a LeRobot shard's (its image statistics)."""
    doc: dict[str, Any] = {
        "format_version": SHARD_FORMAT_VERSION,
        "kind": "maniwav-export-shard",
        "group": group,
        "fingerprint": fingerprint,
        "episodes": [e.export_id for e in sub.episodes],
        "n_frames": sub.n_frames,
        "n_audio_samples": sub.n_audio_samples,
    }
    if sub.format != "umi-zarr":  # umi-zarr markers keep the keys their first version had
        doc["format"] = sub.format
        doc["lerobot"] = details
    return doc


class _Shard:
    """Raw read access to one finished shard store (zarr v2 keys)."""

    def __init__(self, root: Location) -> None:
        self.root = root
        self.meta: dict[str, Any] = json.loads(root.read_bytes(".zmetadata"))["metadata"]

    def get(self, key: str) -> bytes:
        return self.root.read_bytes(key)

    def get_many(self, keys: list[str]) -> list[bytes]:
        """Values of ``keys`` in order; object stores fetch them concurrently."""
        return self.root.read_many(keys)

    def attrs(self, node: str) -> dict[str, Any]:
        return dict(self.meta.get(f"{node}/.zattrs" if node else ".zattrs", {}))

    def zarray(self, name: str) -> dict[str, Any]:
        return dict(self.meta[f"{name}/.zarray"])

    def arrays(self, group: str) -> list[str]:
        prefix = f"{group}/"
        return sorted(
            k[: -len("/.zarray")]
            for k in self.meta
            if k.startswith(prefix) and k.endswith("/.zarray") and k.count("/") == 2
        )

    def read(self, name: str) -> np.ndarray:
        """An uncompressed array's values (chunks are raw C-order bytes, edge padded)."""
        meta = self.zarray(name)
        if meta["compressor"] is not None or meta.get("filters"):
            raise ExportError(f"shard array {name} is compressed; cannot re-chunk", self.root)
        shape, chunks, dtype = tuple(meta["shape"]), tuple(meta["chunks"]), np.dtype(meta["dtype"])
        out = np.zeros(shape, dtype)
        if shape[0] == 0:
            return out
        rest = (0,) * (len(shape) - 1)
        n_chunks = -(-shape[0] // chunks[0])
        keys = [f"{name}/{'.'.join(str(i) for i in (c, *rest))}" for c in range(n_chunks)]
        for c, raw in enumerate(self.get_many(keys)):
            block = np.frombuffer(raw, dtype).reshape(chunks)
            lo = c * chunks[0]
            hi = min(shape[0], lo + chunks[0])
            out[lo:hi] = block[: hi - lo]
        return out


class _RemoteV2Store(V2Store):
    """A :class:`V2Store` writing to object storage, root metadata deferred to the end.

    Object stores have no rename; holding back the root keys makes the dataset appear
    only once all of it is written.
    """

    def __init__(self, root: Location) -> None:  # no folder or ZIP: the object store
        self.path = Path(root.name)
        self._zip = None
        self._written = set()
        self._metadata = {}
        self._chunks = {}
        self._root = root
        self._deferred: dict[str, bytes] = {}
        self._pending: dict[str, bytes] = {}

    def put(self, key: str, data: bytes) -> None:
        if key in self._written:
            raise ValueError(f"zarr key {key} written twice")
        self._written.add(key)
        self._track(key, data)
        if key in _ROOT_KEYS:
            self._deferred[key] = data
            return
        self._pending[key] = data
        if len(self._pending) >= _PUT_BATCH:
            self._flush()

    def _flush(self) -> None:
        if self._pending:  # one concurrent request batch instead of a round trip per key
            self._root.write_many(self._pending)
            self._pending = {}

    def close(self, consolidate: bool = True) -> None:
        super().close(consolidate)
        self._flush()
        if consolidate:
            for key in _ROOT_COMMIT:  # .zgroup last: the commit
                if key in self._deferred:
                    self._root.write_bytes(key, self._deferred.pop(key))


@contextmanager
def _final_store(output: Location) -> Iterator[V2Store]:
    """The output store, committed atomically when the block finishes without error."""
    as_zip = output.name.endswith(".zip")
    # a local store is renamed into place; a ZIP on object storage is one object, which
    # appears only when its upload completes
    if as_zip or not output.remote:
        with output.output() as tmp, V2Store(tmp, as_zip=as_zip) as store:
            yield store
        return
    # a replaced dataset stays readable until the new one is complete (Location.publishing)
    with output.publishing(_ROOT_COMMIT) as target:
        store = _RemoteV2Store(target)
        try:
            yield store
        except BaseException:
            store.close(consolidate=False)
            raise
        store.close(consolidate=True)


def _commit_keys(format: str) -> tuple[str, ...]:
    """Keys written last, in order, on object storage: what readers open first."""
    return COMMIT_KEYS[format]


def _output_exists(output: Location, format: str = "umi-zarr") -> bool:
    """A finished dataset is at ``output`` (on object storage a leftover without the
    commit keys is not one; locally outputs are renamed into place, so any path is)."""
    if not output.remote or (format == "umi-zarr" and output.name.endswith(".zip")):
        return output.exists()
    return output.exists(_commit_keys(format)[-1])  # the last key written: the commit


def _concat_rows(
    store: V2Store,
    name: str,
    parts: list[np.ndarray],
    chunk_rows: int,
    attrs: dict[str, Any] | None,
) -> None:
    values = np.concatenate(parts) if parts else np.zeros((0,))
    per = min(max(1, len(values)), chunk_rows)
    stream = RowStream(
        store.array(name, values.shape, (per, *values.shape[1:]), values.dtype, None, attrs)
    )
    stream.append(values)
    stream.close()


def _finished_shards(plan: ExportPlan, shards: Location) -> list[_Shard]:
    """The shards of ``plan``'s episode groups, in export order.

    Raises:
        ExportError: a shard is missing or its marker does not match its fingerprint.
    """
    opened: list[_Shard] = []
    for group, indices in shard_groups(plan):
        if not _marker_ok(shards / (group + MARKER_SUFFIX), group_fingerprint(plan, indices)):
            raise ExportError(f"shard of episode {group} is missing or unfinished", shards)
        opened.append(_Shard(shards / (group + ".zarr")))
    return opened


def _copy_frame_chunks(
    store: V2Store,
    name: str,
    opened: list[_Shard],
    frame_base: list[int],
    shards: Location,
    progress: ProgressCallback,
) -> None:
    """Copy the encoded frames of array ``name``, one per chunk, from every shard to its
    place in ``store`` (never re-encoded); ``frame_base[k]`` is shard k's first frame.

    Raises:
        ExportError: the shard's array is not one frame per chunk.
    """
    first = opened[0]
    meta = first.zarray(name)
    total = frame_base[-1]
    shape = (total, *meta["shape"][1:])
    if tuple(meta["chunks"][1:]) != tuple(meta["shape"][1:]) or meta["chunks"][0] != 1:
        raise ExportError(f"shard array {name} is not one frame per chunk", shards)
    array = store.array(
        name,
        shape,
        tuple(meta["chunks"]),
        meta["dtype"],
        meta["compressor"],
        first.attrs(name) or None,
    )
    rest = (0,) * (len(shape) - 1)
    for s, base in zip(opened, frame_base, strict=False):
        n = s.zarray(name)["shape"][0]
        for lo in range(0, n, _PUT_BATCH):
            idx = range(lo, min(n, lo + _PUT_BATCH))
            keys = [f"{name}/{'.'.join(str(j) for j in (i, *rest))}" for i in idx]
            for i, data in zip(idx, s.get_many(keys), strict=True):
                array.put_chunk((base + i, *rest), data)
            progress(ProgressEvent("assemble", base + idx[-1] + 1, total))


def assemble(
    plan: ExportPlan, shards: Location, output: Location, progress: ProgressCallback = no_progress
) -> None:
    """Concatenate the finished shards of ``plan`` into the umi-zarr store ``output``.

    Raises:
        ExportError: when a shard is missing or unfinished (nothing is written then).
    """
    opened = _finished_shards(plan, shards)
    first = opened[0]
    details = first.attrs("")["maniwav_export"].get("format_details")
    frame_base = [0]
    audio_base = [0]
    for s in opened:
        frame_base.append(frame_base[-1] + s.zarray("data/frame_time_s")["shape"][0])
        audio_base.append(audio_base[-1] + int(s.read("audio/episode_ends")[-1]))
    total = frame_base[-1]

    with _final_store(output) as store:
        store.group("", {"maniwav_export": export_info(plan, details)})
        store.group("meta")
        store.group("data")
        audio_attrs = first.attrs("audio")
        audio_attrs["episode_start_sample"] = [
            v for s in opened for v in s.attrs("audio")["episode_start_sample"]
        ]
        store.group("audio", audio_attrs)
        for name, bases in (("meta/episode_ends", frame_base), ("audio/episode_ends", audio_base)):
            ends = np.concatenate([s.read(name) + b for s, b in zip(opened, bases, strict=False)])
            store.array(name, ends.shape, ends.shape, "int64").put_raw((0,), ends)
        progress(ProgressEvent("assemble", 0, total))
        for name in first.arrays("data"):
            meta = first.zarray(name)
            attrs = first.attrs(name) or None
            if meta["compressor"] is not None:
                _copy_frame_chunks(store, name, opened, frame_base, shards, progress)
                continue
            # sample indices into the continuous audio move with the audio before them
            shift = attrs is not None and "audio_group" in attrs
            parts = [
                s.read(name) + (b if shift else 0) for s, b in zip(opened, audio_base, strict=False)
            ]
            row = tuple(meta["shape"][1:])
            _concat_rows(
                store, name, parts, rows_per_chunk(row, meta["dtype"], _CHUNK_BYTES), attrs
            )
        for name in first.arrays("audio"):
            if name == "audio/episode_ends":
                continue
            parts = [s.read(name) for s in opened]
            _concat_rows(store, name, parts, _AUDIO_CHUNK_SAMPLES, first.attrs(name) or None)
        progress(ProgressEvent("assemble", total, total))


def assemble_lerobot(
    plan: ExportPlan, shards: Location, output: Location, progress: ProgressCallback = no_progress
) -> None:
    """Build the LeRobot dataset ``output`` from the finished shards of ``plan``.

    Each shard is appended in export order by
    :class:`~maniwav_data.export.lerobot.LeRobotAssembler` (the one-process export's own
    assembly): video segments remuxed, audio and rows appended, ``meta/`` written at the
    end. Shards on object storage are fetched one at a time.

    Raises:
        ExportError: when a shard is missing or unfinished (nothing is written then).
    """
    from .lerobot import LeRobotAssembler

    groups = shard_groups(plan)
    docs = []
    for group, indices in groups:
        doc = _read_marker(shards / (group + MARKER_SUFFIX), group_fingerprint(plan, indices))
        if doc is None or "image_stats" not in doc.get("lerobot", {}):
            raise ExportError(f"shard of episode {group} is missing or unfinished", shards)
        docs.append(doc)
    total, done = plan.n_frames, 0
    progress(ProgressEvent("assemble", 0, total))
    # built locally: renamed into place, or uploaded with meta/info.json last (a replaced
    # dataset on object storage stays readable until the new one is complete)
    with output.output(commit_keys=_commit_keys("lerobot")) as folder:
        assembler = LeRobotAssembler(plan, folder)
        try:
            for (group, indices), doc in zip(groups, docs, strict=True):
                with (shards / shard_store(group, plan.format)).as_local() as local:
                    assembler.add(indices, local, doc["lerobot"]["image_stats"])
                done += sum(plan.episodes[i].n_frames for i in indices)
                progress(ProgressEvent("assemble", done, total, item=group))
            assembler.finish()
        except BaseException:
            assembler.abort()
            raise


def export_sharded(
    workspace: str | Path | Location | Workspace,
    out: str | Path | Location | None = None,
    *,
    episodes: list[str] | None = None,
    latency: float | str | Path | None = None,
    include_augmented: bool = False,
    require_poses: bool = False,
    force: bool = False,
    config: ExportConfig | None = None,
    executor: ExecutorConfig | Executor | None = None,
    workers: int | None = None,
    keep_shards: bool = False,
    progress: ProgressCallback = no_progress,
    format: str = "umi-zarr",
) -> ShardedExportSummary:
    """Export the workspace as umi-zarr or LeRobot v3.0 at ``out`` (a path or fsspec URL)
    through shards.

    Episode shards are written by tasks on ``executor`` (local processes by default; a
    Dask cluster's workers must see the workspace at the same path: local paths are made
    absolute when it is opened), then assembled here. A re-run after a failure reuses every
    finished shard.

    Args:
        workspace: the workspace's folder or URL, or an opened ``Workspace``.
        out: final dataset. umi-zarr: ``.zip`` for a ZIP store, anything else a folder
            store; lerobot: a folder (prefix). Default: the format's
            (``WS/export/dataset.zarr.zip``, ``WS/export/lerobot``).
        format: one of :data:`SHARDED_FORMATS`.
        progress: ``ProgressEvent("export", frames done, total, item=episode id,
            message=one-line error)`` per finished shard, then ``"assemble"`` events.

    Raises:
        ExportError: the output exists without ``force``, or shards failed (the finished
            ones are kept for the next run, and no output is written).
        ConfigError: a format that cannot be sharded; as
            :func:`maniwav_data.export.export_workspace`.
        WorkspaceError: as :func:`maniwav_data.export.export_workspace`.
    """
    if format not in SHARDED_FORMATS:
        raise ConfigError(
            f"a sharded export (an executor, workers or a URL output) is for "
            f"{' and '.join(SHARDED_FORMATS)}, not {format}"
        )
    request = ExportRequest(
        format=format,
        out=out,
        episodes=tuple(episodes) if episodes else None,
        latency=latency,
        include_augmented=include_augmented,
        require_poses=require_poses,
        force=force,
        options=config or ExportConfig(),
    )
    request.check()
    ws = Workspace.of(workspace)
    return run_sharded(
        ws, request, executor=executor, workers=workers, keep_shards=keep_shards, progress=progress
    )


def run_sharded(
    ws: Workspace,
    request: ExportRequest,
    *,
    executor: ExecutorConfig | Executor | None = None,
    workers: int | None = None,
    keep_shards: bool = False,
    progress: ProgressCallback = no_progress,
) -> ShardedExportSummary:
    """:func:`export_sharded` on an opened workspace and one :class:`ExportRequest`."""
    t0 = time.perf_counter()
    format = request.format
    out = sharded_output(ws, request)
    request = _worker_request(request)
    plan = _shard_plan(ws, request)
    if not out.remote:
        check_replaceable(out.local, request.force)
    elif _output_exists(out, format) and not request.force:
        raise ExportError("output already exists; pass --force to replace it", out)
    shards = shards_location(out)
    groups = shard_groups(plan)
    prints = [group_fingerprint(plan, idx) for _, idx in groups]
    reused = [
        g
        for (g, _), fp in zip(groups, prints, strict=True)
        if _marker_ok(shards / (g + MARKER_SUFFIX), fp)
    ]
    tasks = [
        (g, (ws, request, k, shards, prints[k]))
        for k, (g, _) in enumerate(groups)
        if g not in reused
    ]
    frames = {g: sum(plan.episodes[i].n_frames for i in idx) for g, idx in groups}
    written, failed = _write_shards(
        tasks, frames, reused, plan.n_frames, workers, executor, progress
    )
    if failed:
        raise ExportError(
            f"{len(failed)} of {len(groups)} episode shard(s) failed (first: {failed[0][0]}: "
            f"{failed[0][1]}); finished shards are kept in {shards} and a re-run resumes",
            out,
        )
    if format == "lerobot":
        assemble_lerobot(plan, shards, out, progress)
    else:
        assemble(plan, shards, out, progress)
    if not keep_shards and shards.exists():
        shards.remove()
    return _sharded_summary(plan, out, shards, written, reused, time.perf_counter() - t0)


def sharded_output(ws: Workspace, request: ExportRequest) -> Location:
    """The dataset a sharded export of ``request`` writes: ``request.out`` or the format's
    default in the workspace (local: absolute, so the shards folder beside it is the same
    on every worker)."""
    if request.out is not None:
        return Location.of(request.out)
    return ws.location / DEFAULT_OUTPUTS[request.format]


def _worker_request(request: ExportRequest) -> ExportRequest:
    """``request`` as every worker reads it alike: a local calibration.json given as
    ``latency`` becomes its absolute URL."""
    latency = request.latency
    if isinstance(latency, (str, Path)):
        calibration = Location.of(latency)
        if not calibration.remote and calibration.is_file():
            latency = calibration.url  # a calibration.json, read on the workers, absolute
    return dataclasses.replace(
        request, latency=str(latency) if isinstance(latency, Path) else latency
    )


def _write_shards(
    tasks: list[tuple[str, tuple[Any, ...]]],
    frames: dict[str, int],
    reused: list[str],
    total: int,
    workers: int | None,
    executor: ExecutorConfig | Executor | None,
    progress: ProgressCallback,
) -> tuple[list[str], list[tuple[str, str]]]:
    """Run the shard tasks (``(episode id, export_shard's arguments)``).

    Returns:
        ``(written, failed)``: the episodes written, and ``(episode id, one-line error)``
        of those that failed, in finishing order. ``frames`` counts each episode's frames
        for the progress, which starts at the reused shards'.
    """
    done = sum(frames[g] for g in reused)
    progress(ProgressEvent("export", done, total))
    written: list[str] = []
    failed: list[tuple[str, str]] = []
    for outcome in run_tasks(export_shard, tasks, workers, executor=executor):
        done += frames[outcome.key]
        if outcome.value is not None:
            written.append(outcome.key)
            progress(ProgressEvent("export", done, total, item=outcome.key))
        else:
            line = _failure_line(outcome.error)
            failed.append((outcome.key, line))
            progress(ProgressEvent("export", done, total, item=outcome.key, message=line))
    return written, failed


def _failure_line(err: BaseException | None) -> str:
    """A failed shard's error on one line."""
    line = (
        err.one_line()
        if isinstance(err, ManiwavError)
        else f"worker failed: {type(err).__name__}: {err}"
    )
    return " ".join(line.split())


def _sharded_summary(
    plan: ExportPlan,
    out: Location,
    shards: Location,
    written: list[str],
    reused: list[str],
    seconds: float,
) -> ShardedExportSummary:
    """What the sharded export of ``plan`` did."""
    return ShardedExportSummary(
        output=out.url,
        shards=shards.url,
        written=tuple(written),
        reused=tuple(reused),
        n_frames=plan.n_frames,
        seconds=seconds,
        episodes=tuple(e.export_id for e in plan.episodes),
        n_audio_samples=plan.n_audio_samples,
        offset_s=plan.offset_s,
        offset_source=plan.offset_source,
        warnings=plan.warnings,
        has_poses=plan.has_poses,
    )
