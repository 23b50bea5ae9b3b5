"""``maniwav report`` end to end: generated recordings with injected defects, the real
GoPro fixtures, the CLI, and the HTML rendered in headless Chromium.

One workspace of generated recordings (320x240, 3 s, 59.94 fps, two taps each) is built
per module: one clean recording and one per defect. Each defect must be flagged on exactly
the recording that has it, and nothing at all may fire on the clean one.
"""

from __future__ import annotations

import dataclasses
import html
import json
import pickle
import re
import shutil
import subprocess
import tempfile
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any
from urllib.parse import unquote

import matplotlib.image
import numpy as np
import pytest

from maniwav_data import Workspace, ingest
from maniwav_data.errors import ConfigError, WorkspaceError
from maniwav_data.execution.executor import LocalExecutor, Task
from maniwav_data.report import ReportConfig, build_report
from maniwav_data.store.episodes import Episode, write_episodes
from maniwav_data.store.schema import read_json
from maniwav_data.synth import RecordingSpec, Tap, write_recording

CHROMIUM = Path("/usr/bin/chromium")
TAPS = (Tap(0.8, 0.5), Tap(2.0, 0.6))
# recording name -> (spec options, the one check its defect must fire)
CASES: dict[str, tuple[dict, str | None]] = {
    "clean": ({}, None),
    "clipping": ({"defects": frozenset({"clipping"})}, "audio_clipping"),
    "silent": ({"defects": frozenset({"silent_contact"})}, "dead_contact_mic"),
    "swapped": ({"defects": frozenset({"swapped_channels"})}, "swapped_channels"),
    "dropped": ({"defects": frozenset({"dropped_frames"})}, "dropped_frames"),
    "offset": ({"audio_offset_s": 0.2}, "audio_start_offset"),
}
CALIBRATION = {
    "format_version": 1,
    "kind": "maniwav-calibration",
    "audio_video_offset_s": 0.06,
    "image_latency_s": 0.17,
    "audio_latency_s": 0.23,
}


def _episode(ws: Workspace, rec_id: str, index: int, k: int, t0: float, t1: float) -> Episode:
    """An episode of the frames in ``[t0, t1)`` s, its audio range as split computes it."""
    times = ws.frame_times_s(rec_id)
    rec = ws.recording(rec_id)
    start, stop = int(np.searchsorted(times, t0)), int(np.searchsorted(times, t1))
    start_s = float(times[start])
    end_s = float(times[stop - 1] + 1 / rec.frame_rate)
    a0, a1 = ws.sample_index(rec_id, np.array([start_s, end_s]))
    return Episode(
        f"{rec_id}-e{k:03d}", index, rec_id, start_s, end_s, start, stop, int(a0), int(a1), "file"
    )


@pytest.fixture(scope="module")
def synth_ws(tmp_path_factory: pytest.TempPathFactory, fixtures_dir: Path) -> Path:
    """Workspace with one recording per case, episodes, a calibration and augmentation."""
    root = tmp_path_factory.mktemp("report")
    src = root / "src"
    src.mkdir()
    numbers = {}
    for seed, (name, (options, _)) in enumerate(CASES.items(), start=1):
        spec = RecordingSpec(duration_s=3.0, taps=TAPS, seed=seed, **options)
        numbers[f"src-{name}"] = write_recording(src / f"{name}.mp4", spec).frame_numbers
    np.savez(root / "frame_numbers.npz", **numbers)  # the barcode value of every frame
    whole = (src / "clean.mp4").read_bytes()
    (src / "truncated.mp4").write_bytes(whole[: len(whole) // 3])  # fails to ingest
    ws_root = root / "ws"
    summary = ingest([src], ws_root, workers=1)
    assert [rec_id for rec_id, _ in summary.failed] == ["src-truncated"]
    ws = Workspace.open(ws_root)
    episodes = []
    for rec in ws.recordings():
        if rec.recording_id == "src-dropped":
            # a split that left a too-short episode (around the first tap) and the rest
            episodes.append(_episode(ws, rec.recording_id, len(episodes), 0, 0.5, 1.2))
            episodes.append(_episode(ws, rec.recording_id, len(episodes), 1, 1.2, 3.0))
        else:
            episodes.append(_episode(ws, rec.recording_id, len(episodes), 0, 0.0, 3.0))
    write_episodes(ws.location, episodes)
    (ws_root / "calibration.json").write_text(json.dumps(CALIBRATION))
    plot = np.zeros((60, 120, 3), np.uint8)
    plot[:, :60] = (200, 40, 40)
    matplotlib.image.imsave(ws_root / "calibration.png", plot)
    from maniwav_data.augment import AugmentConfig, augment_workspace

    augment_workspace(
        ws_root,
        AugmentConfig(
            esc50=fixtures_dir / "noise" / "esc50-mini",
            copies=2,
            episodes=("src-clean-e000",),
            cache_dir=root / "noise-cache",
        ),
        workers=1,
    )
    return ws_root


@pytest.fixture(scope="module")
def synth_report(synth_ws: Path) -> Path:
    summary = build_report(synth_ws, None, ReportConfig(episodes_per_page=3), workers=1)
    assert summary.html_path == synth_ws / "report" / "index.html"
    assert summary.episode_audio_s == pytest.approx(3.0 * 6 - 0.5, abs=0.1)
    return summary.out_dir


def _doc(report_dir: Path) -> dict:
    return read_json(report_dir / "report.json", "report")


def test_each_defect_flagged_on_exactly_its_recording(synth_report: Path) -> None:
    doc = _doc(synth_report)
    by_check: dict[str, set[str]] = {}
    for f in doc["findings"]:
        by_check.setdefault(f["check"], set()).add(f["episode_id"] or f["recording_id"])
    for name, (_, check) in CASES.items():
        if check is not None:
            assert by_check.pop(check) == {f"src-{name}"}, check
    # the file that failed to ingest, the split's short episode, and nothing else anywhere
    assert by_check.pop("ingest_failed") == {"src-truncated"}
    assert by_check.pop("short_episode") == {"src-dropped-e000"}
    assert by_check == {}
    clean = [f for f in doc["findings"] if f["recording_id"] == "src-clean"]
    assert clean == []
    assert doc["counts"] == {"info": 0, "warning": 5, "error": 2}
    table = {c["check"]: c for c in doc["checks"]}
    assert table["dead_contact_mic"]["recordings"] == ["src-silent"]
    assert table["audio_clipping"]["threshold"] == pytest.approx(2e-5)


def test_measurements_state_what_the_generator_wrote(synth_report: Path) -> None:
    doc = _doc(synth_report)
    d = doc["dataset"]
    assert (d["recordings_ok"], d["recordings_failed"], d["episodes"]) == (6, 1, 7)
    assert d["episodes_source"] == "episodes.parquet"
    # the rate the camera ran at, also for the file with gaps
    assert d["frame_rates"] == {"60000/1001": 6}
    assert d["sample_rates_hz"] == {"48000": 6}
    assert d["cameras"] == [
        {
            "model": "HERO9 Black",
            "serial": "C3441325134679",
            "firmware": "HD9.01.01.72.00",
            "recordings": 6,
        }
    ]
    recs = {r["recording_id"]: r for r in doc["recordings"]}
    assert recs["src-offset"]["stats"]["audio_start_s"] == pytest.approx(0.2, abs=1e-6)
    assert recs["src-dropped"]["stats"]["frames"]["dropped_frames"] == 4
    assert recs["src-dropped"]["stats"]["frames"]["typical_rate"] == "60000/1001"
    assert recs.pop("src-truncated")["status"] == "failed"
    for r in recs.values():
        rates = {i["fourcc"]: i["rate_hz"] for i in r["stats"]["imu"]}
        assert rates == {
            "ACCL": pytest.approx(199.8, abs=0.1),
            "GYRO": pytest.approx(199.8, abs=0.1),
        }
    eps = {e["episode_id"]: e for e in doc["episodes"]}
    # onsets are on the episode's video clock: the taps touch at 0.8 s and 2.0 s
    for name in ("clean", "clipping", "swapped", "offset"):
        onsets = np.array(eps[f"src-{name}-e000"]["onsets_s"])
        for tap in TAPS:
            assert np.min(np.abs(onsets - tap.contact_time_s)) <= 0.015, (name, onsets)
    assert eps["src-silent-e000"]["onsets_s"] == []
    assert eps["src-dropped-e000"]["duration_s"] == pytest.approx(0.7, abs=0.02)


def test_calibration_and_augmentation_are_shown(synth_report: Path) -> None:
    doc = _doc(synth_report)
    cal = doc["calibration"]
    assert cal["audio_video_offset_s"] == 0.06 and cal["plot"] == "calibration.png"
    assert (synth_report / "calibration.png").read_bytes() == (
        synth_report.parent / "calibration.png"
    ).read_bytes()
    index = (synth_report / "index.html").read_text()
    assert "+60.0 ms" in index and 'src="calibration.png"' in index
    aug = doc["augmentation"]["summary"]
    assert (aug["episodes_augmented"], aug["variants"], aug["copies_per_episode"]) == (1, 2, 2)
    eps = {e["episode_id"]: e for e in doc["episodes"]}
    variants = eps["src-clean-e000"]["variants"]
    assert [v["name"] for v in variants] == ["copy 0", "copy 1"]
    for v in variants:
        assert (synth_report / v["figure"]).is_file() and (synth_report / v["audio"]).is_file()
    assert all(not e["variants"] for k, e in eps.items() if k != "src-clean-e000")


def test_files_are_self_contained_and_linked(synth_report: Path) -> None:
    doc = _doc(synth_report)
    pages = sorted((synth_report / "pages").glob("*.html"))
    assert [p.name for p in pages] == [
        "episodes-001.html",
        "episodes-002.html",
        "episodes-003.html",
    ]
    for page in [synth_report / "index.html", *pages]:
        text = page.read_text()
        assert "http://" not in text and "https://" not in text
        for ref in re.findall(r'(?:src|href)="([^"#?]+)', text):
            if ref == "data:,":
                continue  # the empty favicon, so the browser asks for no file
            target = page.parent / unquote(html.unescape(ref))
            assert target.resolve().is_relative_to(synth_report.resolve()), ref
            assert target.exists(), (page.name, ref)
        # images load lazily, audio only when played
        assert text.count("<img") == text.count('loading="lazy"')
        assert text.count("<audio") == text.count('preload="none"')
    for e in doc["episodes"]:
        files = e["files"]
        height, width, _ = matplotlib.image.imread(synth_report / files["figure"]).shape
        assert (width, height) == (1000, 560)
        strip = matplotlib.image.imread(synth_report / files["thumbnails"])
        assert strip.shape[0] == 120 and strip.shape[1] == 8 * 160 + 7 * 2
        import soundfile as sf

        info = sf.info(str(synth_report / files["audio"]))
        assert info.format == "FLAC" and info.samplerate == 48_000 and info.channels == 1
        assert info.frames == pytest.approx(e["duration_s"] * 48_000, abs=2)


def test_thumbnails_show_the_frames_they_are_labelled_with(synth_report: Path) -> None:
    """Each tile's barcode is the frame the page says it is (keyframes or exact frames)."""
    from maniwav_data.synth import read_frame_index

    numbers = np.load(synth_report.parents[1] / "frame_numbers.npz")
    ws = Workspace.open(synth_report.parent)
    for e in _doc(synth_report)["episodes"]:
        times = ws.frame_times_s(e["recording_id"])
        strip = (
            matplotlib.image.imread(synth_report / e["files"]["thumbnails"])[..., :3] * 255
        ).round()
        tiles = [strip[:, x : x + 160].astype(np.uint8) for x in range(0, strip.shape[1], 162)]
        assert len(tiles) == len(e["thumbnail_times_s"]) == 8
        for tile, t in zip(tiles, e["thumbnail_times_s"], strict=True):
            k = int(np.argmin(np.abs(times - (e["start_s"] + t))))
            assert e["start_s"] + t == pytest.approx(times[k], abs=1e-9)
            assert read_frame_index(tile) == numbers[e["recording_id"]][k], (e["episode_id"], k)
            assert e["start_frame"] <= k < e["stop_frame"]


def test_json_only_and_episode_selection(synth_ws: Path, tmp_path: Path) -> None:
    out = tmp_path / "json"
    summary = build_report(synth_ws, out, ReportConfig(format="json"), workers=1)
    assert summary.html_path is None and sorted(p.name for p in out.iterdir()) == ["report.json"]
    doc = _doc(out)
    assert all(e["files"] is None for e in doc["episodes"])
    assert doc["counts"] == {"info": 0, "warning": 5, "error": 2}  # same checks as HTML
    one = build_report(synth_ws, tmp_path / "one", episodes=["src-offset-e000"], workers=1)
    drawn = [e["episode_id"] for e in _doc(one.out_dir)["episodes"] if e["files"]]
    assert drawn == ["src-offset-e000"]
    with pytest.raises(WorkspaceError, match="no-such"):
        build_report(synth_ws, tmp_path / "bad", episodes=["no-such"], workers=1)


class _PicklingExecutor:
    """Runs each task in this process on a pickled copy of its arguments, as a cluster's
    worker would receive them, and keeps those arguments."""

    name = "pickling"

    def __init__(self) -> None:
        self.args: list[tuple[str, tuple[object, ...]]] = []

    def map_unordered(self, fn: Callable[..., Any], tasks: Sequence[Task]) -> Iterator[Any]:
        for key, args in tasks:
            self.args.append((fn.__name__, args))
            yield from LocalExecutor(1).map_unordered(fn, [(key, pickle.loads(pickle.dumps(args)))])


def _paths(value: object) -> list[Path]:
    """Every Path inside ``value`` (through tuples and dataclasses)."""
    if isinstance(value, Path):
        return [value]
    if isinstance(value, tuple | list):
        return [p for v in value for p in _paths(v)]
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return [p for f in dataclasses.fields(value) for p in _paths(getattr(value, f.name))]
    return []


def test_tasks_travel_pickled_with_absolute_paths(
    synth_ws: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """What a remote executor receives: picklable arguments, absolute paths (its workers
    run in other folders) even for a relative workspace and output, and the same report."""
    from _distributed import assert_same_report

    one = ["src-clean-e000"]  # the episode with augmented copies: their sources travel too
    local = build_report(synth_ws, tmp_path / "local", episodes=one, workers=1)
    monkeypatch.chdir(synth_ws.parent)
    executor = _PicklingExecutor()
    summary = build_report(Path(synth_ws.name), Path("remote"), episodes=one, executor=executor)
    assert summary.out_dir == synth_ws.parent / "remote"
    assert_same_report(local.out_dir, synth_ws.parent / "remote")
    names = [name for name, _ in executor.args]
    assert names.count("recording_stats") == 6 and names.count("episode_task") == 7
    paths = [p for _, args in executor.args for p in _paths(args)]
    assert paths and all(p.is_absolute() for p in paths), [p for p in paths if not p.is_absolute()]
    (drawn,) = [a[0] for n, a in executor.args if n == "episode_task" and a[0].render]
    assert len(drawn.variants) == 2 and drawn.variants[0].source.store.is_absolute()
    shutil.rmtree(synth_ws.parent / "remote")


def test_refuses_to_replace_a_folder_that_is_not_a_report(synth_ws: Path, tmp_path: Path) -> None:
    keep = tmp_path / "notes"
    keep.mkdir()
    (keep / "mine.txt").write_text("do not delete")
    with pytest.raises(ConfigError, match="not a maniwav report"):
        build_report(synth_ws, keep, ReportConfig(format="json"), workers=1)
    assert (keep / "mine.txt").read_text() == "do not delete"
    with pytest.raises(WorkspaceError):
        build_report(tmp_path / "nowhere", None, ReportConfig(format="json"))


def test_a_local_empty_folder_takes_a_report_and_a_page_of_ones_own_does_not(
    synth_ws: Path, tmp_path: Path
) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    build_report(synth_ws, empty, ReportConfig(format="json"), workers=1)
    assert (empty / "report.json").is_file()
    pages = tmp_path / "pages"
    pages.mkdir()
    (pages / "index.html").write_text("<p>mine</p>")
    with pytest.raises(ConfigError, match="not a maniwav report"):
        build_report(synth_ws, pages, ReportConfig(format="json"), workers=1)
    assert (pages / "index.html").read_text() == "<p>mine</p>"
    (tmp_path / "a-file").write_text("x")
    with pytest.raises(ConfigError, match="not a maniwav report"):  # a file is not a folder
        build_report(synth_ws, tmp_path / "a-file", ReportConfig(format="json"), workers=1)


def test_cli_fail_on_and_json_output(
    synth_ws: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from maniwav_cli.app import main

    out = tmp_path / "cli"
    rc = main(
        ["report", str(synth_ws), "-o", str(out), "--format", "json", "-q", "--fail-on", "error"]
    )
    captured = capsys.readouterr()
    assert rc == 7
    assert "dead_contact_mic" in captured.err and "ERROR:" in captured.err
    printed = json.loads(captured.out)
    assert printed == json.loads((out / "report.json").read_text())
    assert main(["report", str(synth_ws), "-o", str(out), "-f", "json", "-q"]) == 0
    capsys.readouterr()


# ---- real fixtures --------------------------------------------------------------------


@pytest.fixture(scope="module")
def fixture_report(tmp_path_factory: pytest.TempPathFactory, gopro_dir: Path) -> Path:
    ws_root = tmp_path_factory.mktemp("fixtures") / "ws"
    ingest([gopro_dir], ws_root, workers=1)
    return build_report(ws_root, workers=1).out_dir


def test_real_fixtures_report_states_their_facts(fixture_report: Path) -> None:
    doc = _doc(fixture_report)
    d = doc["dataset"]
    assert d["episodes_source"] == "recordings" and d["episodes"] == 2  # no split yet
    assert d["frame_rates"] == {"30000/1001": 2}
    assert {(c["model"], c["firmware"]) for c in d["cameras"]} == {
        ("HERO7 Black", "HD7.01.01.70.00"),
        ("GoPro Max", "H19.03.01.30.00"),
    }
    assert d["imu_streams"] == {"ACCL": 2, "GYRO": 2}
    hits = {(f["check"], f["recording_id"]) for f in doc["findings"]}
    # true of these clips: 29.97 fps camera footage whose two channels are one stereo mic
    for rec in ("gopro-hero7", "gopro-max-heromode"):
        assert ("video_rate", rec) in hits and ("identical_channels", rec) in hits
    assert doc["counts"]["error"] == 0
    recs = {r["recording_id"]: r for r in doc["recordings"]}
    hero7 = recs["gopro-hero7"]["stats"]
    assert hero7["frames"]["dropped_frames"] == 0 and hero7["channels"][0]["clipped_fraction"] == 0
    assert {i["fourcc"]: round(i["rate_hz"]) for i in hero7["imu"]} == {"ACCL": 199, "GYRO": 199}
    assert abs(hero7["audio_duration_s"] - hero7["video_duration_s"]) < 0.05
    # onset times without float noise: never negative by an epsilon, whole microseconds
    onsets = [o for e in doc["episodes"] for o in e["onsets_s"]]
    assert len(onsets) >= 10
    assert all(o >= 0 and o == round(o, 6) for o in onsets), onsets


def test_episode_times_are_rounded_and_never_negative() -> None:
    from maniwav_data.report.episode import episode_time_s

    assert episode_time_s(0.3 - (0.1 + 0.2)) == 0.0  # -5.6e-17: the first window
    assert episode_time_s(-2.220446049250313e-16) == 0.0
    assert episode_time_s(4.3500000000000005) == 4.35
    assert episode_time_s(0.9099916666666666) == 0.909992


# ---- headless Chromium ----------------------------------------------------------------


def _chromium(url: str, out_dir: Path, *extra: str) -> tuple[str, str]:
    """Load ``url`` in headless Chromium; ``(dumped DOM or '', stderr)``."""
    profile = tempfile.mkdtemp(dir=out_dir)
    cmd = [
        str(CHROMIUM), "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
        "--no-first-run", "--disable-background-networking", "--disable-component-update",
        "--disable-sync", f"--user-data-dir={profile}", "--enable-logging=stderr", "--v=0",
        "--virtual-time-budget=10000", *extra, url,
    ]  # fmt: skip
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False)
    return done.stdout, done.stderr


def _page_state(report_dir: Path, page: str, tmp: Path) -> dict[str, str]:
    dom, log = _chromium(f"{(report_dir / page).as_uri()}?check-images", tmp, "--dump-dom")
    consoles = [line for line in log.splitlines() if ":CONSOLE" in line]
    assert consoles == [], consoles  # the pages log nothing; anything logged is an error
    root = re.search(r"<html[^>]*>", dom)
    assert root, dom[:500]
    return dict(re.findall(r'data-([a-z-]+)="([^"]*)"', root.group(0)))


needs_chromium = pytest.mark.skipif(
    not CHROMIUM.exists(), reason=f"{CHROMIUM} not installed (apt-get install -y chromium)"
)


@needs_chromium
def test_pages_render_in_chromium_with_all_images(
    synth_report: Path, fixture_report: Path, tmp_path: Path
) -> None:
    for report, page in [
        (synth_report, "index.html"),
        (synth_report, "pages/episodes-001.html"),
        (synth_report, "pages/episodes-003.html"),
        (fixture_report, "pages/episodes-001.html"),
    ]:
        state = _page_state(report, page, tmp_path)
        assert state["errors"] == "0", state
        assert state["images-loaded"] == "ok", state
        assert int(state["images-total"]) >= (1 if page == "index.html" else 2)
    shot = tmp_path / "page1.png"
    _chromium(
        (synth_report / "pages/episodes-001.html").as_uri(),
        tmp_path,
        f"--screenshot={shot}",
        "--window-size=1200,1800",
        "--hide-scrollbars",
    )
    pixels = matplotlib.image.imread(shot)
    assert pixels.shape[:2] == (1800, 1200)
    assert pixels[..., :3].std() > 0.1  # figures drawn, not a blank page


@needs_chromium
def test_chromium_check_catches_a_missing_image(synth_report: Path, tmp_path: Path) -> None:
    """The negative control: the same check fails when a figure is gone."""
    broken = tmp_path / "broken"
    shutil.copytree(synth_report, broken)
    doc = _doc(broken)
    (broken / doc["episodes"][0]["files"]["figure"]).unlink()
    state = _page_state(broken, "pages/episodes-001.html", tmp_path)
    assert state["images-loaded"] == "failed"
    assert state["errors"] == "1" and "overview.png" in state["error-list"]
