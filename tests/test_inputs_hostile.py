"""Hostile CSVs, ESC-50 meta files and options: one-line errors naming the file and the
problem, never an internal error, in bounded memory and time."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import pytest
from _bounded import run_cli

from maniwav_data import Workspace, ingest
from maniwav_data.augment.noise_bank import read_esc50_meta
from maniwav_data.augment.offline import AugmentConfig
from maniwav_data.errors import ConfigError, InputError
from maniwav_data.split import by_csv


@pytest.fixture(scope="module")
def ws(gopro_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Workspace:
    root = tmp_path_factory.mktemp("hostile")
    (root / "src").mkdir()
    shutil.copy(gopro_dir / "hero7.mp4", root / "src" / "a.mp4")
    assert not ingest([root / "src"], root / "ws", workers=1).failed
    return Workspace.open(root / "ws")


def _propose(ws: Workspace, tmp_path: Path, text: str) -> by_csv.Proposal:
    path = tmp_path / "cuts.csv"
    path.write_text(text)
    return by_csv.propose(ws, ws.recordings(), path)


def test_a_trailing_comma_does_not_shift_the_columns(ws: Workspace, tmp_path: Path):
    got = _propose(ws, tmp_path, "recording,start_frame,stop_frame\nsrc-a,0,40,\nsrc-a,50,90,\n")
    assert [(c.recording_id, c.start_frame, c.stop_frame) for c in got.candidates] == [
        ("src-a", 0, 40),
        ("src-a", 50, 90),
    ]


def test_a_row_with_more_cells_than_the_header_is_refused(ws: Workspace, tmp_path: Path):
    with pytest.raises(ConfigError, match="line 3: more cells than the header's 3 columns"):
        _propose(ws, tmp_path, "recording,start_frame,stop_frame\nsrc-a,0,40\nsrc-a,50,90,7\n")


def test_a_bom_in_the_csv_is_not_part_of_the_first_column(ws: Workspace, tmp_path: Path):
    got = _propose(ws, tmp_path, "\ufeffrecording,start_frame,stop_frame\nsrc-a,0,40\n")
    assert len(got.candidates) == 1


@pytest.mark.parametrize(
    ("row", "reason"),
    [
        ("src-a,0,inf", "line 2: stop_frame 'inf' is not a finite number"),
        ("src-a,0,1e400", "line 2: stop_frame '1e400' is not a finite number"),
        ("src-a,nan,40", "line 2: start_frame 'nan' is not a finite number"),
        ("src-a,zero,40", "line 2: start_frame 'zero' is not a number"),
        (",0,40", "line 2: the recording cell is empty"),
    ],
)
def test_bad_cells_are_named_with_their_line(ws: Workspace, tmp_path: Path, row: str, reason: str):
    with pytest.raises(ConfigError) as err:
        _propose(ws, tmp_path, f"recording,start_frame,stop_frame\n{row}\n")
    assert err.value.one_line() == f"{tmp_path / 'cuts.csv'} {reason}"
    assert "nan'" not in err.value.message or "nan" in row


def test_times_that_are_infinite_are_refused(ws: Workspace, tmp_path: Path):
    with pytest.raises(ConfigError, match=r"line 2: end_s '-inf' is not a finite number"):
        _propose(ws, tmp_path, "recording,start_s,end_s\nsrc-a,0.5,-inf\n")


def test_reversed_frame_ranges_are_dropped_as_reversed(ws: Workspace, tmp_path: Path):
    from maniwav_data.split import SplitConfig, split_workspace

    path = tmp_path / "cuts.csv"
    path.write_text("recording,start_frame,stop_frame\nsrc-a,90,40\nsrc-a,100,200\n")
    summary = split_workspace(ws.location, "csv", SplitConfig(csv_path=path))
    assert [(e.start_frame, e.stop_frame) for e in summary.episodes] == [(100, 200)]
    (dropped,) = summary.dropped
    assert dropped.reason == "csv line 2: stop_frame 40 is not after start_frame 90"


def test_a_200k_row_csv_is_read_in_bounded_memory_and_time(ws: Workspace, tmp_path: Path):
    path = tmp_path / "many.csv"
    rows = "".join(f"src-a,{i % 300},{i % 300 + 30}\n" for i in range(200_000))
    path.write_text("recording,start_frame,stop_frame\n" + rows)
    result = run_cli("split", str(ws.location), "--by", "csv", "--csv", str(path))
    assert result.returncode == 0, result.stderr
    # frames 0..30 is the first of the 200k rows; every later row overlaps it or another
    episodes = {(e.start_frame, e.stop_frame) for e in Workspace.open(ws.location).episodes()}
    assert (0, 30) in episodes
    assert "... and 199940 more" in result.stderr  # not 200k lines on the terminal
    summary = Workspace.open(ws.location).split_summary()
    assert summary["dropped_count"] == 199_990 and len(summary["dropped"]) == 1000


@pytest.mark.parametrize("window_s", [-1.0, math.nan, math.inf, 1e-9])
def test_nonsensical_window_lengths_are_refused(window_s: float):
    with pytest.raises(ConfigError, match="window length must be a finite number"):
        AugmentConfig(esc50=Path("x"), window_s=window_s)
    assert AugmentConfig(esc50=Path("x"), window_s=None).window_s is None


def test_the_cli_refuses_a_negative_window_instead_of_mixing_whole_episodes(tmp_path: Path):
    result = run_cli("augment", str(tmp_path / "ws"), "--esc50", str(tmp_path), "--window-s=-1")
    assert result.returncode == 2
    assert result.stderr.strip() == (
        "ERROR: window length must be a finite number of seconds, at least 0.01 s "
        "(0 for whole episodes), got -1.0"
    )


def _esc50(tmp_path: Path, meta: str, encoding: str = "utf-8") -> Path:
    (tmp_path / "esc" / "meta").mkdir(parents=True)
    (tmp_path / "esc" / "meta" / "esc50.csv").write_text(meta, encoding=encoding)
    return tmp_path / "esc"


_HEADER = "filename,fold,target,category,esc10,src_file,take\n"


def test_an_esc50_meta_file_with_a_bom_reads_as_without(tmp_path: Path):
    root = _esc50(tmp_path, _HEADER + "1-100-A-0.wav,1,0,dog,True,100,A\n", "utf-8-sig")
    assert (root / "meta" / "esc50.csv").read_bytes().startswith(b"\xef\xbb\xbf")
    (row,) = read_esc50_meta(root)
    assert row["filename"] == "1-100-A-0.wav" and row["category"] == "dog"


@pytest.mark.parametrize("name", ["/etc/passwd", "../outside.wav", "sub/x.wav", "..", "a\\b.wav"])
def test_an_esc50_filename_outside_audio_is_refused(tmp_path: Path, name: str):
    root = _esc50(tmp_path, _HEADER + f"{name},1,0,dog,True,100,A\n")
    with pytest.raises(InputError) as err:
        read_esc50_meta(root)
    assert err.value.path == str(root / "meta" / "esc50.csv")
    assert err.value.message == f"line 2: filename {name!r} is not a file name inside audio/"
