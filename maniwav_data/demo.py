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
from pathlib import Path

import numpy as np

from .errors import ConfigError
from .progress import ProgressCallback, ProgressEvent, no_progress

DEMO_LATENCY_S = 0.06  # the paper's measured audio-after-image offset
DEMO_MARKER = ".maniwav-demo"
DEFAULT_DEMO_DIR = "maniwav-demo"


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
    *,
    n_demos: int = 2,
    duration_s: float = 6.0,
    force: bool = False,
    workers: int | None = None,
    progress: ProgressCallback = no_progress,
) -> DemoSummary:
    """Generate a sample session under ``root`` and run every pipeline stage on it.

    Args:
        root: a new (or, with ``force``, replaced) folder; None is
            :data:`DEFAULT_DEMO_DIR`, which is replaced on every run when it holds an
            earlier demo (as ``maniwav demo`` without ``-o``).
        n_demos: demonstrations in the generated session.
        duration_s: length of each demonstration.
        workers: processes per stage (default: one per core).

    Raises:
        ConfigError: when ``root`` exists and ``force`` is not set, or it is not an
            earlier demo's folder (no :data:`DEMO_MARKER`), ``force`` or not.
    """
    from maniwav_data.calibrate.run import calibrate_latency
    from maniwav_data.ingestion.run import ingest

    from . import synth
    from .augment import AugmentConfig, augment_workspace
    from .export import FORMATS, export_workspace
    from .report import build_report
    from .split import split_workspace
    from .synth.noise import write_esc50_like, write_robot_noise

    if root is None:
        root, force = Path(DEFAULT_DEMO_DIR), True  # the user's own folders stay refused
    root = Path(root)
    if root.exists():
        if not force:
            raise ConfigError(f"{root} exists; pass --force to replace it")
        # --force replaces an earlier demo, never a folder of the user's own
        if any(root.iterdir()) and not (root / DEMO_MARKER).exists():
            raise ConfigError(
                f"{root} is not a demo folder (no {DEMO_MARKER}); choose another --output"
            )
        shutil.rmtree(root)
    root.mkdir(parents=True)
    (root / DEMO_MARKER).write_text(
        "written by `maniwav demo`; replaced by `maniwav demo --force`\n"
    )
    summary = DemoSummary(root=root)
    stages = 3 + 1 + 1 + 1 + len(FORMATS) + 1
    done = 0

    def step(name: str, run: Callable[[], tuple[Path | str, str]]) -> None:
        nonlocal done
        progress(ProgressEvent("demo", done, stages, item=name))
        path, fact = run()
        summary.outputs[name] = path
        summary.facts[name] = fact
        done += 1
        progress(ProgressEvent("demo", done, stages, item=name))

    if duration_s < 4.0:
        raise ConfigError(f"demo recordings need at least 4 s for their taps, got {duration_s} s")
    n_taps = 4 if duration_s >= 6.0 else 3
    session = root / "session"
    spec = synth.RecordingSpec(
        duration_s=duration_s,
        audio_latency_s=DEMO_LATENCY_S,
        # calibration needs at least 3 taps; a tap takes 0.8 s of finger motion
        taps=tuple(synth.Tap(float(t)) for t in np.linspace(0.9, duration_s - 1.0, n_taps)),
        still_intervals_s=((0.0, 0.6),),
    )

    def make_session() -> tuple[Path | str, str]:
        synth.write_umi_session(session, n_demos=n_demos, spec=spec, with_plan=True)
        return session, f"UMI session: mapping, gripper calibration and {n_demos} demos"

    def make_noise() -> tuple[Path | str, str]:
        write_esc50_like(root / "noise" / "esc50")
        write_robot_noise(root / "noise" / "robot")
        return root / "noise", "ESC-50-layout and robot-motor noise folders"

    ws = root / "workspace"

    def run_ingest() -> tuple[Path | str, str]:
        s = ingest([session], ws, workers=workers)
        return ws, f"{s.recordings} recordings, {s.hours * 3600:.1f} s, {len(s.failed)} failed"

    def run_calibrate() -> tuple[Path | str, str]:
        r = calibrate_latency(ws, workers=workers)
        return r.path, (
            f"audio-video offset {r.estimate.offset_s * 1000:.1f} ms "
            f"(generated: {DEMO_LATENCY_S * 1000:.1f} ms) from {r.estimate.n_used} taps"
        )

    def run_split() -> tuple[Path | str, str]:
        s = split_workspace(ws, by="umi-plan")
        return (
            s.path,
            f"{len(s.episodes)} episodes, {s.total_duration_s:.1f} s, poses: {s.has_poses}",
        )

    def run_augment() -> tuple[Path | str, str]:
        config = AugmentConfig(
            esc50=root / "noise" / "esc50", robot_noise=root / "noise" / "robot", copies=1, seed=0
        )
        s = augment_workspace(ws, config, workers=workers)
        copies = "1 copy" if s.copies == 1 else f"{s.copies} copies"
        return s.out_dir, f"{s.episodes} episodes x {copies}, {s.windows} windows mixed"

    step("session", make_session)
    step("noise", make_noise)
    step("workspace", run_ingest)
    step("calibration", run_calibrate)
    step("episodes", run_split)
    step("augment", run_augment)
    for fmt in FORMATS:

        def run_export(fmt: str = fmt) -> tuple[Path | str, str]:
            # where `maniwav export WS -f FMT` writes by default (WS/export/...), so the
            # demo's folders are the ones the docs and --help name
            s = export_workspace(
                ws, fmt, None, include_augmented=fmt == "umi-zarr", progress=no_progress
            )
            variants = sum("+" in e for e in s.episodes)  # export ids <episode>+<variant>
            counted = f"{len(s.episodes) - variants} episodes" + (
                f" + {variants} augmented variants" if variants else ""
            )
            return (
                Path(s.output),  # a local path: only URL outputs stay strings
                f"{counted}, {s.n_frames} frames, offset {s.offset_s * 1000:.1f} ms",
            )

        step(f"export {fmt}", run_export)

    def run_report() -> tuple[Path | str, str]:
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

    step("report", run_report)
    return summary
