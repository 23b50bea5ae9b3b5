"""The ``--executor``, ``--scheduler`` and ``--workers`` options every stage with per-item
tasks takes, defined once so that they read and behave the same in each command."""

from __future__ import annotations

from typing import Any

import typer

from maniwav_data.execution.executor import EXECUTOR_KINDS, ExecutorConfig

from .app import choice


def executor_option(tasks: str = "tasks", default_note: str = "") -> Any:
    """``--executor local|dask``; ``tasks`` names what runs (``"episode tasks"``)."""
    return typer.Option(
        "local",
        "--executor",
        click_type=choice(*EXECUTOR_KINDS),
        help=f"Where {tasks} run: local (processes on this machine) or dask. "
        f"Default: local{default_note}.",
    )


def scheduler_option() -> Any:
    """``--scheduler ADDRESS`` of a running Dask scheduler."""
    return typer.Option(
        None,
        "--scheduler",
        help="Dask scheduler address (tcp://host:8786). Default: a local Dask cluster of "
        "--workers processes.",
    )


def workers_option(what: str = "Parallel processes", zero: str = "one per core") -> Any:
    """``-j/--workers N``; ``zero`` says what the default 0 means for the command."""
    return typer.Option(0, "--workers", "-j", metavar="N", help=f"{what}. Default: 0 = {zero}.")


def executor_config(executor: str, workers: int, scheduler: str | None) -> ExecutorConfig | None:
    """The checked choice of backend, or None for ``local`` (the library's own local
    rules then apply, with ``workers``).

    Raises:
        ConfigError: for an unknown executor, a negative worker count, or a scheduler
            without ``--executor dask``.
    """
    config = ExecutorConfig(kind=executor, workers=workers or None, scheduler_address=scheduler)
    config.check()
    return None if config.kind == "local" else config
