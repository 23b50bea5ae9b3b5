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

Nothing is decoded whole: the signals are read by windows (:mod:`.streams`), and a search
too long for one FFT finds the lag on the onsets of the envelopes first, then at the full
rate near it (:func:`align_files`), so memory does not grow with the files.

Sign: ``lag_samples > 0`` means an event is heard *later* in the target than in the
reference: target sample ``i + lag`` holds reference sample ``i``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import scipy.fft
import scipy.optimize

from maniwav_data.config.calibrate import METHODS, AlignConfig
from maniwav_data.errors import CalibrationError, ConfigError, InputError
from maniwav_data.store.location import Location, parent_and_name
from maniwav_data.store.schema import validate
from maniwav_data.store.workspace import Workspace
from maniwav_data.version import tool_record

from .streams import AudioStream, WorkspaceStream, envelope, open_file_stream

ALIGNMENT_FILE = "alignment.json"
FORMAT_VERSION = 1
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


# Signals longer than this together are correlated in float32 (complex64 spectra: half
# the memory; the lag is still found to the sample, the sub-sample part to about 1e-3);
# shorter ones, every short clip, in float64.
FLOAT64_MAX_SAMPLES = 1 << 21


def _centred(
    x: np.ndarray, dtype: type[np.floating], energy: bool, overwrite: bool
) -> tuple[np.ndarray, float]:
    """``(x - mean as dtype, sum of x**2 if energy else 0)``, in ``x`` itself when it may be
    overwritten and already is ``dtype``; refuses a silent signal."""
    y = x.ravel() if overwrite and x.dtype == dtype else np.array(x, dtype).ravel()
    energy_sum = float(np.sum(y.astype(np.float64, copy=False) ** 2)) if energy else 0.0
    y -= y.mean()
    if not np.any(y):
        raise CalibrationError("a signal to align is silent; there is nothing to correlate")
    return y, energy_sum


def _cross_spectrum(
    reference: np.ndarray, target: np.ndarray, method: str, overwrite: bool = False
) -> tuple[np.ndarray, int]:
    """The (whitened or normalised) one-sided cross spectrum of two signals. Each is made
    float64 and transformed only when needed and the product is formed in place, so a
    search holds about two spectra at once."""
    n = reference.size + target.size - 1
    nfft = scipy.fft.next_fast_len(n, real=True)
    dtype = np.float64 if n < FLOAT64_MAX_SAMPLES else np.float32
    ref, ref_energy = _centred(reference, dtype, method != "gcc-phat", overwrite)
    spec_ref = scipy.fft.rfft(ref, nfft)
    del ref
    tgt, tgt_energy = _centred(target, dtype, method != "gcc-phat", overwrite)
    cross = scipy.fft.rfft(tgt, nfft)
    del tgt
    np.conjugate(spec_ref, out=spec_ref)
    cross *= spec_ref
    del spec_ref
    if method == "gcc-phat":
        mag = np.abs(cross)
        # A tiny floor keeps empty bins (digital silence) from dividing by zero without
        # letting them vote: their whitened value stays near 0.
        np.maximum(mag, mag.max() * 1e-12 + 1e-30, out=mag)
        cross /= mag
    else:
        cross /= max(float(np.sqrt(ref_energy * tgt_energy)), 1e-30)
    return cross, nfft


_FRACTIONAL_BLOCK = 1 << 18


def _fractional_cc(weighted: np.ndarray, nfft: int, lag: float) -> float:
    """The correlation at a fractional lag, from the one-sided cross spectrum with its
    bins weighted (2, or 1 for DC and Nyquist); summed in blocks to bound memory."""
    total = 0.0
    for k0 in range(0, len(weighted), _FRACTIONAL_BLOCK):
        k = np.arange(k0, min(len(weighted), k0 + _FRACTIONAL_BLOCK))
        phase = np.exp(2j * np.pi * k * lag / nfft)
        phase *= weighted[k0 : k0 + len(k)]
        total += float(np.sum(phase.real))
    return total / nfft


def gcc_phat(
    reference: np.ndarray,
    target: np.ndarray,
    sample_rate_hz: int,
    max_lag_samples: int | None = None,
    method: str = "gcc-phat",
    guard_samples: int = 8,
    min_lag_samples: int | None = None,
    overwrite: bool = False,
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
        overwrite: the signals may be overwritten (their mean is removed in place when
            they already have the dtype the search uses), saving a copy of each.

    Raises:
        ConfigError: on an unknown method or empty signal.
        CalibrationError: when a signal is silent, so no lag can be told.
    """
    if method not in METHODS:
        raise ConfigError(f"unknown alignment method {method!r}; use one of {', '.join(METHODS)}")
    reference, target = np.asarray(reference), np.asarray(target)
    if reference.size < 2 or target.size < 2:
        raise ConfigError("alignment needs at least two samples in each signal")
    n_ref, n_tgt = reference.size, target.size
    cross, nfft = _cross_spectrum(reference, target, method, overwrite)
    # cc[k] for k >= 0 is lag +k; negative lags wrap to the end.
    max_pos = n_tgt - 1
    max_neg = n_ref - 1
    if max_lag_samples is not None:
        max_pos = min(max_pos, max_lag_samples)
        max_neg = min(max_neg, max_lag_samples)
    lo_lag = -max_neg if min_lag_samples is None else max(-max_neg, min_lag_samples)
    lags = np.arange(lo_lag, max_pos + 1)
    if len(lags) == 0:
        raise ConfigError("the lag range to search is empty")
    values = scipy.fft.irfft(cross, nfft)[lags % nfft]
    i = int(np.argmax(values))
    lag_int = int(lags[i])
    peak = float(values[i])
    far = np.abs(lags - lag_int) > guard_samples
    runner_up = float(values[far].max()) if np.any(far) else 0.0
    peak_ratio = peak / runner_up if runner_up > 0 else float("inf")
    del values, far, lags
    cross[1:] *= 2.0  # the weights of the one-sided sum (exact: a power of two)
    if nfft % 2 == 0:
        cross[-1] *= 0.5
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
    search: str = "direct"  # "direct", or "coarse+fine" (envelopes first)
    warnings: tuple[str, ...] = ()  # what was read despite a problem (a truncated file)

    def _source(self, ref: ChannelRef) -> dict[str, Any]:
        key = "path" if self.files else "recording_id"
        return {key: ref.recording_id, "channel": ref.channel}

    def to_json(self) -> dict[str, Any]:
        return {
            "format_version": FORMAT_VERSION,
            "kind": "maniwav-alignment",
            "tool": tool_record(),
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
            "search": self.search,
            "warnings": list(self.warnings),
        }


# The search at the full rate correlates the reference window with the target range in
# one FFT while both together hold at most this many samples (60 s against 70 s at
# 48 kHz: the defaults). Longer searches first find the lag on envelopes.
DIRECT_MAX_SAMPLES = 1 << 23
# The coarse pass: envelopes at up to ENVELOPE_MAX_HZ, as coarse as needed to keep the
# target's envelope within COARSE_MAX_SAMPLES (2 h at 291 Hz: 3.4 ms steps).
ENVELOPE_MAX_HZ = 1000.0
COARSE_MAX_SAMPLES = 1 << 21
# The fine pass after it: at most this much of the reference window (its busiest part:
# 21.8 s at 48 kHz) within FINE_MARGIN_S (or four envelope steps) of the coarse lag.
FINE_REF_MAX_SAMPLES = 1 << 20
FINE_MARGIN_S = 0.02
EDGE_GUARD_SAMPLES = 8
# a peak less than this many times the runner-up is also checked against chance (the
# window played backwards); a clearer one is not (one more search saved)
CONFIRM_RATIO = 2.0
MIN_SAMPLES = 64  # fewer in a file is no signal to align
# a lag is only believed where the reference window, moved by it, overlaps this much of
# the target (or all of the window, when shorter): a peak found against the zeros beyond
# a file's end is no lag
MIN_OVERLAP_S = 0.1


@dataclass(frozen=True)
class _Window:
    """Reference samples ``[lo, hi)`` searched at lags ``center - half .. center + half``."""

    lo: int
    hi: int
    center: int
    half: int


def _refuse_constant(x: np.ndarray, stream: AudioStream) -> None:
    if len(x) == 0 or x.min() == x.max():
        raise CalibrationError(
            f"channel {stream.name.rsplit(':', 1)[-1]} is silent (constant) where the search "
            "reads it; there is nothing to correlate",
            stream.where,
        )


def _full_rate_lag(
    ref: AudioStream, tgt: AudioStream, win: _Window, method: str, backwards: bool = False
) -> AlignResult:
    """GCC-PHAT of ``ref[lo:hi]`` (played backwards if asked) against the target around
    ``center`` at the reference rate (the target resampled with soxr when its rate differs)."""
    rate, t_rate = ref.rate_hz, tgt.rate_hz
    ref_sig = ref.read(win.lo, win.hi)
    if backwards:
        ref_sig = np.ascontiguousarray(ref_sig[::-1])
    _refuse_constant(ref_sig, ref)
    start = win.lo + win.center - win.half
    t_lo = round(start * t_rate / rate)
    t_hi = round((win.hi + win.center + win.half) * t_rate / rate)
    tgt_sig: np.ndarray = tgt.read(t_lo, t_hi)
    _refuse_constant(tgt_sig, tgt)
    if t_rate != rate:
        import soxr

        tgt_sig = soxr.resample(tgt_sig.astype(np.float64), t_rate, rate, quality="VHQ")
    # The target window starts `half - center` samples before the reference window's
    # place, so a lag of L between the signals is a lag of L + half - center between them.
    result = gcc_phat(
        ref_sig,
        tgt_sig,
        rate,
        max_lag_samples=2 * win.half,
        min_lag_samples=0,
        method=method,
        overwrite=True,
    )
    offset = win.center - win.half
    return AlignResult(
        lag_samples=result.lag_samples + offset,
        lag_int_samples=result.lag_int_samples + offset,
        peak=result.peak,
        peak_ratio=result.peak_ratio,
        method=result.method,
        sample_rate_hz=rate,
    )


def _onsets(env: np.ndarray) -> np.ndarray:
    """Rises of an envelope (``(n,)`` float64): where sounds start, which line up sharper
    than the envelopes themselves (a tap's envelope decays for tens of milliseconds)."""
    out = np.zeros(len(env))
    if len(env) > 1:
        out[1:] = np.maximum(np.diff(env.astype(np.float64)), 0.0)
    return out


def _ncc(ref: np.ndarray, tgt: np.ndarray) -> np.ndarray:
    """Normalised cross-correlation (Pearson's r) of ``ref`` (``(n,)``) with each
    ``tgt[k : k + n]``, ``k = 0 .. len(tgt) - n``: ``(len(tgt) - n + 1,)`` float32, by
    blocks of lags (overlap-save), so memory is a few times ``n`` plus the output."""
    n = len(ref)
    r = ref - ref.mean()
    r_norm = float(np.sqrt(np.dot(r, r)))
    n_lags = len(tgt) - n + 1
    out = np.zeros(max(0, n_lags), np.float32)
    if n_lags <= 0 or r_norm == 0.0:
        return out
    block = max(1 << 18, n)
    nfft = scipy.fft.next_fast_len(block + n - 1, real=True)
    spec_r = np.conj(scipy.fft.rfft(r, nfft))
    for k0 in range(0, n_lags, block):
        k1 = min(n_lags, k0 + block)
        seg = tgt[k0 : k1 + n - 1].astype(np.float64)
        corr = scipy.fft.irfft(scipy.fft.rfft(seg, nfft) * spec_r, nfft)[: k1 - k0]
        c1 = np.concatenate(([0.0], np.cumsum(seg)))
        c2 = np.concatenate(([0.0], np.cumsum(seg * seg)))
        s1 = c1[n : n + k1 - k0] - c1[: k1 - k0]
        s2 = c2[n : n + k1 - k0] - c2[: k1 - k0]
        var = np.maximum(s2 - s1 * s1 / n, 0.0)
        t_norm = np.sqrt(var)
        ok = t_norm > 1e-12 * max(float(np.sqrt(s2.max(initial=0.0))), 1e-30)
        out[k0:k1] = np.where(ok, corr / np.maximum(t_norm, 1e-300) / r_norm, 0.0)
    return out


def _peak_and_runner_up(values: np.ndarray, guard: int) -> tuple[int, float, float]:
    """``(index of the maximum, it, the highest local maximum farther than guard)``."""
    i = int(np.argmax(values))
    peak = float(values[i])
    v = values.astype(np.float64)
    local = np.ones(len(v), bool)
    local[1:] &= v[1:] >= v[:-1]
    local[:-1] &= v[:-1] >= v[1:]
    local[max(0, i - guard) : i + guard + 1] = False
    runner_up = float(v[local].max()) if local.any() else 0.0
    return i, peak, runner_up


def _coarse_lag(
    ref: AudioStream,
    tgt: AudioStream,
    lo: int,
    hi: int,
    lags: tuple[int, int],
    min_ratio: float,
) -> tuple[int, float, float, np.ndarray]:
    """The lag (reference samples) from the onsets of the envelopes, searched over
    ``lags = (smallest, largest)``.

    Returns:
        ``(lag, peak ratio, envelope rate, the reference window's onsets)``.
    """
    rate, t_rate = ref.rate_hz, tgt.rate_hz
    span_s = (hi - lo + lags[1] - lags[0]) / rate
    env_hz = min(ENVELOPE_MAX_HZ, COARSE_MAX_SAMPLES / span_s, rate / 4, t_rate / 4)
    ref_on = _onsets(envelope(ref, lo, hi, env_hz))
    t0 = int(np.floor((lo + lags[0]) * t_rate / rate))
    t1 = int(np.ceil((hi + lags[1]) * t_rate / rate)) + 1
    tgt_on = _onsets(envelope(tgt, t0, t1, env_hz)).astype(np.float32)
    cc = _ncc(ref_on, tgt_on)
    if len(cc) == 0 or not np.any(cc):
        raise CalibrationError(
            f"no sound starts in the reference window of {ref.name} or in the range of "
            f"{tgt.name} searched; there is nothing to correlate",
            ref.where,
        )
    guard = max(3, int(np.ceil(0.025 * env_hz)))
    k, peak, runner_up = _peak_and_runner_up(cc, guard)
    ratio = peak / runner_up if runner_up > 0 else float("inf")
    if ratio < CONFIRM_RATIO:
        chance = float(_ncc(np.ascontiguousarray(ref_on[::-1]), tgt_on).max(initial=0.0))
        _check_chance(peak, chance, min_ratio, f"{ref.name} and {tgt.name} (envelopes)", ref.where)
    lag_s = t0 / t_rate + k / env_hz - lo / rate
    return round(lag_s * rate), ratio, env_hz, ref_on


def _busiest(onsets: np.ndarray, length: int) -> int:
    """Start of the ``length``-long piece of ``onsets`` with the most onset energy."""
    if length >= len(onsets):
        return 0
    c = np.concatenate(([0.0], np.cumsum(onsets * onsets)))
    return int(np.argmax(c[length:] - c[:-length]))


def _search(
    ref: AudioStream, tgt: AudioStream, config: AlignConfig
) -> tuple[AlignResult, int, int, str]:
    """The lag of a window of the reference in the target (see :func:`align_files`).

    Returns:
        ``(result at the reference rate, window start, window stop, how: "direct" or
        "coarse+fine")``.
    """
    span = _search_span(ref, tgt, config.start_s, config.duration_s, config.max_lag_s)
    if 2 * (span.hi - span.lo) + 2 * span.max_lag <= DIRECT_MAX_SAMPLES:
        result = _direct_lag(ref, tgt, span, config.method, config.min_peak_ratio)
        how = "direct"
    else:
        result = _coarse_fine_lag(ref, tgt, span, config.method, config.min_peak_ratio)
        how = "coarse+fine"
    _check_overlap(result, span.lo, span.hi, span.n_tgt, _names(ref, tgt), ref.where)
    return result, span.lo, span.hi, how


@dataclass(frozen=True)
class _Span:
    """What :func:`_search` searches: reference samples ``[lo, hi)`` at lags
    ``lag_lo .. lag_hi`` (those of ``+-max_lag`` at which they overlap the target at all);
    ``n_tgt`` is the target's length in reference samples."""

    lo: int
    hi: int
    max_lag: int
    max_lag_s: float
    lag_lo: int
    lag_hi: int
    n_tgt: float


def _names(ref: AudioStream, tgt: AudioStream) -> str:
    return f"{ref.name} and {tgt.name}"


def _search_span(
    ref: AudioStream, tgt: AudioStream, start_s: float, duration_s: float, max_lag_s: float
) -> _Span:
    """The window and lags to search, refusing streams too short and ranges that do not fit."""
    rate, t_rate = ref.rate_hz, tgt.rate_hz
    n_ref = ref.length()
    for stream, n in ((ref, n_ref), (tgt, tgt.length())):
        if n < MIN_SAMPLES:
            raise InputError(
                f"channel {stream.name.rsplit(':', 1)[-1]} holds {n} sample(s); "
                f"alignment needs at least {MIN_SAMPLES}",
                stream.where,
            )
    lo = max(0, round(start_s * rate))
    if lo >= n_ref:
        raise ConfigError(
            f"start_s {start_s:g} s is at or past the end of {ref.name} ({n_ref / rate:.3f} s long)"
        )
    hi = min(n_ref, lo + round(duration_s * rate))
    if hi - lo < 2:
        raise ConfigError(f"the reference window starting at {start_s} s is empty")
    max_lag = round(max_lag_s * rate)
    n_tgt = tgt.length() * rate / t_rate
    lag_lo, lag_hi = max(-max_lag, 1 - hi), min(max_lag, int(np.ceil(n_tgt)) - lo - 1)
    if lag_lo > lag_hi:
        raise ConfigError(
            f"the reference window {lo / rate:.3f}-{hi / rate:.3f} s of {ref.name} within "
            f"max_lag_s {max_lag_s:g} s lies outside {tgt.name} "
            f"({n_tgt / rate:.3f} s long); the search range does not fit the files"
        )
    return _Span(lo, hi, max_lag, max_lag_s, lag_lo, lag_hi, n_tgt)


def _check_edge(
    lag: int, tolerance: int, span: _Span, rate: int, names: str, where: str | Path
) -> None:
    """Refuse a peak at the edge of ``max_lag`` (not at an edge of the files): the lag
    may be larger than was searched."""
    max_lag = span.max_lag
    if (lag <= -max_lag + tolerance and span.lag_lo == -max_lag) or (
        lag >= max_lag - tolerance and span.lag_hi == max_lag
    ):
        raise CalibrationError(
            f"the correlation peak of {names} is at the edge of the lags searched "
            f"({lag / rate:+.4f} s, max_lag_s {span.max_lag_s:g} s): the lag may be "
            "larger; search wider",
            where,
        )


def _direct_lag(
    ref: AudioStream, tgt: AudioStream, span: _Span, method: str, min_peak_ratio: float
) -> AlignResult:
    """The lag from one full-rate correlation of the whole window (short searches)."""
    names = _names(ref, tgt)
    window = _Window(span.lo, span.hi, 0, span.max_lag)
    result = _full_rate_lag(ref, tgt, window, method)
    _check_peak(result.peak_ratio, min_peak_ratio, names, ref.where)
    if result.peak_ratio < CONFIRM_RATIO:
        chance = _full_rate_lag(ref, tgt, window, method, backwards=True).peak
        _check_chance(result.peak, chance, min_peak_ratio, names, ref.where)
    _check_edge(result.lag_int_samples, EDGE_GUARD_SAMPLES, span, ref.rate_hz, names, ref.where)
    return result


def _coarse_fine_lag(
    ref: AudioStream, tgt: AudioStream, span: _Span, method: str, min_peak_ratio: float
) -> AlignResult:
    """The lag of the onset envelopes, refined by a full-rate correlation of the busiest
    piece of the window around it (long searches)."""
    rate = ref.rate_hz
    lo, hi = span.lo, span.hi
    names = _names(ref, tgt)
    coarse, coarse_ratio, env_hz, ref_on = _coarse_lag(
        ref, tgt, lo, hi, (span.lag_lo, span.lag_hi), min_peak_ratio
    )
    _check_peak(coarse_ratio, min_peak_ratio, names + " (envelopes)", ref.where)
    tolerance = max(EDGE_GUARD_SAMPLES, round(2 * rate / env_hz))
    _check_edge(coarse, tolerance, span, rate, names, ref.where)
    length = min(hi - lo, FINE_REF_MAX_SAMPLES)
    a = lo + round(_busiest(ref_on, int(length * env_hz / rate)) * rate / env_hz)
    a = max(lo, min(a, hi - length))
    half = max(round(FINE_MARGIN_S * rate), round(4 * rate / env_hz))
    fine = _full_rate_lag(ref, tgt, _Window(a, a + length, coarse, half), method)
    if abs(fine.lag_int_samples - coarse) >= half - EDGE_GUARD_SAMPLES:
        raise CalibrationError(
            f"the full-rate correlation of {names} does not confirm the lag of their "
            f"envelopes ({coarse / rate:+.4f} s); choose a window with distinct sounds",
            ref.where,
        )
    ratio = min(coarse_ratio, fine.peak_ratio)
    _check_peak(ratio, min_peak_ratio, names, ref.where)
    return AlignResult(
        lag_samples=fine.lag_samples,
        lag_int_samples=fine.lag_int_samples,
        peak=fine.peak,
        peak_ratio=ratio,
        method=fine.method,
        sample_rate_hz=rate,
    )


def _check_overlap(
    result: AlignResult, lo: int, hi: int, n_tgt: float, names: str, where: str | Path
) -> None:
    """Refuse a lag at which the window hardly overlaps the target's samples."""
    overlap = min(hi + result.lag_int_samples, n_tgt) - max(lo + result.lag_int_samples, 0)
    need = min(hi - lo, MIN_OVERLAP_S * result.sample_rate_hz)
    if overlap < need:
        raise CalibrationError(
            f"the correlation peak of {names} ({result.lag_s:+.4f} s) puts the reference "
            f"window where the target holds only {max(0.0, overlap) / result.sample_rate_hz:.3f} s "
            "of samples; there is no lag to trust",
            where,
        )


def _check_chance(
    peak: float, chance: float, min_ratio: float, names: str, where: str | Path
) -> None:
    """Refuse a peak not clearly above ``chance``, the best peak of the same window played
    backwards over the same lags: what a match of different sounds of these recordings
    reaches by chance (a reversed sound matches nothing, but has the spectrum and the
    rhythm of the sounds)."""
    if chance > 0 and not peak >= min_ratio * chance:
        raise CalibrationError(
            f"the correlation peak of {names} is {peak / chance:.2f} x that of the window "
            f"played backwards (< {min_ratio}): it may be a chance match of different sounds; "
            "choose a window with more distinct sounds or search wider",
            where,
        )


def _check_peak(ratio: float, min_ratio: float, names: str, where: str | Path) -> None:
    if not ratio >= min_ratio:  # NaN too
        raise CalibrationError(
            f"no clear correlation peak between {names} (peak ratio "
            f"{ratio:.2f} < {min_ratio}); choose a window with distinct sounds",
            where,
        )


def align_recordings(
    workspace: str | Path | Location | Workspace,
    reference: ChannelRef,
    target: ChannelRef,
    config: AlignConfig | None = None,
) -> RecordingAlignment:
    """Align a channel of one recording to a channel of another (or the same) recording.

    A window of the reference (``config.start_s`` .. ``+ config.duration_s`` seconds from
    its first sample) is searched for in the target within ``config.max_lag_s``. The target is
    resampled to the reference rate when they differ. ``workspace`` is a folder, a URL or
    an opened :class:`Workspace`. Only the window and the range searched are read (see
    :func:`align_files`).

    Raises:
        WorkspaceError: when a recording does not exist.
        ConfigError: when a channel does not exist or the search does not fit the recordings.
        InputError: a NaN or infinite sample where the search reads.
        CalibrationError: when the correlation peak is not clearly above the rest
            (``peak_ratio < config.min_peak_ratio``) or lies at the edge of the lags
            searched: the lag would be a guess.
    """
    ws = Workspace.of(workspace)
    ref = WorkspaceStream(ws, reference.recording_id, reference.channel)
    tgt = WorkspaceStream(ws, target.recording_id, target.channel)
    shifted, lo, hi, how = _search(ref, tgt, config or AlignConfig())
    clock = shifted.lag_s + tgt.audio_start_s - ref.audio_start_s
    return RecordingAlignment(
        reference=reference,
        target=target,
        result=shifted,
        clock_offset_s=clock,
        reference_start_s=lo / ref.rate_hz,
        duration_s=(hi - lo) / ref.rate_hz,
        search=how,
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


# what a FILE argument looks like when it does not exist (a recording id has no suffix)
_MEDIA_SUFFIXES = frozenset(
    [
        ".wav",
        ".wave",
        ".flac",
        ".ogg",
        ".oga",
        ".opus",
        ".aif",
        ".aiff",
        ".aifc",
        ".caf",
        ".w64",
        ".rf64",
        ".mp3",
        ".m4a",
        ".aac",
        ".mp4",
        ".mov",
        ".mkv",
        ".webm",
    ]
)


def file_ref(text: str, option: str) -> ChannelRef | None:
    """``FILE`` or ``FILE:CHANNEL`` (a number, ``contact`` or ``environment``) as a
    :class:`ChannelRef` whose ``recording_id`` is the path; None when ``text`` names no file
    and does not look like one (then it is a recording of a workspace).

    Raises:
        InputError: ``text`` is a folder, or looks like a file (a media suffix or a
            folder in it) that does not exist; the message names ``option``.
        ConfigError: the file exists but the channel after its ``:`` is not a channel.
    """
    path, sep, chan = text.rpartition(":")
    if Path(text).is_file():
        return ChannelRef(text, 0)
    if sep and Path(path).is_file():
        if chan.isdigit():
            return ChannelRef(path, int(chan))
        if chan.lower() in CHANNEL_NAMES:
            return ChannelRef(path, CHANNEL_NAMES[chan.lower()])
        raise ConfigError(
            f"{option}: channel {chan!r} of {path} is not a channel "
            "(a number from 0, contact or environment)"
        )
    for p in (text, path) if sep else (text,):
        if p and Path(p).is_dir():
            raise InputError(f"{option}: is a folder, not an audio file", p)
    named = path if sep and not chan.isdigit() and chan.lower() not in CHANNEL_NAMES else text
    named = path if sep and Path(path).suffix.lower() in _MEDIA_SUFFIXES else named
    if Path(named).suffix.lower() in _MEDIA_SUFFIXES or "/" in named or "\\" in named:
        raise InputError(f"{option}: no such audio file", named)
    return None


def file_refs(reference: str, target: str) -> tuple[ChannelRef, ChannelRef] | None:
    """Both arguments as files (see :func:`file_ref`), or None when neither is a file.

    Raises:
        InputError: one is a file and the other is not (files align only with files).
    """
    ref, tgt = file_ref(reference, "--reference"), file_ref(target, "--target")
    if ref is None and tgt is None:
        return None
    if ref is None or tgt is None:
        option, text = ("--reference", reference) if ref is None else ("--target", target)
        raise InputError(
            f"{option}: no such audio file (the other is a file: files align with files)", text
        )
    return ref, tgt


def align_files(
    reference: ChannelRef, target: ChannelRef, config: AlignConfig | None = None
) -> RecordingAlignment:
    """Align a channel of one audio file to a channel of another (an external recorder to
    a camera's sound, say); ``recording_id`` of each reference is the file's path. As
    :func:`align_recordings`, at the reference's rate, the target resampled to it.

    Only what the search needs is read, at each file's own rate, as float32: the reference
    window and the target's range within ``max_lag_s`` of it. When the two together hold
    more than :data:`DIRECT_MAX_SAMPLES`, the lag is first found on the onsets of both
    envelopes (RMS at up to 1 kHz, streamed in blocks), then at the full rate on the
    busiest part of the window within a few milliseconds of it; so memory does not grow
    with the files or the lags searched.

    Raises:
        InputError: when a file cannot be read, or holds a NaN or infinite sample where the
            search reads.
        ConfigError: when a channel does not exist, or the search does not fit the files.
        CalibrationError: when the correlation peak is not clear, or at the edge of the lags.
    """
    ref = open_file_stream(reference.recording_id, reference.channel)
    tgt = open_file_stream(target.recording_id, target.channel)
    shifted, lo, hi, how = _search(ref, tgt, config or AlignConfig())
    return RecordingAlignment(
        reference=reference,
        target=target,
        result=shifted,
        clock_offset_s=shifted.lag_s,
        reference_start_s=lo / ref.rate_hz,
        duration_s=(hi - lo) / ref.rate_hz,
        files=True,
        search=how,
        warnings=tuple(w for w in (ref.warning, tgt.warning) if w),
    )


def write_alignment(path: str | Path | Location, alignment: RecordingAlignment) -> Path | str:
    """Validate and atomically write ``alignment.json`` (a path or URL)."""
    doc = alignment.to_json()
    validate(doc, "alignment", path)
    try:
        json.dumps(doc, allow_nan=False)  # NaN and Infinity are not JSON
    except ValueError:
        raise CalibrationError("the alignment holds a value that is not finite", path) from None
    folder, name = parent_and_name(path)
    folder.write_json(name, doc)
    return (folder / name).path
