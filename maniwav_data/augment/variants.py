"""Read what ``augment`` wrote: the variants (for export and training) and exact rebuilds.

:func:`read_augmented` lists every variant of every augmented episode as an
:class:`AugmentedVariant`, whose :meth:`~AugmentedVariant.load` returns
``(n_samples, channels) float32`` aligned sample for sample with the episode's audio range
in the workspace. :func:`rebuild_variant` re-creates a variant from the provenance table,
the original audio and the noise files alone, bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import zarr

from maniwav_data.store.checked import CheckedArray, open_checked
from maniwav_data.store.location import Location
from maniwav_data.store.workspace import Workspace

from ..errors import InputError, SchemaError, WorkspaceError
from .baselines import BaselineConfig
from .mixer import MixConfig, MixRecord, NoiseMixer
from .noise_bank import Esc50Filter, NoiseBank, load_esc50, load_folder_bank
from .offline import AUGMENT_DIR, FORMAT_VERSION, RUN_FILE
from .provenance import PROVENANCE_FILE, read_provenance

_REPAIR = "re-run `maniwav augment --force`"


@dataclass(frozen=True)
class AugmentedVariant:
    """One augmented copy of one episode.

    Attributes:
        copy_index: 0-based copy number.
        audio_start_sample, audio_stop_sample: the episode's range in the recording's audio.
        channels: the recording's channel count (what :meth:`load` returns).
        mix_channels: the channels that carry noise; the others are the originals.
        store: the episode's zarr store (array ``audio`` of shape (copies, n, len(mix_channels))).
    """

    workspace_root: Path | str
    episode_id: str
    episode_index: int
    recording_id: str
    copy_index: int
    audio_start_sample: int
    audio_stop_sample: int
    sample_rate_hz: int
    channels: int
    mix_channels: tuple[int, ...]
    store: Path | str = field(repr=False)

    @property
    def n_samples(self) -> int:
        return self.audio_stop_sample - self.audio_start_sample

    def audio_array(self) -> CheckedArray:
        """The episode's ``(copies, n_samples, len(mix_channels))`` array (lazy; the store
        may be on object storage), checked whole.

        Raises:
            WorkspaceError: when the store is missing.
            StoredDataError: when a chunk is missing or, when read, cannot be decoded.
        """
        try:
            group = zarr.open_group(str(self.store).rstrip("/"), mode="r")
        except (FileNotFoundError, zarr.errors.BaseZarrError) as err:
            raise WorkspaceError(f"augmented audio is missing ({err})", self.store) from err
        return open_checked(group, "audio", self.store, _REPAIR)

    def load_mixed(self) -> np.ndarray:
        """``(n_samples, len(mix_channels)) float32``: only the augmented channels."""
        arr = self.audio_array()
        if arr.shape[1:] != (self.n_samples, len(self.mix_channels)):
            raise SchemaError(
                f"augmented audio has shape {arr.shape}, expected "
                f"(copies, {self.n_samples}, {len(self.mix_channels)})",
                self.store,
            )
        return arr[self.copy_index]

    def load(self) -> np.ndarray:
        """``(n_samples, channels) float32``: the episode's audio with the mixed channels
        replaced by this variant's."""
        ws = Workspace.open(self.workspace_root)
        out = ws.read_audio(self.recording_id, self.audio_start_sample, self.audio_stop_sample)
        out[:, list(self.mix_channels)] = self.load_mixed()
        return out


def read_run(workspace_root: str | Path) -> dict[str, Any]:
    """The validated ``augment/augment.json``.

    Raises:
        WorkspaceError: when the workspace has not been augmented.
        SchemaError: when it does not validate or is of another format version.
    """
    loc = Location(workspace_root)
    rel = f"{AUGMENT_DIR}/{RUN_FILE}"
    path = loc.child(rel)
    try:
        doc = loc.read_json(rel, "augmentation")
    except (FileNotFoundError, IsADirectoryError, NotADirectoryError):
        raise WorkspaceError(
            "no augmented variants; run `maniwav augment` first", loc.child(AUGMENT_DIR)
        ) from None
    if doc["kind"] != "maniwav-augmentation" or doc["format_version"] != FORMAT_VERSION:
        raise SchemaError(f"not an augmentation run of format {FORMAT_VERSION}", path)
    return doc


def read_augmented(workspace_root: str | Path) -> list[AugmentedVariant]:
    """Every variant, ordered by episode index then copy index (``[]`` before augment).

    Raises:
        SchemaError: when ``augment.json`` does not validate.
    """
    loc = Location(workspace_root)
    if not loc.exists(f"{AUGMENT_DIR}/{RUN_FILE}"):
        return []
    doc = read_run(loc.path)
    mix_channels = tuple(int(c) for c in doc["config"]["mix_channels"])
    out = []
    for e in sorted(doc["episodes"], key=lambda e: e["episode_index"]):
        for k in range(int(e["copies"])):
            out.append(
                AugmentedVariant(
                    workspace_root=loc.path,
                    episode_id=e["episode_id"],
                    episode_index=int(e["episode_index"]),
                    recording_id=e["recording_id"],
                    copy_index=k,
                    audio_start_sample=int(e["audio_start_sample"]),
                    audio_stop_sample=int(e["audio_stop_sample"]),
                    sample_rate_hz=int(e["sample_rate_hz"]),
                    channels=int(e["channels"]),
                    mix_channels=mix_channels,
                    store=loc.child(f"{AUGMENT_DIR}/{e['store']}"),
                )
            )
    return out


def mix_config_from_dict(doc: dict[str, Any]) -> MixConfig:
    return MixConfig(**doc)


def _reload_banks(
    config: dict[str, Any], rate: int, cache_dir: str | Path | None
) -> tuple[NoiseBank | None, NoiseBank | None]:
    banks: list[NoiseBank | None] = []
    for name, root in (("background", config["esc50"]), ("robot", config["robot_noise"])):
        if root is None:
            banks.append(None)
            continue
        if name == "background":
            f = config["esc50_filter"]
            flt = Esc50Filter(
                categories=tuple(f["categories"]) if f.get("categories") else None,
                targets=tuple(f["targets"]) if f.get("targets") else None,
                folds=tuple(f["folds"]) if f.get("folds") else None,
                esc10=f.get("esc10"),
            )
            bank = load_esc50(
                root, rate, flt, config["channel_mode"], config["trim_silence"], cache_dir
            )
        else:
            bank = load_folder_bank(
                root, rate, config["channel_mode"], config["trim_silence"], cache_dir
            )
        recorded = (config.get("banks") or {}).get(name) or {}
        if recorded.get("fingerprint") not in (None, bank.fingerprint):
            raise InputError(
                f"the {name} noise bank changed since augmentation (fingerprint differs)",
                bank.root,
            )
        banks.append(bank)
    return banks[0], banks[1]


def rebuild_variant(
    workspace_root: str | Path,
    episode_id: str,
    copy_index: int = 0,
    cache_dir: str | Path | None = None,
) -> np.ndarray:
    """Re-create one variant's mixed channels from provenance, audio and noise files.

    Returns:
        ``(n_samples, len(mix_channels)) float32``, equal bit for bit to what augment wrote
        when the noise files are unchanged.

    Raises:
        WorkspaceError: unknown episode or copy.
        InputError: a noise file or bank changed since augmentation.
    """
    loc = Location(workspace_root)
    root = loc.path
    doc = read_run(root)
    meta_config = doc["config"] | {"banks": doc["banks"]}
    entry = next((e for e in doc["episodes"] if e["episode_id"] == episode_id), None)
    if entry is None or not 0 <= copy_index < int(entry["copies"]):
        raise WorkspaceError(f"no augmented copy {copy_index} of episode {episode_id}", root)
    df = read_provenance(loc.child(f"{AUGMENT_DIR}/{PROVENANCE_FILE}"))
    rows = df[(df["episode_id"] == episode_id) & (df["copy_index"] == copy_index)]
    rows = rows.sort_values("window_index")
    rate = int(entry["sample_rate_hz"])
    background, robot = _reload_banks(meta_config, rate, cache_dir)
    mixer = NoiseMixer(mix_config_from_dict(doc["config"]["mix"]), background, robot, rate)
    baselines = BaselineConfig.from_dict(doc["config"]["baselines"])
    ws = Workspace.open(root)
    audio = ws.read_audio(
        entry["recording_id"], int(entry["audio_start_sample"]), int(entry["audio_stop_sample"])
    )
    clean = np.ascontiguousarray(audio[:, list(doc["config"]["mix_channels"])])
    out = np.empty_like(clean)
    covered = int(rows["n_samples"].sum()) if len(rows) else 0
    if covered != len(clean):
        raise SchemaError(
            f"provenance covers {covered} of {len(clean)} samples of {episode_id} copy {copy_index}",
            loc.child(f"{AUGMENT_DIR}/{PROVENANCE_FILE}"),
        )
    for row in rows.to_dict("records"):
        record = MixRecord.from_row(row)
        a = int(row["window_start_sample"])
        out[a : a + record.n_samples] = mixer.rebuild(clean[a : a + record.n_samples], record)
    return out if baselines.is_identity else baselines(out, rate)
