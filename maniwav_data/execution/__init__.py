"""The execution layer: how a stage's pure tasks run (a local process pool or Dask).

:mod:`.executor` holds :class:`~.executor.ExecutorConfig`, the local loky pool, the Dask
executor and :func:`~.executor.run_tasks`. A task is a module-level function with plain
inputs, so the same task runs in either. It imports only :mod:`maniwav_data.errors`.
"""
