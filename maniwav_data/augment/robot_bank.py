"""Build a robot-noise bank from recordings of the robot moving.

The paper recorded ten clips of robot-motor noise on random trajectories with the contact
mic where it sits at deployment. :func:`build_robot_bank` takes such recordings (GoPro MP4s
or sound files), keeps one channel (the contact mic, channel 0, by default), optionally
resamples (soxr) and cuts them into segments, and writes a folder of 32-bit float WAVs plus
``bank.json`` (``schemas/noise_bank.schema.json``) saying where each clip came from. The
folder is a noise bank that :func:`~maniwav_data.augment.noise_bank.load_folder_bank` and
``maniwav augment --robot-noise`` read. It is built under a temporary name and renamed.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import soundfile as sf
import soxr

from maniwav_data.config.augment import RobotBankConfig
from maniwav_data.errors import InputError, ManiwavError, MediaError
from maniwav_data.media.audio import AudioDecoder
from maniwav_data.progress import ProgressCallback, ProgressEvent, no_progress
from maniwav_data.store.atomic import atomic_path, write_json_atomic
from maniwav_data.store.schema import validate
from maniwav_data.version import tool_record

from .noise_bank import (
    AUDIO_EXTENSIONS,
    BANK_FILE,
    RESAMPLER_QUALITY,
    decode_file,
    find_audio_files,
)

VIDEO_EXTENSIONS = (".mp4", ".mov")
FORMAT_VERSION = 1


@dataclass(frozen=True)
class RobotBankSummary:
    """What :func:`build_robot_bank` wrote."""

    out_dir: Path
    clips: int
    duration_s: float
    failed: tuple[tuple[str, str], ...]


def _sources(paths: list[Path]) -> list[Path]:
    exts = AUDIO_EXTENSIONS + VIDEO_EXTENSIONS
    out: list[Path] = []
    for p in paths:
        if p.is_dir():
            found = find_audio_files(p, exts)
            if not found:
                raise InputError(f"folder has no recordings ({', '.join(exts)})", p)
            out += found
        elif p.is_file():
            out.append(p)
        else:
            raise InputError("recording does not exist", p)
    seen: set[Path] = set()
    return [p for p in out if not (p.resolve() in seen or seen.add(p.resolve()))]  # type: ignore[func-returns-value]


def _decode(path: Path) -> tuple[np.ndarray, int]:
    """``(n, channels) float32`` and the rate of an MP4's audio track or a sound file."""
    if path.suffix.lower() in VIDEO_EXTENSIONS:
        with AudioDecoder(path, video_first_pts_s=0.0) as dec:
            blocks = list(dec.blocks())
            rate = dec.timing.sample_rate_hz
        return np.concatenate(blocks), rate
    return decode_file(path)


def _db(x: float) -> float | None:
    return 20.0 * np.log10(x) if x > 0 else None


def _clip_entries(
    path: Path,
    channel: int | None,
    sample_rate_hz: int | None,
    segment_s: float | None,
    min_segment_s: float,
) -> tuple[list[np.ndarray], list[dict[str, Any]], int]:
    data, rate = _decode(path)
    if channel is None:
        mono = data.mean(axis=1, dtype=np.float64).astype(np.float32)
    elif channel >= data.shape[1]:
        raise MediaError(f"has {data.shape[1]} audio channel(s), no channel {channel}", path)
    else:
        mono = np.ascontiguousarray(data[:, channel])
    out_rate = sample_rate_hz or rate
    if out_rate != rate:
        mono = soxr.resample(mono, rate, out_rate, quality=RESAMPLER_QUALITY).astype(np.float32)
    if not np.any(mono):
        raise MediaError("recording is silent on the chosen channel", path)
    seg = len(mono) if segment_s is None else max(1, round(segment_s * out_rate))
    arrays, meta = [], []
    for start in range(0, len(mono), seg):
        piece = mono[start : start + seg]
        if len(piece) < min_segment_s * out_rate or not np.any(piece):
            continue  # a short or silent tail is not a useful noise clip
        arrays.append(piece)
        r = float(np.sqrt(np.mean(piece.astype(np.float64) ** 2)))
        meta.append(
            {
                "start_s": start / out_rate,
                "duration_s": len(piece) / out_rate,
                "n_samples": len(piece),
                "sample_rate_hz": out_rate,
                "rms_dbfs": _db(r),
                "peak_dbfs": _db(float(np.max(np.abs(piece)))),
            }
        )
    if not arrays:
        raise MediaError(f"recording is shorter than {min_segment_s} s", path)
    return arrays, meta, rate


def build_robot_bank(
    sources: list[str | Path],
    out_dir: str | Path,
    config: RobotBankConfig | None = None,
    progress: ProgressCallback = no_progress,
) -> RobotBankSummary:
    """Write a robot-noise bank folder from recordings of the robot moving.

    Args:
        sources: MP4/MOV files, sound files (wav, flac, ogg, mp3) or folders of them.
        out_dir: the bank folder to create.
        config: the channel kept (0 = contact mic; ``None`` averages all), the rate
            resampled to (soxr VHQ; ``None`` keeps each file's), the clip length
            (``None`` keeps recordings whole), the shortest clip (tail) kept, and whether
            an existing ``out_dir`` is replaced (:class:`RobotBankConfig`).

    Raises:
        InputError: a source that does not exist, ``out_dir`` exists without ``force``.
        MediaError: when no source could be decoded (single failures are listed instead).
    """
    config = config or RobotBankConfig()
    channel, segment_s = config.channel, config.segment_s
    out_dir = Path(out_dir)
    if out_dir.exists() and not config.force:
        raise InputError("output folder exists; pass --force to replace it", out_dir)
    files = _sources([Path(s) for s in sources])
    if not files:
        raise InputError("no recordings given")
    clips: list[dict[str, Any]] = []
    failed: list[tuple[str, str]] = []
    used: set[str] = set()
    with atomic_path(out_dir) as tmp:
        tmp.mkdir(parents=True)
        for done, path in enumerate(files, start=1):
            message = None
            try:
                arrays, metas, _ = _clip_entries(
                    path, channel, config.sample_rate_hz, segment_s, config.min_segment_s
                )
                sha = hashlib.sha256(path.read_bytes()).hexdigest()
                stem = _unique_stem(path.stem, used)
                used.add(stem)
                clips += _write_clips(tmp, path, sha, stem, arrays, metas, channel)
            except (ManiwavError, OSError) as err:
                message = err.message if isinstance(err, ManiwavError) else str(err)
                failed.append((str(path), message))
            progress(ProgressEvent("noise-bank", done, len(files), path.name, message))
        if not clips:
            raise MediaError(f"no recording could be used (first: {failed[0][1]})", failed[0][0])
        doc = _bank_doc(channel, segment_s, clips, failed)
        validate(doc, "noise_bank", tmp / BANK_FILE)
        write_json_atomic(tmp / BANK_FILE, doc)
    return RobotBankSummary(
        out_dir=out_dir,
        clips=len(clips),
        duration_s=sum(c["duration_s"] for c in clips),
        failed=tuple(failed),
    )


def _unique_stem(stem: str, used: set[str]) -> str:
    """``stem``, or ``stem-2``, ``stem-3``, ... when sources of the same name came before."""
    name, suffix = stem, 2
    while name in used:
        name, suffix = f"{stem}-{suffix}", suffix + 1
    return name


def _write_clips(
    folder: Path,
    path: Path,
    sha: str,
    stem: str,
    arrays: list[np.ndarray],
    metas: list[dict[str, Any]],
    channel: int | None,
) -> list[dict[str, Any]]:
    """Write a source's clips as float WAVs into ``folder``; their ``bank.json`` entries."""
    clips = []
    for i, (arr, meta) in enumerate(zip(arrays, metas, strict=True)):
        name = f"{stem}.wav" if len(arrays) == 1 else f"{stem}-s{i:03d}.wav"
        sf.write(str(folder / name), arr, meta["sample_rate_hz"], subtype="FLOAT")
        clips.append(
            {
                "file": name,
                "source": str(path.resolve()),
                "source_sha256": sha,
                "source_channel": channel,
                **meta,
            }
        )
    return clips


def _bank_doc(
    channel: int | None,
    segment_s: float | None,
    clips: list[dict[str, Any]],
    failed: list[tuple[str, str]],
) -> dict[str, Any]:
    """The ``bank.json`` document (``schemas/noise_bank.schema.json``)."""
    return {
        "format_version": FORMAT_VERSION,
        "kind": "maniwav-noise-bank",
        "tool": tool_record(),
        "created_utc": datetime.now(UTC).isoformat(),
        "source_channel": channel,
        "segment_s": segment_s,
        "clips": clips,
        "failed": [{"source": s, "error": m} for s, m in failed],
    }
