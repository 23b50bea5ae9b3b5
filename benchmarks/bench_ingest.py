"""Ingest speed and memory.

1. Ingest of a generated 2704x2028 59.94 fps H.264 recording of 60 s, as a ratio of its
   time to a full decode with ``ffmpeg -i FILE -f null -`` of the same file, in the same run
   (target <= 0.05: ingest must not decode video).
2. Peak memory of ingest for 60 s and 240 s recordings (must not grow with length).

Run: ``python benchmarks/bench_ingest.py [--quick]`` (``--quick``: 20 s / 80 s, for a smoke run).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import ensure_ffmpeg, generated_recording, run_child, time_command


def ingest_in_child(path: Path) -> tuple[float, float, float]:
    """(wall s of the whole child, ingest s measured inside, peak RSS MiB)."""
    ws = tempfile.mkdtemp(prefix="bench-ws-")
    code = (
        "import time\nfrom maniwav_data import ingest\n"
        f"t0 = time.perf_counter()\ns = ingest([{str(path)!r}], {ws!r}, workers=1)\n"
        "assert not s.failed, s.failed\n"
        "RESULT = {'ingest_s': time.perf_counter() - t0}\n"
    )
    wall, rss, result = run_child(code)
    return wall, result["ingest_s"], rss


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="shorter recordings (20 s and 80 s)")
    args = parser.parse_args()
    short_s, long_s = (20.0, 80.0) if args.quick else (60.0, 240.0)

    big = generated_recording(
        f"h264-2704x2028-{short_s:.0f}s", duration_s=short_s, width=2704, height=2028
    )
    ffmpeg = ensure_ffmpeg()
    _, ingest_s, rss_short = ingest_in_child(big)
    if ffmpeg:
        baseline_s = time_command(
            [ffmpeg, "-v", "error", "-threads", "0", "-i", str(big), "-f", "null", "-"]
        )
        baseline = "ffmpeg -f null (full decode)"
    else:  # the same full decode through PyAV's bundled FFmpeg
        import av

        t0 = time.perf_counter()
        with av.open(str(big)) as c:
            c.streams.video[0].thread_type = "AUTO"
            for _ in c.decode(video=0):
                pass
        baseline_s = time.perf_counter() - t0
        baseline = "PyAV full decode (ffmpeg CLI unavailable)"
    print(f"ingest of {short_s:.0f} s 2704x2028 59.94 fps H.264: {ingest_s:.3f} s")
    print(f"baseline, {baseline}: {baseline_s:.3f} s")
    print(f"ratio ingest / full decode: {ingest_s / baseline_s:.4f}  (target <= 0.05)")

    # Memory: the same content at a size that keeps generation quick; ingest never decodes
    # video, so its memory depends on length (audio, index), not on resolution.
    small = generated_recording(
        f"h264-640x480-{short_s:.0f}s", duration_s=short_s, width=640, height=480
    )
    long = generated_recording(
        f"h264-640x480-{long_s:.0f}s", duration_s=long_s, width=640, height=480
    )
    _, _, rss_small = ingest_in_child(small)
    _, _, rss_long = ingest_in_child(long)
    print(
        f"peak RSS ingest {short_s:.0f} s: {rss_small:.0f} MiB; {long_s:.0f} s: {rss_long:.0f} MiB; "
        f"ratio {rss_long / rss_small:.2f} (target ~1.0: no growth with length)"
    )
    print(f"peak RSS ingest of the 2.7K {short_s:.0f} s file: {rss_short:.0f} MiB")


if __name__ == "__main__":
    main()
