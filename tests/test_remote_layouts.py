"""Session layouts under a URL: discovery, ingest and ``split --by umi-plan`` of a tree on
the local S3 server equal those of the same tree in a local folder.

The tree is uploaded as ``aws s3 sync`` uploads it (links followed, so UMI's
``raw_videos/`` links become second copies of ``demos/*/raw_video.mp4``), and every
comparison is against the local folder's result with paths made relative to the tree.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from _distributed import s3_server, upload_tree

from maniwav_data import Workspace, ingest
from maniwav_data.errors import InputError
from maniwav_data.ingestion.discover import Discovery, discover
from maniwav_data.split import SplitConfig, split_workspace
from maniwav_data.synth import (
    RecordingSpec,
    write_chaptered_recording,
    write_gopro_sd_card,
    write_umi_session,
)

pytest.importorskip("s3fs")
pytest.importorskip("moto.server")


@pytest.fixture(scope="module")
def s3() -> Any:
    import fsspec

    with s3_server():
        fs = fsspec.filesystem("s3")
        fs.mkdir("layouts")
        yield fs


def _rel(location: Path | str, base: str) -> str:
    text = str(location)
    assert text.startswith(base), (text, base)
    return text[len(base) :]


def _relative(d: Discovery, base: str) -> dict[str, list[tuple[Any, ...]]]:
    return {
        "sessions": [(s.session_id, _rel(s.root, base), s.layout) for s in d.sessions],
        "recordings": [
            (r.recording_id, r.session_id, r.role, tuple(_rel(c, base) for c in r.chapters))
            for r in d.recordings
        ],
    }


# ------------------------------------------------------------------ discovery (no media)


def _write(base: Path, rel: str, size: int = 64) -> None:
    path = base / rel
    path.parent.mkdir(parents=True, exist_ok=True)
    # distinct content per file: only UMI's raw_videos/ copies of demos/ are one recording
    path.write_bytes(rel.encode().ljust(size, b"."))


def _fake_tree(base: Path) -> None:
    """Empty-ish files named as the layouts discovery knows (discovery opens no file)."""
    # a raw UMI session whose mapping video is not named: the largest in raw_videos/
    _write(base, "raw/raw_videos/GX010001.MP4", 900)
    _write(base, "raw/raw_videos/GX010002.MP4", 300)
    _write(base, "raw/raw_videos/gripper_calibration/GX010003.MP4")
    _write(base, "raw/raw_videos/.GX010009.MP4", 5000)  # hidden: never a recording
    # a folder of sessions: a processed UMI session with UMI's links, a raw one with a
    # chaptered demo, a top-level link to another session, another folder, a stray video
    for folder, name in [
        ("mapping", "mapping.mp4"),
        ("gripper_calibration_C1_2024.03.14_11.13.37.727350", "GX010002.MP4"),
        ("demo_C1_2024.03.14_11.13.45.735350", "GX010003.MP4"),
    ]:
        _write(base, f"sessions/p/demos/{folder}/raw_video.mp4")
        link = base / "sessions/p/raw_videos" / name
        link.parent.mkdir(parents=True, exist_ok=True)
        link.symlink_to(Path("../demos") / folder / "raw_video.mp4")
    _write(base, "sessions/p/raw_videos/GX010005.MP4")  # not processed yet
    _write(base, "sessions/q/raw_videos/mapping.mp4")
    _write(base, "sessions/q/raw_videos/GX010007.MP4")
    _write(base, "sessions/q/raw_videos/GX020007.MP4")
    _write(base, "sessions/stray.mp4")
    _write(base, "sessions/extra/clip.MOV")
    _write(base, "sessions/extra/notes.txt")
    (base / "sessions/linked").symlink_to(base / "raw")
    # a GoPro SD card: chapters, HERO5-era names, proxies, thumbnails, macOS '._' files
    for name in [
        "GX010001.MP4",
        "GX020001.MP4",
        "GX030001.MP4",
        "GX010002.MP4",
        "GL010002.LRV",
        "GX010002.THM",
        "._GX010002.MP4",
        "GOPR0003.MP4",
        "GP010003.MP4",
    ]:
        _write(base, f"sd/DCIM/100GOPRO/{name}")
    _write(base, "sd/DCIM/101GOPRO/GX010005.MP4")
    _write(base, "sd/MISC/x.mp4")


CASES = [
    ["raw"],
    ["sessions"],
    ["sessions/p"],
    ["sessions/p", "sessions"],
    ["sd"],
    ["sd/DCIM/100GOPRO"],
    ["sd/DCIM/100GOPRO/GX020001.MP4", "sd"],
    # files given one by one (a glob): one session, the chapters joined
    [f"sd/DCIM/100GOPRO/GX0{k}0001.MP4" for k in (1, 2, 3)],
]


def test_discovery_of_a_prefix_equals_discovery_of_the_folder(s3: Any, tmp_path: Path) -> None:
    local = tmp_path / "fake"
    _fake_tree(local)
    upload_tree(s3, local, "layouts/fake")
    base, url = str(local.resolve()), "s3://layouts/fake"
    seen_layouts, seen_roles, chaptered = set(), set(), 0
    for case in CASES:
        here = discover([local / c for c in case])
        there = discover([f"{url}/{c}" for c in case])
        assert _relative(there, url) == _relative(here, base), case
        assert not here.errors and not there.errors
        seen_layouts |= {s.layout for s in there.sessions}
        seen_roles |= {r.role for r in there.recordings}
        chaptered += sum(len(r.chapters) > 1 for r in there.recordings)
        assert all(
            not str(c).rsplit("/", 1)[-1].startswith(".")
            for r in there.recordings
            for c in r.chapters
        )
    # the cases exercised every layout, role and chapter grouping
    assert seen_layouts == {"umi", "gopro_sd", "plain"}
    assert seen_roles == {"demo", "mapping", "gripper_calibration", "unknown"}
    assert chaptered >= 3
    sessions = discover([f"{url}/sessions"])
    # processed videos are preferred to their raw_videos copies; the largest raw video of
    # a session without a named one is its mapping
    roles = {r.recording_id: (r.role, _rel(r.chapters[0], url)) for r in sessions.recordings}
    assert roles["p-demo_C1_2024.03.14_11.13.45.735350"] == (
        "demo",
        "/sessions/p/demos/demo_C1_2024.03.14_11.13.45.735350/raw_video.mp4",
    )
    assert not any(c.endswith("raw_videos/GX010003.MP4") for _, c in roles.values())
    assert roles["linked-GX010001"] == ("mapping", "/sessions/linked/raw_videos/GX010001.MP4")


def test_a_missing_prefix_is_an_input_error(s3: Any) -> None:
    with pytest.raises(InputError, match="no such object or prefix"):
        discover(["s3://layouts/nothing-here"])


# ------------------------------------------------------------- ingest and split (media)


@pytest.fixture(scope="module")
def generated(s3: Any, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """Two UMI sessions (processed with a plan; processed without, so trajectories) and an
    SD card with proxies, a chaptered capture and a hidden file, ingested from a local
    folder and from its upload."""
    local = tmp_path_factory.mktemp("layouts") / "tree"
    spec = RecordingSpec(duration_s=1.0)
    write_umi_session(local / "sessions" / "a", n_demos=2, spec=spec, processed=True)
    write_umi_session(  # content of its own: the same bytes would be a's recordings again
        local / "sessions" / "b",
        n_demos=1,
        spec=RecordingSpec(duration_s=1.0, seed=7),
        processed=True,
        with_plan=False,
    )
    card = local / "sd"
    write_gopro_sd_card(card, [RecordingSpec(duration_s=0.5, seed=1)])
    write_chaptered_recording(
        card / "DCIM" / "100GOPRO", RecordingSpec(duration_s=1.0, seed=3), n_chapters=2
    )
    (card / "DCIM" / "100GOPRO" / "._GX010001.MP4").write_bytes(b"\0\5\26\7 AppleDouble")
    upload_tree(s3, local, "layouts/tree")
    url = "s3://layouts/tree"
    out = local.parent
    here = ingest([local / "sessions", local / "sd"], out / "ws-local", workers=1)
    there = ingest([f"{url}/sessions", f"{url}/sd"], out / "ws-url", workers=1)
    assert not here.failed and not there.failed
    return {"local": local, "url": url, "ws_local": out / "ws-local", "ws_url": out / "ws-url"}


def _comparable(manifest: dict[str, Any], base: str) -> dict[str, Any]:
    """Sessions and recordings with paths relative to the tree; what differs by design
    left out (timings; an object's mtime and fingerprint, which hashes its ETag)."""
    recordings = []
    for r in manifest["recordings"]:
        r = {k: v for k, v in r.items() if k != "probe_seconds"}
        r["sources"] = [
            {"path": _rel(s["path"], base), "size_bytes": s["size_bytes"]} for s in r["sources"]
        ]
        recordings.append(r)
    sessions = [{**s, "root": _rel(s["root"], base)} for s in manifest["sessions"]]
    return {"sessions": sessions, "recordings": recordings, "errors": manifest["errors"]}


def test_ingest_from_a_url_equals_the_local_ingest(generated: dict[str, Any]) -> None:
    here = Workspace.open(generated["ws_local"]).manifest
    there = Workspace.open(generated["ws_url"]).manifest
    assert _comparable(there, generated["url"]) == _comparable(
        here, str(generated["local"].resolve())
    )
    layouts = {s["session_id"]: s["layout"] for s in there["sessions"]}
    assert layouts == {"a": "umi", "b": "umi", "sd": "gopro_sd"}
    roles = [r["role"] for r in there["recordings"] if r["session_id"] == "a"]
    assert sorted(roles) == ["demo", "demo", "gripper_calibration", "mapping"]
    chapters = {r["recording_id"]: len(r["sources"]) for r in there["recordings"]}
    assert chapters["sd-GX0042"] == 2 and len(chapters) == 4 + 3 + 2
    for r in there["recordings"]:
        assert all(s["path"].startswith("s3://layouts/tree/") for s in r["sources"])
        if r["session_id"] != "sd":  # processed sessions: the demos/ videos, not raw_videos/
            assert all(s["path"].endswith("/raw_video.mp4") for s in r["sources"])


def _same_split(a: Path, b: Path) -> list[Any]:
    episodes = Workspace.open(a).episodes()
    assert episodes == Workspace.open(b).episodes() and episodes
    pa, pb = Workspace.open(a).poses(), Workspace.open(b).poses()
    assert sorted(pa) == sorted(pb) == sorted(e.episode_id for e in episodes)
    for key in pa:
        for field in ("frame_index", "time_s", "pose", "gripper_width_m", "demo_start_pose"):
            np.testing.assert_array_equal(getattr(pa[key], field), getattr(pb[key], field))
    return episodes


def test_umi_plan_split_reads_the_plan_from_storage(generated: dict[str, Any]) -> None:
    from maniwav_cli.app import _register, app
    from typer.testing import CliRunner

    _register()
    for ws in (generated["ws_local"], generated["ws_url"]):
        result = CliRunner().invoke(app, ["split", str(ws), "--by", "umi-plan"])
        assert result.exit_code == 0, result.output
    episodes = _same_split(generated["ws_local"], generated["ws_url"])
    # session a's plan: one episode per demo, matched by the demo's URL under demos/
    assert sorted({e.recording_id for e in episodes}) == [
        r.recording_id
        for r in Workspace.open(generated["ws_url"]).recordings()
        if r.session_id == "a" and r.role == "demo"
    ]
    # the same plan named by its URL
    plan = f"{generated['url']}/sessions/a/dataset_plan.pkl"
    summary = split_workspace(generated["ws_url"], "umi-plan", SplitConfig(plan_path=plan))
    assert [e.episode_id for e in summary.episodes] == [e.episode_id for e in episodes]


def test_umi_trajectories_and_tags_are_read_from_storage(generated: dict[str, Any]) -> None:
    for ws in (generated["ws_local"], generated["ws_url"]):
        (demo,) = [
            r.recording_id
            for r in Workspace.open(ws).recordings()
            if r.session_id == "b" and r.role == "demo"
        ]
        summary = split_workspace(ws, "umi-plan", SplitConfig(recordings=(demo,)))
        assert summary.has_poses and summary.episodes
    episodes = _same_split(generated["ws_local"], generated["ws_url"])
    poses = Workspace.open(generated["ws_url"]).poses()[episodes[0].episode_id]
    # widths come from tag_detection.pkl and gripper_range.json, not NaN
    assert np.isfinite(poses.gripper_width_m).all()
