"""Alignment of long files by windows: the lag of generated long recordings to one sample,
only windows read, and the errors when the search does not fit.

The long pairs here are 10 and 20 minutes (quiet noise with bursts at irregular times,
written in blocks); the 2 h pair is in benchmarks/bench_align.py, too slow for the suite
on two cores.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf
from typer.testing import CliRunner

from maniwav_data.calibrate import streams
from maniwav_data.calibrate.align import (
    DIRECT_MAX_SAMPLES,
    FINE_REF_MAX_SAMPLES,
    AlignConfig,
    ChannelRef,
    align_files,
)
from maniwav_data.errors import CalibrationError, ConfigError, InputError
from maniwav_data.synth.long_audio import event_times_s, write_events_wav


def _pair(folder: Path, minutes: float, rate: int, shift: int, t_rate: int | None = None):
    times = event_times_s(minutes * 60, 2.0, np.random.default_rng(28))
    a = write_events_wav(folder / f"ref{rate}.wav", minutes * 60, rate, times, noise_seed=1)
    if t_rate is None:
        b = write_events_wav(
            folder / f"tgt{rate}.wav", minutes * 60, rate, times, shift, noise_seed=2
        )
    else:  # the same bursts, later by `shift` reference samples, at another rate
        b = write_events_wav(
            folder / f"tgt{t_rate}.wav", minutes * 60, t_rate, times + shift / rate, noise_seed=2
        )
    return ChannelRef(str(a), 0), ChannelRef(str(b), 0)


@pytest.fixture(scope="module")
def long16(tmp_path_factory: pytest.TempPathFactory):
    """20 min at 16 kHz, the target 48.6 s later."""
    return _pair(tmp_path_factory.mktemp("long16"), 20, 16000, -777_777)


class _Reads:
    """Every read a stream makes: ``(start, stop)``."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch) -> None:
        self.sizes: list[int] = []
        real = streams.SoundFileStream.read

        def read(stream: streams.SoundFileStream, start: int, stop: int) -> np.ndarray:
            self.sizes.append(stop - start)
            return real(stream, start, stop)

        monkeypatch.setattr(streams.SoundFileStream, "read", read)


def test_a_20_minute_pair_shifted_by_a_known_lag_aligns_to_one_sample_reading_only_blocks(
    long16: tuple[ChannelRef, ChannelRef], monkeypatch: pytest.MonkeyPatch
):
    reads = _Reads(monkeypatch)
    ref, tgt = long16
    al = align_files(ref, tgt, AlignConfig(max_lag_s=300.0))
    assert al.search == "coarse+fine"
    assert abs(al.result.lag_samples - -777_777) <= 1
    assert al.result.sample_rate_hz == 16000
    # no read holds more than a block of the envelope pass or the fine pass's window
    fine = FINE_REF_MAX_SAMPLES + 2 * round(0.02 * 16000) + 64
    assert max(reads.sizes) <= max(streams.BLOCK_SAMPLES + 64, fine)
    assert sum(reads.sizes) < 0.75 * 2 * 20 * 60 * 16000  # not the whole of both files


def test_the_whole_length_of_a_long_file_can_be_searched(long16):
    ref, tgt = long16  # a window at 10 min found 48.6 s earlier, lags of up to 20 min
    al = align_files(ref, tgt, AlignConfig(start_s=600.0, duration_s=30.0, max_lag_s=1200.0))
    assert abs(al.result.lag_samples - -777_777) <= 1
    assert al.reference_start_s == 600.0


def test_a_10_minute_pair_at_48_khz_aligns_to_one_sample_with_the_default_search(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
):
    ref, tgt = _pair(tmp_path, 10, 48000, 123_457)
    reads = _Reads(monkeypatch)
    al = align_files(ref, tgt)  # 60 s window, 5 s lags: one full-rate search
    assert al.search == "direct"
    assert abs(al.result.lag_samples - 123_457) <= 1
    assert max(reads.sizes) <= DIRECT_MAX_SAMPLES
    assert sum(reads.sizes) == 60 * 48000 + 70 * 48000  # the window and the range, once


def test_a_long_target_at_another_rate_aligns_to_one_sample(tmp_path: Path):
    ref, tgt = _pair(tmp_path, 10, 48000, 250_001, t_rate=44100)
    al = align_files(ref, tgt, AlignConfig(max_lag_s=300.0))
    assert al.search == "coarse+fine"
    assert abs(al.result.lag_samples - 250_001) <= 1


def test_a_search_that_does_not_fit_the_files_is_a_clear_error(long16, tmp_path: Path):
    ref, _ = long16
    times = event_times_s(60, 2.0, np.random.default_rng(28))
    short = ChannelRef(str(write_events_wav(tmp_path / "short.wav", 60, 16000, times)), 0)
    with pytest.raises(ConfigError, match="does not fit the files"):
        align_files(ref, short, AlignConfig(start_s=900.0, max_lag_s=10.0))
    with pytest.raises(ConfigError, match="past the end"):
        align_files(short, ref, AlignConfig(start_s=61.0))


def test_a_shift_beyond_the_lags_searched_is_refused_not_answered(tmp_path: Path):
    ref, tgt = _pair(tmp_path, 2, 16000, 16000 * 3 // 2)  # 1.5 s later
    with pytest.raises(CalibrationError):
        align_files(ref, tgt, AlignConfig(max_lag_s=1.0))
    al = align_files(ref, tgt, AlignConfig(max_lag_s=2.0))
    assert abs(al.result.lag_samples - 24000) <= 1


def test_nan_in_the_window_is_an_error_naming_the_file_and_the_sample(tmp_path: Path):
    ref, tgt = _pair(tmp_path, 1, 16000, 400)
    x, rate = sf.read(tgt.recording_id, dtype="float32")
    x[16000 * 20 + 3] = np.nan
    bad = tmp_path / "nan.wav"
    sf.write(bad, x, rate, subtype="FLOAT")
    with pytest.raises(InputError, match=r"sample 320003 .* NaN") as err:
        align_files(ref, ChannelRef(str(bad), 0))
    assert err.value.path == str(bad)


def test_the_cli_warns_about_a_truncated_wav_and_writes_the_lag(tmp_path: Path):
    from maniwav_cli.app import _register, app

    _register()
    ref, tgt = _pair(tmp_path, 1, 16000, 400)
    data = Path(tgt.recording_id).read_bytes()
    cut = tmp_path / "cut.wav"
    cut.write_bytes(data[: len(data) // 2])
    out = tmp_path / "al.json"
    result = CliRunner().invoke(
        app,
        [
            "calibrate-latency",
            "--reference",
            ref.recording_id,
            "--target",
            str(cut),
            "-o",
            str(out),
        ],
    )
    assert result.exit_code == 0, result.output
    assert "truncated: its header announces 60.000 s" in result.output
    doc = json.loads(out.read_text())
    assert abs(doc["lag_samples"] - 400) <= 1
    assert doc["warnings"] and "truncated" in doc["warnings"][0]


def _ambience(clips: list[np.ndarray], rng: np.random.Generator, n: int) -> np.ndarray:
    """Real background noise: random 0.5-2 s excerpts of ``clips`` at random gains, RMS 0.01."""
    parts, m = [], 0
    while m < n:
        c = clips[int(rng.integers(len(clips)))]
        length = int(rng.uniform(0.5, 2.0) * 44100)
        a = int(rng.integers(0, len(c) - length))
        parts.append(c[a : a + length] * rng.uniform(0.5, 2.0))
        m += length
    x = np.concatenate(parts)[:n]
    return (x * (0.01 / np.sqrt(np.mean(x**2)))).astype(np.float32)


@pytest.mark.parametrize("seed", [5, 6])
def test_real_claps_and_knocks_over_real_background_noise_align_through_the_coarse_pass(
    fixtures_dir: Path, tmp_path: Path, seed: int
):
    """Real impulses (claps, snaps, knocks, slaps) at irregular times, 20 dB above real
    ESC-50 ambience (peak over RMS), 5 min at 44.1 kHz. The second mic hears the impulses
    53 s later, low-passed (zero phase: no delay of its own) at half the level, over an
    ambience of its own (other clips); the envelope pass and the full-rate pass find the
    lag to the sample."""
    import scipy.signal

    rate = 44100
    rng = np.random.default_rng(seed)
    impulses = [
        sf.read(p, dtype="float32")[0] for p in sorted((fixtures_dir / "impulses").glob("*.wav"))
    ]
    clips = [
        sf.read(p, dtype="float32")[0]
        for p in sorted((fixtures_dir / "noise" / "esc50-mini" / "audio").glob("*.wav"))
    ]
    shift = 2_345_678  # 53.19 s
    n = 5 * 60 * rate
    events = np.zeros(n + shift, np.float32)
    t = 1.0
    while t < (n + shift) / rate - 1.0:
        x = impulses[int(rng.integers(len(impulses)))]
        s = round(t * rate)
        events[s : s + len(x)] += 0.1 * x / np.abs(x).max()
        t += rng.uniform(1.5, 6.0)
    sos = scipy.signal.butter(4, 4000, fs=rate, output="sos")
    heard = 0.5 * scipy.signal.sosfiltfilt(sos, events)[:n] + 0.5 * _ambience(clips[5:], rng, n)
    ref = events[shift:] + _ambience(clips[:5], rng, n)
    sf.write(tmp_path / "camera.wav", ref, rate, subtype="PCM_16")
    sf.write(tmp_path / "recorder.wav", heard, rate, subtype="PCM_16")
    al = align_files(
        ChannelRef(str(tmp_path / "camera.wav"), 0),
        ChannelRef(str(tmp_path / "recorder.wav"), 0),
        AlignConfig(max_lag_s=150.0),
    )
    assert al.search == "coarse+fine"
    assert abs(al.result.lag_samples - shift) <= 1


def test_an_mp4s_sound_is_read_by_windows_and_aligned_to_a_shifted_copy(
    fixtures_dir: Path, tmp_path: Path
):
    """A real GoPro file's AAC sound (PyAV, decoded only up to the window) against a WAV of
    it 0.3 s later: the lag to the sample."""
    from maniwav_data.calibrate.streams import DecodedStream, open_file_stream

    mp4 = fixtures_dir / "gopro" / "hero7.mp4"
    stream = open_file_stream(mp4, 0)
    assert isinstance(stream, DecodedStream)
    x = stream.read(0, stream.length())
    shift = 14_403
    rng = np.random.default_rng(9)
    y = np.concatenate([rng.normal(0, 1e-3, shift), x]).astype(np.float32)
    sf.write(tmp_path / "copy.wav", y, stream.rate_hz, subtype="FLOAT")
    al = align_files(
        ChannelRef(str(mp4), 0),
        ChannelRef(str(tmp_path / "copy.wav"), 0),
        AlignConfig(max_lag_s=1.0),
    )
    assert al.result.lag_int_samples == shift
    assert abs(al.result.lag_samples - shift) <= 0.05
    # a window at 4 s is read without what comes after it
    assert np.array_equal(stream.read(4 * 48000, 5 * 48000), x[4 * 48000 : 5 * 48000])


def test_decoded_reads_forward_continue_and_backward_restart(fixtures_dir: Path):
    from maniwav_data.calibrate.streams import DecodedStream, envelope

    stream = DecodedStream(fixtures_dir / "gopro" / "hero7.mp4", 0)
    whole = stream.read(0, stream.length())
    starts = 0
    real = stream._restart

    def counted() -> None:
        nonlocal starts
        starts += 1
        real()

    stream._restart = counted  # type: ignore[method-assign]
    pieces = [stream.read(a, a + 10_007) for a in range(-500, len(whole) + 5000, 10_007)]
    joined = np.concatenate(pieces)[500 : 500 + len(whole)]
    assert np.array_equal(joined, whole)
    assert starts == 1  # one decoding for every forward read
    assert np.array_equal(stream.read(1000, 2000), whole[1000:2000]) and starts == 2
    env = envelope(stream, 0, len(whole), 1000.0)
    d = np.diff(np.concatenate(([0.0], whole.astype(np.float64))))
    edges = np.floor(np.arange(len(env) + 1) * 48.0).astype(int)
    expected = np.sqrt(np.add.reduceat((d * d)[: edges[-1]], edges[:-1]) / 48.0)
    assert np.allclose(env, expected, rtol=1e-5, atol=1e-9)


def test_a_long_aac_target_decoded_by_pyav_aligns_through_the_coarse_pass(tmp_path: Path):
    """A 4 min M4A (AAC, encoded here with PyAV) 20.8 s behind a WAV: its envelope is read
    in forward blocks by one decoding, and the lag comes back to the sample."""
    import av

    ref, tgt = _pair(tmp_path, 4, 48000, 1_000_003)
    x, _ = sf.read(tgt.recording_id, dtype="float32")
    m4a = tmp_path / "recorder.m4a"
    with av.open(str(m4a), "w") as out:
        stream = out.add_stream("aac", rate=48000)
        stream.layout = "mono"
        for i in range(0, len(x), 1024):
            frame = av.AudioFrame.from_ndarray(
                np.ascontiguousarray(x[None, i : i + 1024]), format="flt", layout="mono"
            )
            frame.sample_rate, frame.pts = 48000, i
            for packet in stream.encode(frame):
                out.mux(packet)
        for packet in stream.encode(None):
            out.mux(packet)
    al = align_files(ref, ChannelRef(str(m4a), 0), AlignConfig(max_lag_s=100.0))
    assert al.search == "coarse+fine"
    assert abs(al.result.lag_samples - 1_000_003) <= 1


def test_the_workspace_form_takes_the_same_two_passes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
):
    """The two passes read a workspace recording's stored audio by windows too (forced here
    on a short generated recording by lowering the size of a direct search)."""
    from maniwav_data import Workspace, ingest
    from maniwav_data.calibrate import align
    from maniwav_data.synth import RecordingSpec, Tap, write_recording
    from maniwav_data.synth.audio import ENV_TAP_DELAY_SAMPLES

    spec = RecordingSpec(
        duration_s=4.0, audio_codec="pcm_s16le", taps=(Tap(0.8, 0.8), Tap(1.9, 0.6), Tap(3.1, 0.7))
    )
    write_recording(tmp_path / "src" / "clip.mp4", spec)
    assert not ingest([tmp_path / "src"], tmp_path / "ws", workers=1).failed
    rid = Workspace.open(tmp_path / "ws").recordings()[0].recording_id
    monkeypatch.setattr(align, "DIRECT_MAX_SAMPLES", 1000)
    al = align.align_recordings(
        tmp_path / "ws", ChannelRef(rid, 0), ChannelRef(rid, 1), AlignConfig(max_lag_s=1.0)
    )
    assert al.search == "coarse+fine"
    assert abs(al.result.lag_samples - ENV_TAP_DELAY_SAMPLES) <= 1


def test_a_lag_beyond_a_wide_search_is_refused_by_the_coarse_pass(long16):
    ref, tgt = long16  # 48.6 s apart; lags searched up to 40 and 48.5 s, with the envelopes
    for max_lag_s in (40.0, 48.5):
        with pytest.raises(CalibrationError, match=r"envelopes|edge"):
            align_files(ref, tgt, AlignConfig(max_lag_s=max_lag_s, duration_s=300.0))


def test_a_chance_match_when_the_lag_is_not_searched_is_refused(long16):
    """Windows whose match lies outside the target (the first 10 s, 48.6 s before the
    target starts) or beyond the lags searched: the best peak matches two different bursts,
    no higher than that of the window played backwards, and is refused."""
    ref, tgt = long16
    for options in (
        AlignConfig(max_lag_s=50.0, duration_s=10.0),
        AlignConfig(max_lag_s=40.0, duration_s=200.0),
    ):
        with pytest.raises(CalibrationError, match="played backwards"):
            align_files(ref, tgt, options)
    al = align_files(ref, tgt, AlignConfig(start_s=300.0, duration_s=5.0, max_lag_s=60.0))
    assert abs(al.result.lag_samples - -777_777) <= 1
