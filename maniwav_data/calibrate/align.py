"""Audio-to-audio alignment: the lag between two recordings or two channels of one.

Several cameras on one demo, or a contact mic and an environment mic, hear the same
events at different times on their own clocks. The lag is found by generalized
cross-correlation with phase transform (GCC-PHAT, Knapp & Carter 1976): the cross
spectrum is whitened so every frequency votes equally, which turns the broad peak of a
plain cross-correlation of coloured sounds (taps, motor hum) into a sharp one. Plain
cross-correlation (``method="xcorr"``) is kept for signals that are mostly one narrow band.

Sub-sample refinement evaluates the band-limited correlation between integer lags directly
from the cross spectrum (an inverse DTFT at fractional lags) and maximises it, so an
integer shift comes back as that integer and a fractional one is interpolated without the
bias of fitting a parabola to a sharp PHAT peak.

Sign: ``lag_samples > 0`` means an event is heard *later* in the target than in the
reference: target sample ``i + lag`` holds reference sample ``i``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import scipy.fft
import scipy.optimize

from maniwav_data import __version__
from maniwav_data.errors import CalibrationError, ConfigError, InputError
from maniwav_data.store.location import parent_and_name
from maniwav_data.store.schema import validate
from maniwav_data.store.workspace import Workspace

ALIGNMENT_FILE = "alignment.json"
FORMAT_VERSION = 1
METHODS = ("gcc-phat", "xcorr")
CHANNEL_NAMES = {"contact": 0, "environment": 1, "env": 1}


@dataclass(frozen=True)
class AlignResult:
    """The lag of ``target`` behind ``reference``.

    Attributes:
        lag_samples: sub-sample lag (reference sample rate); positive: target later.
        lag_int_samples: the integer lag of the correlation peak.
        peak: correlation value at the peak (PHAT: in [0, 1], 1 = identical up to a shift).
        peak_ratio: peak over the highest value farther than ``guard`` samples from it;
            near 1 means the lag is ambiguous (periodic or silent signals).
        method: ``"gcc-phat"`` or ``"xcorr"``.
        sample_rate_hz: the rate the lag is counted in.
    """

    lag_samples: float
    lag_int_samples: int
    peak: float
    peak_ratio: float
    method: str
    sample_rate_hz: int

    @property
    def lag_s(self) -> float:
        return self.lag_samples / self.sample_rate_hz


def _cross_spectrum(
    reference: np.ndarray, target: np.ndarray, method: str
) -> tuple[np.ndarray, int]:
    n = len(reference) + len(target) - 1
    nfft = scipy.fft.next_fast_len(n, real=True)
    ref = scipy.fft.rfft(reference - reference.mean(), nfft)
    tgt = scipy.fft.rfft(target - target.mean(), nfft)
    cross = tgt * np.conj(ref)
    if method == "gcc-phat":
        mag = np.abs(cross)
        # A tiny floor keeps empty bins (digital silence) from dividing by zero without
        # letting them vote: their whitened value stays near 0.
        cross = cross / np.maximum(mag, mag.max() * 1e-12 + 1e-30)
    else:
        norm = np.sqrt(np.sum(reference**2) * np.sum(target**2))
        cross = cross / max(norm, 1e-30)
    return cross, nfft


def _fractional_cc(cross: np.ndarray, nfft: int, lag: float) -> float:
    """The correlation at a fractional lag, from the one-sided cross spectrum."""
    k = np.arange(len(cross))
    w = np.full(len(cross), 2.0)
    w[0] = 1.0
    if nfft % 2 == 0:
        w[-1] = 1.0
    phase = np.exp(2j * np.pi * k * lag / nfft)
    return float(np.sum(w * (cross * phase).real) / nfft)


def gcc_phat(
    reference: np.ndarray,
    target: np.ndarray,
    sample_rate_hz: int,
    max_lag_samples: int | None = None,
    method: str = "gcc-phat",
    guard_samples: int = 8,
    min_lag_samples: int | None = None,
) -> AlignResult:
    """Lag of ``target`` behind ``reference``.

    Args:
        reference, target: ``(n,)`` and ``(m,)`` float signals at ``sample_rate_hz``.
        max_lag_samples: search only ``lag <= max_lag_samples`` and, unless
            ``min_lag_samples`` is given, ``lag >= -max_lag_samples`` (default: every
            lag where the signals overlap).
        min_lag_samples: the smallest lag to search, for a one-sided search.
        method: ``"gcc-phat"`` (whitened) or ``"xcorr"`` (plain, normalised).
        guard_samples: half-width around the peak excluded when finding the runner-up.

    Raises:
        ConfigError: on an unknown method or empty signal.
        CalibrationError: when a signal is silent, so no lag can be told.
    """
    if method not in METHODS:
        raise ConfigError(f"unknown alignment method {method!r}; use one of {', '.join(METHODS)}")
    ref = np.asarray(reference, np.float64).ravel()
    tgt = np.asarray(target, np.float64).ravel()
    if len(ref) < 2 or len(tgt) < 2:
        raise ConfigError("alignment needs at least two samples in each signal")
    if not np.any(ref - ref.mean()) or not np.any(tgt - tgt.mean()):
        raise CalibrationError("a signal to align is silent; there is nothing to correlate")
    cross, nfft = _cross_spectrum(ref, tgt, method)
    cc = scipy.fft.irfft(cross, nfft)
    # cc[k] for k >= 0 is lag +k; negative lags wrap to the end.
    max_pos = len(tgt) - 1
    max_neg = len(ref) - 1
    if max_lag_samples is not None:
        max_pos = min(max_pos, max_lag_samples)
        max_neg = min(max_neg, max_lag_samples)
    lo_lag = -max_neg if min_lag_samples is None else max(-max_neg, min_lag_samples)
    lags = np.arange(lo_lag, max_pos + 1)
    if len(lags) == 0:
        raise ConfigError("the lag range to search is empty")
    values = cc[lags % nfft]
    i = int(np.argmax(values))
    lag_int = int(lags[i])
    peak = float(values[i])
    far = np.abs(lags - lag_int) > guard_samples
    runner_up = float(values[far].max()) if np.any(far) else 0.0
    peak_ratio = peak / runner_up if runner_up > 0 else float("inf")
    res = scipy.optimize.minimize_scalar(
        lambda x: -_fractional_cc(cross, nfft, x),
        bounds=(lag_int - 1.0, lag_int + 1.0),
        method="bounded",
        options={"xatol": 1e-4},
    )
    lag = float(res.x) if -res.fun >= peak else float(lag_int)
    return AlignResult(
        lag_samples=lag,
        lag_int_samples=lag_int,
        peak=peak,
        peak_ratio=float(peak_ratio),
        method=method,
        sample_rate_hz=int(sample_rate_hz),
    )


@dataclass(frozen=True)
class ChannelRef:
    """One audio channel of a workspace recording: ``REC`` or ``REC:CHANNEL``."""

    recording_id: str
    channel: int

    @classmethod
    def parse(cls, text: str, default_channel: int = 0) -> ChannelRef:
        """``"rec"``, ``"rec:1"`` or ``"rec:environment"``.

        Raises:
            ConfigError: on an unknown channel name.
        """
        rec, sep, chan = text.rpartition(":")
        if not sep:
            return cls(text, default_channel)
        if chan.isdigit():
            return cls(rec, int(chan))
        if chan.lower() in CHANNEL_NAMES:
            return cls(rec, CHANNEL_NAMES[chan.lower()])
        return cls(text, default_channel)  # a colon inside the id itself


@dataclass(frozen=True)
class RecordingAlignment:
    """The lag between two workspace channels and what it means on their video clocks.

    Attributes:
        result: the raw lag (in samples of the reference).
        clock_offset_s: target video-clock time minus reference video-clock time of the
            same sound: ``lag_s + target.audio_start_s - reference.audio_start_s``; for two
            audio files (``files``), time from the target's first sample minus time from the
            reference's, which is ``lag_s``.
    """

    reference: ChannelRef
    target: ChannelRef
    result: AlignResult
    clock_offset_s: float
    reference_start_s: float
    duration_s: float
    files: bool = False  # reference/target name audio files (recording_id is the path)

    def _source(self, ref: ChannelRef) -> dict[str, Any]:
        key = "path" if self.files else "recording_id"
        return {key: ref.recording_id, "channel": ref.channel}

    def to_json(self) -> dict[str, Any]:
        return {
            "format_version": FORMAT_VERSION,
            "kind": "maniwav-alignment",
            "tool": {"name": "maniwav-data", "version": __version__},
            "method": self.result.method,
            "reference": self._source(self.reference),
            "target": self._source(self.target),
            "sample_rate_hz": self.result.sample_rate_hz,
            "lag_samples": self.result.lag_samples,
            "lag_int_samples": self.result.lag_int_samples,
            "lag_s": self.result.lag_s,
            "clock_offset_s": self.clock_offset_s,
            "peak": self.result.peak,
            "peak_ratio": self.result.peak_ratio if np.isfinite(self.result.peak_ratio) else None,
            "window": {"reference_start_s": self.reference_start_s, "duration_s": self.duration_s},
        }


def _channel(ws: Workspace, ref: ChannelRef) -> tuple[int, int, float]:
    rec = ws.recording(ref.recording_id)
    if not 0 <= ref.channel < rec.channels:
        raise ConfigError(
            f"recording {ref.recording_id} has {rec.channels} audio channel(s); "
            f"channel {ref.channel} does not exist"
        )
    return rec.sample_rate_hz, rec.n_samples, rec.audio_start_s


@dataclass(frozen=True)
class AlignOptions:
    """How :func:`align_recordings` and :func:`align_files` search: the reference window
    (``start_s`` .. ``start_s + duration_s`` from its first sample), the lags searched
    (``max_lag_s`` either way), the correlation ``method`` and the clearness required of
    its peak (``min_peak_ratio``)."""

    start_s: float = 0.0
    duration_s: float = 60.0
    max_lag_s: float = 5.0
    method: str = "gcc-phat"
    min_peak_ratio: float = 1.2


def _windowed_lag(
    read_ref: Callable[[int, int], np.ndarray],
    read_tgt: Callable[[int, int], np.ndarray],
    rates: tuple[int, int, int],
    options: AlignOptions,
    names: tuple[str, str],
    where: str | Path | None,
) -> tuple[AlignResult, int, int]:
    """The lag of a window of the reference in the target (see :func:`align_recordings`).

    Args:
        read_ref, read_tgt: ``(start, stop) -> (n,)`` samples, zero outside the signal.
        rates: ``(reference rate, reference length, target rate)``.

    Returns:
        ``(result at the reference rate, window start, window stop)``.
    """
    rate, n_ref, t_rate = rates
    method, min_peak_ratio = options.method, options.min_peak_ratio
    lo = max(0, round(options.start_s * rate))
    hi = min(n_ref, lo + round(options.duration_s * rate))
    if hi - lo < 2:
        raise ConfigError(f"the reference window starting at {options.start_s} s is empty")
    max_lag = round(options.max_lag_s * rate)
    ref_sig = np.asarray(read_ref(lo, hi), np.float64)
    t_lo = round((lo - max_lag) * t_rate / rate)
    t_hi = round((hi + max_lag) * t_rate / rate)
    tgt_sig = np.asarray(read_tgt(t_lo, t_hi), np.float64)
    if t_rate != rate:
        import soxr

        tgt_sig = soxr.resample(tgt_sig, t_rate, rate, quality="VHQ")
    # The target window starts max_lag samples before the reference window, so a lag of
    # 0 between the signals is a lag of max_lag between the windows.
    result = gcc_phat(
        ref_sig, tgt_sig, rate, max_lag_samples=2 * max_lag, min_lag_samples=0, method=method
    )
    shifted = AlignResult(
        lag_samples=result.lag_samples - max_lag,
        lag_int_samples=result.lag_int_samples - max_lag,
        peak=result.peak,
        peak_ratio=result.peak_ratio,
        method=result.method,
        sample_rate_hz=rate,
    )
    if shifted.peak_ratio < min_peak_ratio:
        raise CalibrationError(
            f"no clear correlation peak between {names[0]} and {names[1]} (peak ratio "
            f"{shifted.peak_ratio:.2f} < {min_peak_ratio}); choose a window with distinct sounds",
            where,
        )
    return shifted, lo, hi


def align_recordings(
    workspace: str | Path | Workspace,
    reference: ChannelRef,
    target: ChannelRef,
    options: AlignOptions | None = None,
) -> RecordingAlignment:
    """Align a channel of one recording to a channel of another (or the same) recording.

    A window of the reference (``options.start_s`` .. ``+ options.duration_s`` seconds from
    its first sample) is searched for in the target within ``options.max_lag_s``. The target is
    resampled to the reference rate when they differ. ``workspace`` is a folder, a URL or
    an opened :class:`Workspace`.

    Raises:
        WorkspaceError: when a recording does not exist.
        CalibrationError: when the correlation peak is not clearly above the rest
            (``peak_ratio < options.min_peak_ratio``): the lag would be a guess.
    """
    ws = Workspace.of(workspace)
    rate, n_ref, ref_audio_start = _channel(ws, reference)
    t_rate, _n_tgt, tgt_audio_start = _channel(ws, target)
    shifted, lo, hi = _windowed_lag(
        lambda a, b: ws.read_audio(reference.recording_id, a, b)[:, reference.channel],
        lambda a, b: ws.read_audio(target.recording_id, a, b)[:, target.channel],
        (rate, n_ref, t_rate),
        options or AlignOptions(),
        (
            f"{reference.recording_id}:{reference.channel}",
            f"{target.recording_id}:{target.channel}",
        ),
        ws.root,
    )
    clock = shifted.lag_s + tgt_audio_start - ref_audio_start
    return RecordingAlignment(
        reference=reference,
        target=target,
        result=shifted,
        clock_offset_s=clock,
        reference_start_s=lo / rate,
        duration_s=(hi - lo) / rate,
    )


def read_audio_file(path: str | Path) -> tuple[np.ndarray, int]:
    """``((n, channels) float64, sample rate)`` of an audio file: anything soundfile reads
    (WAV, FLAC, OGG, ...) or, failing that, the first audio stream PyAV decodes (M4A, MP3,
    an MP4's sound).

    Raises:
        InputError: when neither can read it.
    """
    import soundfile as sf

    try:
        x, rate = sf.read(str(path), dtype="float64", always_2d=True)
        return np.asarray(x), int(rate)
    except (sf.LibsndfileError, RuntimeError, TypeError):
        pass
    import av

    from maniwav_data.media.probe import open_media  # read-only, and a bad tag is not a bad file

    try:
        with open_media(path) as container:
            if not container.streams.audio:
                raise InputError("no audio stream", path)
            stream = container.streams.audio[0]
            resampler = av.AudioResampler(format="fltp")
            parts = [
                f.to_ndarray()
                for frame in container.decode(stream)
                for f in resampler.resample(frame)
            ]
            rate = int(stream.rate or 0)
    except av.FFmpegError as err:
        raise InputError(f"cannot read audio: {err}", path) from err
    if not parts or rate <= 0:
        raise InputError("no audio samples", path)
    return np.concatenate(parts, axis=1).T.astype(np.float64), rate


def parse_file_ref(text: str) -> ChannelRef | None:
    """``"a.wav"`` or ``"a.wav:1"`` / ``"a.wav:environment"`` naming an existing file, as a
    :class:`ChannelRef` whose ``recording_id`` is the path; None when it names no file."""
    if Path(text).is_file():
        return ChannelRef(text, 0)
    ref = ChannelRef.parse(text)
    return ref if ref.recording_id != text and Path(ref.recording_id).is_file() else None


def align_files(
    reference: ChannelRef, target: ChannelRef, options: AlignOptions | None = None
) -> RecordingAlignment:
    """Align a channel of one audio file to a channel of another (an external recorder to
    a camera's sound, say); ``recording_id`` of each reference is the file's path. As
    :func:`align_recordings`, at the reference's rate, the target resampled to it.

    Raises:
        InputError: when a file cannot be read.
        ConfigError: when a channel does not exist.
        CalibrationError: when the correlation peak is not clear.
    """
    signals = []
    for ref in (reference, target):
        x, rate = read_audio_file(ref.recording_id)
        if not 0 <= ref.channel < x.shape[1]:
            raise ConfigError(
                f"{ref.recording_id} has {x.shape[1]} audio channel(s); "
                f"channel {ref.channel} does not exist"
            )
        signals.append((x[:, ref.channel], rate))
    (ref_x, rate), (tgt_x, t_rate) = signals

    def window(x: np.ndarray) -> Callable[[int, int], np.ndarray]:
        def read(a: int, b: int) -> np.ndarray:
            out = np.zeros(max(0, b - a))
            lo, hi = max(0, a), min(len(x), b)
            if hi > lo:
                out[lo - a : hi - a] = x[lo:hi]
            return out

        return read

    shifted, lo, hi = _windowed_lag(
        window(ref_x),
        window(tgt_x),
        (rate, len(ref_x), t_rate),
        options or AlignOptions(),
        (
            f"{reference.recording_id}:{reference.channel}",
            f"{target.recording_id}:{target.channel}",
        ),
        reference.recording_id,
    )
    return RecordingAlignment(
        reference=reference,
        target=target,
        result=shifted,
        clock_offset_s=shifted.lag_s,
        reference_start_s=lo / rate,
        duration_s=(hi - lo) / rate,
        files=True,
    )


def write_alignment(path: str | Path, alignment: RecordingAlignment) -> Path | str:
    """Validate and atomically write ``alignment.json`` (a path or URL)."""
    doc = alignment.to_json()
    validate(doc, "alignment", path)
    folder, name = parent_and_name(path)
    folder.write_json(name, doc)
    return folder.child(name)
