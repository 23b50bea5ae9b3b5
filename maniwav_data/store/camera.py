"""Which camera a recording was made with, and whether two records name the same one.

A latency calibration holds for the camera (and microphone path) it was measured on; a
HERO7's offset applied to a GoPro MAX's recordings is the silent audio-video error ManiWAV
warns about most. A camera is known by its serial (GPMF ``CASN``, in the manifest's
``camera.serial``); without one, by its model name, which cannot tell two bodies of the
same model apart.
"""

from __future__ import annotations

from typing import Any, Literal

Match = Literal["same", "other", "unknown"]


def camera_of(record: dict[str, Any]) -> dict[str, str | None]:
    """``{"model", "serial"}`` of a manifest recording record (None where not recorded)."""
    camera = record.get("camera") or {}
    return {"model": camera.get("model") or None, "serial": camera.get("serial") or None}


def camera_label(camera: dict[str, Any] | None) -> str:
    """``HERO7 Black (serial C3281324500963)``, or ``an unidentified camera``."""
    if not camera or not (camera.get("model") or camera.get("serial")):
        return "an unidentified camera"
    model, serial = camera.get("model"), camera.get("serial")
    if model and serial:
        return f"{model} (serial {serial})"
    return str(model) if model else f"serial {serial}"


def camera_key(camera: dict[str, Any] | None) -> str | None:
    """What identifies the camera: ``serial:...``, ``model:...``, or None."""
    if not camera:
        return None
    if camera.get("serial"):
        return f"serial:{camera['serial']}"
    if camera.get("model"):
        return f"model:{camera['model']}"
    return None


def same_camera(a: dict[str, Any] | None, b: dict[str, Any] | None) -> Match:
    """``same`` / ``other`` camera, or ``unknown`` when a record does not say enough.

    Serials decide when both have one; else equal model names count as the same camera
    and different ones as another.
    """
    if a and b and a.get("serial") and b.get("serial"):
        return "same" if a["serial"] == b["serial"] else "other"
    if a and b and a.get("model") and b.get("model"):
        return "same" if a["model"] == b["model"] else "other"
    return "unknown"


def match_any(camera: dict[str, Any] | None, calibrated: list[dict[str, Any]]) -> Match:
    """How ``camera`` relates to the cameras a calibration was measured on."""
    matches = [same_camera(camera, c) for c in calibrated]
    if "same" in matches:
        return "same"
    return "other" if matches and all(m == "other" for m in matches) else "unknown"
