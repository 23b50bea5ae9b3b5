"""``maniwav calibrate-latency``: audio-video offset from taps, or audio-to-audio lag."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer
from typer import _click as click
from typer._types import TyperChoice

from maniwav_data.config.calibrate import CHANNELS, AlignConfig, CalibrationConfig
from maniwav_data.errors import ConfigError

from .app import WORKSPACE_DEFAULT, Done, command
from .executor_options import (
    executor_config,
    executor_option,
    scheduler_option,
    workers_option,
)
from .options import ConfigOptions, Flag
from .output import log, result
from .progress import progress_bar

if TYPE_CHECKING:
    from maniwav_data.store.location import Location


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


CHANNEL_NAMES = ("auto", *CHANNELS)


class _ChannelChoice(TyperChoice[str]):
    """``--channel``: a name (listed in help, with "did you mean" for a typo) or a
    channel number."""

    def get_metavar(self, param: click.Parameter, ctx: click.Context) -> str | None:
        return f"<{'|'.join(self.choices)}|N>"

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        if isinstance(value, str) and value.isdigit():
            return value
        return super().convert(value, param, ctx)

    def get_invalid_choice_message(self, value: Any, ctx: click.Context | None) -> str:
        import difflib

        close = difflib.get_close_matches(str(value).casefold(), self.choices, n=1, cutoff=0.6)
        hint = f" Did you mean {close[0]!r}?" if close else ""
        names = ", ".join(map(repr, self.choices))
        return f"{value!r} is not one of {names} or a channel number.{hint}"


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


CALIBRATION_OPTIONS = ConfigOptions(
    CalibrationConfig,
    {
        "channel": Flag(
            "--channel",
            parse=_channel,
            click_type=_ChannelChoice(CHANNEL_NAMES, case_sensitive=False),
        ),
        "visual.roi": Flag("--roi", parse=lambda text: _ints(text, "--roi", 4)),
        "image_latency_s": Flag("--image-latency"),
        "max_abs_offset_s": Flag("--max-offset"),
        "min_taps": Flag("--min-taps"),
        "taps.threshold_db": Flag("--threshold-db"),
    },
)
ALIGN_OPTIONS = ConfigOptions(
    AlignConfig,
    {
        name: Flag(flag, lead="Alignment: ")
        for name, flag in (
            ("method", "--method"),
            ("start_s", "--start"),
            ("duration_s", "--duration"),
            ("max_lag_s", "--max-lag"),
        )
    },
)


@command(
    "calibrate-latency",
    examples=[
        "maniwav calibrate-latency                    # ./workspace -> workspace/calibration.json",
        "maniwav calibrate-latency taps.MP4 --roi 800,400,600,600",
        "maniwav calibrate-latency ws -r GX010042 --image-latency 0.17",
        "maniwav calibrate-latency ws --reference camA --target camB:environment",
    ],
)
def calibrate_command(
    source_arg: str = typer.Argument(
        WORKSPACE_DEFAULT,
        metavar="SOURCE",
        help="A workspace folder or URL (s3://bucket/ws), or one MP4 recording (ingested "
        f"to a temporary workspace). Default: ./{WORKSPACE_DEFAULT}.",
    ),
    output_arg: str | None = typer.Option(
        None,
        "-o",
        "--output",
        help="JSON to write. Default: WORKSPACE/calibration.json (alignment.json with --target), "
        "./calibration.json for an MP4. The PNG goes beside it.",
    ),
    config: CalibrationConfig = CALIBRATION_OPTIONS,  # type: ignore[assignment]
    contact_frames: str | None = typer.Option(
        None,
        "--contact-frames",
        help="Contact frame numbers given by hand, F,F,... (no video is decoded). Needs a single recording.",
    ),
    recording: list[str] = typer.Option(
        [],
        "--recording",
        "-r",
        help="Recording id to calibrate (repeatable). Default: every recording; those without taps are skipped.",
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
    align: AlignConfig = ALIGN_OPTIONS,  # type: ignore[assignment]
    workers: int = workers_option("Parallel processes for several recordings"),
    executor: str = executor_option("per-recording tasks"),
    scheduler: str | None = scheduler_option(),
) -> Done:
    """Measure how much later the audio records an event than the video.

    Tap the contact microphone on camera a few times (like a clapperboard). Each tap's
    audio onset is paired with the frame where the finger's approach stops; the offset
    (audio time - video time, positive: audio later) is their median, with its spread and
    the taps used. Writes calibration.json and a PNG; export and training read the offset
    from there. With --reference/--target, measures the lag between two recordings' (or
    two channels') audio instead and writes alignment.json.
    """
    from maniwav_data.calibrate.run import calibrate_latency

    from .paths import location

    source = location(source_arg)
    output = location(output_arg) if output_arg is not None else None
    if (reference is None) != (target is None):
        raise ConfigError("--reference and --target go together")
    config.check()  # every number finite and in range before any work, in both modes
    if reference is not None and target is not None:
        return _align(source, output, reference, target, align)
    run_on = executor_config(executor, workers, scheduler)
    with progress_bar("calibrate") as progress:
        run = calibrate_latency(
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
    return _report_calibration(run)


def _align(
    source: Location, output: Location | None, reference: str, target: str, align: AlignConfig
) -> Done:
    """``--reference``/``--target``: align two recordings' (or two files') audio."""
    from maniwav_data.calibrate.align import (
        ALIGNMENT_FILE,
        ChannelRef,
        align_files,
        align_recordings,
        file_refs,
        write_alignment,
    )

    files = file_refs(reference, target)
    if files is not None:  # two plain audio files
        ref, tgt = files
        alignment = align_files(ref, tgt, align)
        default_out: str | Path | Location = Path(ALIGNMENT_FILE)
    else:
        ref, tgt = ChannelRef.parse(reference), ChannelRef.parse(target)
        alignment = align_recordings(source, ref, tgt, align)
        default_out = source / ALIGNMENT_FILE
    for warning in alignment.warnings:
        log(f"warning: {warning}")
    path = write_alignment(output or default_out, alignment)
    res = alignment.result
    # two audio files have no video clock: their offset is the lag itself
    clocks = (
        ""
        if alignment.files
        else f"video clocks differ by {1e3 * alignment.clock_offset_s:+.3f} ms; "
    )
    result(
        f"{tgt.recording_id}:{tgt.channel} lags {ref.recording_id}:{ref.channel} by "
        f"{res.lag_samples:+.2f} samples ({1e3 * res.lag_s:+.3f} ms at {res.sample_rate_hz} Hz); "
        f"{clocks}peak ratio {res.peak_ratio:.2f} -> {path}"
    )
    return Done(
        {
            "mode": "alignment",
            "path": str(path),
            "reference": f"{ref.recording_id}:{ref.channel}",
            "target": f"{tgt.recording_id}:{tgt.channel}",
            "lag_samples": res.lag_samples,
            "lag_s": res.lag_s,
            "sample_rate_hz": res.sample_rate_hz,
            "clock_offset_s": alignment.clock_offset_s,
            "peak_ratio": res.peak_ratio if res.peak_ratio != float("inf") else None,
            "search": alignment.search,
            "warnings": list(alignment.warnings),
        }
    )


_RECORDING_KEYS = (
    "recording_id",
    "status",
    "reason",
    "channel",
    "channel_choice",
    "summary",  # events found, paired, used, dropped and why
    "warning",
)


def _report_calibration(run: Any) -> Done:
    """The summary of a tap calibration (a ``CalibrationResult``)."""
    from maniwav_data.calibrate.run import summary_line

    e = run.estimate
    result(
        f"audio-video offset {1e3 * e.offset_s:+.1f} ms (audio later when positive), spread "
        f"{1e3 * e.spread_s:.1f} ms, {e.n_used} of {run.document['n_taps']} taps used; "
        f"audio latency {1e3 * run.audio_latency_s:.1f} ms = image "
        f"{1e3 * run.image_latency_s:.1f} ms + offset"
    )
    for r in run.recordings:
        if r.estimate is not None:
            choice = f" ({r.channel_note})" if r.channel_note else f" (channel {r.channel})"
            log(f"  {r.recording_id}{choice}: {summary_line(r)}")
            if r.warning:
                log(f"  warning, {r.recording_id}: {r.warning}")
    for o in run.document["outliers"]:
        log(f"  dropped tap {o['tap_index']} of {o['recording_id']}: {o['reason']}")
    for r in run.document["recordings"]:
        if r["status"] != "used":
            log(f"  skipped {r['recording_id']}: {r['reason']}")
    result(f"wrote {run.path}" + (f" and {run.plot_path}" if run.plot_path else ""))
    return Done(
        {
            "mode": "taps",
            "path": str(run.path),
            "plot_path": None if run.plot_path is None else str(run.plot_path),
            "offset_s": e.offset_s,
            "spread_s": e.spread_s,
            "taps_used": e.n_used,
            "taps": run.document["n_taps"],
            "audio_latency_s": run.audio_latency_s,
            "image_latency_s": run.image_latency_s,
            "recordings": [
                {key: r.get(key) for key in _RECORDING_KEYS} for r in run.document["recordings"]
            ],
        }
    )
