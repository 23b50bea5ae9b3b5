"""The map-style torch Dataset over a umi-zarr export.

A sample (defaults: ManiWAV's policy inputs, ANCHORS section 2)::

    {"obs": {"camera0_rgb": (To, 3, S, S) float32 in [0, 1],
             "robot0_eef_pos": (To, 3) float32,             relative to the current pose
             "robot0_eef_rot_axis_angle": (To, 6) float32,  rotation 6D, relative
             "robot0_gripper_width": (To, 1) float32,       metres
             "mic_0": (200, 64) float32 AST fbank (ManiWAV's model input), or
                      (n_mels, n_frames) float32 log-mel in [-1, 1], or (n,) raw samples},
     "action": (Ta, 10) float32}                            pos (3) | rot 6D (6) | gripper (1)

with ``To = 2`` at stride 3, ``Ta = 16`` at stride 3 and 2 s of audio ending at the current
frame. Which frames and samples are read is :mod:`maniwav_data.torch.sampler`; the pose
math is :mod:`maniwav_data.torch.poses`; the features are
:func:`maniwav_data.media.features.ast_features` and :func:`maniwav_data.media.features.log_mel`.

Audio timing. The export stores the contact mic as one continuous array per channel and,
per frame, the sample where that frame's audio starts (``data/audio_frame_index``, with the
export's audio-video offset applied). The window of the current frame ``c`` is the
``n`` samples ending ``audio_end_after_frame_s`` after that index (0 by default; ``1/60``
s ends it where ManiWAV's ends). Passing ``audio_video_offset_s`` (seconds or a
``calibration.json``) re-applies another offset at load time, recomputing each frame's
sample from its own timestamp with the export's block rule, so no re-export is needed.

Noise augmentation. With a :class:`maniwav_data.augment.mixer.NoiseMixer`, the training
split overlays noise on the raw window before features are computed. The mix of sample
``i`` in epoch ``e`` uses the key ``MixKey(seed, episode, current_frame, copy_index=e)``:
it depends on the sample and the epoch only, never on which worker computes it or how many
workers there are, so a run reproduces with any ``num_workers``. Call
:meth:`ManiwavDataset.set_epoch` before each epoch; the epoch lives in shared memory, so
persistent workers see it too.
"""

from __future__ import annotations

import copy
import gc
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from torch.utils.data import Dataset, get_worker_info

from maniwav_data.config.deploy import AUDIO_FEATURES
from maniwav_data.errors import ConfigError, ExportError
from maniwav_data.media.features import (
    DEFAULT_AST,
    DEFAULT_PARAMS,
    AstConfig,
    LogMelConfig,
)

from . import normalizer as norm
from .observation import (
    GRIPPER_KEY,
    IMAGE_KEY,
    POS_KEY,
    ROT_KEY,
    NoiseReduction,
    audio_features,
    audio_keys_of,
    fill_window,
    frame_audio_sample,
    images_chw,
    obs_dict,
    window_features,
    window_span,
    window_valid,
)
from .poses import assemble
from .sampler import (
    SamplerConfig,
    action_steps,
    build_sample_index,
    image_steps,
    lowdim_steps,
    val_mask,
)
from .store import ExportReader

if TYPE_CHECKING:
    from maniwav_data.augment import MixRecord, NoiseMixer


@dataclass(frozen=True)
class DatasetConfig:
    """What a sample holds.

    Attributes:
        sampler: horizons, strides, audio window, padding, pose representation.
        audio_features: ``log_mel`` (the paper's text: Slaney log-mel, ``log_mel``
            params), ``ast`` (ManiWAV's code: its AST encoder's input, ``(200, 64)``,
            ``ast`` params) or ``raw`` (the window itself at the export's rate,
            ``(n,) float32``).
        audio_channels: export channels to load, by name; channel ``contact`` is ``mic_0``
            and ``environment`` is ``mic_1`` (the key is ``mic_<index in the export>``).
        log_mel: log-mel parameters (defaults: the paper's).
        ast: AST chain parameters (defaults: ManiWAV's, with its config's spectrogram
            range -16.0 to 10.6; put the training split's, from
            :meth:`ManiwavDataset.get_normalizer`, in ``spec_min``/``spec_max``).
        audio_video_offset_s: ``None`` keeps the offset the export applied; seconds or a
            ``calibration.json`` path re-applies that offset instead.
        noise_reduction: test-time noise reduction of each window before its features
            (:class:`~maniwav_data.torch.NoiseReduction`, ManiWAV's deployment
            parameters by default), applied after noise mixing; ``None``: off. Give the
            deployment's builder the same value.
        blas_threads: BLAS threads (numpy's OpenBLAS) of each process that builds samples,
            set on its first sample with threadpoolctl, as the reference does
            (``threadpool_limits(1)``): parallelism comes from DataLoader workers, and
            competing BLAS threads make the log-mel's matrix product several times slower.
            ``None`` leaves the process's setting alone.
        overlap_decode: outside DataLoader workers (``num_workers=0``), use threads: a
            single sample decodes its images in a pool thread while its audio features are
            computed, and a batch (DataLoader's ``__getitems__``) is built ``threads``
            samples at a time (JPEG XL decoding, FFTs and matrix products release the
            GIL). Workers never start threads (they already keep the cores busy).
        threads: size of that pool; ``None``: the CPUs this process may run on (at most
            8).
        val_ratio: share of episodes held out by :meth:`ManiwavDataset.get_validation_dataset`.
        seed: seed of the episode split (the reference's ``get_val_mask``) and of the noise
            mixing keys.
    """

    sampler: SamplerConfig = field(default_factory=SamplerConfig)
    audio_features: str = "log_mel"
    audio_channels: tuple[str, ...] = ("contact",)
    log_mel: LogMelConfig = DEFAULT_PARAMS
    ast: AstConfig = DEFAULT_AST
    audio_video_offset_s: float | str | Path | None = None
    noise_reduction: NoiseReduction | None = None
    blas_threads: int | None = 1
    overlap_decode: bool = True
    threads: int | None = None
    val_ratio: float = 0.0
    seed: int = 42

    def __post_init__(self) -> None:
        if self.audio_features not in AUDIO_FEATURES:
            raise ConfigError(
                f"audio_features must be one of {AUDIO_FEATURES}, got {self.audio_features!r}"
            )
        if not self.audio_channels:
            raise ConfigError("audio_channels must name at least one channel")
        if not 0.0 <= self.val_ratio < 1.0:
            raise ConfigError(f"val_ratio must be in [0, 1), got {self.val_ratio}")
        if self.threads is not None and self.threads < 1:
            raise ConfigError(f"threads must be >= 1 or None, got {self.threads}")
        if self.blas_threads is not None and self.blas_threads < 1:
            raise ConfigError(f"blas_threads must be >= 1 or None, got {self.blas_threads}")


@dataclass(frozen=True)
class SampleInfo:
    """Where sample ``index`` comes from (for tests, debugging and provenance).

    Attributes:
        episode: the episode's position in the export (``meta/episode_ends`` order).
        episode_id: its id in the export info (``+<variant>`` for an augmented variant).
        current_frame: the anchor frame (export frame index).
        image_frames, lowdim_frames, action_frames: export frame indices read.
        audio_window: ``(lo, hi)`` samples of the continuous audio the window spans.
        audio_valid: ``(lo, hi)`` the episode's part of the continuous audio; the window
            is zero outside it.
        epoch: the epoch in force.
        mix: the noise draws (``None`` without a mixer or on the validation split).
    """

    index: int
    episode: int
    episode_id: str
    current_frame: int
    image_frames: np.ndarray
    lowdim_frames: np.ndarray
    action_frames: np.ndarray
    audio_window: tuple[int, int]
    audio_valid: tuple[int, int]
    epoch: int
    mix: MixRecord | None = None


def _source_groups(info: dict[str, Any]) -> np.ndarray:
    """``(E,) int64`` group of each export episode: variants share their original's group,
    so an episode-level split never puts an augmented copy on the other side."""
    ids: dict[str, int] = {}
    return np.array(
        [ids.setdefault(str(e["episode_id"]), len(ids)) for e in info["episodes"]], np.int64
    )


class ManiwavDataset(Dataset[dict[str, Any]]):
    """Training samples of a umi-zarr export (folder or ``.zarr.zip``), read lazily.

    Args:
        path: the export.
        config: what a sample holds (:class:`DatasetConfig`).
        mixer: online noise augmentation for the training split (``None``: off).

    Raises:
        InputError, SchemaError: the path is not a maniwav umi-zarr export.
        ExportError: the export has no poses (``robot0_*``), so no actions can be built.
        ConfigError: unknown audio channel, mixer at another sample rate, bad options.
    """

    def __init__(
        self,
        path: str | Path,
        config: DatasetConfig | None = None,
        mixer: NoiseMixer | None = None,
    ) -> None:
        # PyAV filter graphs (decoding, the export) are reference cycles holding FFmpeg
        # threads; left to a DataLoader worker forked from this process, its garbage
        # collector would free them there and hang joining threads that do not exist in
        # the child. Collect them here, in the process that owns the threads.
        gc.collect()
        self.path = Path(path)
        self.config = config or DatasetConfig()
        self.mixer = mixer
        self._reader_obj: ExportReader | None = None
        self._reader_pid = -1
        self._blas_pid = -1
        self._pool: ThreadPoolExecutor | None = None
        self._pool_pid = -1
        reader = self._reader()
        if not reader.has_poses:
            raise ExportError(
                "export has no poses (robot0_* arrays): actions cannot be built; split with "
                "poses (a UMI dataset plan) before exporting",
                self.path,
            )
        self.audio_keys = audio_keys_of(reader.channel_names, self.config.audio_channels)
        self.sample_rate_hz = reader.sample_rate_hz
        if mixer is not None and mixer.sample_rate_hz not in (None, self.sample_rate_hz):
            raise ConfigError(
                f"noise banks are at {mixer.sample_rate_hz} Hz but the export's audio is at "
                f"{self.sample_rate_hz} Hz; load the banks at {self.sample_rate_hz} Hz"
            )
        self.window_samples = self.config.sampler.audio_window_samples(self.sample_rate_hz)
        self.end_after_frame_samples = self.config.sampler.audio_end_samples(self.sample_rate_hz)
        self.episode_ids = [
            str(e["episode_id"]) + (f"+{e['variant']}" if e["variant"] else "")
            for e in reader.info["episodes"]
        ]
        self.offset_s, self.offset_source = self._resolve_offset(reader)
        self.audio_start_index = self._audio_start_index(reader, self.offset_s)
        ends = reader.audio_episode_ends
        self.audio_bounds = np.stack([np.concatenate([[0], ends[:-1]]), ends], axis=1)
        groups = _source_groups(reader.info)
        held_out = val_mask(
            int(groups.max()) + 1 if len(groups) else 0, self.config.val_ratio, self.config.seed
        )
        self.val_episode_mask = held_out[groups] if len(groups) else np.zeros(0, bool)
        self.split = "train"
        self.index = build_sample_index(
            reader.episode_ends, ~self.val_episode_mask, self.config.sampler
        )
        # shared memory: a persistent worker reads the epoch the main process set last
        self._epoch = torch.zeros(1, dtype=torch.int64).share_memory_()

    # ---- process-local store -------------------------------------------------------------

    def _reader(self) -> ExportReader:
        """This process's reader, opened on first use (never one inherited through fork)."""
        pid = os.getpid()
        if self._reader_obj is None or self._reader_pid != pid:
            self._reader_obj = ExportReader(self.path)
            self._reader_pid = pid
        return self._reader_obj

    def _limit_blas(self) -> None:
        """Apply ``blas_threads`` once per process, on its first sample."""
        pid = os.getpid()
        if self.config.blas_threads is not None and self._blas_pid != pid:
            from threadpoolctl import threadpool_limits  # a dependency of librosa's

            threadpool_limits(limits=self.config.blas_threads, user_api="blas")
            self._blas_pid = pid

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_reader_obj"] = None
        state["_reader_pid"] = -1
        state["_pool"] = None
        state["_pool_pid"] = -1
        return state

    def close(self) -> None:
        """Close this process's store handle (reopened on the next access)."""
        if self._reader_obj is not None and self._reader_pid == os.getpid():
            self._reader_obj.close()
        self._reader_obj = None

    # ---- timing ----------------------------------------------------------------------------

    def _resolve_offset(self, reader: ExportReader) -> tuple[float, str]:
        if self.config.audio_video_offset_s is None:
            return reader.offset_s, "export"
        try:
            # the store layer's resolver (calibration files, URLs): the full toolkit's, not
            # part of the training adapter's distribution (adapter/pyproject.toml)
            from maniwav_data.store.offset import resolve_offset_s
        except ImportError as err:
            raise ConfigError(
                "audio_video_offset_s needs the full maniwav-data package (pip install -e "
                "'.[torch]'); with the adapter alone, export with --latency instead"
            ) from err
        return resolve_offset_s(self.config.audio_video_offset_s)

    @staticmethod
    def _audio_start_index(reader: ExportReader, offset_s: float) -> np.ndarray:
        """``(N,) int64`` sample of the continuous audio where each frame's audio starts.

        With the export's own offset this is ``data/audio_frame_index``; another offset is
        applied through the export's block rule, from each frame's own timestamp:
        ``round((t_k + offset - audio_start_s) * rate)`` in recording samples, moved into
        the episode's slice of the continuous audio.
        """
        exported = np.asarray(reader.rows("audio_frame_index"), np.int64)
        if offset_s == reader.offset_s:
            return exported
        times = np.asarray(reader.rows("frame_time_s"), np.float64)
        rate = reader.sample_rate_hz
        out = np.empty_like(exported)
        frame_lo = 0
        for e, ep in enumerate(reader.info["episodes"]):
            frame_hi = int(reader.episode_ends[e])
            audio_base = int(reader.audio_episode_ends[e - 1]) if e else 0
            rec = frame_audio_sample(times[frame_lo:frame_hi], offset_s, ep["audio_start_s"], rate)
            out[frame_lo:frame_hi] = audio_base + rec - int(ep["audio_start_sample"])
            frame_lo = frame_hi
        return out

    # ---- epochs and splits ----------------------------------------------------------------

    def set_epoch(self, epoch: int) -> None:
        """Set the epoch used in the noise keys (call before iterating a DataLoader)."""
        if epoch < 0:
            raise ConfigError(f"epoch must be >= 0, got {epoch}")
        self._epoch[0] = int(epoch)

    @property
    def epoch(self) -> int:
        return int(self._epoch[0])

    def get_validation_dataset(self) -> ManiwavDataset:
        """The held-out episodes (``val_ratio``, ``seed``), without noise augmentation.

        Episodes are split, never frames: no validation sample shares an episode (or an
        augmented copy of one) with a training sample.
        """
        val = copy.copy(self)
        val.split = "val"
        val.mixer = None
        val.index = build_sample_index(
            self._reader().episode_ends, self.val_episode_mask, self.config.sampler
        )
        return val

    # ---- samples ---------------------------------------------------------------------------

    def __len__(self) -> int:
        return len(self.index)

    def _steps(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        s = self.config.sampler
        cur, start, end = rows[..., 0], rows[..., 1], rows[..., 2]
        return (
            image_steps(cur, start, s.obs_horizon, s.obs_stride),
            lowdim_steps(cur, start, end, s.obs_horizon, s.obs_stride),
            action_steps(cur, end, s.action_horizon, s.action_stride),
        )

    def _lowdim(
        self, lowdim: np.ndarray, action: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        reader = self._reader()
        pos, rot = reader.rows(POS_KEY), reader.rows(ROT_KEY)
        grip = reader.rows(GRIPPER_KEY).reshape(-1, 1)
        pose = np.concatenate([pos, rot], axis=-1)
        return assemble(
            pose[lowdim], grip[lowdim], pose[action], grip[action], self.config.sampler.pose_repr
        )

    def _audio_window(self, i: int) -> tuple[np.ndarray, tuple[int, int], tuple[int, int]]:
        """``(n, n_channels) float32`` clean window of sample ``i`` and its ranges."""
        cur, e = int(self.index[i, 0]), int(self.index[i, 3])
        lo, hi = window_span(
            int(self.audio_start_index[cur]), self.end_after_frame_samples, self.window_samples
        )
        valid = (int(self.audio_bounds[e, 0]), int(self.audio_bounds[e, 1]))
        reader = self._reader()
        names = list(self.audio_keys)
        window = fill_window(
            lo, hi, valid, len(names), lambda c, a, b: reader.audio(names[c], a, b)
        )
        return window, (lo, hi), valid

    def _mix(self, i: int, window: np.ndarray) -> tuple[np.ndarray, MixRecord | None]:
        if self.mixer is None or self.split != "train":
            return window, None
        from maniwav_data.augment import MixKey  # the augment stage is only needed when mixing

        cur, e = int(self.index[i, 0]), int(self.index[i, 3])
        key = MixKey(self.config.seed, e, cur, self.epoch)
        return self.mixer(window, key, sample_rate_hz=self.sample_rate_hz)

    def audio_features(self, window: np.ndarray) -> np.ndarray:
        """Features of a ``(n,)`` mono window: ``(200, 64)`` AST fbank, ``(n_mels,
        n_frames)`` log-mel, or ``(n,)`` raw."""
        c = self.config
        return audio_features(window, self.sample_rate_hz, c.audio_features, c.ast, c.log_mel)

    def describe(self, i: int) -> SampleInfo:
        """Which frames and samples sample ``i`` reads, and its noise draws."""
        i = self._check_index(i)
        image, lowdim, action = self._steps(self.index[i])
        window, span, valid = self._audio_window(i)
        _, record = self._mix(i, window)
        e = int(self.index[i, 3])
        return SampleInfo(
            index=i,
            episode=e,
            episode_id=self.episode_ids[e],
            current_frame=int(self.index[i, 0]),
            image_frames=image,
            lowdim_frames=lowdim,
            action_frames=action,
            audio_window=span,
            audio_valid=valid,
            epoch=self.epoch,
            mix=record,
        )

    def _check_index(self, i: int) -> int:
        n = len(self.index)
        if not -n <= i < n:
            raise IndexError(f"sample {i} out of range for a dataset of {n} samples")
        return int(i) % n

    def _images(self, frames_idx: np.ndarray) -> np.ndarray:
        """``(To, 3, S, S) float32`` in ``[0, 1]`` of the given frames."""
        return images_chw(self._reader().frames(frames_idx))  # from (To, S, S, 3) uint8

    def _sample_audio(self, i: int) -> list[np.ndarray]:
        """The features of sample ``i``'s window, one array per audio channel."""
        window, span, valid = self._audio_window(i)
        window, _ = self._mix(i, window)
        c = self.config
        return window_features(
            window,
            self.sample_rate_hz,
            c.audio_features,
            c.ast,
            c.log_mel,
            c.noise_reduction,
            valid=window_valid(*span, valid),
        )

    def _thread_pool(self) -> ThreadPoolExecutor | None:
        """This process's sample-building threads, in a process that is not a DataLoader
        worker (workers already use every core); None when threads are off."""
        if not self.config.overlap_decode or get_worker_info() is not None:
            return None
        self._reader()  # opened here, before any pool thread could race to open its own
        pid = os.getpid()
        if self._pool is None or self._pool_pid != pid:
            n = self.config.threads or min(8, len(os.sched_getaffinity(0)))
            self._pool = ThreadPoolExecutor(max_workers=max(1, n), thread_name_prefix="maniwav")
            self._pool_pid = pid
        return self._pool

    def __getitem__(self, i: int) -> dict[str, Any]:
        return self.__getitems__([i])[0]

    def __getitems__(self, indices: list[int]) -> list[dict[str, Any]]:
        """The samples of a batch (DataLoader fetches a batch with one call).

        The index math and the pose math run once for the whole batch (numpy over a
        leading batch axis: per sample, scipy's rotations and the small matrix products
        cost more in call overhead than in arithmetic). Image decoding and the audio
        features are per sample; outside DataLoader workers they run in this process's
        pool (JPEG and JPEG XL decoding, FFTs and matrix products release the GIL) while this
        thread does the poses and the first sample's audio. Each sample's arrays are
        computed by the same calls whatever the batch, so ``ds[i]`` equals
        ``ds.__getitems__([..., i, ...])`` at ``i``'s place exactly.
        """
        ids = [self._check_index(i) for i in indices]
        if not ids:
            return []
        pool = self._thread_pool()
        self._limit_blas()
        image, lowdim, action = self._steps(self.index[ids])
        if pool is not None:
            rgb_jobs = [pool.submit(self._images, frames) for frames in image]
            audio_jobs = [pool.submit(self._sample_audio, i) for i in ids[1:]]
        eef_pos, eef_rot, grip, act = self._lowdim(lowdim, action)
        audio = [self._sample_audio(ids[0])]
        if pool is not None:
            audio += [job.result() for job in audio_jobs]
            rgb = [job.result() for job in rgb_jobs]
        else:
            audio += [self._sample_audio(i) for i in ids[1:]]
            rgb = [self._images(frames) for frames in image]
        samples = []
        for b in range(len(ids)):
            obs = obs_dict(
                rgb[b], eef_pos[b], eef_rot[b], grip[b], list(self.audio_keys.values()), audio[b]
            )
            samples.append({"obs": obs, "action": torch.from_numpy(act[b])})
        return samples

    # ---- normalization ----------------------------------------------------------------------

    def get_normalizer(
        self, batch_samples: int = 4096, spec_stats: bool | None = None
    ) -> norm.Normalizer:
        """Normalizer statistics over this split's samples (see
        :mod:`maniwav_data.torch.normalizer` for the choices).

        Args:
            batch_samples: samples per vectorised step of the low-dim pass.
            spec_stats: compute ``Normalizer.spec_stats`` (ManiWAV's ``spec_stats.pkl``:
                min, max, mean, std of the unscaled AST fbank of every sample's clean
                window); ``None``: only with ``audio_features="ast"``. This pass reads every
                sample's audio (no images); the low-dim pass reads neither.
        """
        if not len(self.index):
            raise ConfigError("the dataset has no samples to compute statistics of")
        acc = {
            POS_KEY: norm.RunningStats(3),
            ROT_KEY: norm.RunningStats(6),
            GRIPPER_KEY: norm.RunningStats(1),
            "action": norm.RunningStats(10),
        }
        for lo in range(0, len(self.index), batch_samples):
            _, lowdim, action = self._steps(self.index[lo : lo + batch_samples])
            eef_pos, eef_rot, grip, act = self._lowdim(lowdim, action)
            for key, values in (
                (POS_KEY, eef_pos),
                (ROT_KEY, eef_rot),
                (GRIPPER_KEY, grip),
                ("action", act),
            ):
                acc[key].add(values)
        a = acc["action"].stats()
        fields = {
            POS_KEY: norm.range_field(acc[POS_KEY].stats()),
            ROT_KEY: norm.identity_field(acc[ROT_KEY].stats()),
            GRIPPER_KEY: norm.range_field(acc[GRIPPER_KEY].stats()),
            "action": norm.concat_fields(
                [
                    norm.range_field({k: v[:3] for k, v in a.items()}),
                    norm.identity_field({k: v[3:9] for k, v in a.items()}),
                    norm.range_field({k: v[9:] for k, v in a.items()}),
                ]
            ),
            IMAGE_KEY: norm.identity_field(norm.nominal_stats(0.0, 1.0)),
        }
        for key in self.audio_keys.values():
            fields[key] = norm.identity_field(norm.nominal_stats(-1.0, 1.0))
        if spec_stats is None:
            spec_stats = self.config.audio_features == "ast"
        return norm.Normalizer(fields, self.spec_stats() if spec_stats else {})

    def spec_stats(self) -> dict[str, dict[str, float]]:
        """``{audio key: {"min", "max", "mean", "std"}}`` of the unscaled AST log fbank
        (``(200, 64)`` per window, its zero padding rows included as in ManiWAV) over every
        sample of this split, from the clean windows (ManiWAV's pass runs through its
        training ``__getitem__``, so its statistics also see random noise mixes; ours are
        the same for every run)."""
        acc = {key: norm.ScalarStats() for key in self.audio_keys.values()}
        self._limit_blas()
        c = self.config
        for i in range(len(self.index)):
            window, span, valid = self._audio_window(i)
            fbanks = window_features(
                window,
                self.sample_rate_hz,
                "ast",
                c.ast,
                c.log_mel,
                c.noise_reduction,
                valid=window_valid(*span, valid),
                scale=False,
            )
            for k, key in enumerate(acc):
                acc[key].add(fbanks[k])
        return {key: a.stats() for key, a in acc.items()}
