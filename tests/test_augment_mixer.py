"""The online mixer on the real noise fixtures: SNR accuracy, firing frequencies, seeded
determinism, crop/loop, clipping and exact rebuild from a record."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf
from scipy import stats

from maniwav_data.augment import (
    MixConfig,
    MixKey,
    MixRecord,
    NoiseMixer,
    load_esc50,
    load_folder_bank,
    rebuild,
    rms,
)
from maniwav_data.errors import ConfigError, InputError

RATE = 48_000
WINDOW = 2 * RATE


@pytest.fixture(scope="module")
def banks(fixtures_dir: Path):
    noise = fixtures_dir / "noise"
    return load_esc50(noise / "esc50-mini", RATE), load_folder_bank(noise / "contact", RATE)


@pytest.fixture(scope="module")
def clean(fixtures_dir: Path) -> np.ndarray:
    """A 2 s contact-like window: real taps and friction, looped, at 48 kHz."""
    tap, rate = sf.read(fixtures_dir / "noise" / "contact" / "tap.wav", dtype="float32")
    assert rate == RATE
    return np.resize(tap, WINDOW).astype(np.float32) * 0.5


def _snr_db(clean: np.ndarray, mixed: np.ndarray) -> float:
    return 20 * math.log10(rms(clean) / rms(mixed.astype(np.float64) - clean))


@pytest.mark.parametrize("snr_db", [-5.0, 0.0, 7.5, 20.0])
@pytest.mark.parametrize("source", ["background", "robot"])
def test_measured_snr_is_within_half_a_db_of_the_requested_one(banks, clean, snr_db, source):
    cfg = MixConfig(
        p_background=1.0 if source == "background" else 0.0,
        p_robot=1.0 if source == "robot" else 0.0,
        level="snr",
        snr_db_min=snr_db,
        snr_db_max=snr_db,
        clip="none",
    )
    mixer = NoiseMixer(cfg, *banks)
    for window in range(6):
        mixed, rec = mixer(clean, (3, 0, window))
        d = rec.source(source)
        assert d.applied and d.snr_db == pytest.approx(snr_db)
        assert abs(_snr_db(clean, mixed) - snr_db) < 0.5
        assert not rec.source("robot" if source == "background" else "background").fired


def test_same_scale_matches_the_noise_rms_to_the_window(banks, clean):
    mixer = NoiseMixer(MixConfig(p_background=1.0, p_robot=0.0, clip="none"), *banks)
    mixed, rec = mixer(clean, (0, 0, 0))
    assert abs(_snr_db(clean, mixed)) < 0.5
    # against a given reference instead of the window's own level
    mixed, rec = mixer(clean, (0, 0, 0), reference_rms=0.01)
    assert rms(mixed.astype(np.float64) - clean) == pytest.approx(0.01, rel=0.06)
    assert rec.reference_rms == 0.01


def test_snr_range_draws_cover_the_range_uniformly(banks, clean):
    mixer = NoiseMixer(
        MixConfig(
            p_background=1.0, p_robot=0.0, level="snr", snr_db_min=5, snr_db_max=15, clip="none"
        ),
        *banks,
    )
    snrs = [mixer(clean[:4800], (1, 2, w))[1].background.snr_db for w in range(400)]
    assert min(snrs) >= 5 and max(snrs) <= 15
    assert stats.kstest((np.array(snrs) - 5) / 10, "uniform").pvalue > 0.001


def test_each_source_fires_with_its_probability_independently(banks, clean):
    mixer = NoiseMixer(MixConfig(p_background=0.5, p_robot=0.3), *banks)
    n = 3000
    short = clean[:480]  # the draws do not depend on the window length
    fired = np.array(
        [
            (r.background.fired, r.robot.fired)
            for r in (mixer(short, MixKey(11, e, w))[1] for e in range(30) for w in range(n // 30))
        ]
    )
    k_bg, k_robot = fired.sum(axis=0)
    assert stats.binomtest(int(k_bg), n, 0.5).pvalue > 0.001, k_bg
    assert stats.binomtest(int(k_robot), n, 0.3).pvalue > 0.001, k_robot
    table = [
        [np.sum(fired[:, 0] & fired[:, 1]), np.sum(fired[:, 0] & ~fired[:, 1])],
        [np.sum(~fired[:, 0] & fired[:, 1]), np.sum(~fired[:, 0] & ~fired[:, 1])],
    ]
    assert stats.chi2_contingency(table).pvalue > 0.001  # the two sources are independent
    # every bank clip gets used
    used = {mixer(short, MixKey(5, 0, w))[1].background.clip_id for w in range(300)}
    assert used >= {c.clip_id for c in banks[0].clips}


def test_a_key_fixes_the_result_and_changing_any_part_changes_it(banks, clean):
    mixer = NoiseMixer(MixConfig(p_background=1.0, p_robot=1.0), *banks)
    a, ra = mixer(clean, MixKey(7, 3, 2, 1))
    b, rb = mixer(clean.copy(), (7, 3, 2, 1))
    assert a.tobytes() == b.tobytes() and ra == rb
    for other in [(8, 3, 2, 1), (7, 4, 2, 1), (7, 3, 3, 1), (7, 3, 2, 0)]:
        assert mixer(clean, other)[0].tobytes() != a.tobytes(), other
    # one source's probability does not change the other's draws
    only_robot = NoiseMixer(MixConfig(p_background=0.0, p_robot=1.0), *banks)
    assert only_robot(clean, (7, 3, 2, 1))[1].robot == ra.robot
    # a generator is read sequentially and is reproducible too
    g1 = mixer(clean, np.random.default_rng(5))[0]
    g2 = mixer(clean, np.random.default_rng(5))[0]
    assert g1.tobytes() == g2.tobytes()


def test_long_clips_are_cropped_without_wrapping_and_short_ones_loop(banks, clean):
    bg, robot = banks
    mixer = NoiseMixer(MixConfig(p_background=1.0, p_robot=0.0, clip="none"), bg, robot)
    long_seen = 0
    for w in range(50):
        d = mixer(clean, (0, 0, w))[1].background
        if d.clip_n_samples >= WINDOW:
            long_seen += 1
            assert 0 <= d.offset_samples <= d.clip_n_samples - WINDOW
        else:
            assert 0 <= d.offset_samples < d.clip_n_samples
    assert long_seen > 20
    # robot clips are all shorter than 2 s: the added noise repeats with the clip's period
    mixer = NoiseMixer(MixConfig(p_background=0.0, p_robot=1.0, clip="none"), bg, robot)
    silent_clean = np.zeros(WINDOW, np.float32)
    mixed, rec = mixer(silent_clean, (0, 0, 1), reference_rms=0.1)
    d = rec.robot
    clip = robot.audio(robot.index_of(d.clip_id))[:, 0]
    assert d.clip_n_samples < WINDOW and d.offset_samples < d.clip_n_samples
    expected = np.float32(d.gain) * np.resize(np.roll(clip, -d.offset_samples), WINDOW)
    np.testing.assert_array_equal(mixed, expected)


def test_sums_beyond_full_scale_are_scaled_clipped_or_left_never_wrapped(banks, clean):
    loud = (0.9 * clean / np.max(np.abs(clean))).astype(np.float32)
    base = dict(p_background=1.0, p_robot=1.0)

    def mix(clip: str):
        # noise at an RMS of 0.4 per source: its peaks go well past full scale
        return NoiseMixer(MixConfig(**base, clip=clip), *banks)(loud, (0, 0, 0), reference_rms=0.4)

    scaled, rs = mix("scale")
    assert np.max(np.abs(scaled)) <= 1.0 and rs.output_gain < 1.0 and rs.clipped_samples == 0
    raw, rn = mix("none")
    assert np.max(np.abs(raw)) > 1.0 and rn.clipped_samples == np.count_nonzero(np.abs(raw) > 1)
    # scaling keeps the shape (and the SNR): it is the unclipped sum times the output gain
    np.testing.assert_allclose(scaled, raw * np.float32(rs.output_gain), atol=2e-7)
    hard, rh = mix("clip")
    np.testing.assert_array_equal(hard, np.clip(raw, -1, 1))
    assert rh.clipped_samples == rn.clipped_samples > 0
    # the sign is never flipped (no integer wrap-around): values beyond full scale sit at the rail
    over = np.abs(raw) > 1
    assert np.all(hard[over] == np.sign(raw[over]))


def test_a_silent_window_gets_no_noise_unless_a_reference_level_is_given(banks):
    mixer = NoiseMixer(MixConfig(p_background=1.0, p_robot=1.0), *banks)
    silence = np.zeros(WINDOW, np.float32)
    out, rec = mixer(silence, (0, 0, 0))
    assert rec.background.fired and not rec.background.applied and not out.any()
    out, rec = mixer(silence, (0, 0, 0), reference_rms=0.05)
    assert rec.background.applied and rec.robot.applied and rms(out) > 0.05


def test_multichannel_input_gets_the_mono_noise_on_every_channel(banks, clean):
    stereo = np.stack([clean, 0.5 * clean], axis=1)
    mixer = NoiseMixer(MixConfig(p_background=1.0, p_robot=0.0, clip="none"), *banks)
    mixed, rec = mixer(stereo, (2, 0, 0))
    assert mixed.shape == stereo.shape and mixed.dtype == np.float32 and rec.n_channels == 2
    np.testing.assert_allclose(mixed[:, 0] - stereo[:, 0], mixed[:, 1] - stereo[:, 1], atol=1e-6)
    mono, _ = mixer(clean, (2, 0, 0))
    assert mono.shape == clean.shape


def test_the_record_rebuilds_the_output_bit_for_bit(banks, clean):
    cfg = MixConfig(p_background=1.0, p_robot=1.0, level="snr", snr_db_min=-3, snr_db_max=10)
    mixer = NoiseMixer(cfg, *banks)
    for w in range(10):
        mixed, rec = mixer(clean, (9, 1, w))
        row = {k: (np.float64(v) if isinstance(v, float) else v) for k, v in rec.to_row().items()}
        again = MixRecord.from_row(row)
        assert again == rec
        assert rebuild(row, clean, cfg, *banks).tobytes() == mixed.tobytes()


def test_rebuild_refuses_a_changed_noise_file_or_a_wrong_window(banks, clean, tmp_path: Path):
    bg, robot = banks
    mixer = NoiseMixer(MixConfig(p_background=0.0, p_robot=1.0), bg, robot)
    _, rec = mixer(clean, (0, 0, 0))
    with pytest.raises(InputError, match="does not match"):
        mixer.rebuild(clean[:-1], rec)
    (tmp_path / "r").mkdir()
    for c in robot.clips:
        data, rate = sf.read(c.path, dtype="float32")
        sf.write(tmp_path / "r" / c.clip_id, data * 0.5, rate)  # same names, other content
    changed = load_folder_bank(tmp_path / "r", RATE)
    with pytest.raises(InputError, match="changed since it was mixed"):
        NoiseMixer(mixer.config, bg, changed).rebuild(clean, rec)


def test_bad_configuration_is_refused(banks):
    with pytest.raises(ConfigError, match="p_robot"):
        MixConfig(p_robot=1.5)
    with pytest.raises(ConfigError, match="greater than"):
        MixConfig(level="snr", snr_db_min=10, snr_db_max=5)
    with pytest.raises(ConfigError, match="level"):
        MixConfig(level="loud")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="non-negative"):
        MixKey(-1, 0, 0)
    low = load_esc50(banks[0].root, 16_000)
    with pytest.raises(ConfigError, match="different rates"):
        NoiseMixer(MixConfig(), low, banks[1])
    mixer = NoiseMixer(MixConfig(), *banks)
    with pytest.raises(ConfigError, match="16000 Hz"):
        mixer(np.zeros(100, np.float32), (0, 0, 0), sample_rate_hz=16_000)
