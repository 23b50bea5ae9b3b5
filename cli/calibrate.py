"""``maniwav calibrate-latency``: audio-video offset from taps, or audio-to-audio lag."""

from __future__ import annotations

from pathlib import Path

import typer

from maniwav_data.align import (
    ALIGNMENT_FILE,
    ChannelRef,
    align_files,
    align_recordings,
    parse_file_ref,
    write_alignment,
)
from maniwav_data.calibration import calibrate_latency, summary_line
from maniwav_data.errors import ConfigError
from maniwav_data.latency import CHANNELS, CalibrationConfig, TapConfig, VisualConfig
from maniwav_data.location import Location
from maniwav_data.remote import as_path_or_url

from .app import app
from .executor_options import (
    executor_config,
    executor_option,
    scheduler_option,
    workers_option,
)
from .paths import for_workers
from .progress import console, progress_bar


def _ints(text: str | None, what: str, count: int | None = None) -> tuple[int, ...] | None:
    if text is None:
        return None
    try:
        values = tuple(int(v) for v in text.replace(" ", "").split(",") if v != "")
    except ValueError:
        raise ConfigError(
            f"{what} must be whole numbers separated by commas, got {text!r}"
        ) from None
    if count is not None and len(values) != count:
        raise ConfigError(f"{what} needs {count} numbers, got {text!r}")
    return values


def _channel(text: str) -> int | None:
    if text.lower() == "auto":
        return None
    if text.isdigit():
        return int(text)
    if text.lower() in CHANNELS:
        return CHANNELS[text.lower()]
    raise ConfigError(
        f"--channel must be auto, contact, environment or a channel number, got {text!r}"
    )


@app.command("calibrate-latency")
def calibrate_command(
    source_arg: str = typer.Argument(
        "workspace",
        metavar="SOURCE",
        help="A workspace (default: ./workspace; or a URL, s3://bucket/ws) or one MP4 "
        "recording (ingested to a temporary workspace).",
    ),
    output_arg: str | None = typer.Option(
        None,
        "-o",
        "--output",
        help="JSON to write. Default: WORKSPACE/calibration.json (alignment.json with --target), "
        "./calibration.json for an MP4. The PNG goes beside it.",
    ),
    channel: str = typer.Option(
        "auto",
        "--channel",
        help="Audio channel with the taps: auto (try contact and environment, keep the one "
        "that pairs with the video), contact (0), environment (1) or a number. Default: auto.",
    ),
    roi: str | None = typer.Option(
        None,
        "--roi",
        help="Region of the frame to watch, X,Y,W,H in source pixels. Default: the whole frame.",
    ),
    contact_frames: str | None = typer.Option(
        None,
        "--contact-frames",
        help="Contact frame numbers given by hand, F,F,... (no video is decoded). Needs a single recording.",
    ),
    image_latency_s: float = typer.Option(
        0.0,
        "--image-latency",
        help="Image latency of the deployment camera chain in seconds, added to the offset for audio_latency_s (the paper measured 0.17). Default: 0.",
    ),
    recording: list[str] = typer.Option(
        [],
        "--recording",
        "-r",
        help="Recording id to calibrate (repeatable). Default: every recording; those without taps are skipped.",
    ),
    max_offset_s: float = typer.Option(
        0.4, "--max-offset", help="Largest |audio - video| offset searched, seconds. Default: 0.4."
    ),
    min_taps: int = typer.Option(
        3, "--min-taps", help="Fewest paired taps for an estimate. Default: 3."
    ),
    threshold_db: float = typer.Option(
        TapConfig.threshold_db,
        "--threshold-db",
        help=f"Event detection threshold above the noise floor, dB. Default: {TapConfig.threshold_db:g}.",
    ),
    no_plot: bool = typer.Option(False, "--no-plot", help="Do not draw the PNG."),
    reference: str | None = typer.Option(
        None,
        "--reference",
        help="Audio-to-audio alignment: reference REC[:CHANNEL] (channel: contact, environment or a number; default contact), or an audio file FILE[:CHANNEL] (WAV, FLAC, M4A, ...; any rate) with --target a file too.",
    ),
    target: str | None = typer.Option(
        None,
        "--target",
        help="Audio-to-audio alignment: target REC[:CHANNEL] or FILE[:CHANNEL], whose lag behind the reference is measured.",
    ),
    method: str = typer.Option(
        "gcc-phat",
        "--method",
        help="Alignment: gcc-phat (whitened) or xcorr (plain). Default: gcc-phat.",
    ),
    start_s: float = typer.Option(
        0.0,
        "--start",
        help="Alignment: start of the reference window, seconds from its first sample. Default: 0.",
    ),
    duration_s: float = typer.Option(
        60.0, "--duration", help="Alignment: length of the reference window, seconds. Default: 60."
    ),
    max_lag_s: float = typer.Option(
        5.0, "--max-lag", help="Alignment: largest |lag| searched, seconds. Default: 5."
    ),
    workers: int = workers_option("Parallel processes for several recordings"),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar."),
    executor: str = executor_option("per-recording tasks"),
    scheduler: str | None = scheduler_option(),
) -> None:
    """Measure how much later the audio records an event than the video.

    Tap the contact microphone on camera a few times (like a clapperboard). Each tap's
    audio onset is paired with the frame where the finger's approach stops; the offset
    (audio time - video time, positive: audio later) is their median, with its spread and
    the taps used. Writes calibration.json and a PNG; export and training read the offset
    from there. With --reference/--target, measures the lag between two recordings' (or
    two channels') audio instead and writes alignment.json.
    """
    source = as_path_or_url(source_arg)
    output = as_path_or_url(output_arg) if output_arg is not None else None
    if (reference is None) != (target is None):
        raise ConfigError("--reference and --target go together")
    if reference is not None and target is not None:
        ref_file, tgt_file = parse_file_ref(reference), parse_file_ref(target)
        window = {"start_s": start_s, "duration_s": duration_s, "max_lag_s": max_lag_s}
        if ref_file is not None and tgt_file is not None:  # two plain audio files
            ref, tgt = ref_file, tgt_file
            alignment = align_files(ref, tgt, method=method, **window)
            default_out: str | Path = Path(ALIGNMENT_FILE)
        else:
            ref = ChannelRef.parse(reference)
            tgt = ChannelRef.parse(target)
            alignment = align_recordings(source, ref, tgt, method=method, **window)
            default_out = Location(source).child(ALIGNMENT_FILE)
        path = write_alignment(output or default_out, alignment)
        res = alignment.result
        console.print(
            f"{tgt.recording_id}:{tgt.channel} lags {ref.recording_id}:{ref.channel} by "
            f"{res.lag_samples:+.2f} samples ({1e3 * res.lag_s:+.3f} ms at {res.sample_rate_hz} Hz); "
            f"video clocks differ by {1e3 * alignment.clock_offset_s:+.3f} ms; "
            f"peak ratio {res.peak_ratio:.2f} -> {path}",
            highlight=False,
        )
        return
    roi_box = _ints(roi, "--roi", 4)
    config = CalibrationConfig(
        channel=_channel(channel),
        max_abs_offset_s=max_offset_s,
        min_taps=min_taps,
        image_latency_s=image_latency_s,
        taps=TapConfig(threshold_db=threshold_db),
        visual=VisualConfig(roi=roi_box),  # type: ignore[arg-type]
    )
    run_on = executor_config(executor, workers, scheduler)
    if run_on is not None:  # workers run elsewhere: hand them absolute paths
        source = for_workers(source)
    with progress_bar("calibrate", quiet) as progress:
        result = calibrate_latency(
            source,
            output,
            config,
            recordings=list(recording) or None,
            contact_frames=_ints(contact_frames, "--contact-frames"),
            workers=workers or None,
            plot=not no_plot,
            progress=progress,
            executor=run_on,
        )
    e = result.estimate
    console.print(
        f"audio-video offset {1e3 * e.offset_s:+.1f} ms (audio later when positive), spread "
        f"{1e3 * e.spread_s:.1f} ms, {e.n_used} of {result.document['n_taps']} taps used; "
        f"audio latency {1e3 * result.audio_latency_s:.1f} ms = image "
        f"{1e3 * result.image_latency_s:.1f} ms + offset",
        highlight=False,
    )
    for r in result.recordings:
        if r.estimate is not None:
            choice = f" ({r.channel_note})" if r.channel_note else f" (channel {r.channel})"
            console.print(f"  {r.recording_id}{choice}: {summary_line(r)}", highlight=False)
            if r.warning:
                console.print(f"  warning, {r.recording_id}: {r.warning}", highlight=False)
    for o in result.document["outliers"]:
        console.print(
            f"  dropped tap {o['tap_index']} of {o['recording_id']}: {o['reason']}", highlight=False
        )
    for r in result.document["recordings"]:
        if r["status"] != "used":
            console.print(f"  skipped {r['recording_id']}: {r['reason']}", highlight=False)
    console.print(
        f"wrote {result.path}" + (f" and {result.plot_path}" if result.plot_path else ""),
        highlight=False,
    )
