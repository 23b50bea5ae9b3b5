"""PNG figures of the report, drawn with matplotlib's Agg canvas (no display, no pyplot).

Each function takes numpy arrays and a path and writes one PNG; none keeps global state,
so they run unchanged in worker processes. Sizes are chosen so a page of 20 episodes
stays a few MB: 100 dpi, about 1000 x 560 px per episode figure.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib.image
import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from maniwav_data.media.features import (
    DEFAULT_PARAMS,
    LogMelConfig,
    mel_band_edges_hz,
    scale_db,
    unscale_db,
)
from maniwav_data.store.atomic import atomic_path

DPI = 100
_WAVE_COLUMNS = 2000  # min/max pairs drawn for the waveform, whatever the length
_ONSET_COLOUR = "#d62728"


def _save(fig: Figure, path: Path) -> Path:
    FigureCanvasAgg(fig)
    with atomic_path(path) as tmp:
        # zlib level 3 rather than the default 6: slightly larger files, saved faster
        fig.savefig(tmp, format="png", dpi=DPI, pil_kwargs={"compress_level": 3})
    return path


def envelope_minmax(audio: np.ndarray, columns: int = _WAVE_COLUMNS) -> tuple[np.ndarray, ...]:
    """``(n,)`` samples -> ``(index (m,), low (m,), high (m,))`` with ``m <= columns``: the
    min and max of each of ``m`` equal slices, so a long waveform draws in constant time."""
    n = len(audio)
    if n == 0:
        z = np.zeros(1)
        return z, z, z
    m = min(columns, n)
    edges = np.linspace(0, n, m + 1).astype(np.int64)
    lo = np.minimum.reduceat(audio, edges[:-1])
    hi = np.maximum.reduceat(audio, edges[:-1])
    return edges[:-1].astype(np.float64), lo, hi


def _mel_axis(ax: object, params: LogMelConfig) -> None:
    """Label the mel-bin axis in Hz at a few bins."""
    centres = mel_band_edges_hz(params)[1:-1]
    ticks = [0, params.n_mels // 4, params.n_mels // 2, 3 * params.n_mels // 4, params.n_mels - 1]
    ax.set_yticks(ticks)  # type: ignore[attr-defined]
    ax.set_yticklabels([f"{centres[t] / 1000:.1f}k" for t in ticks])  # type: ignore[attr-defined]
    ax.set_ylabel("mel band (Hz)")  # type: ignore[attr-defined]


def _colour_bar(fig: Figure, image: object, cax: object, params: LogMelConfig, size: int) -> None:
    """A colour bar for a log-mel image, ticked in dB: the features are dB mapped linearly
    to [-1, 1], so the dB each colour stands for is what a reader can use."""
    bar = fig.colorbar(image, cax=cax)  # type: ignore[arg-type]
    step = 50 if params.max_db - params.min_db > 100 else 20
    ticks_db = [params.min_db, *range(int(params.min_db) + step, int(params.max_db), step)]
    ticks_db.append(params.max_db)
    if ticks_db[-1] - ticks_db[-2] < step / 2:  # no labels on top of each other
        ticks_db.pop(-2)
    bar.set_ticks([float(v) for v in scale_db(np.array(ticks_db, np.float64), params)])
    bar.set_ticklabels([f"{v:+.0f}" if v > 0 else f"{v:.0f}" for v in ticks_db])
    bar.ax.tick_params(labelsize=size, length=2, pad=1)
    bar.set_label("dB", fontsize=size, labelpad=1)


def episode_figure(
    path: Path,
    contact: np.ndarray,
    sample_rate_hz: int,
    features: np.ndarray,
    onsets_s: tuple[float, ...] | list[float],
    imu: dict[str, tuple[np.ndarray, np.ndarray]],
    title: str,
    params: LogMelConfig = DEFAULT_PARAMS,
    audio_t0_s: float = 0.0,
) -> Path:
    """Waveform, log-mel and IMU magnitude of one episode on a shared time axis.

    Args:
        contact: ``(n,) float32`` contact-mic samples of the episode.
        features: ``(n_mels, n_frames)`` in [-1, 1] from :func:`maniwav_data.media.features.log_mel`
            of the same samples (the model's input, drawn as it is).
        onsets_s: contact onsets, seconds from the episode start (drawn as red lines).
        imu: ``{"ACCL": (time_s (n,), |a| (n,)), "GYRO": ...}`` with times from the
            episode start; missing streams are left out.
        audio_t0_s: episode time of ``contact[0]`` (0 up to a sample's rounding).
    """
    duration_s = max(len(contact) / sample_rate_hz, 1e-3)
    # fixed margins instead of a layout engine: constrained layout costs more than drawing
    fig = Figure(figsize=(10, 5.6))
    fig.subplots_adjust(left=0.085, right=0.925, top=0.94, bottom=0.085, hspace=0.22)
    axes = fig.subplots(3, 1, sharex=True, height_ratios=(1.0, 1.6, 0.9))
    wave, spec, mot = axes

    contact = np.asarray(contact, np.float32)
    idx, lo, hi = envelope_minmax(contact)
    t = audio_t0_s + idx / sample_rate_hz
    peak = float(np.abs(contact).max()) if contact.size else 0.0
    wave.fill_between(t, lo, hi, color="#1f77b4", linewidth=0.6, step="post")
    # scale to the signal (a quiet mic stays readable) but mark full scale when near it
    limit = max(1.1 * peak, 0.01)
    if peak >= 0.5:
        limit = 1.08
        for level in (-1.0, 1.0):
            wave.axhline(level, color=_ONSET_COLOUR, linewidth=0.6, linestyle="--")
    wave.set_ylim(-limit, limit)
    wave.set_ylabel("contact\n(full scale 1)")
    wave.set_title(title, fontsize=10, loc="left")

    n_frames = features.shape[1]
    image = _log_mel_image(
        spec,
        features,
        params,
        audio_t0_s - params.hop_s / 2,
        audio_t0_s + (n_frames - 0.5) * params.hop_s,
    )
    _mel_axis(spec, params)
    box = spec.get_position()
    _colour_bar(fig, image, fig.add_axes((0.935, box.y0, 0.012, box.height)), params, 7)
    low, high = unscale_db(np.array([-1.0, 1.0]), params)
    spec.set_title(
        f"log-mel as the model sees it ({params.n_mels} mels, {params.sample_rate_hz // 1000} kHz, "
        f"hop {params.hop_length}): black -1 = {low:.0f} dB ... white +1 = {high:+.0f} dB",
        fontsize=8,
        loc="left",
    )

    drew_imu = False
    for fourcc, colour, unit in (("ACCL", "#2ca02c", "m/s²"), ("GYRO", "#9467bd", "rad/s")):
        if fourcc in imu and len(imu[fourcc][0]):
            times, mag = imu[fourcc]
            target = mot if fourcc == "ACCL" else mot.twinx()
            target.plot(times, mag, color=colour, linewidth=0.8, label=f"|{fourcc}| ({unit})")
            target.set_ylabel(f"|{fourcc}|\n{unit}", color=colour, fontsize=8)
            drew_imu = True
    if not drew_imu:
        mot.text(0.5, 0.5, "no IMU telemetry", ha="center", va="center", transform=mot.transAxes)
        mot.set_yticks([])
    mot.set_xlabel("time in episode (s)")
    mot.set_xlim(0.0, duration_s)
    for ax in (wave, spec, mot):
        for onset in onsets_s:
            ax.axvline(onset, color=_ONSET_COLOUR, linewidth=0.8, alpha=0.7)
    return _save(fig, path)


def _log_mel_image(
    ax: Axes, features: np.ndarray, params: LogMelConfig, t0_s: float, t1_s: float
) -> matplotlib.image.AxesImage:
    """``features`` (``(n_mels, n_frames)`` in [-1, 1]) drawn on ``ax`` from ``t0_s`` to
    ``t1_s``, one row a mel band, on the colour scale every log-mel image here shares."""
    return ax.imshow(
        features,
        origin="lower",
        aspect="auto",
        extent=(t0_s, t1_s, -0.5, params.n_mels - 0.5),
        vmin=-1.0,
        vmax=1.0,
        cmap="magma",
        interpolation="nearest",
    )


def features_figure(
    path: Path, features: np.ndarray, title: str, params: LogMelConfig = DEFAULT_PARAMS
) -> Path:
    """A small log-mel image (for augmented variants beside the original)."""
    fig = Figure(figsize=(4.8, 2.2))
    fig.subplots_adjust(left=0.16, right=0.86, top=0.87, bottom=0.2)
    ax = fig.subplots()
    image = _log_mel_image(ax, features, params, 0.0, features.shape[1] * params.hop_s)
    _mel_axis(ax, params)
    ax.set_xlabel("s")
    ax.set_title(title, fontsize=9, loc="left")
    _colour_bar(fig, image, fig.add_axes((0.875, 0.2, 0.02, 0.67)), params, 7)
    return _save(fig, path)


SPECTROGRAM_PX = (420, 120)
"""Size of the index page's per-episode log-mel image, pixels (width, height)."""


def small_spectrogram(
    path: Path, features: np.ndarray, params: LogMelConfig = DEFAULT_PARAMS
) -> Path:
    """The index page's small log-mel image of an episode, with a colour bar in dB.

    Args:
        features: ``(n_mels, n_frames)`` in [-1, 1], the model's features as drawn in the
            episode figure.
    """
    w, h = SPECTROGRAM_PX
    fig = Figure(figsize=(w / DPI, h / DPI))
    # fixed pixel margins: room for the tick labels at this size, and nothing clipped
    left, right, bottom, top = 34 / w, 1 - 52 / w, 20 / h, 1 - 6 / h
    ax = fig.add_axes((left, bottom, right - left, top - bottom))
    image = _log_mel_image(ax, features, params, 0.0, max(features.shape[1], 1) * params.hop_s)
    centres = mel_band_edges_hz(params)[1:-1]
    ticks = [0, params.n_mels - 1]
    ax.set_yticks(ticks)
    ax.set_yticklabels([f"{centres[t] / 1000:.1f}k" for t in ticks])
    ax.tick_params(labelsize=7, length=2, pad=1)
    ax.set_xlabel("s", fontsize=7, labelpad=0)
    ax.xaxis.set_label_coords(1.0, -0.08)
    _colour_bar(fig, image, fig.add_axes((right + 8 / w, bottom, 8 / w, top - bottom)), params, 7)
    return _save(fig, path)


def thumbnail_strip(path: Path, frames: list[np.ndarray], gap_px: int = 2) -> Path:
    """Frames (each ``(h, w, 3) uint8``, same size) side by side in one PNG."""
    if not frames:
        raise ValueError("thumbnail_strip needs at least one frame")
    h = max(f.shape[0] for f in frames)
    w = sum(f.shape[1] for f in frames) + gap_px * (len(frames) - 1)
    strip = np.full((h, w, 3), 255, np.uint8)
    x = 0
    for f in frames:
        strip[: f.shape[0], x : x + f.shape[1]] = f
        x += f.shape[1] + gap_px
    with atomic_path(path) as tmp:
        # imsave writes the pixels 1:1 (a Figure would resample them)
        matplotlib.image.imsave(tmp, strip, format="png")
    return path
