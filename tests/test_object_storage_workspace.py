"""A workspace that lives on object storage (``s3://bucket/ws``, a moto S3 server on
loopback): every stage run through the CLI on the URL gives what the same stages give on a
local folder (library calls), file for file, and nothing lands on local disk meanwhile."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

pytest.importorskip("s3fs")

from _distributed import assert_zarr_equal, comparable_manifest, s3_server
from typer.testing import CliRunner

from maniwav_data.augment import AugmentConfig, augment_workspace, read_augmented
from maniwav_data.augment.provenance import read_provenance
from maniwav_data.calibrate.run import calibrate_latency
from maniwav_data.errors import ConfigError, InputError, WorkspaceError
from maniwav_data.export import ExportConfig, McapConfig, export_workspace
from maniwav_data.ingestion.run import ingest
from maniwav_data.report import ReportConfig, build_report
from maniwav_data.split import split_workspace
from maniwav_data.store.location import CACHE_ENV, Location
from maniwav_data.store.workspace import Workspace
from maniwav_data.synth import RecordingSpec, Tap
from maniwav_data.synth.noise import write_esc50_like, write_robot_noise
from maniwav_data.synth.umi import write_umi_session

BUCKET = "maniwav-ws"
URL = f"s3://{BUCKET}/lab/ws"
IMAGE_SIZE = 48
EXPORT_VOLATILE = (  # when and where each was made (the calibration's path names its workspace)
    "maniwav_export.created_utc",
    "maniwav_export.latency.source",
    "maniwav_export.source.workspace",
    "maniwav_export.source.manifest_updated_utc",
    "maniwav_export.inputs",  # hashes the sources' fingerprints: an object's has its ETag
)


def _cli(args: list[str]) -> Any:
    from maniwav_cli.app import _register, app

    _register()
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, (args, result.output, result.exception)
    return result


def _without(doc: dict[str, Any], *keys: str) -> dict[str, Any]:
    return {k: v for k, v in doc.items() if k not in keys}


@pytest.fixture(scope="module")
def pipeline(tmp_path_factory: pytest.TempPathFactory) -> Any:
    """One generated UMI session (2 demos with taps and a plan) and noise folders; the
    whole pipeline once into a local folder (library) and once into s3://.../ws (CLI)."""
    import fsspec

    root = tmp_path_factory.mktemp("object-ws")
    spec = RecordingSpec(duration_s=3.0, audio_latency_s=0.04, taps=(Tap(0.5), Tap(1.4), Tap(2.3)))
    write_umi_session(root / "session", n_demos=2, spec=spec, with_plan=True)
    esc50 = write_esc50_like(root / "noise" / "esc50", clips_per_class=1)
    robot = write_robot_noise(root / "noise" / "robot", n_files=2, duration_s=1.0)
    session = root / "session"
    local = root / "ws-local"
    cwd = root / "cwd"  # the CLI runs here: a workspace on S3 must write nothing locally
    cwd.mkdir()
    options = ExportConfig(image_size=IMAGE_SIZE)
    augment = AugmentConfig(esc50=esc50, robot_noise=robot, copies=1, seed=7)
    with s3_server(), pytest.MonkeyPatch.context() as mp:
        mp.setenv(CACHE_ENV, str(root / "cache"))
        fs = fsspec.filesystem("s3")
        fs.mkdir(BUCKET)

        assert not ingest([session], local, workers=1).failed
        calibrate_latency(local, workers=1)
        split_workspace(local, "umi-plan")
        augment_workspace(local, augment, workers=1)
        export_workspace(local, "umi-zarr", include_augmented=True, latency=None, config=options)
        export_workspace(local, "lerobot", config=options)
        build_report(local, None, ReportConfig(format="json"), workers=1)

        mp.chdir(cwd)
        _cli(["ingest", str(session), "-o", URL, "-j", "1", "-q"])
        _cli(["calibrate-latency", URL, "-j", "1", "-q"])
        _cli(["split", URL, "--by", "umi-plan"])
        noise = ["--esc50", str(esc50), "--robot-noise", str(robot)]
        _cli(["augment", URL, *noise, "--copies", "1", "--seed", "7", "-j", "1", "-q"])
        _cli(["export", URL, "-f", "umi-zarr", "--include-augmented", "--image-size", "48", "-q"])
        _cli(["export", URL, "-f", "lerobot", "--image-size", "48", "-q"])
        _cli(["report", URL, "--format", "json", "-j", "1", "-q"])
        yield {"fs": fs, "local": local, "root": root, "cwd": cwd, "session": session}


def test_nothing_of_the_remote_workspace_is_written_locally(pipeline: Any) -> None:
    assert list(pipeline["cwd"].iterdir()) == []
    # the sources are local files, so none was fetched into this machine's source cache
    # (the resampled noise clips are cached there, as for any workspace)
    assert not (pipeline["root"] / "cache" / "sources").exists()
    assert (pipeline["root"] / "cache" / "noise").is_dir()


def test_manifest_and_recording_arrays_equal_the_local_ingest(pipeline: Any) -> None:
    remote, local = Workspace.open(URL), Workspace.open(pipeline["local"])
    assert remote.location.url == URL and remote.location.remote
    assert comparable_manifest(remote.manifest) == comparable_manifest(local.manifest)
    ids = [r.recording_id for r in local.recordings()]
    assert len(ids) >= 3  # mapping, gripper calibration and demos
    for rid in ids:
        rel = local.record(rid)["arrays"]
        assert_zarr_equal(local.location.local / rel, f"{URL}/{rel}")
        # the typed readers read chunks from the object store
        np.testing.assert_array_equal(
            remote.read_audio(rid, 100, 5000), local.read_audio(rid, 100, 5000)
        )
        np.testing.assert_array_equal(remote.frame_times_s(rid), local.frame_times_s(rid))
        assert remote.imu(rid).keys() == local.imu(rid).keys()


def test_calibration_split_and_augmentation_equal_the_local_ones(pipeline: Any) -> None:
    loc, local = Location(URL), pipeline["local"]
    got = loc.read_json("calibration.json", "calibration")
    want = json.loads((local / "calibration.json").read_text())
    assert _without(got, "created_utc") == _without(want, "created_utc")
    assert abs(got["audio_video_offset_s"] - 0.04) < 0.0085
    assert loc.read_bytes("calibration.png")[:8] == b"\x89PNG\r\n\x1a\n"

    assert Workspace.open(URL).episodes() == Workspace.open(local).episodes()
    assert len(Workspace.open(URL).episodes()) == 2
    got_poses, want_poses = Workspace.open(URL).poses(), Workspace.open(local).poses()
    assert got_poses.keys() == want_poses.keys() and got_poses
    for key in want_poses:
        np.testing.assert_array_equal(got_poses[key].pose, want_poses[key].pose)

    run = loc.read_json("augment/augment.json", "augmentation")
    want_run = json.loads((local / "augment" / "augment.json").read_text())
    assert _without(run, "created_utc", "config") == _without(want_run, "created_utc", "config")
    pd.testing.assert_frame_equal(
        read_provenance(f"{URL}/augment/provenance.parquet"),
        read_provenance(local / "augment" / "provenance.parquet"),
    )
    variants = {(v.episode_id, v.copy_index): v for v in read_augmented(URL)}
    for v in read_augmented(local):
        np.testing.assert_array_equal(variants[(v.episode_id, v.copy_index)].load(), v.load())


def test_exports_written_into_the_remote_workspace_equal_the_local_ones(
    pipeline: Any, tmp_path: Path
) -> None:
    fs, local = pipeline["fs"], pipeline["local"]
    zipped = tmp_path / "remote.zarr.zip"
    fs.get_file(f"{URL}/export/dataset.zarr.zip", str(zipped))
    import zarr

    with (
        zarr.storage.ZipStore(local / "export" / "dataset.zarr.zip", mode="r") as a,
        zarr.storage.ZipStore(zipped, mode="r") as b,
    ):
        # the calibration each export read is named by its own workspace's path
        assert_zarr_equal(a, b, EXPORT_VOLATILE, {"audio": ("offset_source",)})
        assert zarr.open_group(b, mode="r", zarr_format=2)["data/camera0_rgb"].shape[0] > 0

    fs.get(f"{URL}/export/lerobot", str(tmp_path / "lerobot"), recursive=True)
    a, b = local / "export" / "lerobot", tmp_path / "lerobot"
    names = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    assert names == sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
    assert any(n.suffix == ".parquet" for n in names)
    for name in names:
        if name.suffix == ".parquet":
            pd.testing.assert_frame_equal(pd.read_parquet(a / name), pd.read_parquet(b / name))
        elif name.suffix == ".mp4":
            assert (a / name).read_bytes() == (b / name).read_bytes(), name


def test_report_of_the_remote_workspace_equals_the_local_one(pipeline: Any) -> None:
    got = Location(URL).read_json("report/report.json", "report")
    want = json.loads((pipeline["local"] / "report" / "report.json").read_text())
    for key in ("checks", "findings", "counts", "episodes", "dataset"):
        assert got[key] == want[key], key
    assert _without(got["augmentation"]["summary"], "created_utc") == _without(
        want["augmentation"]["summary"], "created_utc"
    )
    assert got["workspace"] == URL
    assert got["calibration"]["audio_video_offset_s"] == want["calibration"]["audio_video_offset_s"]


def test_missing_remote_workspace_is_a_one_line_error(
    pipeline: Any, capsys: pytest.CaptureFixture[str]
) -> None:
    from maniwav_cli.app import main

    with pytest.raises(WorkspaceError, match="not a workspace"):
        Workspace.open(f"s3://{BUCKET}/nothing-here")
    capsys.readouterr()
    assert main(["export", f"s3://{BUCKET}/nothing-here", "-f", "parquet"]) != 0
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and f"s3://{BUCKET}/nothing-here" in err, err


def test_a_report_replaced_on_object_storage_is_published_whole(pipeline: Any) -> None:
    fs = pipeline["fs"]
    before = Location(URL).read_json("report/report.json", "report")
    build_report(URL, None, ReportConfig(format="json"), workers=1)  # replaces WS/report
    after = Location(URL).read_json("report/report.json", "report")
    assert after["created_utc"] >= before["created_utc"]
    assert after["findings"] == before["findings"] and after["episodes"] == before["episodes"]
    # no staging prefix is left beside it, and nothing but the report is inside
    listing = fs.ls(f"{BUCKET}/lab/ws")
    assert not [p for p in listing if p.endswith(".replacing")], listing
    assert sorted(p.rsplit("/", 1)[-1] for p in fs.find(f"{BUCKET}/lab/ws/report")) == [
        "report.json"
    ]
    # a replacement cut off during its swap leaves a report's files without report.json:
    # still a report, rebuilt by the next run; anything else there is refused
    fs.pipe_file(f"{BUCKET}/lab/cut-off/index.html", b"<html></html>")
    build_report(URL, f"s3://{BUCKET}/lab/cut-off", ReportConfig(format="json"), workers=1)
    assert Location(f"s3://{BUCKET}/lab").exists("cut-off/report.json")
    fs.pipe_file(f"{BUCKET}/lab/notes/todo.txt", b"mine")
    with pytest.raises(ConfigError, match="not a maniwav report"):
        build_report(URL, f"s3://{BUCKET}/lab/notes", ReportConfig(format="json"), workers=1)
    # a bucket that does not exist is a one-line error after the work, not a traceback
    with pytest.raises(InputError, match="cannot write"):
        build_report(URL, "s3://no-such-bucket/report", ReportConfig(format="json"), workers=1)


def test_a_forced_augment_on_object_storage_keeps_the_old_run_until_the_new_is_whole(
    pipeline: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    import maniwav_data.augment.offline as offline

    loc, fs = Location(URL), pipeline["fs"]
    old = loc.read_json("augment/augment.json", "augmentation")
    old_audio = {(v.episode_id, v.copy_index): v.load_mixed() for v in read_augmented(URL)}
    noise = pipeline["root"] / "noise"
    config = AugmentConfig(
        esc50=noise / "esc50", robot_noise=noise / "robot", copies=1, seed=8, force=True
    )

    def fail(task: Any) -> Any:
        raise WorkspaceError("disk full (injected)")

    with monkeypatch.context() as mp:
        mp.setattr(offline, "augment_episode", fail)
        with pytest.raises(WorkspaceError, match="every episode failed"):
            augment_workspace(URL, config, workers=1)
    assert loc.read_json("augment/augment.json", "augmentation") == old
    for v in read_augmented(URL):  # the old variants are all still there
        np.testing.assert_array_equal(v.load_mixed(), old_audio[(v.episode_id, v.copy_index)])

    augment_workspace(URL, config, workers=1)
    new = loc.read_json("augment/augment.json", "augmentation")
    assert new["config"]["seed"] == 8 and old["config"]["seed"] == 7
    changed = [
        not np.array_equal(v.load_mixed(), old_audio[(v.episode_id, v.copy_index)])
        for v in read_augmented(URL)
    ]
    assert changed and all(changed)
    assert not [p for p in fs.ls(f"{BUCKET}/lab/ws") if p.endswith(".replacing")]


def _error(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    from maniwav_cli.app import main

    capsys.readouterr()
    code = main(args)
    return code, capsys.readouterr().err.strip()


def test_paths_given_on_object_storage_are_read_from_it_or_refused_in_one_line(
    pipeline: Any, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    fs = pipeline["fs"]
    # a bucket is not a file name: refused, nothing written locally
    code, err = _error(["report", URL, "-o", f"s3://{BUCKET}", "-f", "json", "-q"], capsys)
    assert code != 0 and err.count("\n") == 0 and "name a key under the bucket" in err, err
    assert list(pipeline["cwd"].iterdir()) == []
    # a prefix that is not a workspace is not ingested as one (as a local folder is not)
    code, err = _error(["calibrate-latency", f"s3://{BUCKET}/lab"], capsys)
    assert code != 0 and "neither a workspace nor a recording" in err and "\n" not in err, err
    # noise folders are read from this machine: a URL is a clear error, not a folded path
    code, err = _error(["augment", URL, "--esc50", f"s3://{BUCKET}/esc50", "--force"], capsys)
    assert code != 0 and "--esc50 takes a local folder, not a URL" in err, err
    assert Location(URL).exists("augment/augment.json")  # the earlier run is untouched

    # split --by csv with the CSV on the bucket equals the same CSV read locally (this
    # re-splits the remote workspace: keep this test last in the module)
    ws = Workspace.open(URL)
    demo = next(r for r in ws.recordings() if r.role == "demo")
    csv = f"recording,start_frame,stop_frame\n{demo.recording_id},10,90\n"
    fs.pipe_file(f"{BUCKET}/lab/cut.csv", csv.encode())
    (tmp_path / "cut.csv").write_text(csv)
    local_copy = tmp_path / "ws"
    import shutil

    shutil.copytree(pipeline["local"], local_copy)
    split_workspace_local = split_workspace(
        local_copy, "csv", config=_csv_options(tmp_path / "cut.csv")
    )
    _cli(["split", URL, "--by", "csv", "--csv", f"s3://{BUCKET}/lab/cut.csv"])
    assert Workspace.open(URL).episodes() == list(split_workspace_local.episodes)
    assert [(e.start_frame, e.stop_frame) for e in Workspace.open(URL).episodes()] == [(10, 90)]

    # an MCAP export names the calibration it used, read from the bucket
    out = tmp_path / "mcap"
    export_workspace(URL, "mcap", out, config=ExportConfig(mcap=McapConfig(image_height=48)))
    from mcap.reader import make_reader

    (first,) = sorted(out.glob("*.mcap"))[:1]
    with first.open("rb") as fh:
        meta = {m.name: m.metadata for m in make_reader(fh).iter_metadata()}
    got = json.loads(meta["maniwav.calibration"]["calibration_json"])
    assert got == Location(URL).read_json("calibration.json", "calibration")
    assert meta["maniwav.calibration"]["source"] == f"{URL}/calibration.json"


def _csv_options(path: Path) -> Any:
    from maniwav_data.split import SplitConfig

    return SplitConfig(csv_path=path)
