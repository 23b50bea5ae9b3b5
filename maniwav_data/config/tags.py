"""The settings of ``maniwav detect-tags`` (:class:`DetectConfig`); the detector's own
parameters are :class:`maniwav_data.tags.TagConfig`."""

from __future__ import annotations

from dataclasses import dataclass

from . import setting


@dataclass(frozen=True)
class DetectConfig:
    """How to detect."""

    scale: float = setting(
        1.0,
        "Decode at this fraction of the video size (0.1..1). 1 = UMI's full resolution; "
        "0.5 is faster and less exact (see docs/tags.md).",
    )
    intrinsics: str | None = setting(
        None,
        "UMI camera intrinsics JSON (gopro_intrinsics_2_7k.json format). Default: UMI's GoPro.",
    )
    mask_mirrors: bool = setting(True, "Black out UMI's mirror regions before detecting.")
    force: bool = setting(False, "Detect again even when up to date.")
