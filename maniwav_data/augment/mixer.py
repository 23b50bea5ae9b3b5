"""The online noise mixer: numpy in, numpy out, every draw recorded.

``NoiseMixer(config, background=bank, robot=bank)(audio, key)`` overlays background noise
(ESC-50) and robot-motor noise on a window of audio, each source independently with its
probability, and returns the mixed window and a :class:`MixRecord` of every draw. The
record alone (plus the same noise files) rebuilds the output bit for bit
(:meth:`NoiseMixer.rebuild`).

Draws. A window takes exactly eight uniform draws: four for background, then four for
robot, each in this order: fire (``u < p``), clip index, crop offset, SNR. The count never
changes, so one source's settings never shift the other's draws. With a :class:`MixKey`
they come from ``default_rng([seed, episode_index, window_index, copy_index])``, so a
window's noise depends on nothing but its key: not on how many workers run or in which
order. A passed ``np.random.Generator`` is read the same way, for callers that manage their
own streams.

Level. The noise's RMS over the window is set ``snr_db`` below the reference RMS (the
window's own RMS unless the caller passes one): ``same-scale`` is 0 dB, the paper's
"normalized to the same scale as the collected sound"; ``snr`` draws uniformly from
``[snr_db_min, snr_db_max]``. The noise is cropped at a random offset without wrapping when
the clip is long enough, and looped when it is shorter than the window.

Arithmetic is float32 in a fixed order (input, + background * gain, + robot * gain), so the
result does not depend on the machine's thread count. A sum beyond full scale is handled as
configured (``scale`` the window down, hard ``clip``, or ``none``); it is never wrapped.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

import numpy as np

from maniwav_data.config.augment import MixConfig
from maniwav_data.errors import ConfigError, InputError, SchemaError

from .noise_bank import NoiseBank

SOURCES = ("background", "robot")
_DRAWS_PER_SOURCE = 4
# RMS below this (about -160 dBFS) is treated as silence: no level can be matched to it.
_RMS_FLOOR = 1e-8


@dataclass(frozen=True)
class MixKey:
    """The seed of one window: ``(seed, episode_index, window_index, copy_index)``."""

    seed: int
    episode_index: int
    window_index: int
    copy_index: int = 0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not isinstance(value, int | np.integer) or value < 0:
                raise ConfigError(f"{f.name} must be a non-negative integer, got {value!r}")

    def generator(self) -> np.random.Generator:
        """The window's generator (its draws are documented in this module)."""
        return np.random.default_rng(
            [self.seed, self.episode_index, self.window_index, self.copy_index]
        )


@dataclass(frozen=True)
class SourceDraw:
    """What one source did to one window.

    Attributes:
        p: the probability in force (0 when the source has no bank).
        draw: the uniform draw compared with ``p``; ``fired = draw < p``.
        applied: noise was actually added (fired, and neither reference nor segment silent).
        clip_id, clip_sha256: which noise file (``None`` when not fired).
        clip_n_samples: the clip's length at the mixing rate.
        offset_samples: where in the clip the window's noise starts.
        snr_db: the SNR asked for (reference RMS over noise RMS, in dB).
        gain: the float32 factor the noise was multiplied by (stored exactly).
        gain_db: ``20 log10(gain)`` (``-inf`` as ``None`` when not applied).
        noise_rms: RMS of the unscaled noise segment.
    """

    source: str
    p: float
    draw: float
    fired: bool
    applied: bool
    clip_id: str | None = None
    clip_sha256: str | None = None
    clip_n_samples: int = 0
    offset_samples: int = 0
    snr_db: float | None = None
    gain: float = 0.0
    gain_db: float | None = None
    noise_rms: float | None = None


@dataclass(frozen=True)
class MixRecord:
    """Everything needed to rebuild one mixed window (one provenance row).

    Attributes:
        n_samples, n_channels: the window's shape.
        reference_rms: the level the noise was matched to.
        output_gain: factor applied after summing (``scale`` mode; 1.0 otherwise).
        clipped_samples: samples beyond full scale that were clipped (``clip`` mode) or left
            (``none`` mode).
        key: the window's key when it was given one.
    """

    n_samples: int
    n_channels: int
    reference_rms: float
    background: SourceDraw
    robot: SourceDraw
    output_gain: float = 1.0
    clipped_samples: int = 0
    key: MixKey | None = None

    def source(self, name: str) -> SourceDraw:
        return self.background if name == "background" else self.robot

    def to_row(self) -> dict[str, Any]:
        """A flat dict: window columns plus ``<source>_<field>`` columns."""
        row: dict[str, Any] = {
            "n_samples": self.n_samples,
            "n_channels": self.n_channels,
            "reference_rms": self.reference_rms,
            "output_gain": self.output_gain,
            "clipped_samples": self.clipped_samples,
        }
        if self.key is not None:
            row.update(asdict(self.key))
        for name in SOURCES:
            for k, v in asdict(self.source(name)).items():
                if k != "source":
                    row[f"{name}_{k}"] = v
        return row

    @classmethod
    def from_row(cls, row: dict[str, Any]) -> MixRecord:
        """Inverse of :meth:`to_row` (extra columns are ignored)."""

        def plain(v: Any) -> Any:
            if isinstance(v, np.generic):
                v = v.item()
            if isinstance(v, float) and math.isnan(v):
                return None
            return v

        try:
            draws = {}
            for name in SOURCES:
                vals = {
                    f.name: plain(row[f"{name}_{f.name}"])
                    for f in fields(SourceDraw)
                    if f.name != "source"
                }
                for k in ("clip_n_samples", "offset_samples"):
                    vals[k] = int(vals[k] or 0)
                vals["gain"] = float(vals["gain"] or 0.0)
                draws[name] = SourceDraw(source=name, **vals)
            key = None
            if "seed" in row:
                key = MixKey(
                    *(
                        int(plain(row[k]))
                        for k in ("seed", "episode_index", "window_index", "copy_index")
                    )
                )
            return cls(
                n_samples=int(plain(row["n_samples"])),
                n_channels=int(plain(row["n_channels"])),
                reference_rms=float(plain(row["reference_rms"])),
                background=draws["background"],
                robot=draws["robot"],
                output_gain=float(plain(row["output_gain"])),
                clipped_samples=int(plain(row["clipped_samples"])),
                key=key,
            )
        except KeyError as err:
            raise SchemaError(f"provenance row lacks column {err.args[0]!r}") from err


def rms(x: np.ndarray) -> float:
    """Root mean square over all elements.

    Squares in float32 summed by numpy's pairwise summation: a fixed order of operations
    (no BLAS, no threads), so the same samples give the same bits on every call, and a
    relative error near 1e-6, far below what a level in dB needs.
    """
    if x.size == 0:
        return 0.0
    sq = np.square(np.asarray(x, dtype=np.float32))
    return math.sqrt(float(sq.sum(dtype=np.float32)) / x.size)


def as_2d_float(audio: np.ndarray) -> np.ndarray:
    """``audio`` as ``(n, channels)`` floating point; a 1-D array becomes one channel."""
    a = np.asarray(audio)
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2:
        raise InputError(f"audio must be (n,) or (n, channels), got shape {a.shape}")
    if not np.issubdtype(a.dtype, np.floating):
        raise InputError(f"audio must be floating point, got {a.dtype}")
    return a


def noise_segment(clip: np.ndarray, offset: int, n_samples: int, n_channels: int) -> np.ndarray:
    """``(n_samples, n_channels) float32`` of ``clip`` from ``offset``, looped when short.

    A mono clip is used for every channel; a multi-channel clip gives channel ``j`` its
    channel ``j % clip_channels``.
    """
    length = clip.shape[0]
    if offset + n_samples <= length:
        seg = clip[offset : offset + n_samples]
    else:
        reps = -(-(offset + n_samples) // length)
        seg = np.concatenate([clip] * reps)[offset : offset + n_samples]
    if seg.shape[1] == 1:
        return np.broadcast_to(seg, (n_samples, n_channels))
    cols = [j % seg.shape[1] for j in range(n_channels)]
    return seg[:, cols] if cols != list(range(seg.shape[1])) else seg


class NoiseMixer:
    """Overlay background and robot noise on audio windows.

    Args:
        config: probabilities, level mode, clipping.
        background: the ESC-50 (or any) bank, or ``None`` for no background noise.
        robot: the robot-motor bank, or ``None``.
        sample_rate_hz: the audio rate; taken from the banks when omitted. Both banks must
            have been loaded at the rate of the audio they are mixed into.
    """

    def __init__(
        self,
        config: MixConfig | None = None,
        background: NoiseBank | None = None,
        robot: NoiseBank | None = None,
        sample_rate_hz: int | None = None,
    ) -> None:
        self.config = config or MixConfig()
        self.banks: dict[str, NoiseBank | None] = {"background": background, "robot": robot}
        rates = {b.sample_rate_hz for b in (background, robot) if b is not None}
        if sample_rate_hz is not None:
            rates.add(int(sample_rate_hz))
        if len(rates) > 1:
            raise ConfigError(f"noise banks and audio have different rates {sorted(rates)} Hz")
        self.sample_rate_hz = rates.pop() if rates else None
        for name, bank in self.banks.items():
            if bank is not None and len(bank) == 0:
                raise ConfigError(f"the {name} noise bank is empty", bank.root)

    def effective_p(self, source: str) -> float:
        """The probability in force: the configured one, or 0 without a bank."""
        return self.config.p(source) if self.banks[source] is not None else 0.0

    def __call__(
        self,
        audio: np.ndarray,
        key: MixKey | tuple[int, ...] | np.random.Generator,
        reference_rms: float | None = None,
        sample_rate_hz: int | None = None,
    ) -> tuple[np.ndarray, MixRecord]:
        """Mix one window.

        Args:
            audio: ``(n,)`` or ``(n, channels)`` float audio at the banks' rate.
            key: a :class:`MixKey`, a tuple ``(seed, episode_index, window_index[, copy])``,
                or a generator to draw from sequentially.
            reference_rms: level to match noise to; the window's own RMS when ``None``.
            sample_rate_hz: the audio's rate, checked against the banks when given.

        Returns:
            ``(mixed, record)``: ``mixed`` has the input's shape, float32.
        """
        if sample_rate_hz is not None and self.sample_rate_hz not in (None, sample_rate_hz):
            raise ConfigError(
                f"audio is at {sample_rate_hz} Hz but the noise banks at {self.sample_rate_hz} Hz"
            )
        a = as_2d_float(audio)
        n, c = a.shape
        mix_key: MixKey | None = None
        if isinstance(key, np.random.Generator):
            rng = key
        else:
            mix_key = key if isinstance(key, MixKey) else MixKey(*key)
            rng = mix_key.generator()
        u = rng.random(_DRAWS_PER_SOURCE * len(SOURCES))
        ref = rms(a) if reference_rms is None else float(reference_rms)
        draws = {
            name: self._draw(
                name, u[_DRAWS_PER_SOURCE * i : _DRAWS_PER_SOURCE * (i + 1)], n, c, ref
            )
            for i, name in enumerate(SOURCES)
        }
        record = MixRecord(
            n_samples=n,
            n_channels=c,
            reference_rms=ref,
            background=draws["background"],
            robot=draws["robot"],
            key=mix_key,
        )
        mixed, output_gain, clipped = self._render(a, record)
        record = replace(record, output_gain=output_gain, clipped_samples=clipped)
        return (mixed[:, 0] if np.ndim(audio) == 1 else mixed), record

    def _draw(self, name: str, u: np.ndarray, n: int, c: int, ref: float) -> SourceDraw:
        u_fire, u_clip, u_offset, u_snr = (float(v) for v in u)
        p = self.effective_p(name)
        fired = bool(u_fire < p)
        if not fired:
            return SourceDraw(source=name, p=p, draw=float(u_fire), fired=False, applied=False)
        bank = self.banks[name]
        assert bank is not None
        index = min(int(u_clip * len(bank)), len(bank) - 1)
        clip = bank.clips[index]
        length = clip.n_samples
        # a long clip is cropped without crossing its end (no loop click); a short one loops
        span = length - n + 1 if length >= n else length
        offset = min(int(u_offset * span), span - 1)
        lo, hi = self.config.snr_range_db()
        snr_db = lo + (hi - lo) * float(u_snr)
        # a mono clip is the same on every channel: its RMS is that of the single column
        seg = noise_segment(bank.audio(index), offset, n, 1 if clip.channels == 1 else c)
        noise_rms = rms(seg)
        target = ref * 10.0 ** (-snr_db / 20.0)
        applied = noise_rms > _RMS_FLOOR and target > _RMS_FLOOR
        gain = float(np.float32(target / noise_rms)) if applied else 0.0
        return SourceDraw(
            source=name,
            p=p,
            draw=float(u_fire),
            fired=True,
            applied=applied,
            clip_id=clip.clip_id,
            clip_sha256=clip.sha256,
            clip_n_samples=length,
            offset_samples=offset,
            snr_db=snr_db,
            gain=gain,
            gain_db=20.0 * math.log10(gain) if applied else None,
            noise_rms=noise_rms,
        )

    def _render(self, a: np.ndarray, record: MixRecord) -> tuple[np.ndarray, float, int]:
        a32 = np.asarray(a, dtype=np.float32)
        n, c = a32.shape
        out: np.ndarray | None = None
        for name in SOURCES:
            d = record.source(name)
            if not d.applied:
                continue
            bank = self.banks[name]
            if bank is None:
                raise ConfigError(f"record uses {name} noise but the mixer has no {name} bank")
            index = bank.index_of(d.clip_id or "")
            if bank.clips[index].sha256 != d.clip_sha256:
                raise InputError(
                    f"noise file {d.clip_id} changed since it was mixed (sha256 differs)",
                    bank.clips[index].path,
                )
            seg = noise_segment(bank.audio(index), d.offset_samples, n, c)
            if out is None:
                # gain * noise + clean: float addition commutes, so this equals
                # clean + gain * noise bit for bit, one pass over the window fewer
                out = np.multiply(seg, np.float32(d.gain), dtype=np.float32)
                out += a32
            else:
                out += np.float32(d.gain) * seg
        if out is None:
            out = a32.copy()
        output_gain, clipped = 1.0, 0
        peak = max(float(out.max()), -float(out.min())) if out.size else 0.0
        if peak <= 1.0:
            return out, output_gain, clipped
        if self.config.clip == "scale":
            g = np.float32(1.0 / peak)
            out *= g
            np.clip(out, -1.0, 1.0, out=out)  # float rounding may leave 1.0000001
            output_gain = float(g)
        else:
            clipped = int(np.count_nonzero(np.abs(out) > 1.0))
            if self.config.clip == "clip":
                np.clip(out, -1.0, 1.0, out=out)
        return out, output_gain, clipped

    def rebuild(self, audio: np.ndarray, record: MixRecord | dict[str, Any]) -> np.ndarray:
        """Re-create a mixed window from the clean ``audio`` and its record.

        No random draw and no level is recomputed: the noise file, offset and float32 gain
        come from the record, so the result equals the original output bit for bit.

        Raises:
            InputError: when the window's shape or a noise file's digest does not match.
        """
        rec = record if isinstance(record, MixRecord) else MixRecord.from_row(record)
        a = as_2d_float(audio)
        if a.shape != (rec.n_samples, rec.n_channels):
            raise InputError(
                f"audio shape {a.shape} does not match the record's "
                f"({rec.n_samples}, {rec.n_channels})"
            )
        mixed, _, _ = self._render(a, rec)
        return mixed[:, 0] if np.ndim(audio) == 1 else mixed


def rebuild(
    record: MixRecord | dict[str, Any],
    audio: np.ndarray,
    config: MixConfig,
    background: NoiseBank | None = None,
    robot: NoiseBank | None = None,
) -> np.ndarray:
    """Rebuild one mixed window from a provenance row (see :meth:`NoiseMixer.rebuild`)."""
    return NoiseMixer(config, background, robot).rebuild(audio, record)
