"""What binding chunks to their place costs (store/checked.py): ingest with and without
``bind_chunks``, and a whole read of a recording's audio from a bound store and from the
same store with its tables removed (read as an unbound store), medians of
a few runs in the same process, as ratios bound/unbound.

Run: ``python benchmarks/bench_binding.py [--recording PATH] [--repeats N]`` (default: the
real HERO7 fixture, 11 s of 48 kHz stereo).
"""

from __future__ import annotations

import argparse
import importlib
import json
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from _common import FIXTURES

from maniwav_data import Workspace, ingest


def _ingest_s(src: Path, folder: Path, repeats: int, bind: bool) -> float:
    run: Any = importlib.import_module("maniwav_data.ingestion.run")
    original = run.bind_chunks
    if not bind:
        run.bind_chunks = lambda *args, **kwargs: None
    try:
        times = []
        for i in range(repeats):
            ws = folder / f"ws-{bind}-{i}"
            t0 = time.perf_counter()
            ingest([src], ws, workers=1)
            times.append(time.perf_counter() - t0)
    finally:
        run.bind_chunks = original
    return statistics.median(times)


def _read_s(ws: Path, repeats: int) -> float:
    w = Workspace.open(ws)
    audio = w.array(w.recordings()[0].recording_id, "audio")
    audio[:]  # page cache warm
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        audio[:]
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def _unbind(ws: Path) -> None:
    for meta in ws.rglob("zarr.json"):
        doc = json.loads(meta.read_text())
        doc.get("attributes", {}).pop("chunk_binding", None)
        doc.get("attributes", {}).pop("chunk_crc32c", None)
        meta.write_text(json.dumps(doc))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--recording", type=Path, default=FIXTURES / "gopro" / "hero7.mp4")
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    folder = Path(tempfile.mkdtemp(prefix="bench-binding-"))
    try:
        src = folder / "src"
        src.mkdir()
        shutil.copyfile(args.recording, src / args.recording.name)
        unbound_s = _ingest_s(src, folder, args.repeats, bind=False)
        bound_s = _ingest_s(src, folder, args.repeats, bind=True)
        bound_ws = folder / "ws-True-0"
        plain_ws = folder / "plain"
        shutil.copytree(bound_ws, plain_ws)
        _unbind(plain_ws)
        read_bound = _read_s(bound_ws, args.repeats)
        read_plain = _read_s(plain_ws, args.repeats)
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    print(f"recording: {args.recording.name}; medians of {args.repeats}")
    print(
        f"ingest: unbound {unbound_s * 1000:.0f} ms, bound {bound_s * 1000:.0f} ms, "
        f"ratio {bound_s / unbound_s:.2f}"
    )
    print(
        f"whole audio read: unbound {read_plain * 1000:.2f} ms, bound {read_bound * 1000:.2f} ms,"
        f" ratio {read_bound / read_plain:.2f}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
