"""Hostile inputs to calibrate-latency: every numeric option checked before work, and
generated hostile audio for --reference/--target (silence, DC, clipping, NaN/inf, 1 and
50 taps, mismatched rates, empty, truncated and non-audio files) aligned to the sample or
refused with a one-line error: no internal error, no lag that is wrong."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from maniwav_data.calibrate.align import AlignConfig
from maniwav_data.calibrate.latency import CalibrationConfig, TapConfig
from maniwav_data.errors import ConfigError, ManiwavError
from maniwav_data.synth.hostile_audio import AlignCase, alignment_cases


def _app():
    from maniwav_cli.app import _register, app

    _register()
    return app


@pytest.fixture(scope="module")
def cases(tmp_path_factory: pytest.TempPathFactory) -> dict[str, AlignCase]:
    return {c.name: c for c in alignment_cases(tmp_path_factory.mktemp("hostile"))}


@pytest.mark.parametrize(
    ("args", "option"),
    [
        (["--max-lag", "0"], "--max-lag"),
        (["--max-lag", "0.001"], "--max-lag"),
        (["--max-lag", "nan"], "--max-lag"),
        (["--max-lag", "inf"], "--max-lag"),
        (["--max-lag", "1e9"], "--max-lag"),
        (["--duration", "nan"], "--duration"),
        (["--duration", "inf"], "--duration"),
        (["--duration", "0"], "--duration"),
        (["--start", "nan"], "--start"),
        (["--start", "-1"], "--start"),
        (["--image-latency", "inf"], "--image-latency"),
        (["--image-latency", "nan"], "--image-latency"),
        (["--max-offset", "nan"], "--max-offset"),
        (["--threshold-db", "nan"], "--threshold-db"),
        (["--threshold-db", "-inf"], "--threshold-db"),
    ],
)
def test_every_numeric_option_is_checked_before_work_and_named(
    cases: dict[str, AlignCase], tmp_path: Path, args: list[str], option: str
):
    clean = cases["clean pair"]
    out = tmp_path / "out.json"
    for mode in (["--reference", clean.reference, "--target", clean.target], []):
        # taps mode on a source that does not exist: the option is refused first
        source = [] if mode else [str(tmp_path / "no-such-workspace")]
        result = CliRunner().invoke(
            _app(), ["calibrate-latency", *source, *mode, *args, "-o", str(out)]
        )
        assert isinstance(result.exception, ConfigError), result.output
        assert result.exception.exit_code == 2
        assert result.exception.message.startswith(option + " must be a number")
        assert not out.exists()


def test_the_library_checks_the_same_ranges():
    with pytest.raises(ConfigError, match="max_lag_s"):
        AlignConfig(max_lag_s=float("nan"))
    with pytest.raises(ConfigError, match="image_latency_s"):
        CalibrationConfig(image_latency_s=float("inf")).check()
    with pytest.raises(ConfigError, match="threshold_db"):
        CalibrationConfig(taps=TapConfig(threshold_db=float("nan"))).check()
    CalibrationConfig(image_latency_s=0.17).check()


def test_every_hostile_pair_is_aligned_to_the_sample_or_refused_in_one_line(
    cases: dict[str, AlignCase], tmp_path: Path
):
    outcomes: dict[str, str] = {}
    for case in cases.values():
        out = tmp_path / "al.json"
        out.unlink(missing_ok=True)
        result = CliRunner().invoke(
            _app(),
            ["calibrate-latency", "--reference", case.reference, "--target", case.target,
             *case.args, "-o", str(out)],
        )  # fmt: skip
        err = result.exception
        # in-process the error reaches the runner; `maniwav` exits with its exit_code
        code = err.exit_code if isinstance(err, ManiwavError) else result.exit_code
        assert code in (0, 2, 5), f"{case.name}: {result.output} {err!r}"
        if code == 0:
            lag = json.loads(out.read_text())["lag_samples"]
            assert case.expect != "refuse", f"{case.name}: answered {lag}"
            assert abs(lag - case.lag_samples) <= 1, f"{case.name}: {lag} != {case.lag_samples}"
            outcomes[case.name] = "lag"
        else:
            assert isinstance(err, ManiwavError), f"{case.name}: {err!r}"
            assert "\n" not in err.one_line()
            assert case.expect != "lag", f"{case.name}: refused: {err.one_line()}"
            assert not out.exists()
            outcomes[case.name] = "refused"
    assert outcomes["one tap"] == outcomes["50 taps at random times"] == "lag"
    assert outcomes["nan in reference"] == outcomes["inf in target"] == "refused"


def test_file_arguments_get_errors_about_themselves_not_the_workspace(
    cases: dict[str, AlignCase], tmp_path: Path
):
    ref = cases["clean pair"].reference
    stereo = cases["channel -1"].target.rsplit(":", 1)[0]
    for target, words in (
        (str(tmp_path / "missing.wav"), "--target: no such audio file"),
        (str(tmp_path), "--target: is a folder"),
        (f"{stereo}:-1", "--target: channel '-1'"),
        (f"{stereo}:abc", "--target: channel 'abc'"),
        ("camA", "--target: no such audio file"),
    ):
        result = CliRunner().invoke(
            _app(), ["calibrate-latency", "--reference", ref, "--target", target]
        )
        assert isinstance(result.exception, ManiwavError), result.output
        assert result.exception.exit_code == 2
        assert words in str(result.exception)
        assert "not a workspace" not in str(result.exception)


def test_a_non_finite_number_is_never_written_as_json(tmp_path: Path):
    from maniwav_data.calibrate.align import (
        AlignResult,
        ChannelRef,
        RecordingAlignment,
        write_alignment,
    )
    from maniwav_data.errors import CalibrationError

    bad = AlignResult(float("nan"), 0, float("nan"), 2.0, "gcc-phat", 48000)
    al = RecordingAlignment(ChannelRef("a", 0), ChannelRef("b", 0), bad, float("inf"), 0.0, 1.0)
    with pytest.raises(CalibrationError, match="not finite"):
        write_alignment(tmp_path / "al.json", al)
    assert not (tmp_path / "al.json").exists()
