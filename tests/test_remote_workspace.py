"""A workspace whose sources are s3:// URLs, through every stage that decodes frames: split
(file, hilight), export (umi-zarr, parquet, mcap, lerobot), report (with thumbnails) and
calibrate-latency, each equal to the same pipeline on local copies of the same files. The
objects are fetched once into WORKSPACE/.cache/sources/ and reused after (a moto S3 server on
loopback, no Dask cluster)."""

from __future__ import annotations

import json
import shutil
import struct
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

pytest.importorskip("s3fs")

from _distributed import assert_zarr_equal, s3_server
from matplotlib.image import imread

from maniwav_data.calibrate.latency import CalibrationConfig
from maniwav_data.calibrate.run import calibrate_latency
from maniwav_data.errors import MediaError
from maniwav_data.export import ExportConfig, export_workspace
from maniwav_data.export.sharded import export_sharded
from maniwav_data.ingestion.run import ingest
from maniwav_data.report import ReportConfig, build_report
from maniwav_data.split import split_workspace
from maniwav_data.store.remote import local_source
from maniwav_data.store.workspace import SOURCE_CACHE_DIR, Workspace
from maniwav_data.synth import RecordingSpec, Tap, write_recording
from maniwav_data.synth.mp4edit import Box, patch_moov

IMAGE_SIZE = 64
# differ between the two workspaces by design: when and where each was built
VOLATILE = (
    "maniwav_export.created_utc",
    "maniwav_export.source.workspace",
    "maniwav_export.source.manifest_updated_utc",
    "maniwav_export.inputs",  # hashes the sources' fingerprints: an object's has its ETag
)
URL = "s3://remote-ws/src"
HILIGHTS_MS = [500, 1000]


@pytest.fixture(scope="module")
def s3(tmp_path_factory: pytest.TempPathFactory) -> Any:
    """Two generated recordings, one with taps and one with HiLights, in a local folder and
    under s3://remote-ws/src/, and a workspace ingested from each."""
    import fsspec

    with s3_server():
        root = tmp_path_factory.mktemp("remote-ws")
        src = root / "src"
        write_recording(
            src / "taps.mp4",
            RecordingSpec(
                taps=(Tap(0.6), Tap(1.5), Tap(2.4)), duration_s=3.0, audio_latency_s=0.05
            ),
        )
        write_recording(src / "tags.mp4", RecordingSpec(duration_s=1.6, seed=3))
        patch_moov(
            src / "tags.mp4",
            {},
            [Box(b"HMMT", struct.pack(">3I", len(HILIGHTS_MS), *HILIGHTS_MS))],
        )
        fs = fsspec.filesystem("s3")
        fs.mkdir("remote-ws")
        for mp4 in sorted(src.glob("*.mp4")):
            fs.put_file(str(mp4), f"remote-ws/src/{mp4.name}")
        remote, local = root / "ws-s3", root / "ws-local"
        assert not ingest([URL], remote, workers=1).failed
        assert not ingest([src], local, workers=1).failed
        yield {"fs": fs, "src": src, "remote": remote, "local": local, "root": root}


def _cache(ws_root: Path) -> dict[str, tuple[int, int]]:
    """``{file name: (inode, mtime_ns)}`` of the source cache."""
    folder = ws_root / SOURCE_CACHE_DIR
    if not folder.is_dir():
        return {}
    return {p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in folder.iterdir()}


def _mcap_messages(path: Path) -> list[tuple[str, int, bytes]]:
    from mcap.reader import make_reader

    with path.open("rb") as fh:
        return [(c.topic, m.log_time, m.data) for _, c, m in make_reader(fh).iter_messages()]


def _export_umi(ws_root: Path, out: Path) -> Path:
    export_workspace(
        ws_root, "umi-zarr", out, latency=0.0, config=ExportConfig(image_size=IMAGE_SIZE)
    )
    return out


def test_sources_stay_urls_and_local_paths_pass_through(s3: Any, tmp_path: Path) -> None:
    ws = Workspace.open(s3["remote"])
    assert sorted(str(s) for r in ws.recordings() for s in r.sources) == [
        f"{URL}/tags.mp4",
        f"{URL}/taps.mp4",
    ]
    assert all(isinstance(s, str) for r in ws.recordings() for s in r.sources)
    local = Workspace.open(s3["local"]).recordings()[0]
    assert all(isinstance(s, Path) for s in local.sources)
    # a local source is returned as it is: no copy, no cache folder
    cache = tmp_path / "cache"
    assert local_source(local.sources[0], "", cache) == local.sources[0]
    assert not cache.exists()


def test_split_exports_and_cache_reuse_equal_the_local_pipeline(s3: Any, tmp_path: Path) -> None:
    remote, local, fs = s3["remote"], s3["local"], s3["fs"]
    # hilight split reads each chapter's udta from the cached copy
    got = split_workspace(remote, "hilight").episodes
    want = split_workspace(local, "hilight").episodes
    assert [(e.start_frame, e.stop_frame) for e in got] == [
        (e.start_frame, e.stop_frame) for e in want
    ]
    assert len(got) == len(HILIGHTS_MS) + 1
    for ws_root in (remote, local):
        assert len(split_workspace(ws_root, "file").episodes) == 2

    ref = _export_umi(local, tmp_path / "local.zarr")
    first = _export_umi(remote, tmp_path / "s3-1.zarr")
    assert_zarr_equal(ref, first, VOLATILE)
    ws = Workspace.open(remote)
    fingerprints = sorted(
        s["fingerprint"] + ".mp4" for r in ws.manifest["recordings"] for s in r["sources"]
    )
    cached = _cache(remote)
    assert sorted(cached) == fingerprints
    for mp4 in s3["src"].glob("*.mp4"):  # the cached copies are the objects, byte for byte
        record = next(
            r for r in ws.manifest["recordings"] if r["sources"][0]["path"].endswith(mp4.name)
        )
        copy = remote / SOURCE_CACHE_DIR / (record["sources"][0]["fingerprint"] + ".mp4")
        assert copy.read_bytes() == mp4.read_bytes()

    # with the objects gone, a second export can only come from the cache, untouched
    fs.rm("remote-ws/src", recursive=True)
    try:
        second = _export_umi(remote, tmp_path / "s3-2.zarr")
        assert_zarr_equal(ref, second, VOLATILE)
        assert _cache(remote) == cached
        for fmt in ("parquet", "mcap", "lerobot"):
            a, b = tmp_path / f"local-{fmt}", tmp_path / f"s3-{fmt}"
            options = ExportConfig(image_size=IMAGE_SIZE)
            export_workspace(local, fmt, a, latency=0.0, config=options)
            export_workspace(remote, fmt, b, latency=0.0, config=options)
            names = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
            assert names == sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
            assert names, fmt
            for name in names:
                if name.suffix == ".parquet":
                    pd.testing.assert_frame_equal(
                        pd.read_parquet(a / name), pd.read_parquet(b / name)
                    )
                elif name.suffix == ".mcap":  # every message, images included
                    assert _mcap_messages(a / name) == _mcap_messages(b / name), name
                elif name.suffix == ".mp4":  # the re-encoded video, bit for bit
                    assert (a / name).read_bytes() == (b / name).read_bytes(), name
        assert _cache(remote) == cached
    finally:
        for mp4 in sorted(s3["src"].glob("*.mp4")):
            fs.put_file(str(mp4), f"remote-ws/src/{mp4.name}")


def test_report_thumbnails_and_calibration_from_remote_sources(s3: Any, tmp_path: Path) -> None:
    remote, local = s3["remote"], s3["local"]
    for ws_root in (remote, local):
        split_workspace(ws_root, "file")
    reports = {}
    for name, ws_root in (("s3", remote), ("local", local)):
        summary = build_report(ws_root, tmp_path / name, ReportConfig(thumbnails=2), workers=1)
        doc = json.loads(summary.json_path.read_text())
        reports[name] = doc
        episodes = doc["episodes"]
        assert len(episodes) == 2
        for ep in episodes:
            assert ep["problems"] == [], ep
            assert (tmp_path / name / ep["files"]["thumbnails"]).is_file()
    # the same measures and the same thumbnail pixels as from the local files
    for a, b in zip(reports["s3"]["episodes"], reports["local"]["episodes"], strict=True):
        assert a == b
        strip_a = imread(tmp_path / "s3" / a["files"]["thumbnails"])
        strip_b = imread(tmp_path / "local" / b["files"]["thumbnails"])
        np.testing.assert_array_equal(strip_a, strip_b)
        assert strip_a.std() > 0  # real frames, not a blank strip

    config = CalibrationConfig()
    got = calibrate_latency(remote, tmp_path / "s3.json", config, plot=False, workers=1)
    want = calibrate_latency(local, tmp_path / "local.json", config, plot=False, workers=1)
    assert got.document["audio_video_offset_s"] == want.document["audio_video_offset_s"]
    assert abs(got.document["audio_video_offset_s"] - 0.05) < 0.5 / 59.94
    assert got.document["n_taps"] == want.document["n_taps"] == 3


def test_an_object_changed_since_ingest_is_refused_by_its_url(s3: Any, tmp_path: Path) -> None:
    fs = s3["fs"]
    ws_root = tmp_path / "ws"
    shutil.copytree(s3["remote"], ws_root, ignore=shutil.ignore_patterns(".cache"))
    split_workspace(ws_root, "file")
    other = tmp_path / "other.mp4"
    write_recording(other, RecordingSpec(duration_s=3.0, seed=9))
    fs.put_file(str(other), "remote-ws/src/taps.mp4")
    try:
        with pytest.raises(MediaError) as err:
            _export_umi(ws_root, tmp_path / "out.zarr")
        assert err.value.path == f"{URL}/taps.mp4"
        assert "changed since ingest" in err.value.message
        assert not (tmp_path / "out.zarr").exists()
        cache = ws_root / SOURCE_CACHE_DIR
        record = next(
            r
            for r in Workspace.open(ws_root).manifest["recordings"]
            if r["sources"][0]["path"].endswith("/taps.mp4")
        )
        # a rejected fetch leaves nothing in the cache, not even a temporary file
        assert not (cache / (record["sources"][0]["fingerprint"] + ".mp4")).exists()
        assert [p for p in cache.iterdir() if p.name.startswith(".")] == []
    finally:
        fs.put_file(str(s3["src"] / "taps.mp4"), "remote-ws/src/taps.mp4")


def test_sharded_export_in_worker_processes_shares_one_cache(s3: Any, tmp_path: Path) -> None:
    """Two spawned workers fetch into the workspace's one cache (atomic renames, no clash)."""
    ws_root = tmp_path / "ws"
    shutil.copytree(s3["remote"], ws_root, ignore=shutil.ignore_patterns(".cache"))
    split_workspace(ws_root, "file")
    split_workspace(s3["local"], "file")
    ref = _export_umi(s3["local"], tmp_path / "local.zarr")
    out = tmp_path / "sharded.zarr"
    export_sharded(
        ws_root.absolute(),
        out,
        latency=0.0,
        config=ExportConfig(image_size=IMAGE_SIZE),
        workers=2,
    )
    assert_zarr_equal(ref, out, VOLATILE)
    manifest = Workspace.open(ws_root).manifest
    assert sorted(_cache(ws_root)) == sorted(
        s["fingerprint"] + ".mp4" for r in manifest["recordings"] for s in r["sources"]
    )
