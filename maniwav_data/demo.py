"""``maniwav demo``: the whole pipeline on a generated sample session.

Writes a small UMI-style session (a mapping video, a gripper calibration video and demos
with scripted taps on the contact mic, a known 60 ms audio lag, still periods in the IMU
and a ``dataset_plan.pkl``), then runs every stage on it: ingest, latency calibration,
splitting by the UMI plan, noise augmentation with generated ESC-50-layout and robot-noise
folders, export to every format, and the report. Nothing is downloaded.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .config.demo import DEFAULT_DEMO_DIR, DemoConfig
from .errors import ConfigError
from .progress import ProgressCallback, ProgressEvent, no_progress

if TYPE_CHECKING:
    from .synth import RecordingSpec

DEMO_LATENCY_S = 0.06  # the paper's measured audio-after-image offset
DEMO_MARKER = ".maniwav-demo"

Step = Callable[[], tuple[Path | str, str]]
"""One stage of the demo: runs it, returns ``(where its output is, what it found)``."""


@dataclass(frozen=True)
class DemoSummary:
    """Where the demo put things.

    Attributes:
        root: the demo folder.
        outputs: ``{what: path}`` for every stage that ran, in pipeline order.
        facts: one line per stage saying what it found (for the user to check).
    """

    root: Path
    outputs: dict[str, Path | str] = field(default_factory=dict)
    facts: dict[str, str] = field(default_factory=dict)


def run_demo(
    root: str | Path | None = None,
    config: DemoConfig | None = None,
    *,
    workers: int | None = None,
    progress: ProgressCallback = no_progress,
) -> DemoSummary:
    """Generate a sample session under ``root`` and run every pipeline stage on it.

    Args:
        root: a new (or, with ``config.force``, replaced) folder; None is
            :data:`~maniwav_data.config.demo.DEFAULT_DEMO_DIR`, which is replaced on every run when it holds an
            earlier demo (as ``maniwav demo`` without ``-o``).
        config: the demonstrations in the generated session, the length of each, and
            whether ``root`` is replaced (:class:`DemoConfig`; default: its defaults).
        workers: processes per stage (default: one per core).

    Raises:
        ConfigError: when ``root`` exists and ``force`` is not set, or it is not an
            earlier demo's folder (no :data:`DEMO_MARKER`), ``force`` or not.
    """
    config = config or DemoConfig()
    force = config.force
    if root is None:
        root, force = Path(DEFAULT_DEMO_DIR), True  # the user's own folders stay refused
    root = _prepare_root(Path(root), force)
    steps = _steps(root, config.n_demos, _recording_spec(config.duration_s), workers)
    summary = DemoSummary(root=root)
    for done, (name, run) in enumerate(steps):
        progress(ProgressEvent("demo", done, len(steps), item=name))
        path, fact = run()
        summary.outputs[name] = path
        summary.facts[name] = fact
        progress(ProgressEvent("demo", done + 1, len(steps), item=name))
    return summary


def _prepare_root(root: Path, force: bool) -> Path:
    """``root`` created empty but for :data:`DEMO_MARKER`; an earlier demo there is
    replaced with ``force``, a folder of the user's own never."""
    if root.exists():
        if not force:
            raise ConfigError(f"{root} exists; pass --force to replace it")
        if any(root.iterdir()) and not (root / DEMO_MARKER).exists():
            raise ConfigError(
                f"{root} is not a demo folder (no {DEMO_MARKER}); choose another --output"
            )
        shutil.rmtree(root)
    root.mkdir(parents=True)
    (root / DEMO_MARKER).write_text(
        "written by `maniwav demo`; replaced by `maniwav demo --force`\n"
    )
    return root


def _recording_spec(duration_s: float) -> RecordingSpec:
    """Each generated demo: scripted taps, the known audio lag, a still start."""
    from . import synth

    n_taps = 4 if duration_s >= 6.0 else 3
    return synth.RecordingSpec(
        duration_s=duration_s,
        audio_latency_s=DEMO_LATENCY_S,
        # calibration needs at least 3 taps; a tap takes 0.8 s of finger motion
        taps=tuple(synth.Tap(float(t)) for t in np.linspace(0.9, duration_s - 1.0, n_taps)),
        still_intervals_s=((0.0, 0.6),),
    )


def _steps(
    root: Path, n_demos: int, spec: RecordingSpec, workers: int | None
) -> list[tuple[str, Step]]:
    """The demo's stages in pipeline order, named as :attr:`DemoSummary.outputs` is."""
    from .export import FORMATS

    session, ws = root / "session", root / "workspace"
    return [
        ("session", partial(_make_session, session, n_demos, spec)),
        ("noise", partial(_make_noise, root / "noise")),
        ("workspace", partial(_ingest, session, ws, workers)),
        ("calibration", partial(_calibrate, ws, workers)),
        ("episodes", partial(_split, ws)),
        ("augment", partial(_augment, ws, root / "noise", workers)),
        *[(f"export {fmt}", partial(_export, ws, fmt)) for fmt in FORMATS],
        ("report", partial(_report, ws, workers)),
    ]


def _make_session(session: Path, n_demos: int, spec: RecordingSpec) -> tuple[Path | str, str]:
    from . import synth

    synth.write_umi_session(session, n_demos=n_demos, spec=spec, with_plan=True)
    return session, f"UMI session: mapping, gripper calibration and {n_demos} demos"


def _make_noise(noise: Path) -> tuple[Path | str, str]:
    from .synth.noise import write_esc50_like, write_robot_noise

    write_esc50_like(noise / "esc50")
    write_robot_noise(noise / "robot")
    return noise, "ESC-50-layout and robot-motor noise folders"


def _ingest(session: Path, ws: Path, workers: int | None) -> tuple[Path | str, str]:
    from maniwav_data.ingestion.run import ingest

    s = ingest([session], ws, workers=workers)
    return ws, f"{s.recordings} recordings, {s.hours * 3600:.1f} s, {len(s.failed)} failed"


def _calibrate(ws: Path, workers: int | None) -> tuple[Path | str, str]:
    from maniwav_data.calibrate.run import calibrate_latency

    r = calibrate_latency(ws, workers=workers)
    return r.path, (
        f"audio-video offset {r.estimate.offset_s * 1000:.1f} ms "
        f"(generated: {DEMO_LATENCY_S * 1000:.1f} ms) from {r.estimate.n_used} taps"
    )


def _split(ws: Path) -> tuple[Path | str, str]:
    from .split import split_workspace

    s = split_workspace(ws, by="umi-plan")
    return s.path, f"{len(s.episodes)} episodes, {s.total_duration_s:.1f} s, poses: {s.has_poses}"


def _augment(ws: Path, noise: Path, workers: int | None) -> tuple[Path | str, str]:
    from .augment import AugmentConfig, augment_workspace

    config = AugmentConfig(esc50=noise / "esc50", robot_noise=noise / "robot", copies=1, seed=0)
    s = augment_workspace(ws, config, workers=workers)
    copies = "1 copy" if s.copies == 1 else f"{s.copies} copies"
    return s.out_dir, f"{s.episodes} episodes x {copies}, {s.windows} windows mixed"


def _export(ws: Path, fmt: str) -> tuple[Path | str, str]:
    from .export import export_workspace

    # where `maniwav export WS -f FMT` writes by default (WS/export/...), so the demo's
    # folders are the ones the docs and --help name
    s = export_workspace(ws, fmt, None, include_augmented=fmt == "umi-zarr", progress=no_progress)
    variants = sum("+" in e for e in s.episodes)  # export ids <episode>+<variant>
    counted = f"{len(s.episodes) - variants} episodes" + (
        f" + {variants} augmented variants" if variants else ""
    )
    return (
        Path(s.output),  # a local path: only URL outputs stay strings
        f"{counted}, {s.n_frames} frames, offset {s.offset_s * 1000:.1f} ms",
    )


def _report(ws: Path, workers: int | None) -> tuple[Path | str, str]:
    from .report import build_report

    r = build_report(ws, None, workers=workers)  # WS/report, as `maniwav report` does
    counts = (
        ", ".join(  # "0 errors, 1 warning, 3 info"
            f"{r.counts[k]} {k}" + ("" if r.counts[k] == 1 or k == "info" else "s")
            for k in ("error", "warning", "info")
            if k in r.counts
        )
        or "no findings"
    )
    return r.html_path or r.json_path, counts
