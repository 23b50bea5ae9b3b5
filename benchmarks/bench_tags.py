"""Finger-tag detection speed against decoding alone, on a 2.7K clip.

A generated 59.94 fps H.264 recording (2704x2028, 3 s; ``--quick``: 1352x1014, 2 s)
whose finger tags are rendered through UMI's fisheye model is ingested. Timed, in the same
run, over every frame of the clip:

1. baseline: decoding every frame to RGB at full size (PyAV, one thread, the frames
   module detection uses);
2. ``detect_recording`` at UMI's full resolution (decode + mirror mask + ArUco + pose);
3. ``detect_recording`` at ``--scale 0.5`` (decoded half size by FFmpeg's area scaler).

Printed: frames/s of each, the ratios detection / decoding (how much slower than decoding
alone detection is), and the width error against the rendered truth where both tags are
detected.

Run: ``python benchmarks/bench_tags.py [--quick]``.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import CACHE


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="1352x1014, 2 s")
    args = parser.parse_args()
    from maniwav_data import Workspace, ingest
    from maniwav_data.media.frames import FrameRequest, iter_frames
    from maniwav_data.synth import RecordingSpec
    from maniwav_data.synth.tags import TagRenderer, write_tag_recording
    from maniwav_data.tags.run import DetectConfig, detect_recording
    from maniwav_data.tags.store import read_tags
    from maniwav_data.tags.width import gripper_width_m

    w, h, dur = (1352, 1014, 2.0) if args.quick else (2704, 2028, 3.0)
    spec = RecordingSpec(width=w, height=h, duration_s=dur, taps=(), video_crf=16)
    CACHE.mkdir(exist_ok=True)
    src = CACHE / f"tags_{w}x{h}_{dur:g}s.mp4"
    if not src.exists():
        t0 = time.perf_counter()
        write_tag_recording(src, spec, blurred_frames=(10, 11), occluded={30: (0,)})
        print(f"  generated {src.name} in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    truth = TagRenderer(spec).truth.width_m

    tmp = Path(tempfile.mkdtemp(prefix="bench_tags_"))
    try:
        ws_root = tmp / "ws"
        ingest([src], ws_root, workers=1)
        ws = Workspace.open(ws_root)
        [rec] = ws.recordings()
        pts, _ = ws.frame_pts(rec.recording_id)
        n = len(pts)

        t0 = time.perf_counter()
        decoded = sum(1 for _ in iter_frames(rec, pts, 0, n, FrameRequest(threads=1)))
        t_decode = time.perf_counter() - t0
        assert decoded == n

        rows = []
        for scale in (1.0, 0.5):
            t0 = time.perf_counter()
            detect_recording(ws, rec.recording_id, DetectConfig(scale=scale, force=True))
            t_det = time.perf_counter() - t0
            det, _ = read_tags(ws, rec.recording_id)
            track = gripper_width_m(det, 0, 1)
            both = track.n_tags == 2
            err_mm = np.abs(track.width_m[both] - truth[: det.n_frames][both]) * 1000
            rows.append((scale, t_det, int(both.sum()), float(err_mm.max()), float(err_mm.mean())))

        print(f"clip: {w}x{h}, {n} frames of H.264 at 59.94 fps (single thread each)")
        print(f"decode only (RGB, full size):   {n / t_decode:7.1f} frames/s ({t_decode:.2f} s)")
        for scale, t_det, n_both, e_max, e_mean in rows:
            print(
                f"detect-tags --scale {scale:<4g}:     {n / t_det:7.1f} frames/s ({t_det:.2f} s); "
                f"ratio detect/decode time {t_det / t_decode:.2f}; both tags in {n_both}/{n} "
                f"frames, width error max {e_max:.3f} mm, mean {e_mean:.3f} mm"
            )
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
