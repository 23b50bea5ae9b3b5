"""Command-line start-up and end-to-end ingest through the CLI.

1. ``maniwav ingest`` of a generated 30 s 2704x2028 59.94 fps H.264 recording (x264
   ``veryfast``, 2 B-frames: CABAC and deblocking, as cameras encode), end to end
   (process start, imports, ingest, summary), as a ratio of a full decode of the same file
   with ``ffmpeg -i FILE -f null -`` (PyAV's bundled FFmpeg when the CLI cannot be
   installed), in the same run: wall time and CPU time (user + system; on a shared machine
   the wall time follows the load). Target <= 0.05. Best of 3 runs of each, interleaved
   (the first ingest writes the bytecode an installed package has: this environment may
   set PYTHONDONTWRITEBYTECODE).
2. CPU time (user + system) of ``maniwav --help`` against ``python -c "import typer, rich"``,
   the floor any Typer CLI pays, medians of interleaved runs. Target <= 3.

Run: ``python benchmarks/bench_cli.py [--quick]`` (``--quick``: a 10 s recording, 3 rounds).
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import ensure_ffmpeg, generated_recording


def maniwav_command() -> list[str]:
    """The installed ``maniwav`` entry point beside this interpreter (what a user runs)."""
    script = Path(sys.executable).with_name("maniwav")
    return [str(script)] if script.exists() else [sys.executable, "-m", "maniwav_cli"]


def installed_env() -> dict[str, str]:
    """The environment, minus ``PYTHONDONTWRITEBYTECODE``: an installed package has its
    bytecode (pip compiles it), so the warm-up run writes what a user's install would have
    instead of every run compiling this package's modules again (~0.05 s CPU)."""
    return {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}


def cpu_s(cmd: list[str], env: dict[str, str] | None = None) -> float:
    """User + system CPU seconds of one run of ``cmd`` (and its children)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def timed(cmd: list[str], env: dict[str, str] | None = None) -> tuple[float, float]:
    """(wall s, CPU s) of one run of ``cmd``."""
    t0 = time.perf_counter()
    cpu = cpu_s(cmd, env)
    return time.perf_counter() - t0, cpu


def full_decode(path: Path) -> tuple[float, float, str]:
    """(wall s, CPU s, what) of a full decode of ``path``."""
    ffmpeg = ensure_ffmpeg()
    if ffmpeg:
        cmd = [ffmpeg, "-v", "error", "-threads", "0", "-i", str(path), "-f", "null", "-"]
        return (*timed(cmd), "ffmpeg -i FILE -f null - (full decode)")
    code = (
        "import av, sys\n"
        "with av.open(sys.argv[1]) as c:\n"
        "    c.streams.video[0].thread_type = 'AUTO'\n"
        "    for _ in c.decode(video=0): pass\n"
    )
    return (*timed([sys.executable, "-c", code, str(path)]), "PyAV full decode (no ffmpeg CLI)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="a 10 s recording, 3 rounds")
    args = parser.parse_args()
    duration_s, rounds = (10.0, 3) if args.quick else (30.0, 7)
    maniwav = maniwav_command()

    # encoded as cameras encode (CABAC, deblocking, B-frames): the generator's default
    # ultrafast stream decodes about 2.5x faster, which would make the baseline too cheap
    clip = generated_recording(
        f"h264-2704x2028-{duration_s:.0f}s-veryfast",
        duration_s=duration_s,
        width=2704,
        height=2028,
        video_preset="veryfast",
        b_frames=2,
    )
    ws = Path(tempfile.mkdtemp(prefix="bench-cli-"))
    try:
        cmd = [*maniwav, "ingest", str(clip), "-o", str(ws / "ws"), "-q", "--force"]
        # the first run also warms the page cache and writes the package's bytecode; the
        # decode is timed as often, interleaved, and its best is the baseline too: on a
        # shared machine one decode varied from 13.7 to 20.6 s wall (ffmpeg's threads
        # share the cores with the load), which moved the ratio more than any change did
        runs, decodes = [], []
        for _ in range(3):
            runs.append(timed(cmd, installed_env()))
            decodes.append(full_decode(clip))
        cli_wall, cli_cpu = min(r[0] for r in runs), min(r[1] for r in runs)
        decode_wall, decode_cpu = min(d[0] for d in decodes), min(d[1] for d in decodes)
        baseline = decodes[0][2]
    finally:
        shutil.rmtree(ws, ignore_errors=True)
    what = f"maniwav ingest of {duration_s:.0f} s 2704x2028 59.94 fps H.264, end to end"
    print(f"{what}: {cli_wall:.3f} s wall, {cli_cpu:.3f} s CPU")
    print(f"baseline, {baseline}: {decode_wall:.3f} s wall, {decode_cpu:.3f} s CPU")
    # CPU time is the fairer measure on a shared machine (wall time follows the load)
    print(
        f"ratio CLI ingest / full decode: wall {cli_wall / decode_wall:.4f}, "
        f"CPU {cli_cpu / decode_cpu:.4f}  (target <= 0.05)"
    )

    help_cpu, floor_cpu = [], []
    for _ in range(rounds):  # interleaved, so load on the machine hits both alike
        help_cpu.append(cpu_s([*maniwav, "--help"], installed_env()))
        floor_cpu.append(cpu_s([sys.executable, "-c", "import typer, rich"]))
    h, f = statistics.median(help_cpu), statistics.median(floor_cpu)
    print(f"maniwav --help CPU: {h * 1e3:.0f} ms; python -c 'import typer, rich': {f * 1e3:.0f} ms")
    print(f"ratio --help / import typer, rich: {h / f:.2f}  (target <= 3)")


if __name__ == "__main__":
    main()
