"""Helpers shared by the benchmarks: cached generated media, the real fixtures, the ffmpeg
baseline, peak RSS."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

CACHE = Path(__file__).resolve().parent / ".cache"
# the real recordings beside the project (as the tests find them), or $MANIWAV_FIXTURES
FIXTURES = Path(
    os.environ.get(
        "MANIWAV_FIXTURES", Path(__file__).resolve().parents[1].parent / "shared" / "fixtures"
    )
)


def generated_recording(name: str, **spec_kwargs: object) -> Path:
    """Write (once) a synthetic recording with ``RecordingSpec(**spec_kwargs)``; return its path."""
    from maniwav_data.synth import RecordingSpec, write_recording

    CACHE.mkdir(exist_ok=True)
    path = CACHE / f"{name}.mp4"
    if not path.exists():
        t0 = time.perf_counter()
        write_recording(path, RecordingSpec(**spec_kwargs))  # type: ignore[arg-type]
        print(f"  generated {path.name} in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return path


def ensure_ffmpeg() -> str | None:
    """The ffmpeg CLI, installed from Debian's packages when missing (None if impossible)."""
    found = shutil.which("ffmpeg")
    if found:
        return found
    if shutil.which("apt-get"):
        subprocess.run(
            "apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq ffmpeg",
            shell=True,
            check=False,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
    return shutil.which("ffmpeg")


def time_command(cmd: list[str]) -> float:
    """Wall time of a command, seconds."""
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0


def run_child(code: str) -> tuple[float, float, dict]:
    """Run Python ``code`` in a fresh process; return (wall s, peak RSS MiB, its JSON output).

    ``code`` sets a dict ``RESULT``. Peak RSS is the child's ``VmHWM`` from
    ``/proc/self/status``: ``ru_maxrss`` would report the parent's size, since Linux keeps
    the high-water mark of the forked copy across ``exec``.
    """
    wrapper = (
        code
        + "\nimport json\n"
        + "hwm = [l for l in open('/proc/self/status') if l.startswith('VmHWM')][0]\n"
        + "print(json.dumps({'__hwm_kib': int(hwm.split()[1]), **RESULT}))\n"
    )
    t0 = time.perf_counter()
    out = subprocess.run(
        [sys.executable, "-c", wrapper], check=True, capture_output=True, text=True
    ).stdout
    wall = time.perf_counter() - t0
    result = json.loads(out.strip().splitlines()[-1])
    return wall, result.pop("__hwm_kib") / 1024, result
