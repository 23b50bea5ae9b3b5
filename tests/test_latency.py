"""Latency calibration: tap onsets, contact frames, pairing and the written calibration."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf
from typer.testing import CliRunner

from maniwav_data import Workspace, ingest
from maniwav_data.calibrate.latency import (
    CalibrationConfig,
    TapPair,
    VisualConfig,
    aic_onset,
    detect_events,
    detect_taps,
    estimate_offset,
    motion_stops,
    pair_events,
)
from maniwav_data.calibrate.run import calibrate_latency, calibrate_recording
from maniwav_data.errors import CalibrationError, ConfigError
from maniwav_data.store.offset import resolve_offset_s
from maniwav_data.store.schema import read_json
from maniwav_data.synth import RecordingSpec, Tap, write_recording
from maniwav_data.synth.audio import tap_waveform
from maniwav_data.synth.impulses import load_mono, true_onset

RATE = 48000
HALF_FRAME_S = 0.5 * 1001 / 60000  # 8.3 ms at 59.94 fps


def _app():
    from maniwav_cli.app import _register, app

    _register()
    return app


# ----------------------------------------------------------------------------- audio


def test_aic_finds_where_noise_turns_into_signal():
    rng = np.random.default_rng(0)
    x = np.concatenate([rng.normal(0, 0.01, 700), rng.normal(0, 0.5, 300)])
    assert abs(aic_onset(x) - 700) <= 2


def test_taps_are_found_to_the_sample_with_double_hits_and_clipping():
    rng = np.random.default_rng(3)
    x = rng.normal(0, 1e-3, 4 * RATE) + 0.05  # a DC offset must not matter
    onsets = [12345, 60000, 100000, 150000]
    for s in onsets:
        w = tap_waveform(RATE, 0.5)
        x[s : s + len(w)] += w
    w = tap_waveform(RATE, 0.35)
    x[100000 + 4000 : 100000 + 4000 + len(w)] += w  # a bounce 83 ms after the third tap
    x[150000 : 150000 + 2000] *= 3.0  # the fourth tap clips
    x = np.clip(x, -1, 1)
    taps = detect_taps(x, RATE)
    assert [t.sample for t in taps] == onsets
    assert [t.hits for t in taps][:3] == [1, 1, 2]
    assert [t.clipped for t in taps] == [False, False, False, True]
    assert all(t.snr_db > 40 for t in taps)


def test_noise_alone_has_no_taps():
    x = np.random.default_rng(1).normal(0, 1e-3, 2 * RATE)
    assert detect_taps(x, RATE) == []
    assert detect_taps(np.zeros(RATE), RATE) == []


def _in_bed(path: Path, at: int, rng: np.random.Generator) -> np.ndarray:
    x, rate = sf.read(path, dtype="float64")
    if x.ndim > 1:
        x = x[:, 0]
    if rate != RATE:
        import soxr

        x = soxr.resample(x, rate, RATE)
    bed = rng.normal(0, 3e-4, at + len(x) + RATE)
    bed[at : at + len(x)] += x
    return bed


def test_a_real_tap_is_located_consistently_to_the_sample(fixtures_dir: Path):
    tap = fixtures_dir / "noise" / "contact" / "tap.wav"
    rng = np.random.default_rng(5)
    found = []
    for at in (30000, 91234):
        taps = detect_taps(_in_bed(tap, at, rng), RATE)
        # the tap (its weaker second hit 0.23 s later may be an event of its own, which
        # pairing leaves unpaired)
        assert 1 <= len(taps) <= 2 and taps[0].sample - at < 6000
        found.append(taps[0].sample - at)
    # the same recorded tap, wherever it lands, has the same onset within it: after its
    # quiet lead-in, not after its peak
    assert abs(found[0] - found[1]) <= 2
    peak = int(np.argmax(np.abs(sf.read(tap)[0])))
    assert 2000 < found[0] <= peak


def test_real_taps_are_taps_and_real_friction_and_rubbing_are_not(fixtures_dir: Path):
    rng = np.random.default_rng(6)
    for path in sorted((fixtures_dir / "noise" / "contact").glob("*.wav")):
        detection = detect_events(_in_bed(path, RATE, rng), RATE)
        if "tap" not in path.name:  # friction*, *_rub_*: hits, but no events
            assert detection.taps == () and detection.rejected, (path.name, detection.taps)
            assert all("sustained" in h.reason for h in detection.rejected)
            continue
        # each tap recording's loudest tap is an event, its onset where the clean file's is
        truth = RATE + true_onset(load_mono(path, RATE), RATE)
        assert min(abs(t.sample - truth) for t in detection.taps) <= RATE // 1000, path.name
        assert all(t.duration_s < 0.012 and t.crest_db >= 12 for t in detection.taps)


def test_an_event_keeps_its_onset_next_to_a_sustained_sound_and_a_weak_precursor():
    rng = np.random.default_rng(8)
    x = rng.normal(0, 1e-3, 2 * RATE)
    onset = RATE
    # rubbing (band noise swelling over 200 ms) ending 20 ms before the tap ...
    rub = rng.normal(0, 1, RATE // 5) * np.hanning(RATE // 5) * 0.05
    x[onset - RATE // 5 - RATE // 50 : onset - RATE // 50] += rub
    # ... a precursor click 20 dB under the tap, 8 ms before it
    w = tap_waveform(RATE, 0.5)
    x[onset - 384 : onset - 384 + len(w)] += 0.1 * w
    x[onset : onset + len(w)] += w
    taps = detect_taps(x, RATE)
    assert [t.sample for t in taps] == [onset]


# ----------------------------------------------------------------------------- video and pairing


def test_a_motion_stop_is_the_last_moving_frame_before_stillness():
    m = np.array([np.nan, 0, 0, 0.01, 0.01, 0.012, 0.011, 0.01, 0, 0, 0, 0, 0.02, 0, 0])
    assert motion_stops(m) == [7]  # the lone flicker at 12 is no approach
    area = np.full(len(m), 0.9)  # the whole picture moving is the camera, not a finger
    assert motion_stops(m, area, VisualConfig()) == []


def _pair(taps: np.ndarray, events: list[np.ndarray], period: float = 1001 / 60000) -> float:
    return pair_events(taps, events, period, CalibrationConfig())[0]


def test_pairing_picks_the_offset_all_taps_agree_on():
    taps = np.array([1.0, 2.3, 3.1, 4.6])
    offset = 0.06
    events = [np.array([t - offset, t - offset + 0.55]) for t in taps]  # contact, retract
    events[1] = np.append(events[1], 2.0)  # a stray stop near one tap
    assert _pair(taps, events) == pytest.approx(offset)


def test_periodic_taps_whose_neighbours_explain_them_equally_are_ambiguous():
    # taps every 0.5 s, each window showing this tap's contact and the next one's: the
    # offsets +0.1 s and -0.4 s pair every tap equally well, 0.5 s (a tap period) apart
    taps = np.arange(5) * 0.5 + 1.0
    events = [np.array([t - 0.1, t + 0.4]) for t in taps]
    with pytest.raises(CalibrationError, match="ambiguous"):
        _pair(taps, events)
    # the same two events per tap 0.3 s apart, with taps 1 s apart, are one tap's contact
    # and its retract: the earlier event is the contact
    taps = np.arange(5) * 1.0 + 1.0
    events = [np.array([t - 0.1, t + 0.2]) for t in taps]
    assert _pair(taps, events) == pytest.approx(0.1)


def test_too_few_agreeing_taps_is_an_error():
    taps = np.array([1.0, 2.0, 3.0])
    events = [np.array([0.9]), np.array([1.7]), np.array([])]
    with pytest.raises(CalibrationError, match="agree"):
        _pair(taps, events)
    with pytest.raises(CalibrationError, match="no contact frame"):
        _pair(taps, [np.array([]), np.array([]), np.array([])])


def test_an_outlier_tap_is_dropped_and_reported():
    from maniwav_data.calibrate.latency import Tap as AudioTap

    period = 1001 / 60000
    offsets = [0.100, 0.101, 0.099, 0.100, 0.160]
    pairs = [
        TapPair(i, AudioTap(0, 0.5, 40, 1, False), 1.0 + i, 60 + i, 1.0 + i - o, o, False)
        for i, o in enumerate(offsets)
    ]
    est, marked = estimate_offset(pairs, period, CalibrationConfig())
    assert est.offset_s == pytest.approx(0.1, abs=1e-3)
    assert est.n_used == 4
    assert not marked[4].used and "outlier" in marked[4].reason


# ----------------------------------------------------------------------------- generated recordings


def _recording(
    tmp: Path, latency_s: float, seed: int, **spec_args: object
) -> tuple[Path, str, object]:
    rng = np.random.default_rng(seed)
    t0, gap = rng.uniform(0.75, 0.9), rng.uniform(0.95, 1.15)
    n = int(spec_args.pop("n_taps", 3))  # type: ignore[call-overload]
    taps = tuple(Tap(float(t0 + i * gap), float(rng.uniform(0.15, 0.9))) for i in range(n))
    spec = RecordingSpec(
        duration_s=float(spec_args.pop("duration_s", 1.0 + t0 + n * gap)),  # type: ignore[arg-type]
        audio_latency_s=latency_s,
        taps=taps,
        seed=seed,
        **spec_args,  # type: ignore[arg-type]
    )
    truth = write_recording(tmp / "src" / f"tap{seed}.mp4", spec)
    summary = ingest([tmp / "src"], tmp / "ws", workers=1)
    assert not summary.failed
    rid = next(r for r in summary.ingested if r.endswith(f"tap{seed}"))
    return tmp / "ws", rid, truth


@pytest.mark.parametrize(
    ("latency_s", "seed", "extra"),
    [
        (-0.3, 1, {}),
        (-0.12, 2, {"audio_offset_s": 0.04, "b_frames": 2}),
        (0.0, 3, {"audio_codec": "pcm_s16le"}),
        (0.06, 4, {"audio_offset_s": -0.03}),
        (0.21, 5, {"n_taps": 4}),
        (0.3, 6, {"defects": frozenset({"clipping"})}),
    ],
)
def test_the_offset_of_generated_59_94_fps_taps_is_within_half_a_frame(
    tmp_path: Path, latency_s: float, seed: int, extra: dict
):
    ws, rid, truth = _recording(tmp_path, latency_s, seed, **extra)
    result = calibrate_recording(Workspace.open(ws), rid, CalibrationConfig())
    assert result.error is None, result.error
    assert result.estimate is not None
    assert abs(result.estimate.offset_s - latency_s) < HALF_FRAME_S
    paired = [p for p in result.pairs if p.used]
    assert [p.contact_frame for p in paired] == list(truth.tap_contact_frames)
    amplitudes = np.array([t.amplitude for t in truth.spec.taps])
    if "defects" in extra:  # synth scales the contact channel to a 1.6 peak, then clips
        amplitudes = 1.6 * amplitudes / amplitudes.max()
    for p, onset, amp in zip(paired, truth.tap_sample_indices, amplitudes, strict=True):
        # to the sample on the video clock, through AAC pre-echo too
        assert abs(p.audio_time_s - (truth.audio_start_s + onset / RATE)) <= 2 / RATE
        if amp >= 1.0 or amp < 0.9:
            assert p.tap.clipped == (amp >= 1.0)
    # friction bursts while the camera moves may also rise above the floor; they find no
    # contact frame and are left out, not paired with a wrong one
    for p in result.pairs:
        if not p.used:
            assert p.contact_frame is None and "no contact frame" in p.reason
    assert result.estimate.n_used == len(truth.tap_contact_frames)


@pytest.fixture(scope="module")
def tapped(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str, object]:
    return _recording(tmp_path_factory.mktemp("tapped"), 0.06, 11)


def test_the_workspace_calibration_is_written_validated_and_read_back_with_its_sign(tapped):
    ws, rid, truth = tapped
    result = calibrate_latency(ws, config=CalibrationConfig(image_latency_s=0.17), workers=1)
    assert result.path == ws / "calibration.json"
    doc = read_json(result.path, "calibration")  # schema-validated
    assert doc["audio_video_offset_s"] == pytest.approx(0.06, abs=HALF_FRAME_S)
    assert doc["audio_latency_s"] == pytest.approx(0.17 + doc["audio_video_offset_s"])
    assert doc["n_used"] == doc["n_taps"] == 3 and doc["recording_ids"] == [rid]
    assert [t["contact_frame"] for t in doc["taps"]] == list(truth.tap_contact_frames)
    assert doc["outliers"] == [] and doc["method"] == "tap-onset+motion-stop"
    assert result.plot_path is not None
    assert result.plot_path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the resolver export and training use returns it, and reading the audio at
    # t_frame + offset lands on each tap's onset: positive = audio later
    offset, source = Workspace.open(ws).latency_offset(None)
    assert offset == doc["audio_video_offset_s"] and source == str(result.path)
    w = Workspace.open(ws)
    times = w.frame_times_s(rid)
    for frame, onset in zip(truth.tap_contact_frames, truth.tap_sample_indices, strict=True):
        at = int(w.sample_index(rid, times[frame] + offset))
        assert abs(at - onset) < HALF_FRAME_S * RATE
    assert resolve_offset_s(str(result.path))[0] == offset


def test_manual_contact_frames_and_a_roi_give_the_same_answer(tapped, tmp_path: Path):
    ws, rid, truth = tapped
    manual = calibrate_latency(
        ws,
        tmp_path / "manual.json",
        recordings=[rid],
        contact_frames=tuple(truth.tap_contact_frames),
        plot=False,
    )
    assert manual.document["method"] == "manual-contact-frames"
    assert abs(manual.audio_video_offset_s - 0.06) < HALF_FRAME_S
    assert not (tmp_path / "manual.png").exists()
    rec = Workspace.open(ws).recording(rid)
    roi = (0, rec.height // 3, rec.width // 2, rec.height * 2 // 3)  # the mic and the finger
    boxed = calibrate_latency(
        ws, tmp_path / "roi.json", config=CalibrationConfig(visual=VisualConfig(roi=roi))
    )
    assert boxed.audio_video_offset_s == pytest.approx(manual.audio_video_offset_s, abs=1e-9)
    with pytest.raises(ConfigError, match="roi"):
        calibrate_latency(
            ws,
            tmp_path / "bad.json",
            config=CalibrationConfig(visual=VisualConfig(roi=(0, 0, 9999, 10))),
        )
    assert not (tmp_path / "bad.json").exists()


def test_the_cli_calibrates_an_mp4_and_fails_cleanly_without_taps(
    tapped, tmp_path: Path, capsys: pytest.CaptureFixture[str]
):
    _ws, _rid, truth = tapped
    out = tmp_path / "out" / "cal.json"
    runner = CliRunner()
    result = runner.invoke(
        _app(), ["calibrate-latency", str(truth.path), "-o", str(out), "--image-latency", "0.17"]
    )
    assert result.exit_code == 0, result.output
    doc = json.loads(out.read_text())
    assert doc["audio_latency_s"] == pytest.approx(0.17 + doc["audio_video_offset_s"])
    assert (tmp_path / "out" / "cal.png").is_file()
    # the summary: which channel --channel auto kept, events found, paired and used
    (rec,) = doc["recordings"]
    assert rec["channel"] == 0 and rec["channel_choice"].startswith("auto: contact")
    assert rec["summary"]["found"] >= rec["summary"]["paired"] >= rec["summary"]["used"] == 3
    text = " ".join(result.output.split())
    assert "auto: contact" in text and "3 used" in text and "events found" in text

    plain = write_recording(tmp_path / "plain.mp4", RecordingSpec(duration_s=1.5, taps=()))
    from maniwav_cli.app import main

    capsys.readouterr()
    (tmp_path / "none.png").write_bytes(b"an earlier calibration's plot")
    code = main(["calibrate-latency", str(plain.path), "-o", str(tmp_path / "none.json")])
    assert code == CalibrationError.exit_code
    # no calibration, but the diagnostic plot, and a message saying where it is and what to try
    assert not (tmp_path / "none.json").exists()
    diagnostic = tmp_path / "none.failed.png"
    assert diagnostic.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # a calibration kept from an earlier run keeps its own plot
    assert (tmp_path / "none.png").read_bytes() == b"an earlier calibration's plot"
    message = capsys.readouterr().err
    assert len(message.strip().splitlines()) == 1 and str(diagnostic) in message
    for option in ("--threshold-db", "--roi", "--contact-frames"):
        assert option in message


def test_too_few_taps_skip_a_recording_and_the_rest_still_calibrate(tmp_path: Path):
    ws, rid_two, _ = _recording(tmp_path, 0.1, 21, n_taps=2)
    with pytest.raises(CalibrationError, match="only 2 tap"):
        calibrate_latency(ws, tmp_path / "two.json", workers=1)
    assert not (tmp_path / "two.json").exists()
    _, rid_ok, _ = _recording(tmp_path, 0.1, 22)
    result = calibrate_latency(ws, tmp_path / "both.json", workers=1)
    status = {r["recording_id"]: r["status"] for r in result.document["recordings"]}
    assert status == {rid_two: "skipped", rid_ok: "used"}
    assert result.document["recording_ids"] == [rid_ok]
    assert abs(result.audio_video_offset_s - 0.1) < HALF_FRAME_S


def test_the_plot_gives_offsets_in_plain_milliseconds_and_taps_on_whole_ticks(tapped):
    from maniwav_data.calibrate.plot import calibration_figure

    ws, rid, _truth = tapped
    result = calibrate_recording(Workspace.open(ws), rid, CalibrationConfig())
    assert result.estimate is not None
    fig = calibration_figure([result], result.estimate)
    fig.canvas.draw()  # tick labels exist once drawn
    ax = fig.axes[2]
    labels = [t.get_text() for t in ax.get_yticklabels() if t.get_text()]
    assert labels and ax.yaxis.get_offset_text().get_text() == ""  # no "+6e1"
    values = [float(v.replace("\N{MINUS SIGN}", "-")) for v in labels]
    assert min(values) <= 1e3 * result.estimate.offset_s <= max(values)  # milliseconds
    ticks = ax.get_xticks()
    assert np.allclose(ticks, np.round(ticks))
    # and a failed recording is drawn too: the threshold over the envelope, no estimate
    failed = calibration_figure([replace(result, estimate=None, error="no taps")], None)
    assert any(line.get_label() == "threshold" for line in failed.axes[0].get_lines())


def test_the_report_shows_the_calibration_spread_in_milliseconds():
    from maniwav_data.report.calibration import calibration_extra

    extra = calibration_extra(
        {"spread_s": 0.0012, "std_s": 0.002, "n_used": 5, "method": "tap-onset+motion-stop"}
    )
    assert extra["spread_ms"] == pytest.approx(1.2) and extra["std_ms"] == pytest.approx(2.0)
    assert "spread_s" not in extra and extra["n_used"] == 5


def test_a_steady_rhythm_that_two_offsets_explain_is_flagged_not_silently_chosen(tmp_path: Path):
    # taps exactly 1 s apart with the camera still: the previous tap's retracting finger
    # stops 0.5 s before each contact, so +0.263 s explains every tap as well as -0.237 s
    # (a first touch too soft to hear gives the first heard tap a previous retract too)
    latency = -0.237
    taps = (Tap(1.0, 0.001), Tap(2.0), Tap(3.0), Tap(4.0))  # the first one unheard
    spec = RecordingSpec(duration_s=5.0, audio_latency_s=latency, taps=taps)
    write_recording(tmp_path / "src" / "steady.mp4", spec)
    summary = ingest([tmp_path / "src"], tmp_path / "ws", workers=1)
    result = calibrate_recording(
        Workspace.open(tmp_path / "ws"), summary.ingested[0], CalibrationConfig()
    )
    assert result.estimate is not None
    right = abs(result.estimate.offset_s - latency) < HALF_FRAME_S
    # whichever stop was taken, the tie is said, in the result and the JSON
    assert result.runner_up_offset_s is not None
    assert "explains as many taps" in result.warning, (right, result.estimate)
