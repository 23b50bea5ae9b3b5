"""Render library progress events with rich, on stderr, only when it is a terminal."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from maniwav_data.progress import ProgressCallback, ProgressEvent

console = Console(stderr=True)


@contextmanager
def progress_bar(description: str, quiet: bool = False) -> Iterator[ProgressCallback]:
    """A progress callback that draws a bar and prints one line per failed item."""
    if quiet or not console.is_terminal:

        def plain(event: ProgressEvent) -> None:
            if event.message and not quiet:
                console.print(f"[red]failed[/red] {event.item}: {event.message}", soft_wrap=True)

        yield plain
        return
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
            if event.message:
                bar.console.print(f"[red]failed[/red] {event.item}: {event.message}", soft_wrap=True)

        yield update
