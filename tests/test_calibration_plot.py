"""calibration.png as a reader sees it: titles inside the figure and apart, the per-tap
offsets on a fixed millisecond axis, and every time panel over the same span.

Two generated tap recordings of different lengths, calibrated as ``maniwav
calibrate-latency`` does, drawn with :func:`calibration_figure`.
"""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg

from maniwav_data import Workspace, ingest
from maniwav_data.calibrate.latency import OffsetEstimate, robust_estimate
from maniwav_data.calibrate.plot import (
    ENVELOPE_BELOW_FLOOR_DB,
    OFFSET_HALF_RANGE_MS,
    calibration_figure,
    offset_limits_ms,
)
from maniwav_data.calibrate.run import CalibrationConfig, calibrate_recording
from maniwav_data.synth import RecordingSpec, Tap, write_recording


def _pooled(results: list[object]) -> OffsetEstimate:
    used = [p.offset_s for r in results for p in r.pairs if p.used and p.offset_s is not None]  # type: ignore[attr-defined]
    return robust_estimate(np.asarray(used))


@pytest.fixture(scope="module")
def two_recordings(tmp_path_factory: pytest.TempPathFactory) -> list[object]:
    tmp = tmp_path_factory.mktemp("calplot")
    for seed, n_taps in ((31, 3), (32, 5)):
        taps = tuple(Tap(0.8 + 1.05 * i, 0.6) for i in range(n_taps))
        spec = RecordingSpec(
            duration_s=1.5 + 1.05 * n_taps, audio_latency_s=0.06, taps=taps, seed=seed
        )
        write_recording(tmp / "src" / f"tap{seed}.mp4", spec)
    summary = ingest([tmp / "src"], tmp / "ws", workers=1)
    ws = Workspace.open(tmp / "ws")
    return [calibrate_recording(ws, rid, CalibrationConfig()) for rid in summary.ingested]


def test_titles_fit_the_figure_and_do_not_overlap(two_recordings: list[object]) -> None:
    results = two_recordings
    pooled = _pooled(results)
    fig = calibration_figure(results, pooled)  # type: ignore[arg-type]
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    renderer = canvas.get_renderer()
    page = fig.bbox
    boxes = []
    for ax in fig.axes:
        for title in (ax.title, ax._left_title, ax._right_title):
            if title.get_text():
                box = title.get_window_extent(renderer)
                assert page.x0 <= box.x0 and box.x1 <= page.x1, title.get_text()
                assert page.y0 <= box.y0 and box.y1 <= page.y1, title.get_text()
                boxes.append((title.get_text(), box))
    assert len(boxes) == 6
    for i, (a_text, a) in enumerate(boxes):
        for b_text, b in boxes[i + 1 :]:
            assert not a.overlaps(b), (a_text, b_text)
    # the legend, drawn once, does not cover a title either
    (legend,) = fig.legends
    for text, box in boxes:
        assert not legend.get_window_extent(renderer).overlaps(box), text


def test_offsets_are_on_a_fixed_millisecond_axis(two_recordings: list[object]) -> None:
    results = two_recordings
    pooled = _pooled(results)
    assert pooled is not None and 1e3 * pooled.spread_s < 1.0  # a sub-millisecond spread
    fig = calibration_figure(results, pooled)  # type: ignore[arg-type]
    for ax in fig.axes[2::3]:
        low, high = ax.get_ylim()
        # +-10 ms around the estimate, not zoomed in to the spread
        assert high - low == pytest.approx(2 * OFFSET_HALF_RANGE_MS)
        assert (low + high) / 2 == pytest.approx(1e3 * pooled.offset_s)
    # an outlier widens it in whole steps and stays on it
    assert offset_limits_ms([60.0, 60.01, 85.0], 60.0) == (30.0, 90.0)
    assert offset_limits_ms([], 60.0) == (50.0, 60.0 + OFFSET_HALF_RANGE_MS)


def test_every_time_panel_covers_the_same_span(two_recordings: list[object]) -> None:
    results = two_recordings
    durations = {round(float(r.envelope_time_s[-1]), 1) for r in results}  # type: ignore[attr-defined]
    assert len(durations) == 2  # the recordings differ in length
    fig = calibration_figure(results, None)  # type: ignore[arg-type]
    spans = {ax.get_xlim() for k, ax in enumerate(fig.axes) if k % 3 != 2}
    assert len(spans) == 1
    ((low, high),) = spans
    assert low <= 0.05 and np.isclose(
        high, max(float(r.envelope_time_s[-1]) for r in results), atol=0.05
    )  # type: ignore[attr-defined]


def test_each_per_tap_title_counts_its_own_taps(two_recordings: list[object]) -> None:
    """The recordings have 3 and 5 taps: each per-tap panel says its own count (and the
    pooled one beside it), not the pooled count alone."""
    results = two_recordings
    pooled = _pooled(results)
    fig = calibration_figure(results, pooled)  # type: ignore[arg-type]
    titles = [ax.get_title(loc="left") for ax in fig.axes[2::3]]
    counts = [sum(p.used for p in r.pairs) for r in results]  # type: ignore[attr-defined]
    assert sorted(counts) == [3, 5] and pooled.n_used == 8
    for title, n in zip(titles, counts, strict=True):
        assert title.startswith(f"{n} taps of 8 pooled: "), title


@pytest.fixture(scope="module")
def failed_on_gopro(tmp_path_factory: pytest.TempPathFactory, gopro_dir: object) -> list[object]:
    """The real GoPro fixtures have no taps: calibration fails on each, and their contact
    envelopes start with digital silence (-200 dBFS)."""
    tmp = tmp_path_factory.mktemp("calplot-gopro")
    summary = ingest([gopro_dir], tmp / "ws", workers=1)  # type: ignore[list-item]
    ws = Workspace.open(tmp / "ws")
    return [calibrate_recording(ws, rid, CalibrationConfig()) for rid in summary.ingested]


def test_the_envelope_axis_stops_near_the_noise_floor(failed_on_gopro: list[object]) -> None:
    results = failed_on_gopro
    assert all(r.estimate is None for r in results)  # type: ignore[attr-defined]
    assert min(float(np.min(r.envelope_db)) for r in results) < -150  # type: ignore[attr-defined]
    fig = calibration_figure(results, None)  # type: ignore[arg-type]
    for ax, r in zip(fig.axes[::3], results, strict=True):
        env = r.envelope_db  # type: ignore[attr-defined]
        low, high = ax.get_ylim()
        floor = float(np.median(env))
        assert floor - ENVELOPE_BELOW_FLOOR_DB - 3 <= low < floor - 10, (low, floor)
        assert high >= float(np.max(env)) and high - low < 100, (low, high)
