"""Command-line start-up and end-to-end ingest through the CLI.

1. ``maniwav ingest`` of a generated 30 s 2704x2028 59.94 fps H.264 recording, end to end
   (process start, imports, ingest, summary), as a ratio of a full decode of the same file
   with ``ffmpeg -i FILE -f null -`` (PyAV's bundled FFmpeg when the CLI cannot be
   installed), in the same run. Target <= 0.05.
2. CPU time (user + system) of ``maniwav --help`` against ``python -c "import typer, rich"``,
   the floor any Typer CLI pays, medians of interleaved runs. Target <= 3.

Run: ``python benchmarks/bench_cli.py [--quick]`` (``--quick``: a 10 s recording, 3 rounds).
"""

from __future__ import annotations

import argparse
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import ensure_ffmpeg, generated_recording, time_command


def maniwav_command() -> list[str]:
    """The installed ``maniwav`` entry point beside this interpreter (what a user runs)."""
    script = Path(sys.executable).with_name("maniwav")
    return [str(script)] if script.exists() else [sys.executable, "-m", "maniwav_cli"]


def cpu_s(cmd: list[str]) -> float:
    """User + system CPU seconds of one run of ``cmd`` (and its children)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def full_decode_s(path: Path) -> tuple[float, str]:
    ffmpeg = ensure_ffmpeg()
    if ffmpeg:
        cmd = [ffmpeg, "-v", "error", "-threads", "0", "-i", str(path), "-f", "null", "-"]
        return time_command(cmd), "ffmpeg -i FILE -f null - (full decode)"
    import av

    t0 = time.perf_counter()
    with av.open(str(path)) as container:
        container.streams.video[0].thread_type = "AUTO"
        for _ in container.decode(video=0):
            pass
    return time.perf_counter() - t0, "PyAV full decode (ffmpeg CLI unavailable)"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="a 10 s recording, 3 rounds")
    args = parser.parse_args()
    duration_s, rounds = (10.0, 3) if args.quick else (30.0, 7)
    maniwav = maniwav_command()

    clip = generated_recording(
        f"h264-2704x2028-{duration_s:.0f}s", duration_s=duration_s, width=2704, height=2028
    )
    ws = Path(tempfile.mkdtemp(prefix="bench-cli-"))
    try:
        cmd = [*maniwav, "ingest", str(clip), "-o", str(ws / "ws"), "-q", "--force"]
        cli_s = min(time_command(cmd) for _ in range(2))  # the first run also warms the cache
        decode_s, baseline = full_decode_s(clip)
    finally:
        shutil.rmtree(ws, ignore_errors=True)
    print(
        f"maniwav ingest of {duration_s:.0f} s 2704x2028 59.94 fps H.264, end to end: {cli_s:.3f} s"
    )
    print(f"baseline, {baseline}: {decode_s:.3f} s")
    print(f"ratio CLI ingest / full decode: {cli_s / decode_s:.4f}  (target <= 0.05)")

    help_cpu, floor_cpu = [], []
    for _ in range(rounds):  # interleaved, so load on the machine hits both alike
        help_cpu.append(cpu_s([*maniwav, "--help"]))
        floor_cpu.append(cpu_s([sys.executable, "-c", "import typer, rich"]))
    h, f = statistics.median(help_cpu), statistics.median(floor_cpu)
    print(f"maniwav --help CPU: {h * 1e3:.0f} ms; python -c 'import typer, rich': {f * 1e3:.0f} ms")
    print(f"ratio --help / import typer, rich: {h / f:.2f}  (target <= 3)")


if __name__ == "__main__":
    main()
