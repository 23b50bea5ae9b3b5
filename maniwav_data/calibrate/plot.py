"""The calibration PNG: audio envelope, motion curve and matched events, per recording.

One row of three panels per calibrated recording (or per failed one, when none gave a
calibration): the envelope (dB) of the channel used with the detector's threshold, the
events and the rejected sustained sounds; the motion curve of the decoded windows with the
paired contact frames; the per-tap offsets (ms) against the pooled estimate, outliers
marked. Drawn with a bare matplotlib Figure (Agg, no display, no pyplot state) and written
atomically.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from maniwav_data.store.atomic import write_bytes_atomic

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from .latency import OffsetEstimate
    from .result import RecordingCalibration

MAX_ROWS = 6  # more recordings than this: the first ones are drawn, the JSON has all
# The per-tap offset axis spans at least this much either side of the estimate, so a
# spread of microseconds looks like one (the axis grows, in these steps, for outliers);
# 10 ms is over half a frame at 59.94 fps.
OFFSET_HALF_RANGE_MS = 10.0
# The envelope axis stops this far below the recording's noise floor (its median
# envelope): digital silence (a muted start, -200 dBFS) would otherwise squash the
# signal into the top of the panel.
ENVELOPE_BELOW_FLOOR_DB = 30.0


def envelope_limits_db(
    envelope_db: np.ndarray, threshold_db: np.ndarray | None = None
) -> tuple[float, float] | None:
    """The envelope axis, dBFS: from :data:`ENVELOPE_BELOW_FLOOR_DB` under the median
    envelope (or the lowest value, if higher) to just above the loudest of the envelope
    and the threshold; None without finite values."""
    env = np.asarray(envelope_db, dtype=np.float64)
    env = env[np.isfinite(env)]
    if not len(env):
        return None
    low = max(float(env.min()), float(np.median(env)) - ENVELOPE_BELOW_FLOOR_DB)
    high = float(env.max())
    if threshold_db is not None and len(threshold_db):
        thr = np.asarray(threshold_db, dtype=np.float64)
        thr = thr[np.isfinite(thr)]
        if len(thr):
            high = max(high, float(thr.max()))
    return low - 2.0, high + 3.0


def offset_limits_ms(offsets_ms: list[float], centre_ms: float) -> tuple[float, float]:
    """The per-tap offset axis: ``centre_ms`` +- a multiple of
    :data:`OFFSET_HALF_RANGE_MS` that holds every offset."""
    worst = max((abs(o - centre_ms) for o in offsets_ms), default=0.0)
    steps = max(1, int(np.ceil(1.1 * worst / OFFSET_HALF_RANGE_MS)))
    half = steps * OFFSET_HALF_RANGE_MS
    return centre_ms - half, centre_ms + half


def _ms(value_ms: float) -> str:
    """A spread in ms with the digits it needs (``0.006 ms``, ``1.2 ms``)."""
    return f"{value_ms:.3f} ms" if abs(value_ms) < 0.1 else f"{value_ms:.1f} ms"


def write_plot(
    path: str | Path, results: list[RecordingCalibration], pooled: OffsetEstimate | None
) -> Path:
    """Draw the calibration figure (:func:`calibration_figure`) to ``path`` (PNG)."""
    buf = io.BytesIO()
    calibration_figure(results, pooled).savefig(buf, format="png")
    write_bytes_atomic(path, buf.getvalue())
    return Path(path)


def calibration_figure(
    results: list[RecordingCalibration], pooled: OffsetEstimate | None
) -> Figure:
    """The calibration figure: one row of three panels per recording.

    ``pooled`` None: no calibration came out; the failed recordings are drawn, to show why
    (the envelope against the threshold, the events found and rejected, the motion).
    """
    # A bare Figure renders with Agg without touching pyplot's global backend state.
    from matplotlib.figure import Figure

    shown = [r for r in results if r.estimate is not None][:MAX_ROWS] or results[:MAX_ROWS]
    fig = Figure(figsize=(13, 0.5 + 3.0 * max(1, len(shown))), dpi=100, layout="constrained")
    axes = fig.subplots(max(1, len(shown)), 3, squeeze=False, width_ratios=(1.25, 1.25, 1.0))
    t_range = _time_range(shown)
    _add_legend(fig)
    for row, r in zip(axes, shown, strict=False):
        ax_a, ax_v, ax_o = row
        _draw_envelope(ax_a, r, t_range)
        _draw_motion(ax_v, r, t_range)
        _draw_offsets(ax_o, r, pooled)
    return fig


def _time_range(shown: list[RecordingCalibration]) -> tuple[float, float] | None:
    """The video-clock span of every time panel, so that rows compare by eye."""
    spans = [
        (float(t[0]), float(t[-1]))
        for r in shown
        for t in (r.envelope_time_s, r.motion.time_s)
        if len(t)
    ]
    return (min(a for a, _ in spans), max(b for _, b in spans)) if spans else None


def _add_legend(fig: Figure) -> None:
    """What the colours mean, once for the figure instead of in every title."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    fig.legend(
        handles=[
            Line2D([], [], color="tab:green", lw=1, label="tap used"),
            Line2D([], [], color="tab:red", lw=1, label="tap dropped"),
            Line2D([], [], color="0.6", lw=0.8, ls=":", label="sustained sound (not a tap)"),
            Line2D([], [], color="tab:orange", lw=0.8, ls="--", label="detection threshold"),
            Line2D([], [], color="tab:blue", lw=1, label="estimate"),
            Patch(color="tab:blue", alpha=0.15, label="estimate +- spread"),
        ],
        loc="outside upper center",
        ncols=6,
        fontsize=9,
        frameon=False,
    )


def _draw_envelope(ax: Axes, r: RecordingCalibration, t_range: tuple[float, float] | None) -> None:
    """The envelope of the channel used, its threshold, the taps and the sustained sounds."""
    ax.plot(r.envelope_time_s, r.envelope_db, lw=0.6, color="0.3", label="envelope")
    if r.threshold_db is not None and len(r.threshold_db) == len(r.envelope_time_s):
        ax.plot(
            r.envelope_time_s, r.threshold_db, lw=0.8, ls="--", color="tab:orange",
            label="threshold",
        )  # fmt: skip
    for p in r.pairs:
        color = "tab:green" if p.used else "tab:red"
        ax.axvline(p.audio_time_s, color=color, lw=1)
    start = float(r.envelope_time_s[0]) if len(r.envelope_time_s) else 0.0
    for h in r.rejected:  # sustained sounds: hits that are not events
        t = start + h.sample / max(r.sample_rate_hz, 1)
        ax.axvline(t, color="0.6", lw=0.8, ls=":")
    channel = {0: "contact", 1: "environment"}.get(r.channel, f"channel {r.channel}")
    ax.set_title(f"{r.recording_id}: {channel} channel envelope", fontsize=9, loc="left")
    ax.set_xlabel("video clock (s)")
    ax.set_ylabel("dBFS")
    limits_db = envelope_limits_db(r.envelope_db, r.threshold_db)
    if limits_db is not None:
        ax.set_ylim(*limits_db)
    if t_range is not None:
        ax.set_xlim(*t_range)


def _draw_motion(ax: Axes, r: RecordingCalibration, t_range: tuple[float, float] | None) -> None:
    """The motion curve of the decoded windows and the paired contact frames."""
    if len(r.motion.time_s):
        ax.plot(r.motion.time_s, 100 * r.motion.motion, ".-", ms=2, lw=0.6, color="0.3")
    for p in r.pairs:
        if p.video_time_s is not None:
            ax.axvline(p.video_time_s, color="tab:green" if p.used else "tab:red", lw=1)
    ax.set_title("motion (% of area) and contact frames", fontsize=9, loc="left")
    ax.set_xlabel("video clock (s)")
    if t_range is not None:
        ax.set_xlim(*t_range)


def _draw_offsets(ax: Axes, r: RecordingCalibration, pooled: OffsetEstimate | None) -> None:
    """The per-tap offsets against the pooled estimate and its spread (or the error)."""
    from matplotlib.ticker import MaxNLocator, MultipleLocator, ScalarFormatter

    offsets = [(p.tap_index, p.offset_s, p.used) for p in r.pairs if p.offset_s is not None]
    offsets_ms = [1e3 * o for _, o, _ in offsets]
    if offsets:
        idx, _off, used = zip(*offsets, strict=True)
        colors = ["tab:green" if u else "tab:red" for u in used]
        ax.scatter(idx, offsets_ms, c=colors, s=20, zorder=3)
    if pooled is not None:
        centre_ms = 1e3 * pooled.offset_s
        ax.axhline(centre_ms, color="tab:blue", lw=1)
        ax.axhspan(
            1e3 * (pooled.offset_s - pooled.spread_s),
            1e3 * (pooled.offset_s + pooled.spread_s),
            color="tab:blue",
            alpha=0.15,
        )
        ax.set_ylim(*offset_limits_ms(offsets_ms, centre_ms))
        # this panel's taps; the estimate and its spread pool every recording's
        n_here = sum(1 for _, _, u in offsets if u)
        dropped = len(offsets) - n_here
        here = f"{n_here} tap{'' if n_here == 1 else 's'}" + (
            f" (+{dropped} dropped)" if dropped else ""
        )
        pooled_note = f" of {pooled.n_used} pooled" if pooled.n_used != n_here else ""
        ax.set_title(
            f"{here}{pooled_note}: {centre_ms:+.1f} ms, spread {_ms(1e3 * pooled.spread_s)}",
            fontsize=9,
            loc="left",
        )
    else:
        if offsets_ms:
            ax.set_ylim(*offset_limits_ms(offsets_ms, float(np.median(offsets_ms))))
        ax.set_title(f"no calibration: {r.error}", fontsize=8, color="tab:red", wrap=True)
    # offsets in plain milliseconds (no "+6e1" axis offset), taps on whole numbers
    formatter = ScalarFormatter(useOffset=False)
    formatter.set_scientific(False)
    ax.yaxis.set_major_formatter(formatter)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.yaxis.set_major_locator(MultipleLocator(OFFSET_HALF_RANGE_MS / 2))
    if offsets:
        taps = [i for i, _, _ in offsets]
        ax.set_xlim(min(taps) - 0.5, max(taps) + 0.5)
    ax.set_xlabel("tap")
    ax.set_ylabel("offset per tap,\naudio - video (ms)")
