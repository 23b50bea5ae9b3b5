"""Audio-to-audio alignment: GCC-PHAT / xcorr lags on a real tap, and between workspace channels."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf
from typer.testing import CliRunner

from maniwav_data import Workspace, ingest
from maniwav_data.calibrate.align import (
    AlignConfig,
    ChannelRef,
    align_files,
    align_recordings,
    gcc_phat,
    parse_file_ref,
    write_alignment,
)
from maniwav_data.errors import CalibrationError, ConfigError
from maniwav_data.store.schema import validate
from maniwav_data.synth import RecordingSpec, Tap, write_recording
from maniwav_data.synth.audio import ENV_TAP_DELAY_SAMPLES

RATE = 48000


@pytest.fixture(scope="module")
def tap(fixtures_dir: Path) -> np.ndarray:
    x, rate = sf.read(fixtures_dir / "noise" / "contact" / "tap.wav", dtype="float64")
    assert rate == RATE
    return x


def _bed(rng: np.random.Generator, tap: np.ndarray, at: int, n: int) -> np.ndarray:
    """The real tap at sample ``at`` of an independent noise bed (two mics' own noise)."""
    x = rng.normal(0.0, 0.002, n)
    x[at : at + len(tap)] += tap
    return x


@pytest.mark.parametrize("shift", [0, 1, 37, -250, 4801, -12345])
@pytest.mark.parametrize("method", ["gcc-phat", "xcorr"])
def test_a_real_tap_shifted_by_a_known_number_of_samples_is_found_to_one_sample(
    tap: np.ndarray, shift: int, method: str
):
    rng = np.random.default_rng(abs(shift))
    n = 4 * RATE
    reference = _bed(rng, tap, RATE, n)
    target = _bed(rng, tap, RATE + shift, n)
    res = gcc_phat(reference, target, RATE, max_lag_samples=RATE // 2, method=method)
    assert abs(res.lag_int_samples - shift) <= 1
    assert abs(res.lag_samples - shift) <= 1.0
    assert res.lag_s == pytest.approx(res.lag_samples / RATE)
    assert res.peak_ratio > 1.0


def test_a_copy_of_itself_is_found_exactly(tap: np.ndarray):
    rng = np.random.default_rng(7)
    bed = _bed(rng, tap, 2 * RATE, 5 * RATE)
    for shift in (3, -911):
        target = np.roll(bed, shift)
        res = gcc_phat(bed, target, RATE, max_lag_samples=RATE)
        assert res.lag_int_samples == shift
        assert res.lag_samples == pytest.approx(shift, abs=0.05)
        assert res.peak > 0.95  # PHAT of a pure shift is a unit impulse (less the wrapped edge)


@pytest.mark.parametrize("delay", [0.3, 2.5, -7.75])
def test_a_fractional_delay_is_interpolated(delay: float):
    rng = np.random.default_rng(1)
    n = 4096
    x = rng.normal(0, 1, n)
    spectrum = np.fft.rfft(x)
    k = np.arange(len(spectrum))
    y = np.fft.irfft(spectrum * np.exp(-2j * np.pi * k * delay / n), n)  # band-limited shift
    res = gcc_phat(x[:3000], y[:3000], RATE, max_lag_samples=50)
    assert res.lag_samples == pytest.approx(delay, abs=0.05)
    assert res.lag_int_samples == round(delay)


def test_silent_or_malformed_input_is_refused():
    noise = np.random.default_rng(0).normal(0, 1, 1000)
    with pytest.raises(CalibrationError, match="silent"):
        gcc_phat(np.zeros(1000), noise, RATE)
    with pytest.raises(ConfigError, match="method"):
        gcc_phat(noise, noise, RATE, method="music")
    with pytest.raises(ConfigError):
        gcc_phat(noise[:1], noise, RATE)


def test_channel_references_parse_names_and_numbers():
    assert ChannelRef.parse("rec-1") == ChannelRef("rec-1", 0)
    assert ChannelRef.parse("rec-1:environment") == ChannelRef("rec-1", 1)
    assert ChannelRef.parse("rec-1:0") == ChannelRef("rec-1", 0)
    assert ChannelRef.parse("odd:id") == ChannelRef("odd:id", 0)


@pytest.fixture(scope="module")
def workspace(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("align")
    spec = RecordingSpec(
        duration_s=3.0, audio_codec="pcm_s16le", taps=(Tap(0.8, 0.8), Tap(2.0, 0.6))
    )
    write_recording(root / "src" / "clip.mp4", spec)
    summary = ingest([root / "src"], root / "ws", workers=1)
    assert not summary.failed
    return root / "ws"


def test_the_environment_mic_lags_the_contact_mic_by_the_generated_delay(workspace: Path):
    rid = Workspace.open(workspace).recordings()[0].recording_id
    al = align_recordings(
        workspace,
        ChannelRef(rid, 0),
        ChannelRef(rid, 1),
        AlignConfig(duration_s=3.0, max_lag_s=0.05),
    )
    # synth puts faint copies of the taps on the environment channel 14 samples later
    assert abs(al.result.lag_samples - ENV_TAP_DELAY_SAMPLES) <= 1
    assert al.clock_offset_s == pytest.approx(al.result.lag_s)  # same recording, same clock
    path = write_alignment(workspace / "alignment.json", al)
    doc = json.loads(path.read_text())
    validate(doc, "alignment")
    assert doc["target"] == {"recording_id": rid, "channel": 1}


def test_the_cli_aligns_two_channels_and_rejects_a_half_pair(workspace: Path):
    from maniwav_cli.app import _register, app

    _register()
    rid = Workspace.open(workspace).recordings()[0].recording_id
    out = workspace / "al.json"
    result = CliRunner().invoke(
        app,
        [
            "calibrate-latency",
            str(workspace),
            "--reference",
            f"{rid}:contact",
            "--target",
            f"{rid}:environment",
            "--max-lag",
            "0.05",
            "-o",
            str(out),
        ],
    )
    assert result.exit_code == 0, result.output
    assert abs(json.loads(out.read_text())["lag_samples"] - ENV_TAP_DELAY_SAMPLES) <= 1
    assert "video clocks differ by" in result.stdout  # recordings: what the lag means there
    result = CliRunner().invoke(app, ["calibrate-latency", str(workspace), "--target", rid])
    assert result.exit_code != 0
    assert isinstance(result.exception, ConfigError)


def _tap_files(tmp: Path, tap: np.ndarray, rate: int, shift: int) -> tuple[Path, Path]:
    """A real tap in two independent noise beds, the target's ``shift`` samples later."""
    import soxr

    x = soxr.resample(tap, RATE, rate) if rate != RATE else tap
    rng = np.random.default_rng(rate + shift)
    ref = _bed(rng, x, rate, 3 * rate)
    tgt = _bed(rng, x, rate + shift, 3 * rate)
    a, b = tmp / f"ref{rate}.wav", tmp / f"tgt{rate}_{shift}.wav"
    sf.write(a, ref, rate, subtype="PCM_16")
    sf.write(b, tgt, rate, subtype="PCM_16")
    return a, b


@pytest.mark.parametrize("rate", [16000, 48000])
@pytest.mark.parametrize("shift", [0, 7, -1234, 20011])
def test_two_plain_wav_files_shifted_by_a_known_number_of_samples_align_to_one_sample(
    tmp_path: Path, tap: np.ndarray, rate: int, shift: int
):
    ref, tgt = _tap_files(tmp_path, tap, rate, shift)
    al = align_files(ChannelRef(str(ref), 0), ChannelRef(str(tgt), 0), AlignConfig(max_lag_s=1.5))
    assert al.result.sample_rate_hz == rate
    assert abs(al.result.lag_samples - shift) <= 1
    assert al.clock_offset_s == pytest.approx(al.result.lag_s)
    doc = json.loads(Path(write_alignment(tmp_path / "al.json", al)).read_text())
    validate(doc, "alignment")
    assert doc["reference"] == {"path": str(ref), "channel": 0}


def test_a_file_at_another_rate_is_resampled_to_the_reference_and_the_cli_aligns_files(
    tmp_path: Path, tap: np.ndarray
):
    import soxr

    ref, tgt = _tap_files(tmp_path, tap, RATE, 4801)
    x, _ = sf.read(tgt)
    flac = tmp_path / "recorder.flac"  # an external recorder at 44.1 kHz
    sf.write(flac, soxr.resample(x, RATE, 44100), 44100)
    al = align_files(ChannelRef(str(ref), 0), ChannelRef(str(flac), 0), AlignConfig(max_lag_s=0.5))
    assert al.result.sample_rate_hz == RATE
    assert abs(al.result.lag_samples - 4801) <= 1

    from maniwav_cli.app import _register, app

    _register()
    out = tmp_path / "cli.json"
    result = CliRunner().invoke(
        app,
        ["calibrate-latency", "--reference", str(ref), "--target", f"{flac}:0",
         "--max-lag", "0.5", "-o", str(out)],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    doc = json.loads(out.read_text())
    assert abs(doc["lag_samples"] - 4801) <= 1 and doc["target"]["path"] == str(flac)
    # two audio files have no video clocks: the summary does not mention any
    assert "lags" in result.stdout and "video" not in result.stdout, result.stdout
    assert parse_file_ref(str(tmp_path / "missing.wav")) is None
