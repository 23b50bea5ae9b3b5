"""The clean PCM of a recording: contact mic (left) and environment mic (right).

Contact channel: a noise floor of about -60 dBFS RMS, friction-like band-passed noise bursts
while the camera moves (never inside still intervals, so never near a tap), and each tap as a
sharp transient: its first non-zero sample is exactly the onset sample (about 0.49 x the
amplitude), it peaks at the tap's amplitude within a few samples and rings (damped modes at
0.9, 2.3 and 5.1 kHz, decay time 5 ms: about -35 dB after 20 ms).

Environment channel: quieter broadband noise (about -66 dBFS RMS) plus faint copies of the
friction (x0.12) and of the taps (x0.04, 14 samples later).

Defects (applied in this order): ``clipping`` scales the contact channel so its peak is 1.6
and clips it at full scale; ``dc_offset`` adds +0.1 to the contact channel; ``silent_contact``
zeroes it (digital silence); ``swapped_channels`` swaps left and right.

For ``pcm_s16le`` the signal is quantised to int16 (``round(x * 32768)`` clipped to int16),
and ``audio_clean`` holds ``int16 / 32768`` so that decoded PCM equals it bit for bit.
"""

from __future__ import annotations

import numpy as np
from scipy import signal

from maniwav_data.synth.motion import CameraMotion
from maniwav_data.synth.spec import RecordingSpec

CONTACT_NOISE_RMS = 1e-3  # -60 dBFS
ENVIRONMENT_NOISE_RMS = 5e-4  # -66 dBFS
TAP_DECAY_S = 0.005
_TAP_MODES_HZ = (900.0, 2300.0, 5100.0)
_TAP_MODE_WEIGHTS = (0.5, 0.3, 0.2)
ENV_TAP_GAIN = 0.04
ENV_TAP_DELAY_SAMPLES = 14
DC_OFFSET = 0.1


def tap_waveform(rate_hz: int, amplitude: float) -> np.ndarray:
    """(n,) float64 transient of one tap, peak ``|x| == amplitude``, ``x[0] != 0``."""
    n = int(0.04 * rate_hz)
    k = np.arange(n, dtype=np.float64)
    t = k / rate_hz
    rise = 1.0 - np.exp(-(k + 1) / 1.5)
    decay = np.exp(-t / TAP_DECAY_S)
    modes = sum(
        w * np.cos(2 * np.pi * f * t) for f, w in zip(_TAP_MODES_HZ, _TAP_MODE_WEIGHTS, strict=True)
    )
    x = rise * decay * modes
    return amplitude * x / np.max(np.abs(x))


def synthesize_audio(
    spec: RecordingSpec,
    audio_start_s: float,
    tap_onsets: list[tuple[int, float]],
    motion: CameraMotion,
) -> np.ndarray:
    """The clean PCM fed to the encoder, ``(n_samples, channels)`` float32.

    Args:
        spec: the recording.
        audio_start_s: video-clock time of sample 0.
        tap_onsets: ``(onset sample, amplitude)`` of each tap.
        motion: the camera motion (friction happens only while moving).
    """
    n = spec.n_audio_samples
    rate = spec.audio_rate_hz
    rng = np.random.default_rng([spec.seed, 31])
    contact = rng.normal(0.0, CONTACT_NOISE_RMS, n)
    environment = rng.normal(0.0, ENVIRONMENT_NOISE_RMS, n)

    # Friction: band-passed noise under random bursts, only where the camera moves.
    t = audio_start_s + np.arange(n) / rate
    moving = motion.envelope(t) >= 1.0
    sos = signal.butter(
        2, [250.0, min(3500.0, 0.45 * rate)], btype="bandpass", fs=rate, output="sos"
    )
    carrier = signal.sosfilt(sos, rng.standard_normal(n))
    carrier /= max(float(np.std(carrier)), 1e-12)
    env = np.zeros(n)
    n_bursts = rng.poisson(1.5 * spec.duration_s)
    for _ in range(n_bursts):
        length = int(rng.uniform(0.08, 0.35) * rate)
        start = int(rng.integers(0, max(1, n - length)))
        seg = slice(start, start + length)
        if length < 8 or not moving[seg].all():
            continue
        env[seg] += rng.uniform(0.01, 0.05) * np.hanning(length)
    friction = env * carrier
    contact += friction
    environment += 0.12 * friction

    for onset, amplitude in tap_onsets:
        w = tap_waveform(rate, amplitude)
        m = min(len(w), n - onset)
        contact[onset : onset + m] += w[:m]
        e0 = onset + ENV_TAP_DELAY_SAMPLES
        if e0 < n:
            me = min(len(w), n - e0)
            environment[e0 : e0 + me] += ENV_TAP_GAIN * w[:me]

    if "clipping" in spec.defects:
        contact *= 1.6 / max(float(np.max(np.abs(contact))), 1e-12)
        np.clip(contact, -1.0, 1.0, out=contact)
    if "dc_offset" in spec.defects:
        contact += DC_OFFSET
    if "silent_contact" in spec.defects:
        contact[:] = 0.0
    channels = [contact] if spec.audio_channels == 1 else [contact, environment]
    if "swapped_channels" in spec.defects:
        channels.reverse()
    pcm = np.stack(channels, axis=1)
    if spec.audio_codec == "pcm_s16le":
        return (to_int16(pcm).astype(np.float32) / 32768.0).astype(np.float32)
    return np.clip(pcm, -1.0, 1.0).astype(np.float32)


def to_int16(pcm: np.ndarray) -> np.ndarray:
    """``round(x * 32768)`` clipped to int16 (exact inverse of ``int16 / 32768``)."""
    return np.clip(np.round(np.asarray(pcm, np.float64) * 32768.0), -32768, 32767).astype(np.int16)
