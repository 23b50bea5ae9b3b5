"""Building a robot-noise bank from real WAVs and a real GoPro MP4, and reading it back."""

from __future__ import annotations

import json
from pathlib import Path

import av
import numpy as np
import pytest
import soundfile as sf
from maniwav_cli.app import main

from maniwav_data.augment import (
    MixConfig,
    NoiseMixer,
    RobotBankConfig,
    build_robot_bank,
    load_folder_bank,
)
from maniwav_data.errors import InputError, MediaError, SchemaError
from maniwav_data.store.schema import read_json


def _mp4_audio(path: Path) -> tuple[np.ndarray, int]:
    with av.open(str(path)) as c:
        stream = c.streams.audio[0]
        rate = stream.codec_context.sample_rate
        frames = [f.to_ndarray() for f in c.decode(stream)]
    data = np.concatenate(frames, axis=1).T if frames[0].ndim == 2 else np.concatenate(frames)
    return data.astype(np.float32), rate


def test_a_bank_from_an_mp4_and_wavs_keeps_the_contact_channel(tmp_path: Path, fixtures_dir: Path):
    mp4 = fixtures_dir / "gopro" / "hero7.mp4"
    contact = fixtures_dir / "noise" / "contact"
    out = tmp_path / "bank"
    summary = build_robot_bank([mp4, contact / "tap.wav", contact / "friction0.wav"], out)
    assert summary.clips == 3 and not summary.failed
    doc = read_json(out / "bank.json", "noise_bank")
    by_file = {c["file"]: c for c in doc["clips"]}
    assert set(by_file) == {"hero7.wav", "tap.wav", "friction0.wav"}
    # the MP4's left channel (the contact mic on a ManiWAV gripper), exactly as decoded
    audio, rate = _mp4_audio(mp4)
    clip, clip_rate = sf.read(out / "hero7.wav", dtype="float32")
    assert clip_rate == rate == by_file["hero7.wav"]["sample_rate_hz"]
    assert by_file["hero7.wav"]["duration_s"] == pytest.approx(len(audio) / rate, abs=0.05)
    n = min(len(clip), len(audio))
    corr = np.corrcoef(clip[:n], audio[:n, 0])[0, 1]
    assert corr > 0.999
    # float WAV keeps a WAV source bit for bit; 44.1 kHz kept unless asked otherwise
    tap, _ = sf.read(contact / "tap.wav", dtype="float32")
    assert sf.read(out / "tap.wav", dtype="float32")[0].tobytes() == tap.tobytes()
    assert by_file["friction0.wav"]["sample_rate_hz"] == 44_100
    assert by_file["tap.wav"]["source_sha256"] != by_file["hero7.wav"]["source_sha256"]
    # the folder is a noise bank the mixer can use at the recording rate
    bank = load_folder_bank(out, 48_000)
    assert len(bank) == 3 and {c.source_rate_hz for c in bank.clips} == {44_100, 48_000}
    _, rec = NoiseMixer(MixConfig(p_background=0.0, p_robot=1.0), None, bank)(
        0.1 * np.ones(48_000, np.float32), (0, 0, 0)
    )
    assert rec.robot.applied


def test_segments_resampling_and_channel_choice(tmp_path: Path, fixtures_dir: Path):
    mp4 = fixtures_dir / "gopro" / "hero7.mp4"
    out = tmp_path / "seg"
    summary = build_robot_bank(
        [mp4], out, RobotBankConfig(channel=1, sample_rate_hz=16_000, segment_s=2.0)
    )
    doc = json.loads((out / "bank.json").read_text())
    clips = doc["clips"]
    assert summary.clips == len(clips) >= 5 and doc["segment_s"] == 2.0
    assert [c["start_s"] for c in clips] == [2.0 * i for i in range(len(clips))]
    assert all(c["sample_rate_hz"] == 16_000 and c["source_channel"] == 1 for c in clips)
    assert all(c["n_samples"] == 32_000 for c in clips[:-1]) and clips[-1]["n_samples"] >= 8_000
    assert [c["file"] for c in clips[:2]] == ["hero7-s000.wav", "hero7-s001.wav"]
    assert sf.info(out / "hero7-s000.wav").samplerate == 16_000


def test_bad_sources_are_skipped_or_refused_with_their_path(tmp_path: Path, fixtures_dir: Path):
    contact = fixtures_dir / "noise" / "contact"
    broken = tmp_path / "broken.wav"
    broken.write_bytes(b"RIFF....WAVEnot really")
    out = tmp_path / "bank"
    summary = build_robot_bank([contact / "tap.wav", broken], out, RobotBankConfig(channel=0))
    assert summary.clips == 1 and summary.failed[0][0] == str(broken)
    assert read_json(out / "bank.json", "noise_bank")["failed"][0]["source"] == str(broken)
    with pytest.raises(InputError, match="exists"):
        build_robot_bank([contact / "tap.wav"], out)
    with pytest.raises(InputError, match="does not exist") as err:
        build_robot_bank([tmp_path / "missing.mp4"], tmp_path / "b2")
    assert err.value.path == str(tmp_path / "missing.mp4")
    with pytest.raises(MediaError, match="no channel 3"):
        build_robot_bank([contact / "tap.wav"], tmp_path / "b3", RobotBankConfig(channel=3))
    assert not (tmp_path / "b3").exists()  # nothing half-written
    # a bank.json that lists a file that is gone, or does not validate
    (out / "tap.wav").unlink()
    with pytest.raises(InputError, match=r"listed in bank\.json"):
        load_folder_bank(out, 48_000)
    (out / "bank.json").write_text('{"format_version": 2}')
    with pytest.raises(SchemaError, match="noise_bank"):
        load_folder_bank(out, 48_000)


def test_the_cli_builds_a_bank(tmp_path: Path, fixtures_dir: Path, capsys):
    out = tmp_path / "robot-bank"
    code = main(
        [
            "build-noise-bank",
            str(fixtures_dir / "noise" / "contact"),
            "-o",
            str(out),
            "--segment-s",
            "0.5",
        ]
    )
    assert code == 0
    assert "clips" in capsys.readouterr().out  # the result, on stdout (-q: errors only)
    doc = read_json(out / "bank.json", "noise_bank")
    assert len(doc["clips"]) == len(list(out.glob("*.wav"))) >= 6
    code = main(["build-noise-bank", str(tmp_path / "none"), "-o", str(tmp_path / "x")])
    assert code == 2 and "does not exist" in capsys.readouterr().err
