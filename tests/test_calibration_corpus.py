"""Acceptance corpus for latency calibration: real claps, knocks, snaps and taps.

Every file of ``../shared/fixtures/impulses/`` and the tap recordings of
``../shared/fixtures/noise/contact/`` is placed at known samples in real ambient audio (the
GoPro fixtures' own sound) or in generated motor noise, at envelope SNRs of 20, 30 and
40 dB, with the real friction and rubbing recordings between them; each recording is
AAC-encoded into a 59.94 fps MP4 whose finger touches the mic at every event, with an
audio-video offset drawn from [-0.4, 0.4] s. The truth of an event's onset is defined on
the clean file (:func:`maniwav_data.synth.impulses.true_onset`). One more recording has
its three claps on the environment channel only (a clap in front of the camera), and
friction on the contact channel: ``--channel auto`` must take the environment channel.

Six recordings of 10 events and one of 3 (about 75 s of video in all) are generated once
per session.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import av
import numpy as np
import pytest

from maniwav_data import Workspace, ingest
from maniwav_data.calibrate.latency import CalibrationConfig
from maniwav_data.calibrate.run import RecordingCalibration, calibrate_recording
from maniwav_data.synth import RecordingSpec, Tap
from maniwav_data.synth.impulses import (
    event_excerpt,
    load_mono,
    motor_noise,
    place,
    sustained_excerpt,
)
from maniwav_data.synth.recording import write_recording_with_audio

RATE = 48000
HALF_FRAME_S = 0.5 * 1001 / 60000  # 8.3 ms at 59.94 fps
SNRS_DB = (20, 30, 40)
AMBIENTS = ("gopro", "motor")
BED_DBFS = -50.0  # median 2 ms envelope of the background
MATCH_S = 0.01  # a detected onset this close to a placed one finds it


@dataclass(frozen=True)
class Case:
    """One generated recording and what was placed in it (samples of its decoded audio)."""

    name: str
    latency_s: float
    channel: int  # the channel the events are on
    events: tuple[tuple[str, int], ...]  # (sound, true onset sample)
    sustained: tuple[tuple[str, int, int], ...]  # (sound, first, last sample)
    bed_events: tuple[int, ...]  # onsets the detector finds in the background alone


def _gopro_ambient(gopro_dir: Path) -> np.ndarray:
    """``(2, n)``: the two GoPro fixtures' stereo sound, one after the other."""
    parts = []
    for name in ("hero7.mp4", "max-heromode.mp4"):
        with av.open(str(gopro_dir / name)) as c:
            stream = c.streams.audio[0]
            assert stream.rate == RATE
            x = np.concatenate([f.to_ndarray() for f in c.decode(stream)], axis=1)
        # skip the encoder's leading silence (digital zeros) so the bed is ambient throughout
        first = int(np.argmax(np.abs(x[0]) > 0)) + RATE // 20
        parts.append(x[:, first:].astype(np.float64))
    return np.concatenate(parts, axis=1)


def _normalised(bed: np.ndarray) -> np.ndarray:
    hop = RATE // 500
    n = len(bed) // hop
    env = np.sqrt(np.mean(bed[: n * hop].reshape(n, hop) ** 2, axis=1))
    return bed * 10 ** (BED_DBFS / 20) / float(np.median(env))


def _bed(kind: str, ambient: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    if kind == "motor":
        return _normalised(motor_noise(rng, n, RATE))
    start = int(rng.integers(0, ambient.shape[1] - n))
    return _normalised(ambient[int(rng.integers(0, 2)), start : start + n])


def _onsets_in(bed: np.ndarray) -> tuple[int, ...]:
    from maniwav_data.calibrate.latency import detect_taps

    return tuple(t.sample for t in detect_taps(bed, RATE))


@pytest.fixture(scope="module")
def corpus(
    tmp_path_factory: pytest.TempPathFactory, fixtures_dir: Path
) -> list[tuple[Case, RecordingCalibration]]:
    return build_corpus(tmp_path_factory.mktemp("corpus"), fixtures_dir)


def build_corpus(
    root: Path, fixtures_dir: Path, seed: int = 12
) -> list[tuple[Case, RecordingCalibration]]:
    """Write, ingest and calibrate the corpus under ``root``."""
    rng = np.random.default_rng(seed)
    impulses = sorted((fixtures_dir / "impulses").glob("*.wav"))
    contact = sorted((fixtures_dir / "noise" / "contact").glob("*.wav"))
    taps = [p for p in contact if "tap" in p.name]
    rubs = [p for p in contact if "tap" not in p.name]  # friction*, *_rub_*
    assert len(impulses) == 6 and len(taps) == 3 and len(rubs) == 3
    clips = {p.stem: event_excerpt(load_mono(p, RATE), RATE) for p in impulses + taps}
    rub_clips = {p.stem: sustained_excerpt(load_mono(p, RATE), RATE, 0.5) for p in rubs}
    ambient = _gopro_ambient(fixtures_dir / "gopro")
    latencies = rng.permutation(np.linspace(-0.395, 0.395, len(SNRS_DB) * len(AMBIENTS)))
    plans = []
    for i, (kind, snr) in enumerate((k, s) for k in AMBIENTS for s in SNRS_DB):
        # every sound once, and a hand clap twice: 10 events
        names = [*rng.permutation(sorted(clips)), "HandClap-Med"]
        plans.append((f"{kind}{snr}", kind, snr, float(latencies[i]), names, 0))
    plans.append(
        ("env-claps", "gopro", 30, 0.12, ["HandClap-Med", "Fingersnap-Med", "Clave-Med"], 1)
    )
    cases = []
    for name, kind, snr, latency, names, channel in plans:
        # people tap at irregular intervals (at regular ones, the previous tap's retracting
        # finger can stop exactly where this one's contact would be: an ambiguity)
        contacts = 1.0 + np.concatenate([[0.0], np.cumsum(rng.uniform(0.95, 1.3, len(names) - 1))])
        spec = RecordingSpec(
            duration_s=float(contacts[-1]) + 1.4,
            audio_latency_s=latency,
            taps=tuple(Tap(float(c)) for c in contacts),
            seed=int(rng.integers(1 << 30)),
        )
        held: dict[str, Case] = {}

        def make_audio(onsets: tuple[int, ...], spec=spec, names=names, snr=snr, kind=kind,
                       channel=channel, name=name, latency=latency, held=held) -> np.ndarray:  # fmt: skip
            n = spec.n_audio_samples
            beds = [_bed(kind, ambient, n, rng), _bed("gopro", ambient, n, rng)]
            placed = [(o - clips[s][1], clips[s][0]) for o, s in zip(onsets, names, strict=True)]
            rubs_at = [
                (onsets[k] + int(0.3 * RATE), rub_clips[r])
                for k, r in zip((1, 4, 7), sorted(rub_clips), strict=False)
                if k < len(onsets)
            ]
            if channel == 0:
                events, scaled = place(beds[0], placed + rubs_at, RATE, snr)
                # the environment mic hears the events 26 dB lower
                env = (
                    beds[1]
                    + sum(
                        _shifted(c, start, n)
                        for (start, _), c in zip(placed, scaled[: len(placed)], strict=True)
                    )
                    * 0.05
                )
                pcm = np.stack([events, env], axis=1)
            else:  # claps heard by the environment mic only; rubbing on the contact mic
                rubs_at = [
                    (o + int(0.3 * RATE), c)
                    for o, c in zip(onsets, rub_clips.values(), strict=True)
                ]
                contact_ch, _ = place(beds[0], rubs_at, RATE, snr)
                env, _ = place(beds[1], placed, RATE, snr)
                pcm = np.stack([contact_ch, env], axis=1)
            held["case"] = Case(
                name,
                latency,
                channel,
                tuple((s, o) for o, s in zip(onsets, names, strict=True)),
                tuple(
                    (r, start, start + len(c))
                    for (start, c), r in zip(rubs_at, sorted(rub_clips), strict=False)
                ),
                _onsets_in(beds[channel]),
            )
            return pcm

        write_recording_with_audio(root / "src" / f"{name}.mp4", spec, make_audio)
        cases.append(held["case"])
    summary = ingest([root / "src"], root / "ws", workers=1)
    assert not summary.failed
    out = []
    ws = Workspace.open(root / "ws")
    for case in cases:
        rid = next(r for r in summary.ingested if r.endswith(case.name))
        out.append((case, calibrate_recording(ws, rid, CalibrationConfig())))
    return out


def _shifted(clip: np.ndarray, start: int, n: int) -> np.ndarray:
    out = np.zeros(n)
    m = min(len(clip), n - start)
    out[start : start + m] = clip[:m]
    return out


def _matches(case: Case, result: RecordingCalibration) -> tuple[list[float | None], int]:
    """Per placed event its onset error (s) or None when missed; false events in rubbing."""
    found = np.array([p.tap.sample for p in result.pairs], np.int64)
    errors: list[float | None] = []
    for _sound, onset in case.events:
        d = found - onset
        j = int(np.argmin(np.abs(d))) if len(d) else -1
        errors.append(float(d[j]) / RATE if j >= 0 and abs(d[j]) <= MATCH_S * RATE else None)
    bed = np.array(case.bed_events, np.int64)
    false = 0
    for _sound, lo, hi in case.sustained:
        for s in found[(found >= lo) & (found < hi)]:
            if not (len(bed) and np.min(np.abs(bed - s)) <= MATCH_S * RATE):
                false += 1  # not a sound of the background itself
    return errors, false


def test_real_impulses_are_found_timed_and_calibrated_in_real_noise(corpus):
    all_errors: list[float | None] = []
    lines = []
    for case, result in corpus:
        errors, false = _matches(case, result)
        all_errors += errors
        assert false == 0, (case.name, "an event inside friction or rubbing")
        assert result.error is None, (case.name, result.error)
        assert result.estimate is not None
        cal = result.estimate.offset_s - case.latency_s
        lines.append(f"{case.name}: offset error {1e3 * cal:+.2f} ms")
        assert abs(cal) < HALF_FRAME_S, lines[-1]
        assert abs(cal) <= 0.002, lines[-1]  # the goal: within 2 ms of the truth
        assert result.channel == case.channel, (case.name, result.channel_note)
    found = [e for e in all_errors if e is not None]
    recall = len(found) / len(all_errors)
    median_ms = 1e3 * float(np.median(np.abs(found)))
    assert recall >= 0.95, (recall, lines)
    assert median_ms <= 0.5, (median_ms, lines)


def test_auto_channel_takes_the_environment_mic_when_the_claps_are_there(corpus):
    case, result = next((c, r) for c, r in corpus if c.channel == 1)
    assert result.channel == 1 and result.channel_note.startswith("auto: environment")
    assert result.estimate is not None and result.estimate.n_used == len(case.events) == 3
