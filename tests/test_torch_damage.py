"""A damaged export is a one-line error naming the store and the key, never zeros or NaN
(issue 13, item 4): a missing image chunk, a missing ``meta/episode_ends`` chunk, flipped
audio bytes in a ``.zarr.zip`` (its entry's CRC) and in a folder, a garbled image chunk."""

from __future__ import annotations

import shutil
import zipfile
import zlib
from pathlib import Path

import pytest

pytest.importorskip("torch")

from maniwav_data.errors import ManiwavError
from maniwav_data.torch import DatasetConfig, ManiwavDataset
from maniwav_data.torch.demo import TrainingExportSpec, write_training_export
from maniwav_data.torch.store import DamagedExportError


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("torch_damage")
    return write_training_export(
        root, TrainingExportSpec(n_demos=1, duration_s=2.0, zip_store=False)
    )


def _zip(folder: Path, out: Path, skip: str | None = None) -> Path:
    with zipfile.ZipFile(out, "w", compression=zipfile.ZIP_STORED) as zf:
        for f in sorted(folder.rglob("*")):
            name = f.relative_to(folder).as_posix()
            if f.is_file() and name != skip:
                zf.write(f, name)
    return out


def _flip_in_zip(path: Path, key: str, at: int, n: int = 8) -> None:
    """Flip ``n`` bytes of entry ``key`` in place (its stored CRC is left as it was)."""
    with zipfile.ZipFile(path) as zf:
        info = zf.getinfo(key)
    with open(path, "r+b") as fh:
        fh.seek(info.header_offset + 26)
        name_len = int.from_bytes(fh.read(2), "little")
        extra_len = int.from_bytes(fh.read(2), "little")
        pos = info.header_offset + 30 + name_len + extra_len + at
        fh.seek(pos)
        data = bytes(b ^ 0xFF for b in fh.read(n))
        fh.seek(pos)
        fh.write(data)


def _copy(folder: Path, tmp_path: Path) -> Path:
    out = tmp_path / "dataset.zarr"
    shutil.copytree(folder, out)
    return out


def _assert_one_line(err: pytest.ExceptionInfo[DamagedExportError], store: Path, key: str) -> None:
    assert isinstance(err.value, ManiwavError)
    msg = str(err.value)
    assert "\n" not in msg
    assert msg.startswith(f"{store}: {key}"), msg


def _read_all(ds: ManiwavDataset) -> None:
    for i in range(len(ds)):
        ds[i]


def test_a_missing_image_chunk_is_an_error(folder: Path, tmp_path: Path) -> None:
    for store in (_copy(folder, tmp_path), tmp_path / "d.zarr.zip"):
        if store.suffix == ".zip":
            _zip(folder, store, skip="data/camera0_rgb/7.0.0.0")
        else:
            (store / "data" / "camera0_rgb" / "7.0.0.0").unlink()
        ds = ManiwavDataset(store)
        with pytest.raises(DamagedExportError) as err:
            _read_all(ds)
        _assert_one_line(err, store, "data/camera0_rgb/7.0.0.0")
        assert "missing" in str(err.value)


def test_a_missing_episode_ends_chunk_is_an_error(folder: Path, tmp_path: Path) -> None:
    store = _zip(folder, tmp_path / "d.zarr.zip", skip="meta/episode_ends/0")
    with pytest.raises(DamagedExportError) as err:
        ManiwavDataset(store)
    _assert_one_line(err, store, "meta/episode_ends/0")


def test_flipped_audio_bytes_fail_the_zip_crc(folder: Path, tmp_path: Path) -> None:
    store = _zip(folder, tmp_path / "d.zarr.zip")
    _flip_in_zip(store, "audio/contact/0", at=40_000)
    for features in ("log_mel", "ast", "raw"):
        ds = ManiwavDataset(store, DatasetConfig(audio_features=features))
        with pytest.raises(DamagedExportError) as err:
            _read_all(ds)
        _assert_one_line(err, store, "audio/contact/0")
        assert "CRC" in str(err.value)


def test_flipped_audio_bytes_in_a_folder_are_not_served_as_nan(
    folder: Path, tmp_path: Path
) -> None:
    """A folder has no ZIP CRCs; the export's chunk table catches the changed bytes
    before they are read as a NaN float."""
    store = _copy(folder, tmp_path)
    chunk = store / "audio" / "contact" / "0"
    data = bytearray(chunk.read_bytes())
    data[40_000:40_004] = b"\xff\xff\xff\x7f"  # a NaN float32
    chunk.write_bytes(bytes(data))
    ds = ManiwavDataset(store, DatasetConfig(audio_features="log_mel"))
    with pytest.raises(DamagedExportError) as err:
        _read_all(ds)
    _assert_one_line(err, store, "audio/contact/0")
    assert "does not match its CRC-32 in the export's chunk table" in str(err.value)


def test_a_garbled_image_chunk_is_an_error_naming_it(folder: Path, tmp_path: Path) -> None:
    store = _copy(folder, tmp_path)
    chunk = store / "data" / "camera0_rgb" / "3.0.0.0"
    data = bytearray(chunk.read_bytes())
    data[12:] = bytes(len(data) - 12)  # keep the JPEG XL signature, zero the rest
    chunk.write_bytes(bytes(data))
    ds = ManiwavDataset(store)
    with pytest.raises(DamagedExportError) as err:
        _read_all(ds)
    _assert_one_line(err, store, "data/camera0_rgb/3.0.0.0")
    assert "chunk table" in str(err.value)
    # in a ZIP the same damage fails the entry's CRC before decoding
    zipped = _zip(folder, tmp_path / "d.zarr.zip")
    _flip_in_zip(zipped, "data/camera0_rgb/3.0.0.0", at=100)
    with pytest.raises(DamagedExportError) as err:
        _read_all(ManiwavDataset(zipped))
    _assert_one_line(err, zipped, "data/camera0_rgb/3.0.0.0")


def test_an_intact_export_reads_every_sample(folder: Path, tmp_path: Path) -> None:
    """The checks pass on undamaged data, folder and ZIP (so the tests above fail for the
    damage, not for the checks)."""
    for store in (folder, _zip(folder, tmp_path / "d.zarr.zip")):
        ds = ManiwavDataset(store, DatasetConfig(audio_features="ast"))
        _read_all(ds)
        assert len(ds) > 0


def _rezip(folder: Path, out: Path, replace: dict[str, bytes]) -> Path:
    """``folder`` zipped with the entries ``replace`` names holding other bytes, each
    with its valid CRC-32 (as any tool that re-zips a store writes them)."""
    with zipfile.ZipFile(out, "w", compression=zipfile.ZIP_STORED) as zf:
        for f in sorted(folder.rglob("*")):
            name = f.relative_to(folder).as_posix()
            if f.is_file():
                zf.writestr(name, replace.get(name, f.read_bytes()))
    return out


def _chunk(folder: Path, key: str) -> bytes:
    return (folder / key).read_bytes()


def test_chunks_cut_replaced_or_swapped_under_valid_crcs_are_refused(
    folder: Path, tmp_path: Path
) -> None:
    import numpy as np

    frame = "data/camera0_rgb/3.0.0.0"
    pose = "data/robot0_eef_pos/0.0"
    random = np.random.default_rng(0).bytes(len(_chunk(folder, pose)))
    cases = {
        # a JPEG cut to half: libjpeg decodes it with grey rows
        "cut-jpeg": ({frame: _chunk(folder, frame)[: len(_chunk(folder, frame)) // 2]}, frame),
        # a raw (uncompressed) pose chunk replaced by random bytes of its length
        "random-pose": ({pose: random}, pose),
        # two camera chunks swapped: each a valid JPEG
        "swapped": (
            {
                frame: _chunk(folder, "data/camera0_rgb/4.0.0.0"),
                "data/camera0_rgb/4.0.0.0": _chunk(folder, frame),
            },
            frame,
        ),
    }
    for name, (replace, key) in cases.items():
        store = _rezip(folder, tmp_path / f"{name}.zarr.zip", replace)
        with pytest.raises(DamagedExportError) as err:
            ds = ManiwavDataset(store)
            _read_all(ds)
        _assert_one_line(err, store, key)
        assert "chunk table" in str(err.value), (name, str(err.value))
    # the same in a folder store (no CRCs at all)
    store = _copy(folder, tmp_path)
    (store / pose).write_bytes(random)
    with pytest.raises(DamagedExportError) as err:
        _read_all(ManiwavDataset(store))
    _assert_one_line(err, store, pose)


def test_the_chunk_table_the_export_names_must_be_there(folder: Path, tmp_path: Path) -> None:
    from maniwav_data.torch.store import CHUNK_TABLE

    store = _copy(folder, tmp_path)
    (store / CHUNK_TABLE).unlink()
    with pytest.raises(DamagedExportError) as err:
        ManiwavDataset(store)
    _assert_one_line(err, store, CHUNK_TABLE)


def _without_chunk_table(folder: Path, tmp_path: Path) -> Path:
    """A copy as an export written before chunk tables: no table, none named."""
    import json

    from maniwav_data.torch.store import CHUNK_TABLE

    store = _copy(folder, tmp_path)
    (store / CHUNK_TABLE).unlink()
    for key in (".zattrs", ".zmetadata"):
        doc = json.loads((store / key).read_text())
        attrs = doc["metadata"][".zattrs"] if key == ".zmetadata" else doc
        del attrs["maniwav_export"]["format_details"]["chunk_table"]
        (store / key).write_text(json.dumps(doc))
    return store


def test_a_truncated_jpeg_is_refused_without_a_chunk_table(folder: Path, tmp_path: Path) -> None:
    store = _without_chunk_table(folder, tmp_path)
    _read_all(ManiwavDataset(store))  # such an export reads
    frame = store / "data/camera0_rgb/3.0.0.0"
    frame.write_bytes(frame.read_bytes()[: frame.stat().st_size // 2])
    with pytest.raises(DamagedExportError) as err:
        _read_all(ManiwavDataset(store))
    _assert_one_line(err, store, "data/camera0_rgb/3.0.0.0")
    assert "no end-of-image marker (truncated)" in str(err.value)


def test_the_loader_and_the_export_agree_on_the_chunk_table() -> None:
    from maniwav_data.export import zarr_v2
    from maniwav_data.torch import store

    assert store.CHUNK_TABLE == zarr_v2.CHUNK_TABLE
    key, data = "data/x/0.0", b"\x01\x02\x03"
    ours = zlib.crc32(data, store._chunk_crc32_start(key))
    assert ours == zarr_v2.chunk_crc32(key, data)
