"""``--format parquet``: per-frame and per-episode tables, and the ``maniwav export`` command."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from _export_support import (
    LATENCY_S,
    Generated,
    expected_starts,
    make_workspace,
    truth_audio,
)
from typer.testing import CliRunner

from maniwav_data.export.parquet_tables import (
    EPISODE_COLUMNS,
    FRAME_COLUMNS,
    frame_gaps,
    read_tables,
)
from maniwav_data.store.episodes import POSE_COLUMNS
from maniwav_data.store.schema import validate
from maniwav_data.store.workspace import Workspace


@pytest.fixture(scope="module")
def gen(tmp_path_factory: pytest.TempPathFactory) -> Generated:
    return make_workspace(tmp_path_factory.mktemp("parquet"))


@pytest.fixture(scope="module")
def tables(gen: Generated) -> Path:
    from maniwav_cli.app import _register, app

    _register()
    out = gen.root.parent / "tables"
    result = CliRunner().invoke(
        app,
        [
            "export",
            str(gen.root),
            "--format",
            "parquet",
            "-o",
            str(out),
            "--latency",
            str(LATENCY_S),
        ],
    )
    assert result.exit_code == 0, result.output
    assert "parquet: 2 episodes" in result.output
    return out


def test_frame_table_columns_ranges_and_poses(gen: Generated, tables: Path):
    frames, episodes = read_tables(tables)
    assert tuple(frames.columns) == FRAME_COLUMNS
    assert tuple(episodes.columns) == EPISODE_COLUMNS
    assert len(frames) == sum(e.n_frames for e in gen.episodes)
    ws = Workspace.open(gen.root)
    for i, ep in enumerate(gen.episodes):
        rows = frames[frames["episode_id"] == ep.episode_id]
        np.testing.assert_array_equal(rows["frame_index"], np.arange(ep.start_frame, ep.stop_frame))
        np.testing.assert_array_equal(
            rows["time_s"], gen.truth.frame_time_s[ep.start_frame : ep.stop_frame]
        )
        starts = expected_starts(gen, ep)
        np.testing.assert_array_equal(rows["audio_start_sample"], starts)
        np.testing.assert_array_equal(rows["audio_stop_sample"] - rows["audio_start_sample"], 800)
        np.testing.assert_allclose(
            rows["audio_time_s"], rows["time_s"] + LATENCY_S, atol=0.5 / 48000 + 1e-9
        )
        # a row's range reads exactly the generator's samples of that block
        k = 57
        a, b = int(rows["audio_start_sample"].iloc[k]), int(rows["audio_stop_sample"].iloc[k])
        np.testing.assert_array_equal(ws.read_audio(gen.recording_id, a, b), truth_audio(gen, a, b))
        p = gen.poses[ep.episode_id]
        np.testing.assert_array_equal(rows[list(POSE_COLUMNS)].to_numpy(), p.pose)
        np.testing.assert_array_equal(rows["gripper_width_m"], p.gripper_width_m)
        assert rows["qa_has_pose"].all() and not rows["qa_frame_gap"].any()
        assert not rows["qa_audio_outside"].any()
        row = episodes.iloc[i]
        assert row["episode_id"] == ep.episode_id and row["n_frames"] == ep.n_frames
        assert row["audio_start_sample"] == starts[0] and row["has_poses"]
        assert row["frame_rate"] == "60000/1001" and row["audio_video_offset_s"] == LATENCY_S
    # the taps are the loudest blocks, and what the peak column says is the audio's own
    loud = frames[frames["contact_peak"] > 0.3]["frame_index"].to_numpy()
    for frame in gen.truth.tap_contact_frames:
        assert frame in loud


def test_metadata_and_export_info(tables: Path):
    info = json.loads((tables / "export_info.json").read_text())
    validate(info, "export")
    for name in ("frames.parquet", "episodes.parquet"):
        schema = pq.read_schema(tables / name)
        assert json.loads(schema.metadata[b"maniwav"])["format"] == "parquet"
        # a nullable string in both tables, also when every row is an original (None)
        assert schema.field("variant").type == pa.string(), name


def test_frame_gaps_flag_missing_frames():
    t = np.arange(10) / 60.0
    t = np.delete(t, [4, 5])
    gaps = frame_gaps(t, 60.0)
    assert list(np.flatnonzero(gaps)) == [4]


def test_cli_reports_a_bad_workspace_in_one_line(tmp_path: Path):
    from maniwav_cli.app import main

    code = main(["export", str(tmp_path / "nope"), "--format", "parquet", "-q"])
    assert code == 4  # WorkspaceError


def test_cli_refuses_an_unknown_format_and_an_existing_output(gen: Generated, tables: Path, capsys):
    from maniwav_cli.app import main

    assert main(["export", str(gen.root), "--format", "hdf5", "-q"]) == 2
    err = capsys.readouterr().err
    assert "'hdf5' is not one of" in err and "umi-zarr" in err
    assert main(["export", str(gen.root), "--format", "parquet", "-o", str(tables), "-q"]) == 6
    assert "--force" in capsys.readouterr().err


def test_cli_exports_the_chosen_episodes(gen: Generated, tmp_path: Path):
    from maniwav_cli.app import main

    out = tmp_path / "one"
    chosen = gen.episodes[1].episode_id
    assert main(["export", str(gen.root), "-f", "parquet", "-o", str(out), "-e", chosen, "-q"]) == 0
    frames, episodes = read_tables(out)
    assert list(episodes["episode_id"]) == [chosen]
    assert set(frames["episode_id"]) == {chosen}
    # no --latency and no calibration.json: no offset, and the export says so
    assert episodes["audio_video_offset_s"][0] == 0.0
    info = json.loads((out / "export_info.json").read_text())
    assert info["latency"] == {
        "audio_video_offset_s": 0.0,
        "source": "none",
        "calibration_cameras": None,
        "other_camera_allowed": False,
    }
