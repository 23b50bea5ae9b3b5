"""The ``maniwav`` command line: arguments, progress and error messages; no logic.

Each command parses its options, calls one library function and prints a summary. Errors
from the library (``ManiwavError``) are mapped to a one-line message and an exit code in
:func:`main`, the one place that does so; ``--debug`` shows the traceback instead.
"""

from __future__ import annotations

import importlib
import os
import sys
import traceback

import typer

from maniwav_data import __version__
from maniwav_data.errors import ManiwavError

app = typer.Typer(
    name="maniwav",
    help="Turn GoPro/UMI gripper recordings into training-ready audio-visual datasets.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)

# Command modules register themselves on `app`; each is one file in cli/.
COMMAND_MODULES = (
    "ingest",
    "demo",
    "calibrate",
    "split",
    "augment",
    "export",
    "report",
    "tags",
)

_DEBUG_ENV = "MANIWAV_DEBUG"


def _version_callback(value: bool) -> None:
    if value:
        typer.echo(f"maniwav-data {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    debug: bool = typer.Option(
        False, "--debug", help="Show full tracebacks on errors (also MANIWAV_DEBUG=1)."
    ),
    version: bool = typer.Option(
        False,
        "--version",
        callback=_version_callback,
        is_eager=True,
        help="Print the version and exit.",
    ),
) -> None:
    """maniwav: ingest, calibrate, split, augment, export and report on gripper recordings."""
    if debug:
        os.environ[_DEBUG_ENV] = "1"


def _first_sentence(doc: str) -> str:
    paragraph = " ".join(doc.strip().split("\n\n")[0].split())
    head, dot, _ = paragraph.partition(". ")
    return head + ("." if dot else "")


def _register() -> None:
    for name in COMMAND_MODULES:
        try:
            importlib.import_module(f"maniwav_cli.{name}")
        except ModuleNotFoundError as err:
            if err.name != f"maniwav_cli.{name}":
                raise
    # `maniwav --help` lists each command by the first sentence of its docstring; the
    # full text stays for `maniwav COMMAND --help`.
    for command in app.registered_commands:
        doc = command.help or (command.callback.__doc__ if command.callback else None)
        if doc and not command.short_help:
            command.short_help = _first_sentence(doc)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``maniwav`` console script; returns the exit code."""
    _register()
    debug = (
        "--debug" in (argv if argv is not None else sys.argv[1:])
        or os.environ.get(_DEBUG_ENV) == "1"
    )
    try:
        app(args=argv, standalone_mode=False)
    except ManiwavError as err:
        if debug:
            traceback.print_exc()
        typer.secho(f"ERROR: {err.one_line()}", err=True, fg=typer.colors.RED)
        return err.exit_code
    except typer.Exit as exc:
        return int(exc.exit_code or 0)
    except typer.Abort:
        typer.echo("Aborted.", err=True)
        return 130
    except KeyboardInterrupt:
        typer.echo("Interrupted.", err=True)
        return 130
    except Exception as err:  # usage errors (Typer's vendored Click) and library bugs
        if isinstance(err, typer.TyperException) and hasattr(err, "show"):
            err.show()
            return int(getattr(err, "exit_code", 2))
        if isinstance(err, OSError) and err.filename and err.strerror:
            # the system refused a file (disk full, permissions) where no stage named it
            if debug:
                traceback.print_exc()
            typer.secho(f"ERROR: {err.filename}: {err.strerror}", err=True, fg=typer.colors.RED)
            return 1
        if debug:
            traceback.print_exc()
        typer.secho(
            f"ERROR: internal error: {type(err).__name__}: {err} (run with --debug for the traceback)",
            err=True,
            fg=typer.colors.RED,
        )
        return 70
    return 0
