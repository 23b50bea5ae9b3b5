"""A small umi-zarr export from a generated UMI session: data for the training example's
quick mode, the tests and the benchmark, made by the real pipeline.

``write_training_export(root)`` writes a UMI session with a ``dataset_plan.pkl``
(:func:`maniwav_data.synth.write_umi_session`), ingests it, splits it by the plan (episodes
with the plan's per-frame poses and gripper widths), optionally adds offline-augmented
copies, and exports with ``maniwav export --format umi-zarr``. It is the route a user's data
takes, made small (320x240, a few seconds). ``maniwav demo`` runs the same stages and more
(calibration, every format, the report); use its ``exports/dataset.zarr.zip`` when it exists.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class TrainingExportSpec:
    """What the generated export holds.

    Attributes:
        n_demos: demonstrations in the session (one episode each).
        duration_s: length of each demonstration (seconds).
        width, height: generated video size (pixels); the export crops to 224x224.
        audio_latency_s: audio lag generated into each recording (seconds).
        latency_s: the audio-video offset the export applies (seconds).
        augmented_copies: offline-augmented variants per episode included in the export.
        zip_store: write ``dataset.zarr.zip`` (else a ``dataset.zarr`` folder).
        seed: generator seed.
    """

    n_demos: int = 3
    duration_s: float = 3.0
    width: int = 320
    height: int = 240
    audio_latency_s: float = 0.06
    latency_s: float = 0.06
    augmented_copies: int = 0
    zip_store: bool = True
    seed: int = 0


def write_training_export(root: str | Path, spec: TrainingExportSpec | None = None) -> Path:
    """Generate, ingest, split by the UMI plan and export under ``root``; return the export.

    Layout: ``session/`` (the UMI session), ``noise/`` (when augmenting), ``ws/`` (the
    workspace) and ``ws/export/dataset.zarr.zip`` (or ``dataset.zarr``).
    """
    from maniwav_data import synth
    from maniwav_data.export import export_workspace
    from maniwav_data.ingestion.run import ingest
    from maniwav_data.split import split_workspace

    spec = spec or TrainingExportSpec()
    root = Path(root)
    rec = synth.RecordingSpec(
        duration_s=spec.duration_s,
        width=spec.width,
        height=spec.height,
        audio_latency_s=spec.audio_latency_s,
        taps=tuple(synth.Tap(float(t)) for t in np.arange(0.9, spec.duration_s - 0.8, 1.2)),
        seed=spec.seed,
    )
    synth.write_umi_session(root / "session", n_demos=spec.n_demos, spec=rec, with_plan=True)
    ws = root / "ws"
    ingest([root / "session"], ws, workers=1)
    split_workspace(ws, by="umi-plan")
    if spec.augmented_copies:
        from maniwav_data.augment import AugmentConfig, augment_workspace
        from maniwav_data.synth.noise import write_esc50_like, write_robot_noise

        esc50 = write_esc50_like(root / "noise" / "esc50", clips_per_class=1)
        robot = write_robot_noise(root / "noise" / "robot", n_files=2)
        config = AugmentConfig(esc50=esc50, robot_noise=robot, copies=spec.augmented_copies)
        augment_workspace(ws, config, workers=1)
    name = "dataset.zarr.zip" if spec.zip_store else "dataset.zarr"
    out = ws / "export" / name
    export_workspace(
        ws,
        "umi-zarr",
        out,
        latency=spec.latency_s,
        include_augmented=spec.augmented_copies > 0,
        require_poses=True,
        force=True,
    )
    return out
