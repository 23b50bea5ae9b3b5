"""Render library progress events on stderr: a bar on a terminal, plain lines elsewhere.

On a terminal the bar shows items done, elapsed time and the time left. Off a terminal
(a pipe, CI, a SLURM log) a bar would be noise, so a line such as
``report: 12/40 items (30 %), 2.1 items/s, 0:13 left`` is written every few seconds
(``MANIWAV_PROGRESS_S``, default 5; a run shorter than that prints none) and once at the
end of a run that printed any. ``-q`` shows neither.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from maniwav_data.progress import ProgressCallback, ProgressEvent

from .output import MODE, log, stderr_console

PROGRESS_INTERVAL_ENV = "MANIWAV_PROGRESS_S"
DEFAULT_INTERVAL_S = 5.0


def clock_text(seconds: float) -> str:
    """``75`` -> ``1:15``, ``3725`` -> ``1:02:05``."""
    s = max(0, round(seconds))
    h, rest = divmod(s, 3600)
    m, sec = divmod(rest, 60)
    return f"{h}:{m:02d}:{sec:02d}" if h else f"{m}:{sec:02d}"


class ProgressLines:
    """A progress callback writing one line every ``interval_s`` seconds (and at the end).

    Each line says the items done (of the total, when known), the rate since the first
    event and, with a total, the time left at that rate.
    """

    def __init__(
        self,
        description: str,
        interval_s: float = DEFAULT_INTERVAL_S,
        write: Callable[[str], None] = log,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.description = description
        self.interval_s = interval_s
        self.write = write
        self.clock = clock
        self.start: float | None = None
        self.last_line: float | None = None
        self.printed = 0
        self.last: ProgressEvent | None = None

    def line(self, event: ProgressEvent, now: float) -> str:
        elapsed = now - (self.start if self.start is not None else now)
        done, total = event.done, event.total
        parts = [f"{done}/{total} items ({100 * done / total:.0f} %)" if total else f"{done} items"]
        rate = done / elapsed if elapsed > 0 else 0.0
        if rate > 0:
            parts.append(f"{rate:.3g} items/s" if rate >= 0.1 else f"{60 * rate:.2g} items/min")
        if total is not None and done >= total:
            parts.append(f"done in {clock_text(elapsed)}")
        else:
            if total and rate > 0:
                parts.append(f"{clock_text((total - done) / rate)} left")
            parts.append(f"{clock_text(elapsed)} elapsed")
        stage = event.stage if event.stage and event.stage != self.description else ""
        return f"{self.description}{' ' + stage if stage else ''}: " + ", ".join(parts)

    def __call__(self, event: ProgressEvent) -> None:
        now = self.clock()
        if self.start is None or (self.last is not None and event.stage != self.last.stage):
            self.start = self.last_line = now  # a new stage (the demo runs several)
            self.printed = 0
        self.last = event
        finished = event.total is not None and event.done >= event.total
        due = self.last_line is not None and now - self.last_line >= self.interval_s
        # the end of a step gets a line when lines were printed or the step took long
        # (one slow item reports only its end)
        long = self.start is not None and now - self.start >= self.interval_s
        if (due and not finished) or (finished and (self.printed or long)):
            self.write(self.line(event, now))
            self.printed += 1
            self.last_line = now
        if finished:
            self.printed = 0  # the final line is written; a next pass starts afresh
            self.start = None

    def finish(self) -> None:
        """At the end of the run: the last state, when lines were printed and the last
        event did not say it was the end (an unknown total)."""
        if self.printed and self.last is not None:
            self.write(self.line(self.last, self.clock()))
            self.printed = 0


def _interval_s() -> float:
    try:
        return max(0.0, float(os.environ.get(PROGRESS_INTERVAL_ENV, DEFAULT_INTERVAL_S)))
    except ValueError:
        return DEFAULT_INTERVAL_S


@contextmanager
def progress_bar(description: str, show_messages: bool = True) -> Iterator[ProgressCallback]:
    """A progress callback that draws a bar on a terminal and writes lines elsewhere
    (neither with ``-q``).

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
        lines = ProgressLines(description, _interval_s())

        def report(event: ProgressEvent) -> None:
            message(event)
            lines(event)

        yield report
        lines.finish()
        return
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    with Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TextColumn("eta"),
        TimeRemainingColumn(),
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
