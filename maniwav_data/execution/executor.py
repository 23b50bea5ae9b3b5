"""Run pure tasks (a function of plain, picklable inputs) locally, on a process pool, or on
a Dask cluster.

Each pipeline stage is written as ``task(inputs, config) -> result`` per recording or
episode, writing its own files. The executor only schedules: results come back in
completion order with the task's key, and an exception in one task is returned as that
task's result so a failed file never aborts a batch.

Two backends implement :class:`Executor`:

* :class:`LocalExecutor` (the default): in-process for one worker, else a loky process
  pool on this machine (joblib's; it does not re-import ``__main__``, so plain scripts
  and notebooks without an ``if __name__ == "__main__":`` guard work).
* :class:`DaskExecutor`: Dask ``distributed``, either a cluster given by its scheduler
  address or a ``LocalCluster`` of worker processes started here. Outcomes are collected
  with ``as_completed`` in the client, so the caller's progress callback (and so the
  CLI's progress bar and one-line errors) sees remote tasks exactly as local ones. A task
  whose worker process dies is re-run by the scheduler on another worker; ``retries``
  also re-runs tasks that raised (network blips on object storage).

Stages call :func:`run_tasks`; the choice of backend travels as an
:class:`ExecutorConfig` (or an already open :class:`Executor`). See docs/scale-out.md.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import signal
import threading
import time
import uuid
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, wait
from contextlib import contextmanager, suppress
from dataclasses import dataclass
from pathlib import PurePath
from types import TracebackType
from typing import Any, Generic, Protocol, TypeVar, runtime_checkable

from maniwav_data.errors import ConfigError

T = TypeVar("T")
Task = tuple[str, tuple[Any, ...]]
"""``(key, args)``: the key names the task's item (a recording or episode id)."""

EXECUTOR_KINDS = ("local", "dask")


@dataclass(frozen=True)
class TaskOutcome(Generic[T]):
    """The result of one task: ``value`` when it succeeded, else ``error``."""

    key: str
    value: T | None
    error: BaseException | None


@dataclass(frozen=True)
class ExecutorConfig:
    """Which backend runs a stage's tasks.

    Attributes:
        kind: ``"local"`` (process pool on this machine) or ``"dask"``.
        workers: local processes, or Dask worker processes of a cluster started here;
            None means one per core. Ignored when ``scheduler_address`` is given (the
            cluster decides).
        scheduler_address: a running Dask scheduler (``tcp://host:8786``); None with
            ``kind="dask"`` starts a ``LocalCluster`` on 127.0.0.1 for this run.
        retries: extra attempts of a task that raised on a Dask worker. A worker process
            that dies is handled by the scheduler itself (its task is re-run elsewhere,
            up to ``distributed.scheduler.allowed-failures`` times).
        connect_timeout_s: how long to wait for ``scheduler_address`` to answer.
    """

    kind: str = "local"
    workers: int | None = None
    scheduler_address: str | None = None
    retries: int = 2
    connect_timeout_s: float = 30.0

    def check(self) -> None:
        """Raise :class:`ConfigError` for an unknown kind or impossible values."""
        if self.kind not in EXECUTOR_KINDS:
            raise ConfigError(
                f"unknown executor {self.kind!r}; choose one of {', '.join(EXECUTOR_KINDS)}"
            )
        if self.workers is not None and self.workers < 1:
            raise ConfigError(f"workers must be >= 1, got {self.workers}")
        if self.retries < 0:
            raise ConfigError(f"retries must be >= 0, got {self.retries}")
        if self.scheduler_address and self.kind != "dask":
            raise ConfigError("a scheduler address needs --executor dask")


@runtime_checkable
class Executor(Protocol):
    """Runs ``fn(*args)`` per task and yields outcomes as they finish (any order)."""

    name: str

    def map_unordered(
        self, fn: Callable[..., T], tasks: Sequence[Task]
    ) -> Iterator[TaskOutcome[T]]: ...


def default_workers() -> int:
    """The core count this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


# Idle pool workers exit after this long; the pool is reused by the next stage of a run
# (a worker's start-up, imports included, costs seconds) but not kept by a notebook forever.
_IDLE_WORKER_TIMEOUT_S = 60
# After Ctrl-C, how long interrupted workers get to remove their temporaries before they
# are killed.
_INTERRUPT_GRACE_S = 10.0


class LocalExecutor:
    """In-process for one worker or one task, else a process pool on this machine.

    The pool is loky's (vendored in joblib): its workers are fresh interpreters (not
    ``fork``: FFmpeg and zarr hold threads and locks that ``fork`` would copy in an
    undefined state), and unlike ``multiprocessing``'s ``spawn`` they do not re-run the
    caller's ``__main__`` module. A script or notebook cell that calls ``ingest(...,
    workers=2)`` at top level, without a ``__main__`` guard, therefore works; with
    ``spawn`` every worker re-ran the script and the pool broke.

    On an interrupt (Ctrl-C) pending tasks are cancelled, the workers are interrupted
    too, given :data:`_INTERRUPT_GRACE_S` to clean up their temporaries, and then killed;
    the interrupt is re-raised to the caller.
    """

    name = "local"

    def __init__(self, workers: int | None = None) -> None:
        self.workers = default_workers() if workers is None else max(1, workers)

    def map_unordered(
        self, fn: Callable[..., T], tasks: Sequence[Task]
    ) -> Iterator[TaskOutcome[T]]:
        if self.workers == 1 or len(tasks) <= 1:
            # in-process keeps tracebacks simple and avoids start-up for small jobs
            for key, args in tasks:
                try:
                    yield TaskOutcome(key, fn(*args), None)
                except Exception as err:
                    yield TaskOutcome(key, None, err)
            return
        from joblib.externals.loky import get_reusable_executor

        workers = min(self.workers, len(tasks))
        with _sigint_blocked():
            pool = get_reusable_executor(
                max_workers=workers,
                timeout=_IDLE_WORKER_TIMEOUT_S,
                initializer=_worker_init,
                initargs=(os.getpid(),),
                # the environment as it is now: loky reuses a pool only when its arguments
                # are unchanged, so workers started under an earlier environment (another
                # object-storage endpoint or credentials, set since in a notebook) are
                # replaced
                env=dict(os.environ),
            )
        # At most one task per worker is handed out: the pool would otherwise queue more
        # in each worker, where they cannot be cancelled and would start after Ctrl-C.
        queue = list(reversed(tasks))
        in_flight: dict[Future[Any], str] = {}

        def submit() -> None:
            key, args = queue.pop()
            with _sigint_blocked():  # workers (and loky's manager thread) start here
                in_flight[pool.submit(_run_task, fn, *args)] = key

        try:
            for _ in range(workers):
                submit()
            while in_flight:
                done, _ = wait(in_flight, return_when=FIRST_COMPLETED)
                for future in done:
                    key = in_flight.pop(future)
                    if queue:
                        submit()
                    try:
                        yield TaskOutcome(key, future.result(), None)
                    except Exception as err:
                        yield TaskOutcome(key, None, err)
        except BaseException:  # KeyboardInterrupt, or the caller closing the generator
            _stop(pool, list(in_flight))
            raise


_in_task = False  # in a pool worker: whether a task is running
_interrupted_at_start = False  # in a pool worker: SIGINT came while it started


@contextmanager
def _sigint_blocked() -> Iterator[None]:
    """SIGINT blocked in this thread while pool workers may be started.

    A worker is a fresh interpreter that imports loky, numpy and the stage before its
    initializer installs :func:`_worker_sigint`; a Ctrl-C on a terminal (sent to the
    whole process group) in that window printed the worker's KeyboardInterrupt traceback
    above ``Interrupted.``. The signal mask is inherited through fork and exec (and by
    loky's manager thread, started here), so workers start with SIGINT blocked, and
    :func:`_worker_init` unblocks it once its handler is in place. Here a Ctrl-C in the
    window stays pending and is raised as soon as the mask is restored.
    """
    if not hasattr(signal, "pthread_sigmask"):  # Windows: no signal masks
        yield
        return
    # Starting multiprocessing's resource tracker (which a worker's start needs) unblocks
    # SIGINT afterwards on Python < 3.12 instead of restoring the mask: start the
    # trackers first, then block.
    from multiprocessing import resource_tracker as mp_tracker

    from joblib.externals.loky.backend import resource_tracker as loky_tracker

    mp_tracker.ensure_running()
    loky_tracker.ensure_running()
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _worker_init(parent_pid: int) -> None:
    """In each pool worker: Ctrl-C interrupts a running task (which then removes its
    temporaries), never the worker's own loop between tasks; the worker exits when its
    parent is gone (killed -9). SIGINT arrives blocked (:func:`_sigint_blocked`): one
    sent while the worker started is handled now, by the handler, and ignored."""
    global _interrupted_at_start
    if hasattr(signal, "pthread_sigmask"):
        # a Ctrl-C while starting reached the parent too, which is stopping the pool: its
        # tasks are interrupted at once rather than run to the end of the grace time
        _interrupted_at_start = signal.SIGINT in signal.sigpending()
    signal.signal(signal.SIGINT, _worker_sigint)
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    watch_parent(parent_pid)


def _worker_sigint(_signum: int, _frame: Any) -> None:
    if _in_task:
        raise KeyboardInterrupt


def _run_task(fn: Callable[..., T], *args: Any) -> T:
    global _in_task
    if _interrupted_at_start:  # every task: the parent shuts the pool down after this
        raise KeyboardInterrupt
    _in_task = True
    try:
        return fn(*args)
    finally:
        _in_task = False


def _stop(pool: Any, futures: list[Future[Any]]) -> None:
    """Interrupt the running tasks, give them :data:`_INTERRUPT_GRACE_S` to clean up
    their temporaries and return, then stop the workers (killed if still busy)."""
    for future in futures:
        future.cancel()
    running = [f for f in futures if not f.done()]
    processes = list(getattr(pool, "_processes", {}).values())
    # Ctrl-C on a terminal reaches the workers as well (one process group); a signal to
    # this process alone (kill -INT, a supervisor) is passed on here
    for process in processes if running else ():
        with suppress(OSError, AttributeError):
            os.kill(process.pid, signal.SIGINT)
    finished = True
    with suppress(BaseException):  # a second Ctrl-C stops the wait
        finished = not wait(running, timeout=_INTERRUPT_GRACE_S).not_done
    if not finished:
        for process in processes:
            with suppress(OSError, AttributeError):
                process.kill()
    # a clean shutdown when every task returned: killed workers leave their semaphores to
    # the resource tracker, which warns about them on the terminal
    with suppress(BaseException):
        pool.shutdown(wait=True, kill_workers=not finished)


PARENT_POLL_S = 0.5


def watch_parent(parent_pid: int) -> None:
    """Pool worker initializer: exit as soon as ``parent_pid`` is gone.

    A parent killed with SIGKILL cannot stop its pool, and a worker busy on an hour of
    video would run on, orphaned, writing into folders nobody will commit. A daemon thread
    polls the parent id (portable, unlike ``PR_SET_PDEATHSIG``, which also fires when the
    thread that started the worker ends) and ends the process; its temporaries are
    removed by the next run (:func:`maniwav_data.store.atomic.remove_stale_temporaries`).
    """

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(PARENT_POLL_S)
        os._exit(1)

    threading.Thread(target=watch, name="maniwav-watch-parent", daemon=True).start()


def _import_distributed() -> Any:
    try:
        import distributed  # optional extra, imported only when asked
    except ImportError as err:
        raise ConfigError(
            "--executor dask needs Dask distributed: pip install -e '.[distributed]' in the maniwav-data folder"
        ) from err
    return distributed


class DaskExecutor:
    """Tasks as Dask futures, collected with ``as_completed`` in this process.

    Use as a context manager. Give ``client`` to run on a cluster the caller owns (it is
    not closed here); otherwise the executor connects to ``config.scheduler_address`` or
    starts a ``LocalCluster`` (worker processes, one thread each, loopback only, its
    dashboard on a free port) and closes what it opened on exit.

    The task function must be importable on the workers (a function of an installed
    module, as every stage's task is); arguments travel pickled, so they are plain
    values, paths and opened workspaces (which pickle with their manifest and location),
    and every path must be reachable from the workers (a shared folder or an fsspec URL
    of object storage).
    """

    name = "dask"

    def __init__(self, config: ExecutorConfig | None = None, client: Any = None) -> None:
        self.config = config or ExecutorConfig(kind="dask")
        self._client = client
        self._owned: list[Any] = []

    def __enter__(self) -> DaskExecutor:
        self.client  # noqa: B018 - connect now, so errors surface at the `with`
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    @property
    def client(self) -> Any:
        """The ``distributed.Client`` in use (connected or started on first use)."""
        if self._client is None:
            distributed = _import_distributed()
            address = self.config.scheduler_address
            if address:
                try:
                    self._client = distributed.Client(
                        address, timeout=f"{self.config.connect_timeout_s}s"
                    )
                except (OSError, TimeoutError) as err:
                    raise ConfigError(
                        f"cannot reach the Dask scheduler at {address}: {err}"
                    ) from err
            else:
                cluster = distributed.LocalCluster(
                    n_workers=self.config.workers or default_workers(),
                    threads_per_worker=1,
                    processes=True,
                    host="127.0.0.1",
                    # None would mean the default port 8787, and a warning on the user's
                    # terminal whenever another cluster holds it
                    dashboard_address=":0",
                    # the workers share this terminal: a task's error comes back to the
                    # client, which reports it in one line; the workers' own "Compute
                    # Failed" log would repeat it with a traceback per attempt
                    silence_logs=logging.CRITICAL,
                )
                self._owned.append(cluster)
                self._client = distributed.Client(cluster)
            self._owned.insert(0, self._client)
        return self._client

    def close(self) -> None:
        """Close the client and cluster this executor opened (not a given client)."""
        for thing in self._owned:
            thing.close()
        self._owned.clear()
        self._client = None

    def map_unordered(
        self, fn: Callable[..., T], tasks: Sequence[Task]
    ) -> Iterator[TaskOutcome[T]]:
        if not tasks:
            return
        distributed = _import_distributed()
        client = self.client
        run = uuid.uuid4().hex[:8]
        name = getattr(fn, "__name__", "task")
        shared = _scatter_shared(client, tasks)
        futures = {
            # pure=False: a task writes files, so an identical resubmission must run again;
            # the key names the item, which makes the dashboard and worker logs readable
            client.submit(
                fn,
                *(shared.get(id(a), a) for a in args),
                key=f"{name}-{key}-{run}",
                pure=False,
                retries=self.config.retries,
            ): key
            for key, args in tasks
        }
        try:
            for future in distributed.as_completed(futures):
                # drop our reference as each one is collected, so the cluster can release
                # its result (report tasks return their figures' bytes) before the run ends
                key = futures.pop(future)
                if future.status == "finished":
                    yield TaskOutcome(key, future.result(), None)
                else:  # "error" (the task raised on every attempt) or "cancelled"
                    try:
                        err = future.exception()
                    except BaseException as cancelled:
                        err = cancelled
                    yield TaskOutcome(key, None, err)
        finally:
            # a caller that stops early (or is interrupted) must not leave work running
            client.cancel(list(futures))


def _scatter_shared(client: Any, tasks: Sequence[Task]) -> dict[int, Any]:
    """``{id(argument): its future}`` for the arguments every task shares by identity (the
    opened workspace with its manifest, the export request): sent to the cluster once and
    copied to every worker, instead of pickled into each of thousands of tasks. Plain
    values (strings, numbers, paths) stay in the tasks. Broadcast, so a killed worker's
    copy is not the only one and its tasks still run elsewhere."""
    if len(tasks) < 2:
        return {}
    plain = (str, bytes, int, float, bool, type(None), PurePath, list, tuple, dict, set, frozenset)
    first = {id(a): a for a in tasks[0][1] if not isinstance(a, plain)}
    common = [
        a for i, a in first.items() if all(any(id(b) == i for b in args) for _, args in tasks[1:])
    ]
    return {id(a): client.scatter(a, broadcast=True, hash=False) for a in common}


def make_executor(config: ExecutorConfig | None = None) -> LocalExecutor | DaskExecutor:
    """The executor ``config`` asks for (not yet connected; use it in a ``with``)."""
    config = config or ExecutorConfig()
    config.check()
    if config.kind == "dask":
        return DaskExecutor(config)
    return LocalExecutor(config.workers)


@contextmanager
def open_executor(
    executor: ExecutorConfig | Executor | None, workers: int | None = None
) -> Iterator[Executor]:
    """One executor kept open for several :func:`run_tasks` passes of a stage.

    A stage whose second pass depends on the first (the report: recording stats, then
    episodes) would otherwise start and stop a Dask ``LocalCluster`` per pass. A config
    is opened here and closed on exit; an open executor is yielded as it is (its caller
    keeps it); None is a :class:`LocalExecutor` of ``workers``.
    """
    if executor is None:
        yield LocalExecutor(workers)
        return
    if not isinstance(executor, ExecutorConfig):
        yield executor
        return
    if executor.workers is None and workers is not None:
        executor = dataclasses.replace(executor, workers=workers)
    opened = make_executor(executor)
    if isinstance(opened, DaskExecutor):
        with opened:
            yield opened
    else:
        yield opened


def run_tasks(
    fn: Callable[..., T],
    tasks: Sequence[Task],
    workers: int | None = None,
    *,
    executor: ExecutorConfig | Executor | None = None,
) -> Iterator[TaskOutcome[T]]:
    """Run ``fn(*args)`` for each ``(key, args)`` and yield outcomes as they finish.

    Args:
        workers: local processes when ``executor`` is None (None: one per core; 1: in
            this process).
        executor: an :class:`ExecutorConfig` (an executor is opened for this call and
            closed after) or an open :class:`Executor` the caller keeps (a Dask client
            reused across stages).
    """
    if executor is None:
        yield from LocalExecutor(workers).map_unordered(fn, tasks)
        return
    if isinstance(executor, ExecutorConfig):
        if executor.workers is None and workers is not None:
            executor = dataclasses.replace(executor, workers=workers)
        opened = make_executor(executor)
        if isinstance(opened, DaskExecutor):
            with opened:
                yield from opened.map_unordered(fn, tasks)
        else:
            yield from opened.map_unordered(fn, tasks)
        return
    yield from executor.map_unordered(fn, tasks)
