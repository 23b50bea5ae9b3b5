"""Sharded LeRobot v3.0 export through a Dask LocalCluster (2 worker processes on loopback):
the same dataset as the one-process export file for file, resumable, safe when a worker
dies, on S3, and a forced replace on S3 that keeps the old dataset readable until the new
one is complete (umi-zarr folder stores too)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import av
import numpy as np
import pyarrow.parquet as pq
import pytest

pytest.importorskip("distributed")
pytest.importorskip("s3fs")

from _distributed import (
    assert_zarr_equal,
    export_with_a_recording_unreadable,
    local_cluster,
    run_killing_a_worker,
    s3_server,
    source_hidden,
)

from maniwav_data.errors import ConfigError, ExportError
from maniwav_data.execution.executor import DaskExecutor
from maniwav_data.export import ExportConfig, export_workspace
from maniwav_data.export.sharded import MARKER_SUFFIX, shards_location
from maniwav_data.ingestion.run import ingest
from maniwav_data.progress import ProgressEvent
from maniwav_data.store import remote
from maniwav_data.store.episodes import write_episodes
from maniwav_data.store.location import Location
from maniwav_data.store.schema import validate
from maniwav_data.store.workspace import Workspace
from maniwav_data.synth import RecordingSpec, read_frame_index, write_recording
from maniwav_data.synth.episodes import frame_range_episodes

OPTIONS = ExportConfig(image_size=64, batch_frames=16)
VIDEO = "videos/observation.images.camera0/chunk-000/file-000.mp4"


@pytest.fixture(scope="module")
def env():
    """An S3 server (first, so the workers inherit its environment) and a 2-worker cluster."""
    with s3_server() as endpoint, local_cluster(2) as client:
        yield {"endpoint": endpoint, "client": client}


@pytest.fixture(scope="module")
def workspace(tmp_path_factory: pytest.TempPathFactory, fixtures_dir: Path) -> Path:
    """Two generated 1.2 s recordings, 4 episodes with poses, one augmented copy each."""
    from maniwav_data.augment import AugmentConfig, augment_workspace

    root = tmp_path_factory.mktemp("lerobot-shards")
    for k in range(2):
        write_recording(root / "src" / f"clip{k}.mp4", RecordingSpec(duration_s=1.2, seed=k))
    ws_root = root / "ws"
    assert not ingest([root / "src"], ws_root, workers=1).failed
    ws = Workspace.open(ws_root)
    episodes, poses = frame_range_episodes(
        ws,
        lambda n: [(3, 33), (36, n - 3)],
        rng=np.random.default_rng(7),
        task=lambda j: f"task {j}",
    )
    write_episodes(ws.location, episodes, poses)
    noise = fixtures_dir / "noise"
    config = AugmentConfig(
        esc50=noise / "esc50-mini", robot_noise=noise / "contact", copies=1, seed=1, window_s=0.5
    )
    augment_workspace(ws_root, config, workers=1)
    return ws_root


def _export(ws: Path, out: Any, **kw: Any) -> Any:
    return export_workspace(ws, "lerobot", out, include_augmented=True, config=OPTIONS, **kw)


@pytest.fixture(scope="module")
def reference(workspace: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The one-process export every sharded export must equal."""
    out = tmp_path_factory.mktemp("ref") / "lerobot"
    summary = _export(workspace, out)
    assert summary.shards_written is None and len(summary.episodes) == 8  # 4 + 4 variants
    return out


def _files(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in root.rglob("*") if p.is_file()}


def _decoded(path: Path) -> list[np.ndarray]:
    with av.open(str(path)) as c:
        return [f.to_ndarray(format="rgb24") for f in c.decode(c.streams.video[0])]


def assert_same_dataset(reference: Path, other: Path) -> None:
    """Every parquet table, JSON document, WAV and MP4 equal; the video decodes to the same
    frames; the export info differs only in its creation time."""
    ref, got = _files(reference), _files(other)
    assert sorted(ref) == sorted(got)
    for name in ref:
        if name.endswith(".parquet"):
            assert pq.read_table(other / name).equals(pq.read_table(reference / name)), name
        if name == "export_info.json":
            a, b = json.loads(ref[name]), json.loads(got[name])
            validate(b, "export")
            assert a.pop("created_utc") != "" and b.pop("created_utc") != ""
            assert a == b
        else:  # the encoder is deterministic here: even the video is byte-identical
            assert ref[name] == got[name], name
    frames_ref, frames = _decoded(reference / VIDEO), _decoded(other / VIDEO)
    eps = pq.read_table(reference / "meta/episodes/chunk-000/file-000.parquet").to_pylist()
    originals = sum(e["length"] for e in eps if e["maniwav/variant"] is None)  # variants share
    assert len(frames) == len(frames_ref) == originals > 0
    assert all(np.array_equal(a, b) for a, b in zip(frames_ref, frames, strict=True))


def test_one_process_dataset_has_one_segment_per_original_in_one_file(reference: Path):
    """The layout both paths share: variants point at their original's segment."""
    eps = pq.read_table(reference / "meta/episodes/chunk-000/file-000.parquet").to_pandas()
    assert [v if isinstance(v, str) else None for v in eps["maniwav/variant"]] == [
        None,
        "aug00",
    ] * 4
    frm = eps["videos/observation.images.camera0/from_timestamp"].to_numpy()
    to = eps["videos/observation.images.camera0/to_timestamp"].to_numpy()
    np.testing.assert_array_equal(frm[0::2], frm[1::2])  # a variant shares the frames
    np.testing.assert_allclose(frm[2::2], to[0:-2:2])  # originals follow each other
    frames = _decoded(reference / VIDEO)
    start = np.round(frm[0::2] * 60).astype(int)
    lengths = eps["length"].to_numpy()[0::2]
    assert len(frames) == lengths.sum()
    ws_starts = [3, 36, 3, 36]
    for s, n, first in zip(start, lengths, ws_starts, strict=True):
        # each segment holds its episode's frames in order (the generator stamps indices)
        assert [read_frame_index(frames[s + k]) for k in (0, n - 1)] == [first, first + n - 1]
    df = pq.read_table(reference / "data/chunk-000/file-000.parquet").to_pandas()
    np.testing.assert_array_equal(df["index"], np.arange(len(df)))
    assert list(df.groupby("episode_index")["task_index"].first()) == [0, 0, 1, 1, 0, 0, 1, 1]


def test_sharded_lerobot_on_dask_equals_the_one_process_export(env, workspace, reference, tmp_path):
    out = tmp_path / "lerobot"
    events: list[ProgressEvent] = []
    summary = _export(
        workspace, out, executor=DaskExecutor(client=env["client"]), progress=events.append
    )
    assert summary.output == out and summary.format == "lerobot"
    originals = sorted({e.split("+")[0] for e in summary.episodes})
    assert len(originals) == 4 and sorted(summary.shards_written or ()) == originals
    assert summary.shards_reused == ()
    assert_same_dataset(reference, out)
    assert not shards_location(Location(out)).exists()  # removed after success
    shard_events = [e for e in events if e.stage == "export" and e.item]
    assert len(shard_events) == 4 and shard_events[-1].done == shard_events[-1].total
    assert [e for e in events if e.stage == "assemble"][-1].done == summary.n_frames
    assert all(e.message is None for e in events)


def test_killed_worker_is_retried_and_the_dataset_is_identical(env, workspace, reference, tmp_path):
    out = tmp_path / "lerobot"
    run = run_killing_a_worker(
        env["client"], tmp_path, lambda executor: _export(workspace, out, executor=executor)
    )
    assert len(run.result.shards_written or ()) == 4
    assert_same_dataset(reference, out)


def test_failed_shard_leaves_no_dataset_and_rerun_resumes(env, workspace, reference, tmp_path):
    out = tmp_path / "lerobot"
    failed = export_with_a_recording_unreadable(
        env["client"],
        workspace,
        out,
        lambda executor, progress: _export(workspace, out, executor=executor, progress=progress),
    )
    shards = failed.shards
    for k in failed.kept:  # a finished shard: its segment, its rows, the WAVs of both episodes
        marker = json.loads((shards / f"{k}{MARKER_SUFFIX}").read_text())
        validate(marker, "export_shard")
        assert marker["format"] == "lerobot" and marker["episodes"] == [k, f"{k}+aug00"]
        names = sorted(p.name for p in (shards / k).iterdir())
        assert names[:2] == ["audio-000.observation.audio.contact.wav",
                             "audio-000.observation.audio.environment.wav"]  # fmt: skip
        assert names[-2:] == ["data.parquet", "video.mp4"] and len(names) == 6

    summary = _export(workspace, out, workers=2)  # the re-run may use another executor
    assert sorted(summary.shards_reused) == failed.kept
    assert sorted(summary.shards_written or ()) == [f"{failed.victim}-e00{j}" for j in (0, 1)]
    assert_same_dataset(reference, out)
    with pytest.raises(ExportError, match="already exists"):
        _export(workspace, out, workers=2)


def test_sharded_export_rejects_formats_that_run_in_one_process(workspace, tmp_path):
    for fmt in ("mcap", "parquet"):
        with pytest.raises(ConfigError, match=f"{fmt} exports run in one process"):
            export_workspace(workspace, fmt, tmp_path / fmt, workers=2)
    assert not list(tmp_path.iterdir())


def test_one_process_formats_to_s3_are_uploaded_when_complete(env, workspace, tmp_path):
    import fsspec

    fs = fsspec.filesystem("s3")
    fs.mkdir("one-process-out")
    for fmt in ("mcap", "parquet"):
        url = f"s3://one-process-out/{fmt}"
        local = tmp_path / f"local-{fmt}"
        got = export_workspace(workspace, fmt, url, latency=0.0, config=OPTIONS)
        export_workspace(workspace, fmt, local, latency=0.0, config=OPTIONS)
        assert got.output == url and got.shards_written is None
        fetched = _get(fs, url, tmp_path / f"s3-{fmt}")
        names = sorted(p.relative_to(local) for p in local.rglob("*") if p.is_file())
        assert names == sorted(p.relative_to(fetched) for p in fetched.rglob("*") if p.is_file())
        assert any(n.suffix in (".mcap", ".parquet") for n in names)
        for name in names:  # equal but for the creation time each export records
            if name.suffix == ".parquet":
                assert pq.read_table(local / name).equals(pq.read_table(fetched / name)), name
            elif name.suffix == ".mcap":
                assert _messages(local / name) == _messages(fetched / name), name
        with pytest.raises(ExportError, match="already exists"):
            export_workspace(workspace, fmt, url, latency=0.0, config=OPTIONS)


def _messages(path: Path) -> list[tuple[str, int, bytes]]:
    from mcap.reader import make_reader

    with path.open("rb") as fh:
        return [(c.topic, m.log_time, m.data) for _, c, m in make_reader(fh).iter_messages()]


def _get(fs: Any, prefix: str, local: Path) -> Path:
    fs.get(prefix, str(local), recursive=True)
    return local


def test_lerobot_to_s3_and_a_forced_replace_keeps_the_old_dataset_until_the_new_is_complete(
    env, workspace, reference, tmp_path, monkeypatch
):
    import fsspec

    fs = fsspec.filesystem("s3")
    fs.mkdir("lerobot-out")
    url = "s3://lerobot-out/datasets/run1"
    summary = _export(workspace, url, executor=DaskExecutor(client=env["client"]))
    assert summary.output == url and len(summary.shards_written or ()) == 4
    assert not fs.exists("lerobot-out/datasets/run1.shards")
    assert_same_dataset(reference, _get(fs, url, tmp_path / "first"))
    old = {
        k: fs.cat_file(f"lerobot-out/datasets/run1/{k}")
        for k in remote.prefix_keys(fs, url.removeprefix("s3://"))
    }

    # a failed forced replace leaves the old dataset as it was
    source = Workspace.open(workspace).recordings()[0].sources[0]
    with source_hidden(source), pytest.raises(ExportError, match="shard"):
        _export(workspace, url, force=True, workers=1)
    assert {k: fs.cat_file(f"lerobot-out/datasets/run1/{k}") for k in old} == old

    # a smaller dataset replaces it: while the new one is written the old one is intact
    smaller = tmp_path / "smaller"
    export_workspace(workspace, "lerobot", smaller, episodes=["0"], config=OPTIONS)
    seen: list[str] = []
    swap = remote._swap

    def checked_swap(fsys: Any, staged: str, root: str, keys: Any) -> None:
        assert {k: fs.cat_file(f"{root}/{k}") for k in remote.prefix_keys(fs, root)} == old
        assert staged == root + remote.REPLACING_SUFFIX
        assert_same_dataset(smaller, _get(fs, staged, tmp_path / "staged"))  # complete
        seen.append(staged)
        swap(fsys, staged, root, keys)

    monkeypatch.setattr(remote, "_swap", checked_swap)
    with pytest.raises(ExportError, match="already exists"):
        export_workspace(workspace, "lerobot", url, episodes=["0"], config=OPTIONS)
    export_workspace(workspace, "lerobot", url, episodes=["0"], config=OPTIONS, force=True)
    assert seen
    assert_same_dataset(smaller, _get(fs, url, tmp_path / "second"))  # no stale keys either
    assert not fs.exists("lerobot-out/datasets/run1.replacing")


def test_umi_zarr_forced_replace_on_s3_keeps_the_old_store_until_the_new_is_complete(
    env, workspace, tmp_path, monkeypatch
):
    import fsspec

    fs = fsspec.filesystem("s3")
    fs.mkdir("zarr-out")
    url = "s3://zarr-out/run.zarr"
    options = ExportConfig(image_size=32)
    export_workspace(workspace, "umi-zarr", url, config=options, workers=1)
    old = {
        k: fs.cat_file(f"zarr-out/run.zarr/{k}")
        for k in remote.prefix_keys(fs, url.removeprefix("s3://"))
    }
    smaller = tmp_path / "smaller.zarr"
    export_workspace(workspace, "umi-zarr", smaller, episodes=["1"], config=options)
    swap = remote._swap
    seen: list[str] = []

    def checked_swap(fsys: Any, staged: str, root: str, keys: Any) -> None:
        assert {k: fs.cat_file(f"{root}/{k}") for k in remote.prefix_keys(fs, root)} == old
        assert_zarr_equal(str(smaller), f"s3://{staged}", ("maniwav_export.created_utc",))
        seen.append(staged)
        swap(fsys, staged, root, keys)

    monkeypatch.setattr(remote, "_swap", checked_swap)
    export_workspace(
        workspace, "umi-zarr", url, episodes=["1"], config=options, force=True, workers=1
    )
    assert seen
    assert_zarr_equal(str(smaller), url, ("maniwav_export.created_utc",))
    keys = remote.prefix_keys(fs, url.removeprefix("s3://"))
    assert keys == sorted(
        p.relative_to(smaller).as_posix() for p in smaller.rglob("*") if p.is_file()
    )
