"""Render library progress events with rich, on stderr, only when it is a terminal."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

from maniwav_data.progress import ProgressCallback, ProgressEvent

from .output import MODE, log, stderr_console


@contextmanager
def progress_bar(description: str, show_messages: bool = True) -> Iterator[ProgressCallback]:
    """A progress callback that draws a bar on a terminal (not with ``-q``).

    ``show_messages``: print each event's message (a failed item) as it happens; off for
    commands whose summary lists the failures, so that each is printed once.
    """

    def message(event: ProgressEvent) -> None:
        if show_messages and event.message:
            log(f"failed {event.item}: {event.message}")

    if MODE.quiet:  # before the console: with -q a run need not import rich at all
        yield message
        return
    console = stderr_console()
    if not console.is_terminal:
        yield message
        return
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
    )

    with Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TextColumn("{task.fields[item]}"),
        console=console,
        transient=True,
    ) as bar:
        task = bar.add_task(description, total=None, item="")

        def update(event: ProgressEvent) -> None:
            bar.update(task, completed=event.done, total=event.total, item=event.item or "")
            if show_messages and event.message:
                bar.console.print(f"failed {event.item}: {event.message}", markup=False)

        yield update
