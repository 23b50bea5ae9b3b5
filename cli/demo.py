"""``maniwav demo``."""

from __future__ import annotations

from pathlib import Path

import typer

from maniwav_data.demo import run_demo

from .app import app
from .progress import console, progress_bar


@app.command("demo")
def demo_command(
    output: Path = typer.Option(
        Path("maniwav-demo"), "-o", "--output", help="Folder to write the demo into."
    ),
    demos: int = typer.Option(2, "--demos", min=1, help="Generated demonstrations."),
    duration: float = typer.Option(
        6.0, "--duration", min=2.0, help="Length of each demonstration, seconds."
    ),
    workers: int = typer.Option(
        0, "--workers", "-j", help="Processes per stage; 0 = one per core."
    ),
    force: bool = typer.Option(
        False, "--force", help="Replace the output folder if it holds an earlier demo."
    ),
) -> None:
    """Run every stage on a generated sample session and print where the results are.

    Generates a UMI session (mapping, gripper calibration and demos with taps on the
    contact mic), then runs ingest, calibrate-latency, split, augment, export to every
    format, and report.
    """
    with progress_bar("demo") as progress:
        summary = run_demo(
            output,
            n_demos=demos,
            duration_s=duration,
            force=force,
            workers=workers or None,
            progress=progress,
        )
    console.print(f"[bold]maniwav demo[/bold] wrote {summary.root}/")
    for name, path in summary.outputs.items():
        console.print(f"  {name:<16} {_shown(path)}", highlight=False)
        console.print(f"  {'':<16} {summary.facts[name]}", highlight=False, style="dim")
    report = summary.outputs.get("report")
    if report is not None:
        console.print(f"Open the report: {Path(report).resolve().as_uri()}")


def _shown(path: Path | str) -> str:
    """``path`` relative to the working directory when it is inside it (stages report
    absolute paths), so the listing reads as one tree."""
    try:
        return str(Path(path).resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)
