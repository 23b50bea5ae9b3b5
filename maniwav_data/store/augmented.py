"""What ``augment`` wrote, read back: the run document and its variants.

Readers for the export, the report and training; :mod:`maniwav_data.augment` writes them
and rebuilds a variant from provenance. Every reader takes the opened workspace
(:meth:`maniwav_data.store.workspace.Workspace.augmented`), so a stage opens it once.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import zarr

from maniwav_data.errors import SchemaError, WorkspaceError

from .checked import CheckedArray, open_checked
from .location import Location

AUGMENT_DIR = "augment"
RUN_FILE = "augment.json"
FORMAT_VERSION = 1
_REPAIR = "re-run `maniwav augment --force`"


class AudioSource(Protocol):
    """What a variant reads the original audio from (an opened ``Workspace``)."""

    @property
    def location(self) -> Location: ...

    def read_audio(
        self, recording_id: str, start_sample: int = 0, stop_sample: int | None = None
    ) -> np.ndarray: ...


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

    workspace: AudioSource = field(repr=False, compare=False)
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
        return open_checked(group, "audio", self.store, _REPAIR, self.episode_id)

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
        out = self.workspace.read_audio(
            self.recording_id, self.audio_start_sample, self.audio_stop_sample
        )
        out[:, list(self.mix_channels)] = self.load_mixed()
        return out


def read_run(loc: Location) -> dict[str, Any]:
    """The validated ``augment/augment.json`` of the workspace at ``loc``.

    Raises:
        WorkspaceError: when the workspace has not been augmented.
        SchemaError: when it does not validate or is of another format version.
    """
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


def read_augmented(workspace: AudioSource) -> list[AugmentedVariant]:
    """Every variant of an opened workspace, ordered by episode index then copy index
    (``[]`` before augment).

    Raises:
        SchemaError: when ``augment.json`` does not validate.
    """
    loc = workspace.location
    if not loc.exists(f"{AUGMENT_DIR}/{RUN_FILE}"):
        return []
    doc = read_run(loc)
    mix_channels = tuple(int(c) for c in doc["config"]["mix_channels"])
    out = []
    for e in sorted(doc["episodes"], key=lambda e: e["episode_index"]):
        for k in range(int(e["copies"])):
            out.append(
                AugmentedVariant(
                    workspace=workspace,
                    episode_id=e["episode_id"],
                    episode_index=int(e["episode_index"]),
                    recording_id=e["recording_id"],
                    copy_index=k,
                    audio_start_sample=int(e["audio_start_sample"]),
                    audio_stop_sample=int(e["audio_stop_sample"]),
                    sample_rate_hz=int(e["sample_rate_hz"]),
                    channels=int(e["channels"]),
                    mix_channels=mix_channels,
                    store=(loc / f"{AUGMENT_DIR}/{e['store']}").path,
                )
            )
    return out
