"""Noise banks on the real ESC-50-layout and contact-noise fixtures: resampling, filters,
recursive folders, caching and every kind of bad noise input."""

from __future__ import annotations

import pickle
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from maniwav_data.augment import Esc50FilterConfig, load_esc50, load_folder_bank
from maniwav_data.errors import ConfigError, InputError, MediaError


@pytest.fixture(scope="module")
def esc50_dir(fixtures_dir: Path) -> Path:
    return fixtures_dir / "noise" / "esc50-mini"


@pytest.fixture(scope="module")
def contact_dir(fixtures_dir: Path) -> Path:
    return fixtures_dir / "noise" / "contact"


def _dominant_hz(x: np.ndarray, rate: int) -> float:
    spec = np.abs(np.fft.rfft(x * np.hanning(len(x))))
    return float(np.fft.rfftfreq(len(x), 1.0 / rate)[np.argmax(spec[1:]) + 1])


def _trimmed(x: np.ndarray) -> np.ndarray:
    loud = np.flatnonzero(np.abs(x) > 1 / 65536)
    return x[loud[0] : loud[-1] + 1]


def test_esc50_clips_are_resampled_from_44100_to_the_recording_rate(esc50_dir: Path):
    bank = load_esc50(esc50_dir, 48_000)
    assert bank.sample_rate_hz == 48_000 and len(bank) == 10
    for i, clip in enumerate(bank.clips):
        assert clip.source_rate_hz == 44_100
        src, _ = sf.read(clip.path, dtype="float32")
        src = _trimmed(src)
        # same duration in seconds (soxr keeps length to within a sample)
        assert abs(clip.n_samples - len(src) * 48_000 / 44_100) <= 1
        # same pitch in Hz: an un-resampled clip played at 48 kHz would be 8.8 % sharp
        out = bank.audio(i)[:, 0]
        f_src, f_out = _dominant_hz(src, 44_100), _dominant_hz(out, 48_000)
        assert abs(f_out - f_src) <= max(2.0, 0.005 * f_src), (clip.clip_id, f_src, f_out)
        assert bank.audio(i).dtype == np.float32 and bank.audio(i).shape == (clip.n_samples, 1)


def test_a_clip_at_the_target_rate_is_only_trimmed_not_resampled(contact_dir: Path):
    bank = load_folder_bank(contact_dir, 48_000)
    clip = next(c for c in bank.clips if c.clip_id == "tap.wav")
    src, rate = sf.read(clip.path, dtype="float32")
    assert rate == 48_000
    np.testing.assert_array_equal(bank.audio(bank.index_of("tap.wav"))[:, 0], _trimmed(src))
    friction = next(c for c in bank.clips if c.clip_id == "friction0.wav")
    assert friction.source_rate_hz == 44_100 and friction.n_samples > 22_239  # upsampled


def test_esc50_filters_by_category_target_fold_and_esc10(esc50_dir: Path):
    cats = load_esc50(esc50_dir, 16_000, Esc50FilterConfig(categories=("dog", "cat")))
    assert sorted(c.category for c in cats.clips) == ["cat", "dog"]
    folds = load_esc50(esc50_dir, 16_000, Esc50FilterConfig(folds=(1, 2, 3)))
    assert len(folds) == 6 and {c.fold for c in folds.clips} == {1, 2, 3}
    assert all(c.clip_id.split("/")[1][0] in "123" for c in folds.clips)
    esc10 = load_esc50(esc50_dir, 16_000, Esc50FilterConfig(esc10=True))
    assert sorted(c.category for c in esc10.clips) == ["dog", "rooster"]
    target = load_esc50(esc50_dir, 16_000, Esc50FilterConfig(targets=(44,)))
    assert [c.category for c in target.clips] == ["engine"]
    assert folds.fingerprint != cats.fingerprint


def test_esc50_filter_errors_name_the_unknown_value_and_the_meta_file(esc50_dir: Path):
    with pytest.raises(ConfigError, match=r"rain") as err:
        load_esc50(esc50_dir, 48_000, Esc50FilterConfig(categories=("dog", "rain")))
    assert err.value.path and err.value.path.endswith("esc50.csv")
    with pytest.raises(ConfigError, match="no ESC-50 clip"):
        load_esc50(esc50_dir, 48_000, Esc50FilterConfig(categories=("dog",), folds=(2,)))


def test_folder_banks_are_searched_recursively_in_every_format(tmp_path: Path, contact_dir: Path):
    root = tmp_path / "robot"
    (root / "arm" / "slow").mkdir(parents=True)
    (root / ".hidden").mkdir()
    tap, rate = sf.read(contact_dir / "tap.wav", dtype="float32")
    friction, frate = sf.read(contact_dir / "friction0.wav", dtype="float32")
    sf.write(root / "arm" / "tap.flac", tap, rate)
    sf.write(root / "arm" / "slow" / "friction.ogg", friction, frate)
    sf.write(root / "friction.mp3", friction, frate)
    shutil.copy(contact_dir / "tap.wav", root / "tap.wav")
    shutil.copy(contact_dir / "tap.wav", root / ".hidden" / "tap.wav")
    (root / "._tap.wav").write_bytes(b"\0\5\26\7resource fork")  # macOS junk is skipped
    (root / "notes.txt").write_text("not audio")
    bank = load_folder_bank(root, 48_000)
    assert [c.clip_id for c in bank.clips] == [
        "arm/slow/friction.ogg",
        "arm/tap.flac",
        "friction.mp3",
        "tap.wav",
    ]
    # lossless flac decodes to the same samples as the wav
    np.testing.assert_array_equal(
        bank.audio(bank.index_of("arm/tap.flac")), bank.audio(bank.index_of("tap.wav"))
    )
    for i, clip in enumerate(bank.clips):
        assert clip.n_samples > 0.3 * 48_000 and np.isfinite(bank.audio(i)).all()


def test_keep_mode_keeps_channels_and_mono_mode_averages(tmp_path: Path, contact_dir: Path):
    tap, rate = sf.read(contact_dir / "tap.wav", dtype="float32")
    stereo = np.stack([tap, -0.5 * tap], axis=1)
    (tmp_path / "s").mkdir()
    sf.write(tmp_path / "s" / "stereo.wav", stereo, rate, subtype="FLOAT")
    keep = load_folder_bank(tmp_path / "s", rate, channel_mode="keep")
    assert keep.clips[0].channels == 2 and keep.clips[0].source_channels == 2
    np.testing.assert_allclose(keep.audio(0)[:, 1], -0.5 * keep.audio(0)[:, 0], atol=1e-7)
    mono = load_folder_bank(tmp_path / "s", rate, channel_mode="mono", trim_silence=False)
    np.testing.assert_allclose(mono.audio(0)[:, 0], 0.25 * tap, atol=1e-7)


def test_disk_cache_is_reused_and_a_pickled_bank_memory_maps_it(tmp_path: Path, esc50_dir: Path):
    cache = tmp_path / "cache"
    first = load_esc50(esc50_dir, 48_000, cache_dir=cache)
    files = sorted(cache.rglob("*.npy"))
    assert len(files) == 10
    mtimes = [f.stat().st_mtime_ns for f in files]
    again = load_esc50(esc50_dir, 48_000, cache_dir=cache)
    assert [f.stat().st_mtime_ns for f in sorted(cache.rglob("*.npy"))] == mtimes
    blob = pickle.dumps(again)
    assert len(blob) < 100_000  # arrays stay in the cache, not in the pickle
    loaded = pickle.loads(blob)
    for i in range(len(first)):
        assert isinstance(loaded.audio(i), np.memmap)
        np.testing.assert_array_equal(loaded.audio(i), first.audio(i))
    assert loaded.fingerprint == first.fingerprint
    # the loading process itself holds memory maps, not decoded copies
    assert all(isinstance(first.audio(i), np.memmap) for i in range(len(first)))
    # a worker that cannot see the cache (another machine) decodes the file again
    np.save(tmp_path / "expected.npy", np.asarray(first.audio(3)))
    (tmp_path / "bank.pkl").write_bytes(blob)
    shutil.rmtree(cache)
    code = (
        "import pickle, sys, numpy as np; from pathlib import Path; d = Path(sys.argv[1]); "
        "bank = pickle.loads((d / 'bank.pkl').read_bytes()); a = bank.audio(3); "
        "assert not isinstance(a, np.memmap); "
        "assert a.tobytes() == np.load(d / 'expected.npy').tobytes()"
    )
    subprocess.run([sys.executable, "-c", code, str(tmp_path)], check=True)


def test_a_missing_or_empty_noise_folder_is_a_clear_error(tmp_path: Path):
    with pytest.raises(InputError, match="does not exist") as err:
        load_folder_bank(tmp_path / "nope", 48_000)
    assert err.value.path == str((tmp_path / "nope").resolve())
    (tmp_path / "empty" / "sub").mkdir(parents=True)
    (tmp_path / "empty" / "sub" / "readme.txt").write_text("x")
    with pytest.raises(InputError, match="no sound files") as err:
        load_folder_bank(tmp_path / "empty", 48_000)
    assert err.value.path == str((tmp_path / "empty").resolve())


def test_unreadable_zero_length_and_silent_noise_files_name_the_file(tmp_path: Path):
    cases = {
        "zero.wav": b"",
        "garbage.wav": b"RIFF\x10\x00\x00\x00WAVEjunkjunkjunk",
    }
    for name, data in cases.items():
        d = tmp_path / name.split(".")[0]
        d.mkdir()
        (d / name).write_bytes(data)
        with pytest.raises(MediaError) as err:
            load_folder_bank(d, 48_000)
        assert err.value.path == str((d / name).resolve())
    d = tmp_path / "noframes"
    d.mkdir()
    sf.write(d / "empty.wav", np.zeros((0, 1), np.float32), 48_000)
    with pytest.raises(MediaError, match="zero-length"):
        load_folder_bank(d, 48_000)
    d = tmp_path / "silent"
    d.mkdir()
    sf.write(d / "silent.wav", np.zeros(4800, np.float32), 48_000)
    with pytest.raises(MediaError, match="silent") as err:
        load_folder_bank(d, 48_000)
    assert err.value.path == str((d / "silent.wav").resolve())


def test_esc50_without_its_meta_file_or_with_a_missing_clip(tmp_path: Path, esc50_dir: Path):
    root = tmp_path / "esc"
    shutil.copytree(esc50_dir / "audio", root / "audio")
    with pytest.raises(InputError, match=r"meta/esc50\.csv is missing") as err:
        load_esc50(root, 48_000)
    assert err.value.path == str(root.resolve() / "meta" / "esc50.csv")
    shutil.copytree(esc50_dir / "meta", root / "meta")
    (root / "audio" / "3-900003-A-2.wav").unlink()
    with pytest.raises(InputError, match="listed in meta") as err:
        load_esc50(root, 48_000)
    assert err.value.path and err.value.path.endswith("3-900003-A-2.wav")
    (root / "meta" / "esc50.csv").write_text("filename,fold\nx.wav,1\n")
    with pytest.raises(InputError, match="lacks columns"):
        load_esc50(root, 48_000)
    with pytest.raises(InputError, match="does not exist"):
        load_esc50(tmp_path / "missing", 48_000)
