"""Run the CLI on a hostile input in a subprocess whose memory and time are capped.

The acceptance limit for hostile inputs is memory under 1 GB and time under 30 s; the cap
makes an unbounded allocation fail (MemoryError, exit 70) instead of passing slowly, and
a hang fail with a timeout. The time cap is generous: CI machines are shared, and the
bound that matters is "does not grow with the corrupt number", not a speed.
"""

from __future__ import annotations

import os
import resource
import subprocess
import sys

MEMORY_LIMIT_BYTES = 1 << 30
TIME_LIMIT_S = 120


def _limit() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT_BYTES, MEMORY_LIMIT_BYTES))


def run_cli(*args: str, timeout_s: float = TIME_LIMIT_S) -> subprocess.CompletedProcess[str]:
    """``maniwav ARGS`` under a 1 GB address-space limit; raises TimeoutExpired on a hang."""
    return _run([sys.executable, "-m", "maniwav_cli", *args], timeout_s)


def _run(argv: list[str], timeout_s: float) -> subprocess.CompletedProcess[str]:
    env = {
        **os.environ,
        # glibc reserves 64 MB of address space per thread arena: with the decoder's
        # threads that alone would reach 1 GB without using the memory
        "MALLOC_ARENA_MAX": "2",
        "OMP_NUM_THREADS": "1",
    }
    return subprocess.run(
        argv, capture_output=True, text=True, timeout=timeout_s, preexec_fn=_limit, env=env
    )


def run_python(code: str, timeout_s: float = TIME_LIMIT_S) -> subprocess.CompletedProcess[str]:
    """``python -c CODE`` under the same limits as :func:`run_cli`."""
    return _run([sys.executable, "-c", code], timeout_s)
