"""``export --force`` replaces only an earlier maniwav export, never the user's folder or file
(issue 27 item 1: `-o datasets --force` deleted a thesis.tex beside the export)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from maniwav_cli.app import main

from maniwav_data import ingest
from maniwav_data.errors import ExportError
from maniwav_data.export import FORMATS, export_workspace
from maniwav_data.export.ownership import foreign_reason
from maniwav_data.split import split_workspace

OUTPUT_NAMES = {
    "umi-zarr": "dataset.zarr.zip",
    "lerobot": "lerobot",
    "mcap": "dataset.mcap",
    "parquet": "tables",
}


@pytest.fixture(scope="module")
def ws(tmp_path_factory: pytest.TempPathFactory, gopro_dir: Path) -> Path:
    root = tmp_path_factory.mktemp("replace") / "ws"
    ingest([gopro_dir / "hero7.mp4"], root, workers=1)
    split_workspace(root)
    return root


@pytest.mark.parametrize("fmt", FORMATS)
def test_force_keeps_a_folder_of_the_users_own(ws: Path, tmp_path: Path, fmt: str, capsys):
    datasets = tmp_path / "datasets"
    datasets.mkdir()
    (datasets / "thesis.tex").write_text("\\chapter{Results}\n")
    code = main(["export", str(ws), "-f", fmt, "-o", str(datasets), "--force", "-q"])
    err = capsys.readouterr().err
    assert code != 0
    assert (datasets / "thesis.tex").read_text() == "\\chapter{Results}\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["datasets"]
    assert str(datasets) in err and "not an earlier maniwav export" in err
    assert "without a maniwav export's export_info.json" in err
    # without --force the message does not suggest --force either
    code = main(["export", str(ws), "-f", fmt, "-o", str(datasets), "-q"])
    assert code != 0 and "pass --force" not in capsys.readouterr().err
    if fmt in ("umi-zarr", "lerobot"):  # the sharded writer checks the same way
        with pytest.raises(ExportError, match="not an earlier maniwav export"):
            export_workspace(ws, fmt, datasets, force=True, workers=1)
        assert sorted(p.name for p in datasets.iterdir()) == ["thesis.tex"]


@pytest.mark.parametrize("fmt", FORMATS)
def test_force_replaces_an_earlier_export_and_nothing_beside_it(ws: Path, tmp_path: Path, fmt: str):
    out = tmp_path / OUTPUT_NAMES[fmt]
    (tmp_path / "thesis.tex").write_text("beside the export\n")
    export_workspace(ws, fmt, out)
    assert foreign_reason(out) is None
    with pytest.raises(ExportError, match="pass --force"):
        export_workspace(ws, fmt, out)
    summary = export_workspace(ws, fmt, out, force=True)
    assert summary.output == out and foreign_reason(out) is None
    assert (tmp_path / "thesis.tex").read_text() == "beside the export\n"
    if out.is_dir():  # a file put inside an export is not deleted with it
        (out / "thesis.tex").write_text("inside\n")
        with pytest.raises(ExportError, match=r"also holds thesis\.tex") as err:
            export_workspace(ws, fmt, out, force=True)
        assert err.value.path == str(out)
        assert (out / "thesis.tex").read_text() == "inside\n"


def test_force_keeps_a_file_of_the_users_own(ws: Path, tmp_path: Path, gopro_dir: Path):
    for name, fmt in (("talk.mcap", "mcap"), ("photos.zarr.zip", "umi-zarr")):
        mine = tmp_path / name
        shutil.make_archive(str(tmp_path / "photos.zarr"), "zip", gopro_dir)
        if fmt == "mcap":
            mine.write_bytes((gopro_dir / "hero7.mp4").read_bytes()[:4096])
        before = mine.read_bytes()
        with pytest.raises(ExportError, match="a file that no maniwav export wrote"):
            export_workspace(ws, fmt, mine, force=True)
        assert mine.read_bytes() == before


def test_an_empty_folder_is_written_into(ws: Path, tmp_path: Path):
    out = tmp_path / "empty"
    out.mkdir()
    with pytest.raises(ExportError, match="pass --force"):
        export_workspace(ws, "parquet", out)
    export_workspace(ws, "parquet", out, force=True)
    assert (out / "export_info.json").is_file()


def test_a_sharded_export_elsewhere_ignores_the_workspace_default_output(ws: Path, tmp_path: Path):
    """The sharded plan is built for a placeholder output: a folder of the user's own at
    the format's default place inside the workspace is not this export's output."""
    default = ws / "export" / "lerobot"
    default.mkdir(parents=True)
    (default / "notes.txt").write_text("mine\n")
    try:
        summary = export_workspace(ws, "lerobot", tmp_path / "lr", workers=1)
        assert summary.output == tmp_path / "lr" and (tmp_path / "lr" / "meta").is_dir()
        assert (default / "notes.txt").read_text() == "mine\n"
    finally:
        shutil.rmtree(ws / "export")


@pytest.mark.parametrize(("fmt", "name"), [("umi-zarr", "dataset.zarr"), ("mcap", "episodes")])
def test_folder_stores_of_zarr_and_mcap_are_recognised(
    ws: Path, tmp_path: Path, fmt: str, name: str
):
    """A umi-zarr folder store (its root .zattrs) and an MCAP folder of one file per
    episode are replaced as earlier exports; a stray file inside either is kept."""
    out = tmp_path / name
    export_workspace(ws, fmt, out)
    assert out.is_dir() and foreign_reason(out) is None
    export_workspace(ws, fmt, out, force=True)
    (out / "thesis.tex").write_text("inside\n")
    with pytest.raises(ExportError, match=r"also holds thesis\.tex"):
        export_workspace(ws, fmt, out, force=True)
    assert (out / "thesis.tex").read_text() == "inside\n"
