"""The export reader reads what zarr reads: every array of a real export, byte-range reads
across chunk boundaries, compressed chunks, ZIP entries stored or deflated."""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torch")

import zarr

from maniwav_data.errors import ExportError
from maniwav_data.torch.demo import TrainingExportSpec, write_training_export
from maniwav_data.torch.store import DamagedExportError, ExportReader, _Array, _Keys


@pytest.fixture(scope="module")
def folder_export(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("torch_store")
    spec = TrainingExportSpec(n_demos=1, duration_s=2.0, zip_store=False, latency_s=0.03)
    return write_training_export(root, spec)


def _zip(folder: Path, out: Path, compression: int) -> Path:
    with zipfile.ZipFile(out, "w", compression=compression) as zf:
        for f in sorted(folder.rglob("*")):
            if f.is_file():
                zf.write(f, f.relative_to(folder).as_posix())
    return out


ARRAYS = [
    "meta/episode_ends",
    "data/robot0_eef_pos",
    "data/robot0_eef_rot_axis_angle",
    "data/robot0_gripper_width",
    "data/audio_frame_index",
    "data/frame_time_s",
    "data/mic_0",
    "audio/contact",
    "audio/environment",
    "audio/episode_ends",
]


@pytest.mark.parametrize("store", ["folder", "zip-stored", "zip-deflated"])
def test_every_array_reads_as_zarr_reads_it(folder_export: Path, store: str, tmp_path) -> None:
    path = folder_export
    if store != "folder":
        kind = zipfile.ZIP_STORED if store == "zip-stored" else zipfile.ZIP_DEFLATED
        path = _zip(folder_export, tmp_path / "d.zarr.zip", kind)
    zstore = (
        zarr.storage.ZipStore(path, mode="r")
        if path.is_file()
        else zarr.storage.LocalStore(path, read_only=True)
    )
    group = zarr.open_group(zstore, mode="r", zarr_format=2)
    with ExportReader(path) as reader:
        for name in ARRAYS:
            np.testing.assert_array_equal(
                reader.array(name).read_all(), group[name][:], err_msg=name
            )
        n = reader.n_frames
        idx = np.array([0, 5, 5, n - 1, 17])
        np.testing.assert_array_equal(
            reader.frames(idx), group["data/camera0_rgb"].get_orthogonal_selection((idx,))
        )
        m = group["audio/contact"].shape[0]
        for lo, hi in [(0, 10), (1234, m - 2000), (m - 50, m)]:
            np.testing.assert_array_equal(
                reader.audio("contact", lo, hi), group["audio/contact"][lo:hi]
            )
        assert reader.image_shape == (224, 224, 3)
        assert reader.channel_names == ("contact", "environment")
        assert reader.offset_s == pytest.approx(0.03)
    zstore.close()


@pytest.mark.parametrize("compressor", [None, "zstd"])
def test_rows_across_chunks_match_zarr(tmp_path: Path, compressor: str | None) -> None:
    """A zarr-written v2 array with small chunks: partial first/last chunks, compressed and
    not; a chunk deleted afterwards is an error naming it, never zarr's fill value."""
    from numcodecs import Zstd

    g = zarr.open_group(tmp_path / "s.zarr", mode="w", zarr_format=2)
    rows = np.arange(103 * 4, dtype="<f4").reshape(103, 4)
    arr = g.create_array(
        "x",
        shape=(103, 4),
        chunks=(10, 4),
        dtype="<f4",
        fill_value=-7.0,
        compressors=None if compressor is None else Zstd(level=3),
    )
    arr[:] = rows
    keys = _Keys(tmp_path / "s.zarr")
    meta = keys.json("x/.zarray")
    assert meta is not None
    ours = _Array.open(keys, "x", meta)
    for lo, hi in [(0, 103), (3, 27), (38, 52), (99, 103), (10, 20), (45, 46)]:
        np.testing.assert_array_equal(ours.rows(lo, hi), arr[lo:hi])
    idx = np.array([102, 0, 41, 41, 59])
    np.testing.assert_array_equal(ours.take(idx), arr[:][idx])
    with pytest.raises(IndexError):
        ours.rows(100, 104)
    (tmp_path / "s.zarr" / "x" / "4.0").unlink()  # rows 40..49
    np.testing.assert_array_equal(ours.rows(0, 40), rows[:40])
    with pytest.raises(DamagedExportError, match=r"s\.zarr: x/4\.0: chunk is missing"):
        ours.rows(38, 52)
    with pytest.raises(DamagedExportError, match=r"x/4\.0"):
        ours.take(np.array([45]))
    chunk = tmp_path / "s.zarr" / "x" / "1.0"  # rows 10..19, the last row cut short
    chunk.write_bytes(chunk.read_bytes()[:-8])
    match = r"x/1\.0: " + ("truncated" if compressor is None else "cannot be decoded")
    with pytest.raises(DamagedExportError, match=match):
        ours.rows(12, 20)
    keys.close()


def test_arrays_chunked_across_columns_are_refused(tmp_path: Path) -> None:
    g = zarr.open_group(tmp_path / "c.zarr", mode="w", zarr_format=2)
    g.create_array("x", shape=(10, 8), chunks=(5, 4), dtype="<f4")
    keys = _Keys(tmp_path / "c.zarr")
    meta = keys.json("x/.zarray")
    assert meta is not None
    with pytest.raises(ExportError, match="chunked"):
        _Array.open(keys, "x", meta)
    keys.close()
