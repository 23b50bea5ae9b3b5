"""The demo's report as a person sees it: rendered in headless Chromium, checked through
the layout the browser computed, and read for the words and units on its index page.

The browser tests need Debian's ``chromium`` (.ci/run installs it) and are skipped
without it. They write screenshots of the index, an episode page and the calibration
plot into ``$MANIWAV_SCREENSHOTS`` when it is set (docs/images/ holds the ones
docs/report.md shows: ``MANIWAV_SCREENSHOTS=docs/images pytest tests/test_report_browser.py``),
else into the test's temporary folder.
"""

from __future__ import annotations

import os
import re
import shutil
from html.parser import HTMLParser
from pathlib import Path
from typing import Any

import pytest
from _browser import Browser, chromium_path

from maniwav_data import ingest
from maniwav_data.demo import run_demo
from maniwav_data.report import ReportConfig, build_report
from maniwav_data.report.figures import SPECTROGRAM_PX
from maniwav_data.split import split_workspace
from maniwav_data.store.schema import read_json

# Every element whose content is wider than its box, or whose box leaves its parent's,
# unless the parent is a scroll container (the episode table scrolls on a narrow window);
# and the page itself wider than the window.
LAYOUT_PROBLEMS = r"""
(() => {
  const out = [];
  const scrolls = (s) => ["auto", "scroll", "hidden"].includes(s.overflowX);
  const name = (el) => el.tagName.toLowerCase() + (el.className ? "." + el.className : "");
  for (const el of document.body.querySelectorAll("*")) {
    const style = getComputedStyle(el);
    if (style.display === "none" || ["SCRIPT", "STYLE", "BR"].includes(el.tagName)) continue;
    const text = (el.textContent || "").trim().slice(0, 60);
    if (!scrolls(style) && el.clientWidth > 0 && el.scrollWidth > el.clientWidth + 1)
      out.push(`${name(el)} "${text}": content ${el.scrollWidth}px wide in ${el.clientWidth}px`);
    const parent = el.parentElement;
    if (!parent || parent === document.body || scrolls(getComputedStyle(parent))) continue;
    const r = el.getBoundingClientRect(), p = parent.getBoundingClientRect();
    if (r.width > 0 && (r.left < p.left - 1 || r.right > p.right + 1))
      out.push(`${name(el)} "${text}": x ${r.left}-${r.right} outside its parent's ${p.left}-${p.right}`);
  }
  const page = document.documentElement.scrollWidth;
  if (page > window.innerWidth + 1) out.push(`page ${page}px wide in a ${window.innerWidth}px window`);
  return out;
})()
"""

# Scroll containers whose content is wider than they are: a table that scrolls sideways.
SCROLLING = r"""
Array.from(document.querySelectorAll(".scroll"))
  .filter((el) => el.scrollWidth > el.clientWidth + 1)
  .map((el) => `${el.scrollWidth}px of content in ${el.clientWidth}px`)
"""

IMAGES = r"""
Array.from(document.images).map((i) => ({
  src: i.getAttribute("src"), cls: i.className, ok: i.complete && i.naturalWidth > 0,
  width: i.getBoundingClientRect().width, height: i.getBoundingClientRect().height,
}))
"""


@pytest.fixture(scope="module")
def demo_report(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The report folder of ``maniwav demo`` (2 demos: 4 recordings, 2 episodes)."""
    root = tmp_path_factory.mktemp("demo") / "demo"
    summary = run_demo(root, workers=1)
    return Path(summary.outputs["report"]).parent


@pytest.fixture(scope="module")
def findings_report(tmp_path_factory: pytest.TempPathFactory, gopro_dir: Path) -> Path:
    """The report of the two real GoPro fixtures, ingested and split: its episodes carry
    findings (a warning and info badges), unlike the demo's."""
    ws = tmp_path_factory.mktemp("gopro") / "ws"
    ingest(sorted(gopro_dir.glob("*.mp4")), ws, workers=1)
    split_workspace(ws)
    return build_report(ws, tmp_path_factory.mktemp("gopro-report") / "report", workers=1).out_dir


@pytest.fixture(scope="module")
def browser() -> Any:
    exe = chromium_path()
    if exe is None:
        pytest.skip("chromium is not installed (.ci/run installs Debian's)")
    with Browser(exe) as b:
        yield b


def _screenshots(tmp_path: Path) -> Path:
    out = Path(os.environ.get("MANIWAV_SCREENSHOTS") or tmp_path)
    out.mkdir(parents=True, exist_ok=True)
    return out


class _Text(HTMLParser):
    """The text a reader sees (no tags, no attribute values)."""

    def __init__(self) -> None:
        super().__init__()
        self.parts: list[str] = []

    def handle_data(self, data: str) -> None:
        self.parts.append(data)


def _visible_text(path: Path) -> str:
    body = path.read_text().split("<body>", 1)[1]
    parser = _Text()
    parser.feed(re.sub(r'<code class="key">.*?</code>', "", body))
    return " ".join(" ".join(parser.parts).split())


def test_the_index_reads_in_words_and_human_units(demo_report: Path) -> None:
    text = _visible_text(demo_report / "index.html")
    # thresholds, durations and summaries as a person writes them
    for shown in ("48 kHz", "0.002 %", "50 ms", "0.5 %", "2 % of full scale", "59.94 fps"):
        assert shown in text, shown
    assert "26.0 s recorded" in text and "in episodes" in text
    assert "spread of the taps (median |deviation|) 0.0" in text  # calibration in ms
    assert "background noise probability per window 50 %" in text
    assert "audio channel 0 (contact)" in text
    # and not as raw keys or exponents
    for raw in ("spread_ms", "n_used", "mix.p_", "created_utc", "fraction", " h "):
        assert raw not in text, raw
    assert not re.search(r"\de[+-]\d", text), re.search(r".{20}\de[+-]\d.{20}", text)
    assert "audio/video duration mismatch" in text and "finger-tag detection" in text
    # every check passed on the demo, and the index says so before the tables
    glance = re.search(
        r"(\d+) checks 0 errors, 0 warnings, 0 notes \(info\); \1 found nothing", text
    )
    assert glance and int(glance[1]) >= 22 and glance.start() < text.index("Dataset"), text[:300]


def test_the_glance_counts_notes_apart_from_failures(findings_report: Path) -> None:
    """Only warnings and info fired on the GoPro fixtures: the index counts checks by the
    severity they fired with and does not call the info-level ones failed."""
    doc = read_json(findings_report / "report.json", "report")
    fired = {
        s: {c["check"] for c in doc["checks"] if c["fired"] and c["severity"] == s}
        for s in ("error", "warning", "info")
    }
    assert not fired["error"] and fired["warning"] and fired["info"], fired
    quiet = sum(1 for c in doc["checks"] if not c["fired"])
    text = _visible_text(findings_report / "index.html")
    w, i = len(fired["warning"]), len(fired["info"])
    line = (
        f"{len(doc['checks'])} checks 0 errors, {w} warning{'s' if w != 1 else ''}, "
        f"{i} note{'s' if i != 1 else ''} (info); {quiet} found nothing"
    )
    assert line in text, text[:400]
    assert "checks passed" not in text and f"of {len(doc['checks'])}" not in text
    counts = doc["counts"]
    assert (
        f"findings: error {counts['error']} warning {counts['warning']} info {counts['info']}"
        in text
    )


def test_a_json_report_over_an_html_one_removes_the_old_pages_with_a_note(
    demo_report: Path, tmp_path: Path
) -> None:
    folder = tmp_path / "report"
    shutil.copytree(demo_report, folder)
    workspace = read_json(folder / "report.json", "report")["workspace"]
    summary = build_report(workspace, folder, ReportConfig(format="json"), workers=1)
    assert sorted(p.name for p in folder.iterdir()) == ["report.json"]
    assert len(summary.notes) == 1 and "removed the HTML pages" in summary.notes[0]
    again = build_report(workspace, folder, ReportConfig(format="json"), workers=1)
    assert again.notes == ()  # nothing left to remove


def _check_page(
    browser: Browser, url: str, widths: tuple[int, ...] = (1400, 1280, 1000), fits: int = 1280
) -> None:
    """The page loads without errors, every image decodes, nothing overflows its box at
    a desktop, a laptop and a narrow window width; from ``fits`` px up, no table needs
    to scroll sideways."""
    for width in widths:
        browser.call(
            "Emulation.setDeviceMetricsOverride",
            {"width": width, "height": 1000, "deviceScaleFactor": 1, "mobile": False},
        )
        browser.open(url + "?check-images")
        loaded = browser.wait_for("document.documentElement.dataset.imagesLoaded")
        assert loaded == "ok", (url, width, browser.evaluate(IMAGES))
        assert browser.evaluate("document.documentElement.dataset.errors") == "0"
        assert browser.evaluate(LAYOUT_PROBLEMS) == [], (url, width)
        if width >= fits:
            assert browser.evaluate(SCROLLING) == [], (url, width)
    browser.call(
        "Emulation.setDeviceMetricsOverride",
        {"width": 1400, "height": 1000, "deviceScaleFactor": 1, "mobile": False},
    )


def test_the_layout_check_finds_an_overflowing_cell(browser: Browser, tmp_path: Path) -> None:
    """The check above can fail: a word wider than its fixed-width cell is caught."""
    page = tmp_path / "bad.html"
    page.write_text(
        "<!DOCTYPE html><html><body><table style='table-layout:fixed;width:120px'><tr>"
        "<td style='width:60px'>recording_with_a_very_long_unbroken_identifier</td>"
        "<td>x</td></tr></table></body></html>"
    )
    browser.open(page.as_uri())
    problems = browser.evaluate(LAYOUT_PROBLEMS)
    assert any("td" in p and "recording_with" in p for p in problems), problems


def test_an_index_with_findings_fits_a_laptop_window(
    browser: Browser, findings_report: Path, tmp_path: Path
) -> None:
    """Episodes with several findings: the badges wrap inside the checks column, the
    episodes table fits 1280 px without scrolling and every badge shows its whole name."""
    doc = read_json(findings_report / "report.json", "report")
    assert len(doc["findings"]) >= 3
    index = findings_report / "index.html"
    _check_page(browser, index.as_uri())
    browser.call(
        "Emulation.setDeviceMetricsOverride",
        {"width": 1280, "height": 1000, "deviceScaleFactor": 1, "mobile": False},
    )
    browser.open(index.as_uri())
    badges = browser.evaluate(
        "Array.from(document.querySelectorAll('.checks .sev')).map((b) => {"
        " const r = b.getBoundingClientRect(), t = b.closest('.scroll').getBoundingClientRect();"
        " return [b.textContent, r.right <= t.right + 1 && b.scrollWidth <= b.clientWidth + 1]; })"
    )
    assert len(badges) >= 4 and all(ok for _, ok in badges), badges
    browser.screenshot(_screenshots(tmp_path) / "report-index-findings.png", full_page=True)
    browser.call(
        "Emulation.setDeviceMetricsOverride",
        {"width": 1400, "height": 1000, "deviceScaleFactor": 1, "mobile": False},
    )


def test_the_demo_report_renders_one_spectrogram_per_episode_in_chromium(
    browser: Browser, demo_report: Path, tmp_path: Path
) -> None:
    doc = read_json(demo_report / "report.json", "report")
    index = (demo_report / "index.html").as_uri()
    _check_page(browser, index)
    images = browser.evaluate(IMAGES)
    spectrograms = [i for i in images if i["cls"] == "spectrogram"]
    assert len(spectrograms) == len(doc["episodes"]) == 2
    expected = [e["files"]["spectrogram"] for e in doc["episodes"]]
    assert [i["src"] for i in spectrograms] == expected
    assert all(i["ok"] for i in images), images
    w, h = SPECTROGRAM_PX
    assert all((i["width"], i["height"]) == (w, h) for i in spectrograms)  # shown 1:1
    cal = [i for i in images if i["src"] == "calibration.png"]
    assert len(cal) == 1 and cal[0]["ok"] and cal[0]["width"] > 800
    shots = _screenshots(tmp_path)
    browser.open(index)
    top = browser.screenshot(shots / "report-index.png", full_page=False)

    page = demo_report / "pages" / "episodes-001.html"
    _check_page(browser, page.as_uri())
    assert browser.evaluate("document.querySelectorAll('section.card').length") == 2
    browser.open(page.as_uri())
    episode = browser.screenshot(shots / "report-episode.png", full_page=False)

    browser.open((demo_report / "calibration.png").as_uri())
    size = browser.evaluate("[document.images[0].naturalWidth, document.images[0].naturalHeight]")
    assert size[0] >= 1000 and size[1] >= 300
    calibration = browser.screenshot(shots / "report-calibration.png", full_page=False)
    for shot in (top, episode, calibration):
        assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and shot.stat().st_size > 20_000
