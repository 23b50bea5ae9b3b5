"""The report's HTML: every data value escaped, and hundreds of episodes paginated.

Built on the real HERO7 fixture, split by hand into episodes whose ids and task labels
carry markup.
"""

from __future__ import annotations

import copy
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from maniwav_data import Workspace, ingest
from maniwav_data.report import ReportConfig, build_report
from maniwav_data.report.html import EPISODES_PER_PAGE, esc, page_name, write_html
from maniwav_data.store.episodes import Episode, write_episodes
from maniwav_data.store.schema import read_json, validate

NASTY = 'e<script>alert("x")</script>&\'1'


@pytest.fixture(scope="module")
def hero7_report(tmp_path_factory: pytest.TempPathFactory, gopro_dir: Path) -> Path:
    ws_root = tmp_path_factory.mktemp("html") / "ws"
    ingest([gopro_dir / "hero7.mp4"], ws_root, workers=1)
    ws = Workspace.open(ws_root)
    rec = ws.recordings()[0]
    times = ws.frame_times_s(rec.recording_id)
    episodes = []
    for k, (ep_id, a, b) in enumerate([(NASTY, 0, 120), ("plain", 120, 352)]):
        end_s = float(times[b - 1] + 1 / rec.frame_rate)
        s0, s1 = ws.sample_index(rec.recording_id, np.array([times[a], end_s]))
        episodes.append(
            Episode(ep_id, k, rec.recording_id, float(times[a]), end_s, a, b, int(s0), int(s1), "file", task="<b>pick</b>")
        )  # fmt: skip
    write_episodes(ws.location, episodes)
    return build_report(ws_root, None, ReportConfig(thumbnails=3), workers=1).out_dir


def test_markup_in_data_is_escaped(hero7_report: Path) -> None:
    page = (hero7_report / "pages" / page_name(1)).read_text()
    index = (hero7_report / "index.html").read_text()
    for text in (page, index):
        assert "<script>alert" not in text
        assert text.count("<script>") == 1  # only the page's own check script
        assert esc(NASTY) in text
    assert "task <i>&lt;b&gt;pick&lt;/b&gt;</i>" in page
    doc = read_json(hero7_report / "report.json", "report")
    nasty = next(e for e in doc["episodes"] if e["episode_id"] == NASTY)
    folder = Path(nasty["files"]["figure"]).parent.name
    assert re.fullmatch(r"[A-Za-z0-9._-]+", folder), folder  # file names never carry the id raw
    assert (hero7_report / nasty["files"]["audio"]).is_file()
    # thumbnails come from inside each episode
    for e in doc["episodes"]:
        assert len(e["thumbnail_times_s"]) == 3
        assert all(0 <= t < e["duration_s"] for t in e["thumbnail_times_s"])


def test_hundreds_of_episodes_are_paginated(hero7_report: Path, tmp_path: Path) -> None:
    """300 episodes: 15 pages of 20, an index of plain rows, every link resolving."""
    out = tmp_path / "big"
    shutil.copytree(hero7_report, out)
    doc = read_json(out / "report.json", "report")
    template = next(e for e in doc["episodes"] if e["episode_id"] == "plain")
    doc["episodes"] = []
    for i in range(300):
        e = copy.deepcopy(template)
        e.update(episode_id=f"gopro-hero7-e{i:03d}", episode_index=i)
        doc["episodes"].append(e)
    validate(doc, "report")
    write_html(out, doc)
    pages = sorted((out / "pages").glob("episodes-*.html"))
    assert len(pages) == 300 // EPISODES_PER_PAGE == 15
    index = (out / "index.html").read_text()
    assert index.count("<tr>") >= 300
    # one small spectrogram per episode, loaded only when scrolled to
    listing = index.split("<h2>Episodes</h2>")[1].split("<h2>")[0]
    assert listing.count("<img") == listing.count('loading="lazy"') == 300
    assert listing.count("spectrogram.png") == 300
    assert len(index.encode()) < 400_000
    for page in pages:
        text = page.read_text()
        assert text.count('<section class="card"') == EPISODES_PER_PAGE
        assert text.count("<img") == text.count('loading="lazy"') == 2 * EPISODES_PER_PAGE
    last = pages[-1].read_text()
    assert 'href="../index.html"' in last and f'href="{page_name(1)}"' in last
    assert f"pages/{page_name(15)}#gopro-hero7-e299" in index


def test_recordings_without_a_camera_are_listed_as_what_they_are(
    hero7_report: Path, tmp_path: Path
) -> None:
    """A file that names no camera (a generated or converted clip) is not a camera row
    with a blank model and serial."""
    out = tmp_path / "nocam"
    shutil.copytree(hero7_report, out)
    doc = read_json(out / "report.json", "report")
    assert doc["dataset"]["cameras"][0]["model"] == "HERO7 Black"  # the real fixture
    (rec,) = doc["recordings"]
    rec["camera"] = {"model": None, "serial": None, "firmware": None}
    doc["dataset"]["cameras"] = [{"model": None, "serial": None, "firmware": None, "recordings": 1}]
    write_html(out, doc)
    index = (out / "index.html").read_text()
    cameras = index.split("<h2>Cameras</h2>")[1].split("<h2>")[0]
    assert "<table>" not in cameras and "None" not in cameras
    assert "1 recording does not come from a camera" in cameras and rec["recording_id"] in cameras
    # a camera that records its firmware only is a camera, with what it did not record said
    doc["dataset"]["cameras"][0]["firmware"] = "HD6.01.01.51.00"
    rec["camera"]["firmware"] = "HD6.01.01.51.00"
    write_html(out, doc)
    cameras = (out / "index.html").read_text().split("<h2>Cameras</h2>")[1].split("<h2>")[0]
    assert "model not recorded" in cameras and "serial not recorded" in cameras
    assert "HD6.01.01.51.00" in cameras and "not come from a camera" not in cameras


def test_values_read_in_human_units() -> None:
    from maniwav_data.report.words import check_label, duration, field_label, quantity

    assert quantity(48000.0, "Hz") == "48 kHz" and quantity(150.0, "Hz") == "150 Hz"
    assert quantity(2e-05, "fraction") == "0.002 %" and quantity(0.005, "fraction") == "0.5 %"
    assert quantity(0.05, "s") == "50 ms" and quantity(1.0, "s") == "1.0 s"
    assert quantity(0.02, "full scale") == "2 % of full scale"
    assert quantity(0.006177, "ms") == "0.0062 ms" and quantity(1.25, "ms") == "1.2 ms"
    assert quantity(-70.0, "dBFS") == "-70 dBFS" and quantity(1, "frames") == "1 frame"
    assert duration(0.013 * 3600) == "46.8 s" and duration(900) == "15.0 min"
    assert duration(5 * 3600) == "5.00 h"
    assert field_label("mix.p_background") == (
        "background noise probability per window",
        "probability",
    )
    assert field_label("mix.new_gain_db") == ("new gain", "dB")  # unknown keys in words too
    assert check_label("av_duration_mismatch") == "audio/video duration mismatch"
