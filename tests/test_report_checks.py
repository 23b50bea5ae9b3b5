"""The report's measurements and checks on their own: each threshold fires on one side only.

Inputs are real signals (noise, tones, taps decoded from the HERO7 fixture) and real
timestamp patterns (59.94 fps pts with frames removed), fed to the same functions the
report runs.
"""

from __future__ import annotations

from dataclasses import replace
from fractions import Fraction

import numpy as np
import pytest

from maniwav_data.report.checks import (
    CHECKS,
    CheckConfig,
    EpisodeMeasure,
    check_audio_offset,
    check_clipping,
    check_contact_activity,
    check_dead_mic,
    check_durations,
    check_failed,
    check_identical,
    check_sample_rate,
    check_short_episode,
    check_swapped,
    check_vfr,
    check_video_rate,
    run_recording_checks,
    severity_rank,
    threshold_of,
)
from maniwav_data.report.stats import (
    CLIP_LEVEL,
    RecordingStats,
    audio_stats,
    contact_activity,
    frame_stats,
    imu_stats,
    window_rms_db,
)

RATE = 48_000
NTSC = Fraction(60000, 1001)


def _stats(audio: np.ndarray, **overrides: object) -> RecordingStats:
    """RecordingStats of ``audio`` as a clean 59.94 fps, 200 Hz IMU recording."""
    channels, corr, env, window = audio_stats(audio, RATE)
    n_frames = round(len(audio) / RATE * 60000 / 1001)
    times = np.arange(n_frames) * 1001 / 60000
    imu_t = np.arange(round(len(audio) / RATE * 200)) / 200.0
    base = RecordingStats(
        recording_id="rec",
        sample_rate_hz=RATE,
        n_channels=audio.shape[1],
        n_samples=len(audio),
        audio_duration_s=len(audio) / RATE,
        video_duration_s=n_frames * 1001 / 60000,
        audio_start_s=0.0,
        n_frames=n_frames,
        frames=frame_stats(times, NTSC),
        channels=channels,
        channel_correlation=corr,
        imu=imu_stats(
            {"ACCL": (imu_t, np.zeros((len(imu_t), 3))), "GYRO": (imu_t, np.zeros((len(imu_t), 3)))}
        ),
        envelope_db=env,
        envelope_window_samples=window,
    )
    return replace(base, **overrides)  # type: ignore[arg-type]


def _contact_and_room(seconds: float = 2.0, seed: int = 0) -> np.ndarray:
    """(n, 2): a contact channel with taps over a -60 dBFS floor, a quieter room channel."""
    rng = np.random.default_rng(seed)
    n = int(seconds * RATE)
    contact = rng.normal(0, 1e-3, n)
    room = rng.normal(0, 5e-4, n)
    t = np.arange(int(0.03 * RATE)) / RATE
    tap = 0.5 * np.exp(-t / 0.005) * np.cos(2 * np.pi * 900 * t)
    for onset_s in (0.5, 1.3):
        i = int(onset_s * RATE)
        contact[i : i + len(tap)] += tap
        room[i : i + len(tap)] += 0.04 * tap
    return np.stack([contact, room], axis=1).astype(np.float32)


def test_clean_signal_fires_nothing() -> None:
    assert run_recording_checks(_stats(_contact_and_room()), CheckConfig()) == []


def test_window_rms_ignores_dc_and_handles_a_partial_window() -> None:
    x = np.full((1000, 1), 0.3, np.float32)
    x[::2] += 0.1
    x[1::2] -= 0.1
    env = window_rms_db(x, 480)
    assert env.shape == (1, 3)  # 480 + 480 + 40 samples
    np.testing.assert_allclose(env[0], 20 * np.log10(0.1), atol=0.01)
    assert window_rms_db(np.zeros((0, 2), np.float32), 480).shape == (2, 0)


def test_audio_stats_in_blocks_equals_whole_array() -> None:
    audio = _contact_and_room(seconds=25.0)  # more than one 10 s block
    channels, corr, env, window = audio_stats(audio, RATE)
    x = audio.astype(np.float64)
    assert window == 480 and env.shape == (2, 2500)
    assert channels[0].peak == pytest.approx(np.abs(x[:, 0]).max())
    assert channels[0].rms_db == pytest.approx(
        20 * np.log10(np.sqrt(np.mean(x[:, 0] ** 2))), abs=1e-6
    )
    assert corr == pytest.approx(np.corrcoef(x[:, 0], x[:, 1])[0, 1], abs=1e-6)


def test_clipping_threshold() -> None:
    audio = _contact_and_room()
    t = CheckConfig()
    limit = int(t.clipped_fraction * len(audio))
    few = audio.copy()
    few[1000 : 1000 + limit, 0] = 1.0  # exactly at the limit: not clipping
    assert check_clipping(_stats(few), t) == []
    many = audio.copy()
    many[1000 : 1000 + 4 * limit + 4, 0] = -CLIP_LEVEL  # negative rail counts too
    found = check_clipping(_stats(many), t)
    assert [f.check for f in found] == ["audio_clipping"]
    assert found[0].value == pytest.approx((4 * limit + 4) / len(audio))


def test_dead_mic_digital_silence_and_noise_floor() -> None:
    audio = _contact_and_room()
    silent = audio.copy()
    silent[:, 0] = 0.0
    found = check_dead_mic(_stats(silent), CheckConfig())
    assert [f.severity for f in found] == ["error"] and "digital silence" in found[0].message
    floor = audio.copy()
    floor[:, 0] = np.random.default_rng(1).normal(0, 1e-4, len(audio))  # -80 dBFS hiss
    assert check_dead_mic(_stats(floor), CheckConfig())[0].value < -70
    assert check_dead_mic(_stats(audio), CheckConfig()) == []
    # a dead mic is not also called swapped
    assert check_swapped(_stats(silent), CheckConfig()) == []


def test_swapped_and_identical_channels() -> None:
    audio = _contact_and_room()
    assert check_swapped(_stats(audio[:, ::-1].copy()), CheckConfig())[0].value > 20
    same = np.repeat(audio[:, :1], 2, axis=1)
    assert check_identical(_stats(same), CheckConfig())[0].severity == "info"
    assert check_identical(_stats(audio), CheckConfig()) == []


def test_frame_gaps_against_the_typical_interval() -> None:
    times = np.arange(600) * 1001 / 60000
    dropped = np.delete(times, [100, 300, 301])
    s = frame_stats(dropped, NTSC)
    assert (s.dropped_frames, s.duplicated_frames, s.typical_rate) == (3, 0, "60000/1001")
    # a container rate that is an average over the gaps does not hide them
    assert frame_stats(dropped, Fraction(59000, 1001)).dropped_frames == 3
    dup = np.insert(times, 200, times[200])
    assert frame_stats(dup, NTSC).duplicated_frames == 1
    jitter = times + np.random.default_rng(0).uniform(-0.004, 0.004, len(times))
    stats = _stats(_contact_and_room(), frames=frame_stats(jitter, NTSC))
    assert check_vfr(stats, CheckConfig())[0].check == "variable_frame_rate"
    assert check_vfr(_stats(_contact_and_room()), CheckConfig()) == []


def test_video_rate_fact_and_sample_rate() -> None:
    times = np.arange(300) * 1001 / 30000
    s = _stats(_contact_and_room(), frames=frame_stats(times, Fraction(30000, 1001)))
    assert check_video_rate(s, CheckConfig())[0].value == pytest.approx(29.97, abs=0.01)
    assert check_sample_rate(_stats(_contact_and_room(), sample_rate_hz=44_100), CheckConfig())
    assert check_sample_rate(_stats(_contact_and_room()), CheckConfig()) == []


def test_offset_and_duration_thresholds_are_strict_bounds() -> None:
    t = CheckConfig()
    base = _stats(_contact_and_room())
    assert check_audio_offset(replace(base, audio_start_s=t.audio_start_offset_s), t) == []
    assert check_audio_offset(replace(base, audio_start_s=-0.2), t)[0].message.startswith(
        "audio starts 200.0 ms before"
    )
    longer = replace(base, audio_duration_s=base.video_duration_s + 0.2)
    assert check_durations(longer, t)[0].value == pytest.approx(0.2)


def test_imu_gaps_and_rate() -> None:
    t = np.arange(1000) / 200.0
    gapped = np.delete(t, range(400, 450))
    (accl,) = imu_stats({"ACCL": (gapped, np.zeros((len(gapped), 3)))})
    assert accl.gaps == 1 and accl.max_gap_s == pytest.approx(0.255)
    assert accl.rate_hz < 200
    slow = imu_stats({"ACCL": (np.arange(100) / 50.0, np.zeros((100, 3)))})
    found = run_recording_checks(_stats(_contact_and_room(), imu=slow), CheckConfig())
    assert {f.check for f in found} == {"imu_rate", "imu_missing"}  # 50 Hz, and no GYRO


def test_contact_activity_finds_the_taps() -> None:
    audio = _contact_and_room()
    _, _, env, window = audio_stats(audio, RATE)
    act = contact_activity(env[0], float(np.percentile(env[0], 10)), window / RATE)
    assert act.onsets_s == pytest.approx((0.5, 1.3), abs=0.011)
    assert 0.005 < act.share < 0.05
    quiet = EpisodeMeasure("ep", "rec", 5.0, 0.001, 0, contact_unusable=False)
    assert check_contact_activity(quiet, CheckConfig())[0].episode_id == "ep"
    assert check_contact_activity(replace(quiet, contact_unusable=True), CheckConfig()) == []
    assert check_short_episode(replace(quiet, duration_s=0.4), CheckConfig())[0].value == 0.4


def test_failed_record_and_check_table() -> None:
    found = check_failed({"recording_id": "x", "status": "failed", "error": "x.mp4: truncated"})
    assert found[0].severity == "error" and "truncated" in found[0].message
    assert check_failed({"recording_id": "y", "status": "ok"}) == []
    names = [c.name for c in CHECKS]
    assert len(names) == len(set(names))
    for spec in CHECKS:
        value = threshold_of(spec, CheckConfig())
        assert value is None or isinstance(value, float)
    assert severity_rank("error") > severity_rank("warning") > severity_rank("info")
