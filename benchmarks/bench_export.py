"""Benchmark of the 224 px exports (umi-zarr, lerobot) against decoding alone.

Speed: on a generated 2704x2028 59.94 fps H.264 recording (``--preset veryfast``, 2
B-frames: CABAC and in-loop deblocking as cameras encode, so the exports' skipped
deblocking counts; ``--preset ultrafast`` for the generator's own), in one run, in alternating
rounds (decode-only, decode+scale, umi-zarr, lerobot, then the same in reverse, and so on):

- decode-only: PyAV decodes every frame with N frame threads, default decoder settings (the
  floor, as ``ffmpeg -threads N -i FILE -f null -``);
- decode+scale: the exports' frame path (:func:`maniwav_data.media.frames.iter_frames` with
  :func:`~maniwav_data.export.common.square_request`): centre crop, area resize to 224,
  RGB, decoded in keyframe-aligned pieces on N single-threaded decoders (0: one per core),
  as the exports decode by default (``--one-decoder``: one decoder with N frame threads,
  ``ExportConfig(decode_pieces=False)``, for exports and decode+scale alike);
- each export with ``decode_threads = encode_threads = N``;

for each N of ``--threads`` (default ``2,0``: two threads, and 0, the automatic choice the
exports and ``ffmpeg`` make when not told, which is cores + 1 decoder threads), all in the
same rounds.

It prints frames/s and CPU ms per frame of each (best, and every round's rate) and, for each
N, the ratios export / decode-only at the same N (target >= 0.9, by wall time: throughput),
export / the fastest decode-only of the round at any N (so a thread count that slows
decoding down cannot flatter the export) and export / decode+scale, each the median of the
rounds' ratios with their range (runs of one round ran next to each other, so the machine's
drift cancels), and the ratio of the bests. The CPU-time ratio is what a machine whose cores
are all busy can reach.

Quality: PSNR of the exports' frame path against the exact path (no decoder shortcuts), on
the benchmark clip and on a deblocked camera-like re-encode of its first 3 s (libx264
``veryfast``: CABAC, deblocking, B-frames; the generator's ``ultrafast`` stream has no
deblocking, so the decoder option changes nothing there), with the decode CPU time each
costs; the JPEG XL round trip of what umi-zarr stores; JPEG XL encode and decode (what the
training loader pays per frame) for efforts 1-3 and decoding speeds 0 and 4.

Memory: peak resident memory of exports of 1 and of 4 episodes of ``--memory-episode-s``
seconds each, every export in its own process (target: flat in the number of episodes).

    python benchmarks/bench_export.py [--seconds 30] [--preset veryfast] [--repeat 4] [--threads 2,0]
        [--one-decoder] [--formats umi-zarr,lerobot] [--memory-episode-s 60] [--skip-memory]
        [--skip-quality]
        [--workdir /tmp/maniwav-bench-export]
"""

from __future__ import annotations

import argparse
import io
import json
import os
import resource
import time
from collections.abc import Callable, Iterator
from dataclasses import replace
from fractions import Fraction
from functools import partial
from pathlib import Path
from typing import Any

import av
import imagecodecs
import numpy as np
from _common import FIXTURES, run_child

from maniwav_data import Workspace, ingest
from maniwav_data.export import ExportConfig, export_workspace
from maniwav_data.export.common import square_request
from maniwav_data.export.lerobot import x264_options
from maniwav_data.media.frames import FrameRequest, iter_frames
from maniwav_data.store.episodes import Episode, write_episodes
from maniwav_data.synth import RecordingSpec, exact_square_rgb, write_recording

WIDTH, HEIGHT = 2704, 2028
TARGET = 0.9
OUTPUTS = {"umi-zarr": "speed.zarr.zip", "lerobot": "speed-lerobot"}
# the exports' frame shape: centre square, area-resized to 224x224
SQUARE_224 = FrameRequest((224, 224), center_crop_square=True)


def _recording(folder: Path, seconds: float, preset: str = "veryfast") -> Path:
    """A generated 2.7K 59.94 fps H.264 recording (kept between runs). ``veryfast`` with 2
    B-frames encodes as cameras do (CABAC, in-loop deblocking); ``ultrafast`` has neither
    and decodes about 2.5x faster, which flatters everything measured against decoding."""
    path = folder / f"src-{seconds:g}s-{preset}" / "GX010001.MP4"
    marker = path.with_suffix(".json")
    b_frames = 0 if preset == "ultrafast" else 2
    spec = RecordingSpec(
        duration_s=seconds,
        width=WIDTH,
        height=HEIGHT,
        seed=1,
        video_preset=preset,
        b_frames=b_frames,
    )
    if not (path.exists() and marker.exists()):
        t0 = time.perf_counter()
        write_recording(path, spec)
        marker.write_text(
            json.dumps({"seconds": seconds, "width": WIDTH, "height": HEIGHT, "preset": preset})
        )
        print(f"generated {path} ({spec.n_frames} frames) in {time.perf_counter() - t0:.0f} s")
    return path


def _workspace(folder: Path, source: Path, n_episodes: int) -> Path:
    """Ingest ``source`` and write ``n_episodes`` episodes, each over the whole recording."""
    root = folder / f"ws-{source.parent.name}-{n_episodes}ep"
    if not (root / "episodes.parquet").exists():
        ingest([source.parent], root, workers=1)
        ws = Workspace.open(root)
        rec = ws.recordings()[0]
        times = ws.frame_times_s(rec.recording_id)
        end = float(times[-1] + 1 / rec.frame_rate)
        episodes = [
            Episode(
                episode_id=f"{rec.recording_id}-e{i:03d}",
                episode_index=i,
                recording_id=rec.recording_id,
                start_s=float(times[0]),
                end_s=end,
                start_frame=0,
                stop_frame=rec.n_frames,
                audio_start_sample=0,
                audio_stop_sample=rec.n_samples,
                source="file",
            )
            for i in range(n_episodes)
        ]
        write_episodes(ws.location, episodes)
    return root


def _cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _timed(run: Callable[[], int]) -> tuple[float, float]:
    """``(frames/s, CPU ms/frame)`` of ``run`` (which returns its frame count)."""
    t0, c0 = time.perf_counter(), _cpu_s()
    n = run()
    return n / (time.perf_counter() - t0), (_cpu_s() - c0) / n * 1000


def _decode_only(source: Path, threads: int) -> int:
    with av.open(str(source)) as container:
        stream = container.streams.video[0]
        stream.thread_type = "AUTO"
        stream.codec_context.thread_count = threads
        return sum(1 for _ in container.decode(stream))


def _frames(root: Path, request: FrameRequest, stop: int | None = None) -> list[np.ndarray]:
    ws = Workspace.open(root)
    rec = ws.recordings()[0]
    pts, _ = ws.frame_pts(rec.recording_id)
    end = rec.n_frames if stop is None else min(stop, rec.n_frames)
    return [rgb for _, rgb in iter_frames(rec, pts, 0, end, request)]


def _decode_scale(root: Path, options: ExportConfig) -> int:
    ws = Workspace.open(root)
    rec = ws.recordings()[0]
    pts, _ = ws.frame_pts(rec.recording_id)
    request = square_request(options, rec)
    return sum(1 for _ in iter_frames(rec, pts, 0, rec.n_frames, request))


def _export(root: Path, fmt: str, out: Path, options: ExportConfig) -> int:
    return export_workspace(root, fmt, out, force=True, config=options).n_frames


def _psnr_db(a: list[np.ndarray], b: list[np.ndarray]) -> tuple[float, float]:
    """``(worst frame, mean over frames)`` PSNR in dB of equally long frame lists."""
    mse = np.array(
        [
            np.mean((x.astype(np.float64) - y.astype(np.float64)) ** 2)
            for x, y in zip(a, b, strict=True)
        ]
    )
    db = 10 * np.log10(255.0**2 / np.maximum(mse, 1e-12))
    return float(db.min()), float(10 * np.log10(255.0**2 / max(float(mse.mean()), 1e-12)))


def _db(x: float) -> str:
    return "identical" if x > 110 else f"{x:.1f} dB"


def _threads_label(threads: int) -> str:
    return "auto" if threads == 0 else str(threads)


def _auto_decoder_threads(source: Path) -> int:
    """The frame threads FFmpeg picks for ``thread_count=0`` on this machine (cores + 1)."""
    with av.open(str(source)) as container:
        stream = container.streams.video[0]
        stream.thread_type = "AUTO"
        stream.codec_context.thread_count = 0
        next(container.decode(stream))
        return int(stream.codec_context.thread_count)


def _speed(args: argparse.Namespace, work: Path, source: Path, root: Path) -> None:
    n_frames = Workspace.open(root).recordings()[0].n_frames
    sides: dict[str, Callable[[], int]] = {}
    for t in args.threads_list:
        options = ExportConfig(decode_threads=t, encode_threads=t, decode_pieces=args.decode_pieces)
        tag = f" t={_threads_label(t)}"
        sides["decode-only" + tag] = partial(_decode_only, source, t)
        sides["decode+scale" + tag] = partial(_decode_scale, root, options)
        for fmt in args.formats:
            sides[fmt + tag] = partial(_export, root, fmt, work / OUTPUTS[fmt], options)
    runs: dict[str, list[tuple[float, float]]] = {k: [] for k in sides}
    rounds = max(1, args.repeat)
    order = list(sides)
    for r in range(rounds):
        # every other round in reverse, so a machine that speeds up or slows down during
        # the run favours no side
        for name in order if r % 2 == 0 else order[::-1]:
            runs[name].append(_timed(sides[name]))
    best = {k: (max(r[0] for r in v), min(r[1] for r in v)) for k, v in runs.items()}
    settings = ", ".join(_threads_label(t) for t in args.threads_list)
    print(
        f"{WIDTH}x{HEIGHT} 59.94 fps H.264, {n_frames} frames, decoder/encoder threads "
        f"{settings} (auto: FFmpeg's choice, {_auto_decoder_threads(source)} decoder threads "
        f"here, and one encoder per core), {os.cpu_count()} CPUs, load "
        f"{os.getloadavg()[0]:.1f}, {rounds} alternating rounds"
    )
    for name, (fps, cpu) in best.items():
        rates = " ".join(f"{x[0]:.0f}" for x in runs[name])
        print(f"  {name:20s} {fps:7.1f} frames/s  {cpu:6.2f} CPU ms/frame (best; rounds: {rates})")
    # the floor at any thread count: the fastest decode-only of each round, so a thread
    # count that slows decoding down cannot flatter the export measured against it
    fastest = [
        max(
            (runs[f"decode-only t={_threads_label(t)}"][r] for t in args.threads_list),
            key=lambda x: x[0],
        )
        for r in range(rounds)
    ]
    for t in args.threads_list:
        tag = f" t={_threads_label(t)}"
        base = runs["decode-only" + tag]
        for fmt in args.formats:
            side = runs[fmt + tag]
            wall = _paired(side, base)
            cpu_ratio = _paired(side, base, cpu=True)
            scale = _paired(side, runs["decode+scale" + tag])
            floor = _paired(side, fastest)
            print(
                f"{fmt}{tag}: export/decode-only (same threads) {_ratio(wall)} wall "
                f"({_verdict(wall)}), {_ratio(cpu_ratio)} CPU time; "
                f"export/fastest decode-only of the round {_ratio(floor)} wall "
                f"({_verdict(floor)}); "
                f"export/decode+scale {_ratio(scale)} wall; "
                f"best/best {best[fmt + tag][0] / best['decode-only' + tag][0]:.2f} wall, "
                f"{best['decode-only' + tag][1] / best[fmt + tag][1]:.2f} CPU time"
            )
    print(
        "  (ratios of each round's runs, which ran next to each other: median [lowest-highest]."
        " The machine's speed drifts by up to 40 % over minutes here, so a ratio of two bests"
        " from different rounds mixes that drift in; on a busy machine the export's extra"
        " threads win it a larger share of the CPUs, so the wall ratio flatters it, and the"
        " CPU-time ratio is what a machine with every core busy gets)"
    )


def _paired(
    side: list[tuple[float, float]], base: list[tuple[float, float]], cpu: bool = False
) -> list[float]:
    """Per-round ratios of ``side`` to ``base`` (throughput: frames/s, or CPU time)."""
    return sorted(b[1] / s[1] if cpu else s[0] / b[0] for s, b in zip(side, base, strict=True))


def _ratio(ratios: list[float]) -> str:
    return f"{float(np.median(ratios)):.2f} [{ratios[0]:.2f}-{ratios[-1]:.2f}]"


def _verdict(ratios: list[float]) -> str:
    median = float(np.median(ratios))
    return f"target >= {TARGET}: {'met' if median >= TARGET else 'NOT met'}"


def _deblocked_clip(source: Path, work: Path, n_frames: int = 180) -> Path:
    """The first ``n_frames`` of ``source`` re-encoded as a camera would (kept)."""
    path = work / f"deblocked-{source.parent.name}.mp4"
    if path.exists():
        return path
    with av.open(str(source)) as src, av.open(str(path), "w") as dst:
        stream = dst.add_stream("libx264", rate=Fraction(60000, 1001))
        stream.width, stream.height, stream.pix_fmt = WIDTH, HEIGHT, "yuv420p"
        stream.options = {"preset": "veryfast", "crf": "20", "x264-params": "keyint=30:bframes=2"}
        for k, frame in enumerate(src.decode(video=0)):
            if k == n_frames:
                break
            frame.pict_type = av.video.frame.PictureType.NONE
            for packet in stream.encode(frame):
                dst.mux(packet)
        for packet in stream.encode(None):
            dst.mux(packet)
    return path


def _open_clip(container: av.container.InputContainer, threads: int, skip: bool) -> av.VideoStream:
    stream = container.streams.video[0]
    stream.thread_type = "AUTO"
    stream.codec_context.thread_count = threads
    if skip:
        stream.codec_context.options = {"skip_loop_filter": "all"}
    return stream


def _clip_decode_cpu_ms(path: Path, threads: int, skip: bool) -> float:
    """Decode CPU ms/frame of a plain MP4, with or without the in-loop filter."""
    with av.open(str(path)) as container:
        stream = _open_clip(container, threads, skip)
        c0 = _cpu_s()
        n = sum(1 for _ in container.decode(stream))
        return (_cpu_s() - c0) / n * 1000


def _clip_frames(
    path: Path, threads: int, skip: bool, n: int | None = None, before: bool = False
) -> list[np.ndarray]:
    """224 px frames of a plain MP4 (its first ``n``) through the exports' own crop + area
    filter graph, or with ``before`` the packed-rgb24 graph (area-scaled straight into
    packed rgb24, the baseline of the quality lines)."""
    return [rgb for _, rgb in _decoded_224(path, threads, skip, n, before)]


def _decoded_224(
    path: Path, threads: int, skip: bool, n: int | None, before: bool = False
) -> Iterator[tuple[av.VideoFrame, np.ndarray]]:
    """``(decoded frame, its 224 px square)`` of the first ``n`` frames of a plain MP4."""
    from maniwav_data.media.frames import _graph

    with av.open(str(path)) as container:
        stream = _open_clip(container, threads, skip)
        graph = _packed_graph(stream) if before else _graph(stream, SQUARE_224)
        assert graph is not None
        for k, frame in enumerate(container.decode(stream)):
            if k == n:
                break
            graph.push(frame)
            yield frame, graph.pull().to_ndarray()


def _packed_graph(stream: av.VideoStream) -> av.filter.Graph:
    """The packed-rgb24 frame path: centre crop, area scale straight into packed rgb24."""
    ctx = stream.codec_context
    side = min(ctx.width, ctx.height)
    graph = av.filter.Graph()
    last = graph.add_buffer(template=stream)
    for name, arg in (
        ("crop", f"{side}:{side}:{(ctx.width - side) // 2}:{(ctx.height - side) // 2}"),
        ("scale", "224:224:flags=area"),
        ("format", "rgb24"),
        ("buffersink", None),
    ):
        node = graph.add(name, arg)
        last.link_to(node)
        last = node
    graph.configure()
    return graph


def _colour_accuracy(source: Path, threads: int) -> None:
    """Both frame paths, exact decode, against exact float arithmetic (BT.601/709 equations
    on every pixel, float area average: :func:`exact_square_rgb`)."""
    print(
        "colour: 224 px frames (exact decode) against exact float YCbCr->RGB + area average; "
        "worst / mean PSNR, mean error R G B (levels):"
    )
    clips = [("the benchmark clip", source, 8)] + [
        (f"{p.name} (real)", p, 12) for p in sorted((FIXTURES / "gopro").glob("*.mp4"))
    ]
    for label, path, n in clips:
        for before in (False, True):
            exact, got = [], []
            for frame, rgb in _decoded_224(path, threads, False, n, before):
                exact.append(exact_square_rgb(frame, 224))
                got.append(rgb)
            worst, mean = _psnr_db(got, exact)
            cast = np.mean(
                [a.astype(np.float64) - b for a, b in zip(got, exact, strict=True)], (0, 1, 2)
            )
            name = "before issue 18 (packed rgb24)" if before else "export path (planar RGB)"
            print(
                f"  {label:32s} {name:31s} worst {_db(worst)}, mean {_db(mean)}, "
                f"error {' '.join(f'{c:+.2f}' for c in cast)}"
            )


def _quality(args: argparse.Namespace, work: Path, source: Path, root: Path) -> None:
    options = ExportConfig(decode_threads=args.threads)
    rec = Workspace.open(root).recordings()[0]
    exact = replace(square_request(options, rec), skip_loop_filter=False)
    n = 300
    new = _frames(root, square_request(options, rec), n)
    old = _frames(root, exact, n)
    worst, mean = _psnr_db(new, old)
    print(
        f"quality, first {len(new)} frames at 224 px: export path vs exact path "
        f"worst {_db(worst)}, mean {_db(mean)} ("
        + (
            "the ultrafast stream has no deblocking to skip)"
            if args.preset == "ultrafast"
            else f"{args.preset}: deblocked, as a camera's stream)"
        )
    )
    before = _clip_frames(source, args.threads, False, n, before=True)
    worst, mean = _psnr_db(new, before)
    print(
        f"quality, same frames: export path vs the path before issue 18 (exact decode, area "
        f"scale into packed rgb24) worst {_db(worst)}, mean {_db(mean)}"
    )
    _colour_accuracy(source, args.threads)
    clip = _deblocked_clip(source, work)
    times: dict[bool, list[float]] = {False: [], True: []}
    for _ in range(4):
        for skip in (False, True):
            times[skip].append(_clip_decode_cpu_ms(clip, args.threads, skip))
    by_skip = {skip: _clip_frames(clip, args.threads, skip) for skip in (False, True)}
    worst, mean = _psnr_db(by_skip[True], by_skip[False])
    print(
        f"deblocked re-encode ({len(by_skip[True])} frames, GOP 30, 2 B-frames): decode "
        f"{min(times[False]):.2f} CPU ms/frame exact, {min(times[True]):.2f} with "
        f"skip_loop_filter; 224 px PSNR worst {_db(worst)}, mean {_db(mean)}"
    )
    if "umi-zarr" in args.formats:
        import zarr

        out = work / OUTPUTS["umi-zarr"]
        if not out.exists():
            _export(root, "umi-zarr", out, options)
        group = zarr.open_group(zarr.storage.ZipStore(out, mode="r"), mode="r")
        cam = group["data/camera0_rgb"]
        assert isinstance(cam, zarr.Array)
        stored = list(np.asarray(cam[: len(new)]))
        worst, mean = _psnr_db(stored, old)
        codec: Any = cam.metadata.to_dict().get("compressor") or {}
        print(
            f"umi-zarr camera0_rgb ({codec.get('id')}) vs exact path: worst {_db(worst)}, "
            f"mean {_db(mean)}"
        )
    _image_codecs(new[:: max(1, len(new) // 40)], "the benchmark clip", ExportConfig())
    _lerobot_videos(new, ExportConfig())
    for label, frames in _fixture_frames():
        _image_codecs(frames, label, ExportConfig())


def _image_codecs(images: list[np.ndarray], label: str, defaults: ExportConfig) -> None:
    """Encode and decode CPU time of one 224 px frame (one thread each, as the export's
    encoder pool and the training loader), size and worst PSNR, of JPEG XL and JPEG."""
    print(f"camera0_rgb codecs on {len(images)} frames of {label}, one thread:")

    def row(
        name: str,
        encode: Callable[[np.ndarray], bytes | bytearray],
        decode: Callable[[bytes | bytearray], Any],
        mark: str,
    ) -> None:
        enc_ms = dec_ms = float("inf")
        for _ in range(3):
            c0 = time.thread_time()
            blobs = [bytes(encode(im)) for im in images]
            enc_ms = min(enc_ms, (time.thread_time() - c0) / len(images) * 1000)
            c0 = time.thread_time()
            back = [decode(b) for b in blobs]
            dec_ms = min(dec_ms, (time.thread_time() - c0) / len(images) * 1000)
        worst, _ = _psnr_db(back, images)
        print(
            f"  {name:32s} encode {enc_ms:5.2f} ms, decode {dec_ms:5.2f} ms, "
            f"{np.mean([len(b) for b in blobs]) / 1024:5.1f} KiB, worst {worst:.1f} dB{mark}"
        )

    jxl_default = defaults.umi_zarr.camera_codec == "jpegxl"
    for effort in (1, 2, 3):
        for speed in (0, 4):
            row(
                f"JPEG XL level {defaults.umi_zarr.jpegxl_level} effort {effort} speed {speed}",
                partial(
                    imagecodecs.jpegxl_encode,
                    level=defaults.umi_zarr.jpegxl_level,
                    effort=effort,
                    decodingspeed=speed,
                    numthreads=1,
                ),
                partial(imagecodecs.jpegxl_decode, numthreads=1),
                " (--camera-codec jpegxl)"
                if effort == defaults.umi_zarr.jpegxl_effort and speed == 0
                else "",
            )
    for quality in (90, 95, 97):
        for sub in ("420", "444"):
            default = (
                quality == defaults.umi_zarr.camera_jpeg_quality
                and sub == "444"
                and not jxl_default
            )
            row(
                f"JPEG quality {quality} {sub}",
                partial(imagecodecs.jpeg8_encode, level=quality, subsampling=sub),
                imagecodecs.jpeg8_decode,
                " (default)" if default else "",
            )


def _lerobot_videos(images: list[np.ndarray], defaults: ExportConfig) -> None:
    """LeRobot's H.264 at 224 px with the export's x264 options and variants: encode CPU per
    frame (from RGB, one thread, as the export), decode CPU per frame (one thread, what the
    training loader pays every epoch), size and PSNR against the frames encoded."""
    base = x264_options(defaults)
    print(f"lerobot video on {len(images)} frames of the benchmark clip, CRF {base['crf']}:")
    variants: list[tuple[str, dict[str, str]]] = [
        ("superfast", {"preset": "superfast"}),
        ("superfast, tune fastdecode", {"preset": "superfast", "tune": "fastdecode"}),
        ("veryfast", {"preset": "veryfast"}),
        ("ultrafast", {"preset": "ultrafast"}),
    ]
    for name, change in variants:
        opts = {k: v for k, v in base.items() if k not in ("preset", "tune")} | change
        enc_ms = dec_ms = float("inf")
        for _ in range(2):
            data, ms = _x264_encode(images, opts)
            enc_ms = min(enc_ms, ms)
            c0 = time.thread_time()
            with av.open(io.BytesIO(data), mode="r") as container:
                assert isinstance(container, av.container.InputContainer)
                stream = container.streams.video[0]
                stream.codec_context.thread_count = 1
                back = [f.to_ndarray(format="rgb24") for f in container.decode(stream)]
            dec_ms = min(dec_ms, (time.thread_time() - c0) / len(images) * 1000)
        worst, mean = _psnr_db(back, images)
        mark = " (the export's)" if opts == base else ""
        print(
            f"  {name:28s} encode {enc_ms:5.2f} ms, decode {dec_ms:5.2f} ms, "
            f"{len(data) / len(images) / 1024:5.2f} KiB, worst {_db(worst)}, mean {_db(mean)}"
            f"{mark}"
        )


def _x264_encode(images: list[np.ndarray], opts: dict[str, str]) -> tuple[bytes, float]:
    """``(MP4 bytes, encode CPU ms per frame)`` of 224 px RGB frames, one x264 thread."""
    buf = io.BytesIO()
    with av.open(buf, "w", format="mp4") as container:
        stream = container.add_stream("libx264", rate=60)
        stream.width, stream.height, stream.pix_fmt = 224, 224, "yuv420p"
        stream.codec_context.options = opts
        stream.codec_context.thread_count = 1
        c0 = time.thread_time()
        for i, rgb in enumerate(images):
            frame = av.VideoFrame.from_ndarray(rgb, format="rgb24")
            frame.pts = i
            for packet in stream.encode(frame):
                container.mux(packet)
        for packet in stream.encode(None):
            container.mux(packet)
        ms = (time.thread_time() - c0) / len(images) * 1000
    return buf.getvalue(), ms


def _fixture_frames(per_file: int = 20) -> list[tuple[str, list[np.ndarray]]]:
    """Square frames of the real GoPro recordings in the fixtures' ``gopro/``, if present."""
    out = []
    for path in sorted((FIXTURES / "gopro").glob("*.mp4")):
        with av.open(str(path)) as c:
            stream = c.streams.video[0]
            w, h = stream.codec_context.width, stream.codec_context.height
        frames = _clip_frames(path, 2, False)
        out.append((f"{path.name} ({w}x{h}, real)", frames[:: max(1, len(frames) // per_file)]))
    return out


def _memory(args: argparse.Namespace, work: Path) -> None:
    long_source = _recording(work, args.memory_episode_s)
    for fmt in args.formats:
        peaks = []
        for n in (1, 4):
            ws_root = _workspace(work, long_source, n)
            out = work / f"memory-{n}-{OUTPUTS[fmt]}"
            code = (
                "from maniwav_data.export import ExportConfig, export_workspace\n"
                f"options = ExportConfig(decode_pieces={args.decode_pieces!r})\n"
                f"s = export_workspace({str(ws_root)!r}, {fmt!r}, {str(out)!r}, force=True, "
                "config=options)\n"
                "RESULT = {'frames': s.n_frames}\n"
            )
            seconds, peak, result = run_child(code)
            peaks.append(peak)
            print(
                f"{fmt} peak RSS, {n} episode(s) of {args.memory_episode_s:g} s "
                f"({result['frames']} frames): {peak:.0f} MB ({result['frames'] / seconds:.1f} frames/s)"
            )
        growth = peaks[1] - peaks[0]
        flat = max(peaks) < 1536 and growth < 100
        print(
            f"{fmt} memory (< 1536 MB, flat): {'met' if flat else 'NOT met'} "
            f"(4 vs 1 episode: {growth:+.0f} MB)"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=30.0, help="speed clip length (s)")
    parser.add_argument(
        "--preset",
        default="veryfast",
        help="x264 preset of the generated clip: veryfast (camera-like, the default) or ultrafast",
    )
    parser.add_argument(
        "--repeat", type=int, default=4, help="alternating rounds of every side (median ratio)"
    )
    parser.add_argument(
        "--threads",
        default="2,0",
        help="decoder and encoder thread counts to compare, comma-separated (0: automatic, "
        "what the exports and ffmpeg use by default); the quality figures use the first",
    )
    parser.add_argument("--formats", default="umi-zarr,lerobot", help="comma-separated")
    parser.add_argument(
        "--one-decoder",
        action="store_true",
        help="the exports (speed and memory) and decode+scale decode with one frame-threaded "
        "decoder instead of keyframe-aligned pieces (ExportConfig(decode_pieces=False))",
    )
    parser.add_argument("--memory-episode-s", type=float, default=60.0, help="episode length (s)")
    parser.add_argument("--skip-memory", action="store_true", help="no memory benchmark")
    parser.add_argument("--skip-quality", action="store_true", help="no PSNR / JPEG XL figures")
    parser.add_argument("--workdir", type=Path, default=Path("/tmp/maniwav-bench-export"))
    args = parser.parse_args()
    args.formats = [f for f in args.formats.split(",") if f]
    args.decode_pieces = not args.one_decoder
    try:
        args.threads_list = [int(t) for t in args.threads.split(",") if t]
    except ValueError:
        raise SystemExit(f"--threads: comma-separated integers, got {args.threads!r}") from None
    if not args.threads_list or min(args.threads_list) < 0:
        raise SystemExit(f"--threads: counts >= 0 (0: automatic), got {args.threads!r}")
    args.threads = args.threads_list[0]
    unknown = set(args.formats) - set(OUTPUTS)
    if unknown:
        raise SystemExit(f"--formats: unknown {sorted(unknown)}; choose from {sorted(OUTPUTS)}")
    work = args.workdir
    work.mkdir(parents=True, exist_ok=True)
    source = _recording(work, args.seconds, args.preset)
    root = _workspace(work, source, 1)
    _speed(args, work, source, root)
    if not args.skip_quality:
        _quality(args, work, source, root)
    if not args.skip_memory:
        _memory(args, work)


if __name__ == "__main__":
    main()
