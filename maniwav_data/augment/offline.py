"""Offline augmentation: K noisy variants of every episode, beside the originals.

Layout written by :func:`augment_workspace` (never over the recordings' own audio)::

    WORKSPACE/augment/
      augment.json              the run (schemas/augmentation.schema.json, kind
                                maniwav-augmentation): config, noise banks and their
                                fingerprints, one entry per episode, failures
      provenance.parquet        one row per episode x copy x window (provenance.py)
      episodes/<episode_id>.zarr/
        audio                   (copies, n_samples, n_mix_channels) float32, zarr v3,
                                lossless; sample i is episode audio sample
                                audio_start_sample + i; column j is workspace channel
                                mix_channels[j] (default only channel 0, the contact mic)

The episode's audio range ``[audio_start_sample, audio_stop_sample)`` is cut into windows
of ``window_s`` (default 2.0 s, the policy's audio horizon; the last may be shorter; or
the whole episode when ``window_s`` is ``None``). Window ``w`` of copy ``k`` of episode
index ``e`` is mixed with key ``(seed, e, w, k)``; the baselines (if any) are then applied
to the whole mixed episode. Each episode is a pure task, so results are the same for any
number of workers or executor.

:func:`~maniwav_data.store.augmented.read_augmented` (``Workspace.augmented()``) lists the variants for export and
training; each loads as ``(n_samples, channels) float32`` aligned sample for sample with the
episode's audio, the channels that were not mixed taken from the workspace unchanged.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import zarr

from maniwav_data.config.augment import AugmentConfig
from maniwav_data.errors import ConfigError, InputError, StorageError, WorkspaceError
from maniwav_data.execution.executor import Executor, ExecutorConfig, run_tasks
from maniwav_data.progress import ProgressCallback, ProgressEvent, no_progress
from maniwav_data.store.atomic import atomic_path
from maniwav_data.store.augmented import AUGMENT_DIR, FORMAT_VERSION, RUN_FILE
from maniwav_data.store.checked import WRITE_ALL_CHUNKS, bind_chunks, checksummed
from maniwav_data.store.episodes import Episode, select
from maniwav_data.store.location import Location
from maniwav_data.store.workspace import Recording, Workspace
from maniwav_data.version import tool_record

from .baselines import apply_baselines
from .mixer import MixKey, NoiseMixer, rms
from .noise_bank import (
    NoiseBank,
    default_cache_dir,
    load_esc50,
    load_folder_bank,
)
from .provenance import PROVENANCE_FILE, write_provenance

EPISODES_DIR = "episodes"
_CHUNK_SAMPLES = 1 << 18


@dataclass(frozen=True)
class AugmentSummary:
    """What :func:`augment_workspace` did."""

    workspace: Path | str
    out_dir: Path | str
    episodes: int
    copies: int
    windows: int
    background_applied: int
    robot_applied: int
    audio_s: float
    failed: tuple[tuple[str, str], ...] = ()


@dataclass(frozen=True)
class EpisodeTask:
    """Inputs of one episode's pure task (picklable: the workspace travels without its
    open arrays, a location as its URL; banks memory-map their cache).

    Attributes:
        workspace: the opened workspace the episode's audio is read from.
        out: the ``augment/`` folder being built; the task writes only ``store`` in it.
        store: the episode's zarr store, relative to ``out``.
    """

    workspace: Workspace
    episode: Episode
    sample_rate_hz: int
    config: AugmentConfig
    background: NoiseBank | None
    robot: NoiseBank | None
    dataset_reference_rms: float | None
    out: Location
    store: str


def window_bounds(n_samples: int, window_samples: int | None) -> list[tuple[int, int]]:
    """Half-open ``[start, stop)`` windows covering ``n_samples`` (last one may be shorter)."""
    if n_samples <= 0:
        return []
    step = n_samples if window_samples is None else max(1, window_samples)
    return [(a, min(a + step, n_samples)) for a in range(0, n_samples, step)]


def _window_samples(config: AugmentConfig, rate: int) -> int | None:
    return None if config.window_s is None else max(1, round(config.window_s * rate))


def render_episode(
    clean: np.ndarray,
    episode_index: int,
    rate: int,
    config: AugmentConfig,
    mixer: NoiseMixer,
    dataset_reference_rms: float | None = None,
) -> tuple[np.ndarray, list[dict[str, Any]]]:
    """Mix every window of every copy of one episode's ``(n, c)`` clean audio.

    Returns:
        ``(audio (copies, n, c) float32, provenance rows)``.
    """
    n, c = clean.shape
    out = np.empty((config.copies, n, c), np.float32)
    rows: list[dict[str, Any]] = []
    ref = {"episode": rms(clean), "dataset": dataset_reference_rms}.get(config.level_reference)
    for k in range(config.copies):
        for w, (a, b) in enumerate(window_bounds(n, _window_samples(config, rate))):
            key = MixKey(config.seed, episode_index, w, k)
            mixed, record = mixer(clean[a:b], key, reference_rms=ref)
            out[k, a:b] = mixed
            row = record.to_row()
            row.update(window_start_sample=a, sample_rate_hz=rate)
            rows.append(row)
        if not config.baselines.is_identity:
            # on the whole episode: the STFT mask and noisereduce would mark every window edge
            out[k] = apply_baselines(config.baselines, out[k], rate)
    return out, rows


def augment_episode(task: EpisodeTask) -> list[dict[str, Any]]:
    """The pure task: read one episode's audio, write its variants' store, return rows."""
    ep = task.episode
    ws = task.workspace
    audio = ws.read_audio(ep.recording_id, ep.audio_start_sample, ep.audio_stop_sample)
    if audio.shape[0] == 0:
        raise InputError(f"episode {ep.episode_id} has no audio samples", ws.location)
    clean = np.ascontiguousarray(audio[:, list(task.config.mix_channels)])
    mixer = NoiseMixer(task.config.mix, task.background, task.robot, task.sample_rate_hz)
    variants, rows = render_episode(
        clean, ep.episode_index, task.sample_rate_hz, task.config, mixer, task.dataset_reference_rms
    )
    for row in rows:
        row.update(episode_id=ep.episode_id, recording_id=ep.recording_id)
    # renamed into place, or uploaded with the root zarr.json last, when complete
    with task.out.output(task.store, commit_keys=("zarr.json",)) as tmp:
        group = zarr.open_group(str(tmp), mode="w", zarr_format=3)
        group.attrs.update(
            {
                "format_version": FORMAT_VERSION,
                "episode_id": ep.episode_id,
                "sample_rate_hz": task.sample_rate_hz,
                "audio_start_sample": ep.audio_start_sample,
                "audio_stop_sample": ep.audio_stop_sample,
                "mix_channels": list(task.config.mix_channels),
            }
        )
        chunks = (1, min(len(clean), _CHUNK_SAMPLES), clean.shape[1])
        # every chunk stored with its crc32c: a missing or garbled one is damage, not zeros
        group.create_array(
            "audio",
            data=variants,
            chunks=chunks,
            compressors=checksummed(),
            config=WRITE_ALL_CHUNKS,
        )
        bind_chunks(tmp, ep.episode_id)
    return rows


def _load_banks(config: AugmentConfig, rate: int) -> tuple[NoiseBank | None, NoiseBank | None]:
    cache = config.cache_dir or default_cache_dir()
    bg = robot = None
    if config.esc50 is not None:
        bg = load_esc50(
            config.esc50, rate, config.esc50_filter, config.channel_mode, config.trim_silence, cache
        )
    if config.robot_noise is not None:
        robot = load_folder_bank(
            config.robot_noise, rate, config.channel_mode, config.trim_silence, cache
        )
    return bg, robot


def _dataset_rms(ws: Workspace, episodes: list[Episode], channels: tuple[int, ...]) -> float:
    total, count = 0.0, 0
    for ep in episodes:
        a = ws.read_audio(ep.recording_id, ep.audio_start_sample, ep.audio_stop_sample)
        x = a[:, list(channels)].astype(np.float64)
        total += float(np.sum(x * x))
        count += x.size
    return (total / count) ** 0.5 if count else 0.0


@contextmanager
def _staging(loc: Location) -> Iterator[Location]:
    """Where this run builds ``augment/``: a local workspace's temporary sibling, renamed
    into place when complete. On object storage (no rename) ``augment/`` is published with
    :meth:`Location.publishing`: written in place when there is no run yet,
    else under ``augment.replacing/`` while the old run stays readable, and moved into
    place with ``augment.json`` (what readers start from) last once the block ends."""
    # the one Location made here: of the output being built, never of the workspace
    if not loc.remote:
        with atomic_path((loc / AUGMENT_DIR).local) as tmp:
            (tmp / EPISODES_DIR).mkdir(parents=True)
            yield Location(tmp)
        return
    with (loc / AUGMENT_DIR).publishing((RUN_FILE,)) as target:
        yield target


def augment_workspace(
    workspace: str | Path | Location | Workspace,
    config: AugmentConfig,
    workers: int | None = None,
    progress: ProgressCallback = no_progress,
    executor: ExecutorConfig | Executor | None = None,
) -> AugmentSummary:
    """Write ``config.copies`` augmented variants of each episode into ``WORKSPACE/augment/``.

    ``workspace`` is the workspace folder or URL, or an opened :class:`Workspace`;
    it is opened once here and handed to every episode task.

    The folder is built under a temporary name and renamed when complete; an existing one
    is replaced only with ``config.force``. An episode that fails is listed in the summary
    and ``augment.json``; the others are still written. ``executor`` runs the episode tasks
    elsewhere (a Dask cluster); its workers must reach the workspace and the noise folders.

    Raises:
        WorkspaceError: no workspace or episodes, or ``augment/`` exists without ``force``,
            or every episode failed.
        InputError, MediaError, ConfigError: bad noise folders or options.
    """
    ws = Workspace.of(workspace)
    if executor is not None:
        # the banks resolve their own folders for workers; this keeps the noise folders
        # that augment/ records absolute for a run on workers
        config = replace(
            config,
            esc50=config.esc50.resolve() if config.esc50 else None,
            robot_noise=config.robot_noise.resolve() if config.robot_noise else None,
        )
    episodes, recordings = _chosen_episodes(ws, config)
    rates = sorted({r.sample_rate_hz for r in recordings.values()})
    banks = {rate: _load_banks(config, rate) for rate in rates}
    dataset_ref = (
        _dataset_rms(ws, episodes, config.mix_channels)
        if config.level_reference == "dataset"
        else None
    )
    # one writer at a time: a second augment (or an ingest) is refused, not interleaved
    with ws.lock("augment"), _staging(ws.location) as staged:
        tasks = [
            _episode_task(ws, ep, recordings, config, banks, dataset_ref, staged) for ep in episodes
        ]
        results = _run_episodes(tasks, recordings, config, workers, executor, progress)
        if not results.entries:
            first = results.failed[0][1] if results.failed else "no episodes"
            raise WorkspaceError(f"every episode failed to augment (first: {first})", ws.location)
        _write_run(staged, config, banks[rates[0]], rates, dataset_ref, results)
    return _summary(ws, config, results)


def _chosen_episodes(
    ws: Workspace, config: AugmentConfig
) -> tuple[list[Episode], dict[str, Recording]]:
    """The episodes to augment and their recordings, checked before any work.

    Raises:
        WorkspaceError: no episodes, or ``augment/`` exists without ``config.force``.
        ConfigError: a mix channel a recording does not have.
    """
    episodes = select(ws.episodes(), list(config.episodes) if config.episodes else None)
    if not episodes:
        raise WorkspaceError("the episodes table is empty; nothing to augment", ws.location)
    if ws.location.exists(AUGMENT_DIR) and not config.force:
        raise WorkspaceError(
            "augment output exists; pass --force to replace it", ws.location.child(AUGMENT_DIR)
        )
    recordings = {e.recording_id: ws.recording(e.recording_id) for e in episodes}
    for rec in recordings.values():
        if max(config.mix_channels) >= rec.channels:
            raise ConfigError(
                f"mix channel {max(config.mix_channels)} does not exist: recording "
                f"{rec.recording_id} has {rec.channels} channel(s)"
            )
    return episodes, recordings


def _episode_task(
    ws: Workspace,
    ep: Episode,
    recordings: dict[str, Recording],
    config: AugmentConfig,
    banks: dict[int, tuple[NoiseBank | None, NoiseBank | None]],
    dataset_ref: float | None,
    staged: Location,
) -> EpisodeTask:
    """The task of episode ``ep``: the noise banks of its recording's sample rate, its
    store under ``staged``."""
    rate = recordings[ep.recording_id].sample_rate_hz
    return EpisodeTask(ws, ep, rate, config, *banks[rate], dataset_ref, staged, _store_rel(ep))


def _store_rel(ep: Episode) -> str:
    """Episode ``ep``'s variants store, relative to ``augment/``."""
    return f"{EPISODES_DIR}/{ep.episode_id}.zarr"


@dataclass(frozen=True)
class _Results:
    """What the episode tasks gave: provenance rows, ``augment.json`` entries (by episode
    index) and ``(episode_id, error)`` of the failed episodes."""

    rows: list[dict[str, Any]]
    entries: list[dict[str, Any]]
    failed: list[tuple[str, str]]


def _run_episodes(
    tasks: list[EpisodeTask],
    recordings: dict[str, Recording],
    config: AugmentConfig,
    workers: int | None,
    executor: ExecutorConfig | Executor | None,
    progress: ProgressCallback,
) -> _Results:
    """Run the episode tasks, an episode's failure listed rather than raised.

    Raises:
        StorageError: a task's; a full disk is no episode's fault.
    """
    results = _Results([], [], [])
    by_id = {task.episode.episode_id: task.episode for task in tasks}
    keyed = [(task.episode.episode_id, (task,)) for task in tasks]
    progress(ProgressEvent("augment", 0, len(tasks)))
    for done, outcome in enumerate(
        run_tasks(augment_episode, keyed, workers, executor=executor), start=1
    ):
        message = None
        if isinstance(outcome.error, StorageError):
            # stop, keeping an earlier augment/ whole (the error names the path as it
            # would be, not the temporary)
            raise outcome.error
        if outcome.error is not None:
            message = str(outcome.error) or type(outcome.error).__name__
            results.failed.append((outcome.key, message))
        else:
            assert outcome.value is not None
            results.rows.extend(outcome.value)
            ep = by_id[outcome.key]
            entry = _episode_entry(ep, recordings[ep.recording_id], config, outcome.value)
            results.entries.append(entry)
        progress(ProgressEvent("augment", done, len(tasks), outcome.key, message))
    results.entries.sort(key=lambda e: e["episode_index"])
    return results


def _episode_entry(
    ep: Episode, rec: Recording, config: AugmentConfig, rows: list[dict[str, Any]]
) -> dict[str, Any]:
    """Episode ``ep``'s entry in ``augment.json``, from its provenance ``rows``."""
    return {
        "episode_id": ep.episode_id,
        "episode_index": ep.episode_index,
        "recording_id": ep.recording_id,
        "audio_start_sample": ep.audio_start_sample,
        "audio_stop_sample": ep.audio_stop_sample,
        "sample_rate_hz": rec.sample_rate_hz,
        "channels": rec.channels,
        "copies": config.copies,
        "windows": sum(1 for r in rows if r["copy_index"] == 0),
        "store": _store_rel(ep),
    }


def _write_run(
    staged: Location,
    config: AugmentConfig,
    banks: tuple[NoiseBank | None, NoiseBank | None],
    rates: list[int],
    dataset_ref: float | None,
    results: _Results,
) -> None:
    """Write ``provenance.parquet``, then ``augment.json``: last, on object storage the
    run's commit point."""
    described = config.describe()
    bank_docs = {
        name: bank.describe() if bank is not None else None
        for name, bank in zip(("background", "robot"), banks, strict=True)
    }
    described["dataset_reference_rms"] = dataset_ref
    write_provenance(staged, results.rows, described | {"banks": bank_docs}, PROVENANCE_FILE)
    staged.write_json(
        RUN_FILE,
        {
            "format_version": FORMAT_VERSION,
            "kind": "maniwav-augmentation",
            "tool": tool_record(),
            "created_utc": datetime.now(UTC).isoformat(),
            "config": described,
            "banks": bank_docs,
            "sample_rates_hz": rates,
            "episodes": results.entries,
            "failed": [{"episode_id": k, "error": m} for k, m in sorted(results.failed)],
            "provenance": PROVENANCE_FILE,
        },
    )


def _summary(ws: Workspace, config: AugmentConfig, results: _Results) -> AugmentSummary:
    """The counts of a run written from ``results``."""
    rows, entries = results.rows, results.entries
    return AugmentSummary(
        workspace=ws.location.path,
        out_dir=(ws.location / AUGMENT_DIR).path,
        episodes=len(entries),
        copies=config.copies,
        windows=sum(1 for r in rows if r["copy_index"] == 0),
        background_applied=sum(bool(r["background_applied"]) for r in rows),
        robot_applied=sum(bool(r["robot_applied"]) for r in rows),
        audio_s=sum(
            (e["audio_stop_sample"] - e["audio_start_sample"]) / e["sample_rate_hz"]
            for e in entries
        ),
        failed=tuple(sorted(results.failed)),
    )
