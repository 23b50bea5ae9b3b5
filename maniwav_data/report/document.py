"""``report.json``'s sections (``schemas/report.schema.json``), built from what the
recording and episode passes returned: plain dicts, in manifest and episode order."""

from __future__ import annotations

from typing import Any

from maniwav_data.store.episodes import Episode
from maniwav_data.store.workspace import Workspace

from .checks import CHECKS, SEVERITIES, CheckConfig, Finding, threshold_of
from .episode import EpisodeResult
from .stats import RecordingStats

FORMAT_VERSION = 1


def stats_json(s: RecordingStats) -> dict[str, Any]:
    """A recording's measurements, channels named (``contact``, ``environment``, ...)."""
    names = ["contact", "environment"] + [f"ch{i}" for i in range(2, s.n_channels)]
    return {
        "audio_duration_s": s.audio_duration_s,
        "video_duration_s": s.video_duration_s,
        "audio_start_s": s.audio_start_s,
        "channels": [{"name": names[c], **ch.__dict__} for c, ch in enumerate(s.channels)],
        "channel_correlation": s.channel_correlation,
        "frames": dict(s.frames.__dict__),
        "imu": [dict(i.__dict__) for i in s.imu],
    }


def recording_json(record: dict[str, Any], stats: RecordingStats | None) -> dict[str, Any]:
    """One row of ``recordings``: the manifest's record and what the pass measured."""
    video = record.get("video") or {}
    audio = record.get("audio") or {}
    return {
        "recording_id": record["recording_id"],
        "session_id": record["session_id"],
        "role": record["role"],
        "status": record["status"],
        "error": record.get("error"),
        "duration_s": (record.get("container") or {}).get("duration_s"),
        "frame_rate": video.get("frame_rate"),
        "n_frames": video.get("frame_count"),
        "width": video.get("width"),
        "height": video.get("height"),
        "sample_rate_hz": audio.get("sample_rate_hz"),
        "channels": audio.get("channels"),
        "camera": record.get("camera") or {},
        "stats": None if stats is None else stats_json(stats),
    }


def _count(values: list[Any]) -> dict[str, int]:
    out: dict[str, int] = {}
    for v in values:
        if v is not None:
            out[str(v)] = out.get(str(v), 0) + 1
    return dict(sorted(out.items()))


def _cameras(ok: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Recordings per camera (model, serial, firmware)."""
    cameras: dict[tuple[Any, ...], int] = {}
    for r in ok:
        cam = r.get("camera") or {}
        key = (cam.get("model"), cam.get("serial"), cam.get("firmware"))
        cameras[key] = cameras.get(key, 0) + 1
    return [
        {"model": m, "serial": s, "firmware": f, "recordings": n}
        for (m, s, f), n in sorted(cameras.items(), key=lambda kv: str(kv[0]))
    ]


def dataset_json(
    ws: Workspace, episodes: list[Episode], source: str, stats: dict[str, RecordingStats]
) -> dict[str, Any]:
    """The ``dataset`` section: sessions, hours, and what the recordings were made with."""
    records = ws.manifest["recordings"]
    ok = [r for r in records if r["status"] == "ok"]
    per_session = _count([r["session_id"] for r in records])
    imu: list[str] = [f for r in ok for f in (r.get("imu") or {}) if f in ("ACCL", "GYRO")]
    return {
        "sessions": [
            {
                "session_id": s["session_id"],
                "layout": s["layout"],
                "recordings": per_session.get(s["session_id"], 0),
            }
            for s in ws.manifest["sessions"]
        ],
        "recordings_ok": len(ok),
        "recordings_failed": len(records) - len(ok),
        "episodes": len(episodes),
        "episodes_source": source,
        "recording_hours": sum(r["container"]["duration_s"] for r in ok) / 3600,
        "episode_hours": sum(e.duration_s for e in episodes) / 3600,
        "sample_rates_hz": _count([r["audio"]["sample_rate_hz"] for r in ok]),
        "channels": _count([r["audio"]["channels"] for r in ok]),
        # the rate the camera ran at (median frame interval); the container's own rate
        # can be an average that counts dropped frames
        "frame_rates": _count(
            [
                stats[r["recording_id"]].frames.typical_rate
                if r["recording_id"] in stats
                else r["video"]["frame_rate"]
                for r in ok
            ]
        ),
        "resolutions": _count([f"{r['video']['width']}x{r['video']['height']}" for r in ok]),
        "imu_streams": _count(imu),
        "cameras": _cameras(ok),
    }


def episode_json(e: Episode, r: EpisodeResult | None, error: str | None) -> dict[str, Any]:
    """One row of ``episodes``: the episode, and what its task measured and drew (None:
    it did not run, ``error`` says why)."""
    doc: dict[str, Any] = {
        "episode_id": e.episode_id,
        "episode_index": e.episode_index,
        "recording_id": e.recording_id,
        "task": e.task,
        "start_s": e.start_s,
        "end_s": e.end_s,
        "duration_s": e.duration_s,
        "start_frame": e.start_frame,
        "stop_frame": e.stop_frame,
        "n_frames": e.n_frames,
        "contact_share": 0.0,
        "onsets_s": [],
        "peak": None,
        "rms_db": None,
        "files": None,
        "thumbnail_times_s": [],
        "variants": [],
        "problems": [] if error is None else [error],
    }
    if r is None:
        return doc
    doc.update(
        contact_share=r.contact_share,
        onsets_s=list(r.onsets_s),
        peak=r.peak,
        rms_db=r.rms_db,
        thumbnail_times_s=list(r.thumbnail_times_s),
        variants=[v.__dict__ for v in r.variants],
        problems=list(r.problems),
    )
    if r.figure is not None:
        files = {"figure": r.figure, "thumbnails": r.thumbnails, "audio": r.audio}
        if r.spectrogram is not None:
            files["spectrogram"] = r.spectrogram
        if r.original is not None:
            files["original"] = r.original
        doc["files"] = files
    return doc


def check_table(findings: list[Finding], t: CheckConfig) -> list[dict[str, Any]]:
    """The ``checks`` section: every check, its threshold, and what it fired on."""
    out = []
    for spec in CHECKS:
        hits = [f for f in findings if f.check == spec.name]
        out.append(
            {
                "check": spec.name,
                "severity": spec.severity,
                "scope": spec.scope,
                "unit": spec.unit,
                "threshold": threshold_of(spec, t),
                "description": spec.description,
                "fired": len(hits),
                "recordings": sorted({f.recording_id for f in hits if f.episode_id is None}),
                "episodes": sorted({f.episode_id for f in hits if f.episode_id is not None}),
            }
        )
    return out


def severity_counts(findings: list[Finding]) -> dict[str, int]:
    """Findings per severity, every severity listed."""
    return {sev: sum(f.severity == sev for f in findings) for sev in SEVERITIES}


def finite(value: Any) -> Any:
    """JSON has no NaN/inf: replace them with None, recursively."""
    if isinstance(value, float):
        return value if value == value and abs(value) != float("inf") else None
    if isinstance(value, dict):
        return {k: finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [finite(v) for v in value]
    return value
