"""``maniwav demo``."""

from __future__ import annotations

from pathlib import Path

import typer

from maniwav_data.config.demo import DEFAULT_DEMO_DIR, DemoConfig

from .app import Done, command
from .executor_options import workers_option
from .options import ConfigOptions, Flag
from .output import result
from .progress import progress_bar

DEMO_OPTIONS = ConfigOptions(
    DemoConfig,
    {
        "n_demos": Flag("--demos", min=1),
        "duration_s": Flag("--duration", min=2.0),
        "force": Flag("--force"),
    },
)


@command(
    "demo",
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
        help=f"Folder to write the demo into. Default: ./{DEFAULT_DEMO_DIR}, replaced on "
        "every run when it holds an earlier demo.",
    ),
    config: DemoConfig = DEMO_OPTIONS,  # type: ignore[assignment]
    workers: int = workers_option("Processes per stage"),
) -> Done:
    """Run every stage on a generated sample session and print where the results are.

    Generates a UMI session (mapping, gripper calibration and demos with taps on the
    contact mic), then runs ingest, calibrate-latency, split, augment, export to every
    format, and report.
    """
    from maniwav_data.demo import run_demo

    with progress_bar("demo") as progress:
        summary = run_demo(output, config, workers=workers or None, progress=progress)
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
