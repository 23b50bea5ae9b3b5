"""Read what ``augment`` wrote: the variants (for export and training) and exact rebuilds.

:func:`~maniwav_data.store.augmented.read_augmented` lists every variant of every augmented episode as an
:class:`AugmentedVariant`, whose :meth:`~AugmentedVariant.load` returns
``(n_samples, channels) float32`` aligned sample for sample with the episode's audio range
in the workspace. :func:`rebuild_variant` re-creates a variant from the provenance table,
the original audio and the noise files alone, bit for bit.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from maniwav_data.errors import InputError, SchemaError, WorkspaceError
from maniwav_data.store.augmented import AUGMENT_DIR, AugmentedVariant
from maniwav_data.store.location import Location
from maniwav_data.store.workspace import Workspace

from .baselines import BaselineConfig, apply_baselines
from .mixer import MixConfig, MixRecord, NoiseMixer
from .noise_bank import Esc50FilterConfig, NoiseBank, load_esc50, load_folder_bank
from .provenance import PROVENANCE_FILE, run_provenance


def _opened(workspace: Workspace | Location | str | Path) -> Workspace:
    # the public readers take a folder or URL, as documented, or an opened workspace;
    # the stages hand theirs down, so it is opened once per run
    return Workspace.of(workspace)


def read_run(workspace: Workspace | Location | str | Path) -> dict[str, Any]:
    """The validated ``augment/augment.json`` of a workspace (opened, or its folder/URL).

    Raises:
        WorkspaceError: when the workspace has not been augmented.
        SchemaError: when it does not validate or is of another format version.
    """
    return _opened(workspace).augment_run()


def read_augmented(workspace: Workspace | Location | str | Path) -> list[AugmentedVariant]:
    """Every variant of a workspace (opened, or its folder/URL), ordered by episode index
    then copy index (``[]`` before augment); each :meth:`~AugmentedVariant.load` returns
    ``(n_samples, channels) float32``.

    Raises:
        SchemaError: when ``augment.json`` does not validate.
    """
    return _opened(workspace).augmented()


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
            flt = Esc50FilterConfig(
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
    workspace: Workspace | Location | str | Path,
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
    ws = _opened(workspace)
    loc = ws.location
    root = loc.path
    doc = ws.augment_run()
    meta_config = doc["config"] | {"banks": doc["banks"]}
    entry = next((e for e in doc["episodes"] if e["episode_id"] == episode_id), None)
    if entry is None or not 0 <= copy_index < int(entry["copies"]):
        raise WorkspaceError(f"no augmented copy {copy_index} of episode {episode_id}", root)
    df = run_provenance(ws)
    rows = df[(df["episode_id"] == episode_id) & (df["copy_index"] == copy_index)]
    rows = rows.sort_values("window_index")
    rate = int(entry["sample_rate_hz"])
    background, robot = _reload_banks(meta_config, rate, cache_dir)
    mixer = NoiseMixer(mix_config_from_dict(doc["config"]["mix"]), background, robot, rate)
    baselines = BaselineConfig.from_dict(doc["config"]["baselines"])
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
    return out if baselines.is_identity else apply_baselines(baselines, out, rate)
