"""Numbers and names as the report's pages show them: human units, words for keys.

``report.json`` keeps plain SI values and the keys scripts use (``spread_ms``,
``mix.p_background``, thresholds as fractions and Hz); the HTML shows the same values as a
person reads them: ``48 kHz``, ``0.002 %``, ``50 ms``, ``26 s``, "background noise
probability". Every function here takes a value and returns text (not HTML-escaped).
"""

from __future__ import annotations

import math
from typing import Any

CHECK_LABELS = {
    "ingest_failed": "ingest failed",
    "arrays_unreadable": "arrays unreadable",
    "store_damaged": "store damaged",
    "audio_clipping": "audio clipping",
    "dead_contact_mic": "dead contact mic",
    "dc_offset": "DC offset",
    "sample_rate": "audio sample rate",
    "channel_count": "audio channel count",
    "av_duration_mismatch": "audio/video duration mismatch",
    "audio_start_offset": "audio start offset",
    "dropped_frames": "dropped frames",
    "duplicated_frames": "duplicated frames",
    "variable_frame_rate": "variable frame rate",
    "video_rate": "video frame rate",
    "imu_missing": "IMU missing",
    "imu_rate": "IMU rate",
    "imu_gaps": "IMU gaps",
    "swapped_channels": "swapped channels",
    "identical_channels": "identical channels",
    "short_episode": "short episode",
    "contact_activity": "contact activity",
    "tag_detection": "finger-tag detection",
}

# keys of the calibration and augmentation summaries, and the unit each value is in
FIELD_LABELS: dict[str, tuple[str, str]] = {
    "method": ("method", ""),
    "spread_ms": ("spread of the taps (median |deviation|)", "ms"),
    "std_ms": ("standard deviation of the taps", "ms"),
    "n_taps": ("taps paired", ""),
    "n_used": ("taps used", ""),
    "recording_ids": ("recordings", ""),
    "channel": ("audio channel", "channel"),
    "created_utc": ("created (UTC)", ""),
    "episodes_augmented": ("episodes augmented", ""),
    "episodes_failed": ("episodes failed", ""),
    "copies_per_episode": ("copies per episode", ""),
    "variants": ("augmented variants", ""),
    "seed": ("random seed", ""),
    "window_s": ("mixing window", "s"),
    "mix_channels": ("channels mixed", ""),
    "level_reference": ("noise level matched to", ""),
    "background_noise": ("background noise", ""),
    "robot_noise": ("robot noise", ""),
    "episodes_not_in_table": ("episodes no longer in episodes.parquet", ""),
    "mix.p_background": ("background noise probability per window", "probability"),
    "mix.p_robot": ("robot noise probability per window", "probability"),
    "mix.level": ("noise level", ""),
    "mix.snr_db_min": ("lowest SNR", "dB"),
    "mix.snr_db_max": ("highest SNR", "dB"),
    "mix.clip": ("sums beyond full scale", ""),
}

_CHANNEL_NAMES = {0: "contact", 1: "environment"}


def check_label(name: str) -> str:
    """A check's name in words (``"av_duration_mismatch"`` -> "audio/video duration
    mismatch"); unknown names lose their underscores."""
    return CHECK_LABELS.get(name, name.replace("_", " "))


def _unit_of_key(key: str) -> str:
    leaf = key.rsplit(".", 1)[-1]
    for suffix, unit in (("_ms", "ms"), ("_s", "s"), ("_db", "dB"), ("_hz", "Hz")):
        if leaf.endswith(suffix):
            return unit
    return "probability" if leaf.startswith("p_") else ""


def field_label(key: str) -> tuple[str, str]:
    """``(label, unit)`` of a summary key: known keys from :data:`FIELD_LABELS`, others
    in words with the unit their suffix names (``window_s`` -> ``("window", "s")``)."""
    if key in FIELD_LABELS:
        return FIELD_LABELS[key]
    unit = _unit_of_key(key)
    leaf = key.rsplit(".", 1)[-1]
    for suffix in ("_ms", "_s", "_db", "_hz"):
        leaf = leaf.removesuffix(suffix)
    if unit == "probability":
        leaf = leaf.removeprefix("p_") + " probability"
    return leaf.replace("_", " "), unit


def number(value: float, digits: int = 3) -> str:
    """``value`` with ``digits`` significant digits, no exponent for everyday sizes."""
    if value == 0 or not math.isfinite(value):
        return f"{value:g}"
    if 1e-4 <= abs(value) < 1e7:
        decimals = max(0, digits - 1 - math.floor(math.log10(abs(value))))
        text = f"{value:.{decimals}f}"
        return text.rstrip("0").rstrip(".") if "." in text else text
    return f"{value:.{digits - 1}e}"


def duration(seconds: float) -> str:
    """``0.013 h`` as ``47 s``; ``1.2 min``; ``3.4 h``."""
    if seconds < 1:
        return f"{number(1e3 * seconds)} ms"
    if seconds < 100:
        return f"{seconds:.1f} s"
    if seconds < 6000:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.2f} h"


def percent(fraction: float) -> str:
    """A fraction as a percentage with sensible precision (``2e-05`` -> ``0.002 %``)."""
    return f"{number(100 * fraction, 2)} %"


def quantity(value: Any, unit: str) -> str:
    """A value in a check's or summary field's unit as a person writes it.

    ``(48000, "Hz")`` -> ``48 kHz``; ``(2e-05, "fraction")`` -> ``0.002 %``;
    ``(0.05, "s")`` -> ``50 ms``; ``(0.02, "full scale")`` -> ``2 % of full scale``;
    ``(0.5, "probability")`` -> ``50 %``; ``(0, "channel")`` -> ``0 (contact)``.
    """
    if value is None:
        return "–"
    if isinstance(value, bool) or not isinstance(value, int | float):
        return str(value)
    v = float(value)
    if unit == "Hz":
        return f"{number(v / 1000)} kHz" if abs(v) >= 1000 else f"{number(v)} Hz"
    if unit in ("fraction", "probability"):
        return percent(v)
    if unit == "full scale":
        return f"{percent(v)} of full scale"
    if unit == "s":
        return duration(v) if v >= 1 else f"{number(1e3 * v)} ms"
    if unit == "ms":
        return f"{number(v, 2)} ms" if abs(v) < 1 else f"{v:.1f} ms"
    if unit == "channel":
        name = _CHANNEL_NAMES.get(int(v))
        return f"{int(v)} ({name})" if name else str(int(v))
    if unit in ("dB", "dBFS"):
        return f"{number(v)} {unit}"
    if unit in ("frames", "gaps", "channels"):
        n = int(v)
        return f"{n} {unit if n != 1 else unit[:-1]}"
    if isinstance(value, int):
        return f"{value:,}" + (f" {unit}" if unit else "")
    return number(v) + (f" {unit}" if unit else "")


def frame_rate(text: str) -> str:
    """A rational rate (``"60000/1001"``) as ``59.94 fps``."""
    num, _, den = text.partition("/")
    try:
        return f"{float(num) / float(den or 1):.2f}".rstrip("0").rstrip(".") + " fps"
    except (ValueError, ZeroDivisionError):
        return text
