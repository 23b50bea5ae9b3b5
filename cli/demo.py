"""``maniwav demo``."""

from __future__ import annotations

from pathlib import Path

import typer

from .app import Done, command
from .output import result
from .progress import progress_bar


@command(
    "demo",
    aliases={"n_demos": "--demos", "duration_s": "--duration"},
    examples=[
        "maniwav demo                   # into ./maniwav-demo",
        "maniwav demo -o /tmp/demo --demos 3 --force",
    ],
)
def demo_command(
    output: Path | None = typer.Option(
        None,
        "-o",
        "--output",
        metavar="FOLDER",
        help="Folder to write the demo into. Default: ./maniwav-demo, replaced on every "
        "run when it holds an earlier demo.",
    ),
    demos: int = typer.Option(2, "--demos", min=1, help="Generated demonstrations. Default: 2."),
    duration: float = typer.Option(
        6.0, "--duration", min=2.0, help="Length of each demonstration, seconds. Default: 6."
    ),
    workers: int = typer.Option(
        0, "--workers", "-j", help="Processes per stage; 0 = one per core. Default: 0."
    ),
    force: bool = typer.Option(
        False,
        "--force",
        help="Replace an -o folder that holds an earlier demo (never a folder of your own).",
    ),
) -> Done:
    """Run every stage on a generated sample session and print where the results are.

    Generates a UMI session (mapping, gripper calibration and demos with taps on the
    contact mic), then runs ingest, calibrate-latency, split, augment, export to every
    format, and report.
    """
    from maniwav_data.demo import run_demo

    with progress_bar("demo") as progress:
        summary = run_demo(
            output,
            n_demos=demos,
            duration_s=duration,
            force=force,
            workers=workers or None,
            progress=progress,
        )
    result(f"maniwav demo wrote {summary.root}/")
    for name, path in summary.outputs.items():
        result(f"  {name:<16} {_shown(path)}")
        result(f"  {'':<16} {summary.facts[name]}")
    report = summary.outputs.get("report")
    if report is not None:
        result(f"Open the report: {Path(report).resolve().as_uri()}")
    return Done(
        {
            "root": str(summary.root),
            "outputs": {name: str(path) for name, path in summary.outputs.items()},
            "facts": dict(summary.facts),
        }
    )


def _shown(path: Path | str) -> str:
    """``path`` relative to the working directory when it is inside it (stages report
    absolute paths), so the listing reads as one tree."""
    try:
        return str(Path(path).resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)
