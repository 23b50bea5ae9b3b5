"""A task for pool tests: importable by name in spawned workers."""

from __future__ import annotations

import os
import time
from pathlib import Path


def record_pid_and_sleep(folder: str) -> None:
    """Leave this worker's pid in ``folder``, then work for a long time (a stand-in for an
    hour of video)."""
    (Path(folder) / str(os.getpid())).touch()
    time.sleep(120)
