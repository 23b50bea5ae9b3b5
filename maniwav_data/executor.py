"""Run pure tasks (a function of plain, picklable inputs) locally or on a process pool.

Each pipeline stage is written as ``task(inputs, config) -> result`` per recording or
episode, writing its own files. The executor only schedules: results come back in
completion order with the task's key, and an exception in one task is returned as that
task's result so a failed file never aborts a batch.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

T = TypeVar("T")


@dataclass(frozen=True)
class TaskOutcome(Generic[T]):
    """The result of one task: ``value`` when it succeeded, else ``error``."""

    key: str
    value: T | None
    error: BaseException | None


def default_workers() -> int:
    """The core count this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def run_tasks(
    fn: Callable[..., T],
    tasks: Sequence[tuple[str, tuple[Any, ...]]],
    workers: int | None = None,
) -> Iterator[TaskOutcome[T]]:
    """Run ``fn(*args)`` for each ``(key, args)`` and yield outcomes as they finish.

    With ``workers == 1`` (or a single task) the tasks run in this process, which keeps
    tracebacks simple and avoids process start-up for small jobs. Otherwise a process pool
    with the ``spawn`` start method is used: FFmpeg and zarr hold threads and locks that
    ``fork`` would copy in an undefined state.
    """
    workers = default_workers() if workers is None else max(1, workers)
    if workers == 1 or len(tasks) <= 1:
        for key, args in tasks:
            try:
                yield TaskOutcome(key, fn(*args), None)
            except Exception as err:
                yield TaskOutcome(key, None, err)
        return
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=min(workers, len(tasks)), mp_context=ctx) as pool:
        futures = {pool.submit(fn, *args): key for key, args in tasks}
        for future in as_completed(futures):
            key = futures[future]
            try:
                yield TaskOutcome(key, future.result(), None)
            except Exception as err:
                yield TaskOutcome(key, None, err)
