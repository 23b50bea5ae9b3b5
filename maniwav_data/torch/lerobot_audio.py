"""Contiguous audio windows (or their features) for the items of a LeRobot export.

LeRobot 0.4.x has no audio type. A maniwav ``--format lerobot`` export gives it audio two
ways:

- with ``--lerobot-audio-blocks``, ``observation.audio.mic_<k>`` is a plain per-frame
  ``(samples_per_block,) float32`` feature (frame k's block by the block rule), which
  ``LeRobotDataset`` loads and windows with ``delta_timestamps`` as it is:
  ``delta_timestamps={"observation.audio.mic_0": [(j - 119) / fps for j in range(120)]}``
  gives ManiWAV's ``(120, 800)`` blocks;
- :class:`LeRobotAudioWindows` wraps a ``LeRobotDataset`` of the export and adds to each
  item ``observation.audio.<channel>`` (LeRobot's audio branch's key): the contiguous
  window of the item's frame, read from the export's audio files (``audio/``), raw or as
  ``ast``/``log_mel`` features. The window is :class:`ManiwavDataset`'s for the same frame
  and settings: the ``audio_window_s`` of samples ending ``audio_end_after_frame_s`` after
  the frame's block start (``audio_sample_index``), zero outside the episode's audio. With
  ``audio_end_after_frame_s = samples_per_block / rate`` (``1/60`` s at 48 kHz, 800
  samples) it ends where the last of the blocks above ends, as ManiWAV's window does.

The window belongs to the item's own frame (delta 0), whatever ``delta_timestamps`` the
wrapped dataset applies to its other keys; its is-pad flag
``observation.audio.<channel>_is_pad`` is true where the window reaches outside the
episode's audio (those samples are zeros, as in :class:`ManiwavDataset`).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from maniwav_data.errors import ConfigError, ExportError
from maniwav_data.media.features import (
    DEFAULT_AST,
    DEFAULT_PARAMS,
    AstConfig,
    LogMelConfig,
    ast_features,
    log_mel,
)

from .sampler import cut_window

AUDIO_PREFIX = "observation.audio."
EPISODES_GLOB = "meta/episodes/*/*.parquet"
DATA_GLOB = "data/*/*.parquet"


def _read_info(root: Path) -> dict[str, Any]:
    path = root / "meta" / "info.json"
    try:
        info: dict[str, Any] = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise ExportError(f"not a LeRobot export ({err})", path) from err
    if "maniwav" not in info:
        raise ExportError("info.json has no 'maniwav' section: not a maniwav export", path)
    return info


class LeRobotAudioWindows(torch.utils.data.Dataset):  # type: ignore[type-arg]
    """A ``LeRobotDataset`` of a maniwav LeRobot export with audio windows per item.

    Args:
        dataset: the wrapped dataset (``lerobot.datasets.lerobot_dataset.LeRobotDataset``
            or anything whose items carry ``index``, with ``root`` the export folder).
        channels: export channels (``contact``, ``environment``) to add.
        audio_features: ``raw`` (``(n,)`` samples), ``ast`` (``(200, 64)``, ManiWAV's
            model input) or ``log_mel`` (``(64, 201)``), as :class:`DatasetConfig`'s.
        audio_window_s, audio_end_after_frame_s: as :class:`SamplerConfig`'s (defaults: 2 s
            ending at the frame's block start).
        ast, log_mel: feature parameters.
        root: the export folder; None: ``dataset.root``.

    Raises:
        ExportError: the folder is not a maniwav LeRobot export, or lacks the audio files.
        ConfigError: unknown channel or feature kind.
    """

    def __init__(
        self,
        dataset: Any,
        channels: Sequence[str] = ("contact",),
        audio_features: str = "raw",
        audio_window_s: float = 2.0,
        audio_end_after_frame_s: float = 0.0,
        ast: AstConfig = DEFAULT_AST,
        log_mel: LogMelConfig = DEFAULT_PARAMS,
        root: str | Path | None = None,
    ) -> None:
        import pyarrow.parquet as pq  # LeRobot's own dependency (its tables are parquet)

        if audio_features not in ("raw", "ast", "log_mel"):
            raise ConfigError(f"audio_features must be raw, ast or log_mel, got {audio_features!r}")
        self.dataset = dataset
        self.root = Path(root if root is not None else dataset.root)
        info = _read_info(self.root)
        details = info["maniwav"]
        self.sample_rate_hz = int(details["audio_capture_sample_rate_hz"])
        self.declared_rate_hz = int(details["audio_declared_sample_rate_hz"])
        known = [k[len(AUDIO_PREFIX) :] for k in details.get("audio_features", {})]
        for name in channels:
            if name not in known:
                raise ConfigError(f"export has no audio channel {name!r} (it has {known})")
        self.keys = [AUDIO_PREFIX + name for name in channels]
        self.audio_features = audio_features
        self.ast, self.log_mel = ast, log_mel
        self.window_samples = round(audio_window_s * self.sample_rate_hz)
        self.end_after_frame_samples = round(audio_end_after_frame_s * self.sample_rate_hz)
        self.audio_path = str(info["audio_path"])

        episodes = [pq.read_table(p) for p in sorted(self.root.glob(EPISODES_GLOB))]
        if not episodes:
            raise ExportError("no episodes table (meta/episodes/)", self.root)
        self.episodes: dict[int, dict[str, Any]] = {}
        for table in episodes:
            for row in table.to_pylist():
                self.episodes[int(row["episode_index"])] = row
        columns = ["index", "episode_index", "audio_sample_index"]
        rows = [pq.read_table(p, columns=columns) for p in sorted(self.root.glob(DATA_GLOB))]
        index = np.concatenate([t.column("index").to_numpy() for t in rows])
        n = int(index.max()) + 1 if len(index) else 0
        self.frame_episode = np.full(n, -1, np.int64)
        self.frame_start = np.zeros(n, np.int64)
        self.frame_episode[index] = np.concatenate(
            [t.column("episode_index").to_numpy() for t in rows]
        )
        self.frame_start[index] = np.concatenate(
            [t.column("audio_sample_index").to_numpy() for t in rows]
        )

    def __len__(self) -> int:
        return len(self.dataset)

    def _episode_audio(self, episode: int, key: str) -> tuple[Path, int, int]:
        """The file holding channel ``key`` of ``episode`` and the episode's sample range
        in it (the declared rate converts the table's timestamps back to samples)."""
        row = self.episodes[episode]
        path = self.root / self.audio_path.format(
            audio_key=key,
            chunk_index=int(row[f"audio/{key}/chunk_index"]),
            file_index=int(row[f"audio/{key}/file_index"]),
        )
        lo = round(float(row[f"audio/{key}/from_timestamp"]) * self.declared_rate_hz)
        hi = round(float(row[f"audio/{key}/to_timestamp"]) * self.declared_rate_hz)
        return path, lo, hi

    def window(self, index: int, key: str) -> tuple[np.ndarray, bool]:
        """``((n,) float32, padded)``: the window of dataset frame ``index`` (the global
        ``index`` column) for channel key ``key``, and whether it reaches outside the
        episode's audio."""
        import soundfile as sf  # LeRobot's and maniwav's WAV reader

        if not 0 <= index < len(self.frame_episode) or self.frame_episode[index] < 0:
            raise IndexError(f"frame {index} is not in the export")
        path, valid_lo, valid_hi = self._episode_audio(int(self.frame_episode[index]), key)
        hi = int(self.frame_start[index]) + self.end_after_frame_samples
        lo = hi - self.window_samples
        (r_lo, r_hi), (o_lo, o_hi) = cut_window(lo, hi, valid_lo, valid_hi)
        out = np.zeros(self.window_samples, np.float32)
        if r_hi > r_lo:
            try:
                data = sf.read(str(path), start=r_lo, stop=r_hi, dtype="float32")[0]
            except (sf.LibsndfileError, OSError) as err:
                raise ExportError(f"audio file unreadable ({err})", path) from err
            if len(data) != r_hi - r_lo:
                raise ExportError(
                    f"audio file ends before sample {r_hi} (read {len(data)} of {r_hi - r_lo})",
                    path,
                )
            out[o_lo:o_hi] = data
        return out, (o_lo, o_hi) != (0, self.window_samples)

    def features(self, window: np.ndarray) -> np.ndarray:
        """The configured features of a ``(n,)`` window (as :class:`ManiwavDataset`'s)."""
        if self.audio_features == "ast":
            return ast_features(window, self.sample_rate_hz, self.ast)
        if self.audio_features == "log_mel":
            return log_mel(window, self.sample_rate_hz, self.log_mel)
        return window

    def __getitem__(self, i: int) -> dict[str, Any]:
        item = dict(self.dataset[i])
        index = int(item["index"])
        for key in self.keys:
            window, padded = self.window(index, key)
            item[key] = torch.from_numpy(np.ascontiguousarray(self.features(window)))
            item[f"{key}_is_pad"] = torch.tensor(padded)
        return item
