"""What ``augment`` wrote, as the report shows it: a summary and variants per episode.

Read through the opened workspace (its ``augment/augment.json`` and variants) and the
augment stage's provenance reader; a workspace without ``augment/`` gives no summary, and
an unreadable one gives a summary that carries the error instead of failing the report.
Variant *audio* is never loaded here: each :class:`~.episode.AugmentVariant` holds a
reference that the episode task loads in its own process.
"""

from __future__ import annotations

from typing import Any

from maniwav_data.errors import ManiwavError
from maniwav_data.store.augmented import AUGMENT_DIR, RUN_FILE
from maniwav_data.store.episodes import Episode
from maniwav_data.store.workspace import Workspace

from .episode import AugmentVariant


def _describe_copies(ws: Workspace, provenance: str) -> dict[tuple[str, int], str]:
    """``{(episode_id, copy): "background 3/5 windows @ 12.1 dB SNR; robot 1/5 ..."}``."""
    from maniwav_data.augment import run_provenance

    df = run_provenance(ws, provenance)
    out: dict[tuple[str, int], str] = {}
    for (episode_id, copy), g in df.groupby(["episode_id", "copy_index"], sort=False):
        parts = []
        for source in ("background", "robot"):
            applied = g[f"{source}_applied"].astype(bool)
            if not len(g):
                continue
            text = f"{source} in {int(applied.sum())}/{len(g)} window(s)"
            if applied.any():
                text += f" at {float(g.loc[applied, f'{source}_snr_db'].mean()):.1f} dB SNR"
                clips = sorted({str(c) for c in g.loc[applied, f"{source}_clip_id"]})
                text += f" ({', '.join(clips[:3])}{', ...' if len(clips) > 3 else ''})"
            parts.append(text)
        clipped = int(g["clipped_samples"].sum())
        if clipped:
            parts.append(f"{clipped} clipped sample(s)")
        out[(str(episode_id), int(copy))] = "; ".join(parts)
    return out


def read_augmentation(
    ws: Workspace, episodes: list[Episode], drawn: set[str]
) -> tuple[dict[str, list[AugmentVariant]], dict[str, Any] | None]:
    """Variants of the ``drawn`` episodes and a summary of the run.

    Returns:
        ``({episode_id: [variant, ...]}, summary)``; summary is None when the workspace
        has no ``augment/augment.json``, ``{"error": ...}`` when it cannot be read.
    """
    if not ws.location.exists(f"{AUGMENT_DIR}/{RUN_FILE}"):
        return {}, None
    try:
        run = ws.augment_run()
        variants = ws.augmented()
        try:
            described = _describe_copies(ws, run["provenance"])
        except (ManiwavError, KeyError, OSError):
            described = {}
    except (ManiwavError, KeyError, OSError, ImportError) as err:
        return {}, {"error": str(err)}
    config = run["config"]
    mix = config.get("mix") or {}
    known = {e.episode_id for e in episodes}
    summary: dict[str, Any] = {
        "created_utc": run.get("created_utc"),
        "episodes_augmented": len(run["episodes"]),
        "episodes_failed": len(run["failed"]),
        "copies_per_episode": config["copies"],
        "variants": len(variants),
        "seed": config["seed"],
        "window_s": config["window_s"],
        "mix_channels": ", ".join(str(c) for c in config["mix_channels"]),
        "level_reference": config["level_reference"],
        "background_noise": config.get("esc50") or "none",
        "robot_noise": config.get("robot_noise") or "none",
        "episodes_not_in_table": sum(e["episode_id"] not in known for e in run["episodes"]),
    }
    for key, value in mix.items():
        if isinstance(value, str | int | float | bool) or value is None:
            summary[f"mix.{key}"] = "none" if value is None else value
    out: dict[str, list[AugmentVariant]] = {}
    for v in variants:
        if v.episode_id not in drawn:
            continue
        out.setdefault(v.episode_id, []).append(
            AugmentVariant(
                name=f"copy {v.copy_index}",
                source=v,
                sample_rate_hz=v.sample_rate_hz,
                description=described.get((v.episode_id, v.copy_index), ""),
            )
        )
    return out, {"summary": summary}
