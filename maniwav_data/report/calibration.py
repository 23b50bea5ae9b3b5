"""The report's calibration section: the workspace's ``calibration.json`` in plain facts,
its plot copied into the report folder."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from maniwav_data.errors import SchemaError
from maniwav_data.store.workspace import Workspace

CALIBRATION_FILE = "calibration.json"
CALIBRATION_PLOT = "calibration.png"


def calibration_section(ws: Workspace, out_dir: Path, copy_plot: bool) -> dict[str, Any] | None:
    """The workspace's calibration, its plot copied into ``out_dir`` when ``copy_plot``
    (HTML only); None when the workspace has none."""
    path = ws.location / CALIBRATION_FILE
    if not ws.location.exists(CALIBRATION_FILE):
        return None
    try:
        doc = ws.location.read_json(CALIBRATION_FILE, "calibration")
    except (SchemaError, OSError) as err:
        return {"file": str(path), "error": str(err)}
    out: dict[str, Any] = {
        "file": str(path),
        "audio_video_offset_s": float(doc["audio_video_offset_s"]),
        "image_latency_s": float(doc["image_latency_s"]),
        "audio_latency_s": float(doc["audio_latency_s"]),
        "plot": None,
        "extra": calibration_extra(doc),
    }
    # the plot the calibration names (calibrate-latency writes calibration.png beside it)
    named = doc.get("plot")
    plot = Path(named if isinstance(named, str) else CALIBRATION_PLOT).name
    if copy_plot and ws.location.exists(plot):
        (out_dir / CALIBRATION_PLOT).write_bytes(ws.location.read_bytes(plot))
        out["plot"] = CALIBRATION_PLOT
    return out


def calibration_extra(doc: dict[str, Any]) -> dict[str, Any]:
    """The calibration's other plain facts (method, spread, taps used, recordings)."""
    skip = ("format_version", "kind", "audio_video_offset_s", "image_latency_s",
            "audio_latency_s", "plot")  # fmt: skip
    out: dict[str, Any] = {}
    for key, value in doc.items():
        if key in skip:
            continue
        if key in ("spread_s", "std_s") and isinstance(value, int | float):
            out[f"{key[:-2]}_ms"] = 1e3 * value  # a spread reads in milliseconds
        elif isinstance(value, str | int | float | bool):
            out[key] = value
        elif isinstance(value, list) and value and all(isinstance(v, str) for v in value):
            out[key] = ", ".join(value)
    return out
