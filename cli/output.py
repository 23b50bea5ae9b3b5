"""Where the command line writes: results on stdout, progress and logs on stderr.

One :data:`MODE` per run holds the options every command takes (``-q``, ``--json``,
``--debug``). Commands print through :func:`result` (stdout: the summary of what was
done), :func:`log` (stderr: skipped items, warnings; silenced by ``-q``) and
:func:`error` (stderr, always). With ``--json`` the human summary is replaced by one JSON
object on stdout (:func:`emit_json`, schema ``schemas/cli_summary.schema.json``).

Lines are never hard-wrapped (a path split over two lines cannot be copied or grepped);
colour follows the terminal and ``NO_COLOR`` (rich's rules), so a pipe gets plain text.
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from functools import cache
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # rich is imported on first output, not with the CLI
    from rich.console import Console

CLI_SUMMARY_VERSION = 1
"""The ``version`` of the ``--json`` summary object (schemas/cli_summary.schema.json)."""


@dataclass
class Mode:
    """The run's output options; set by the command wrapper before the command runs."""

    command: str | None = None
    quiet: bool = False
    json: bool = False
    debug: bool = False
    json_written: bool = False


MODE = Mode()


def reset() -> None:
    """Forget the previous run's options (one process may run several commands)."""
    MODE.__dict__.update(Mode().__dict__)


@cache
def _stderr_console(file_id: int) -> Console:
    from rich.console import Console

    return Console(stderr=True, soft_wrap=True, highlight=False)


def stderr_console() -> Console:
    """A rich console on the current ``sys.stderr`` (test runners swap it)."""
    return _stderr_console(id(sys.stderr))


def _write(text: str, stream: Any) -> None:
    stream.write(text + "\n")
    stream.flush()


def result(text: str) -> None:
    """One line of the command's result on stdout (not with ``-q`` or ``--json``)."""
    if not (MODE.quiet or MODE.json):
        _write(text, sys.stdout)


def log(text: str) -> None:
    """One line of information on stderr (skipped items, warnings; not with ``-q``)."""
    if not MODE.quiet:
        _write(text, sys.stderr)


def error(text: str) -> None:
    """An error line on stderr, red on a colour terminal; printed even with ``-q``."""
    stderr_console().print(text, style="red", markup=False)


def emit_json(
    status: str, exit_code: int, data: dict[str, Any] | None, message: str | None
) -> None:
    """Write the run's one ``--json`` summary object to stdout (once)."""
    if MODE.json_written:
        return
    MODE.json_written = True
    document = {
        "version": CLI_SUMMARY_VERSION,
        "command": MODE.command,
        "status": status,
        "exit_code": exit_code,
        "error": message,
        "result": data,
    }
    _write(json.dumps(document, default=str), sys.stdout)


def duration(seconds: float) -> str:
    """A length of time as a person reads it: ``47.0 s``, ``12.5 min``, ``3.40 h``."""
    if seconds < 100:
        return f"{seconds:.1f} s"
    if seconds < 6000:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.2f} h"


def plural(n: int, noun: str, plural_form: str | None = None) -> str:
    """``"1 copy"``, ``"2 copies"``, ``"0 errors"``."""
    if n == 1:
        return f"{n} {noun}"
    if plural_form is None:
        if noun.endswith("y") and noun[-2:-1] not in "aeiou":
            plural_form = noun[:-1] + "ies"
        elif noun.endswith(("s", "x", "ch", "sh")):
            plural_form = noun + "es"
        else:
            plural_form = noun + "s"
    return f"{n} {plural_form}"
