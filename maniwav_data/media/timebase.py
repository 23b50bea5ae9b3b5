"""Exact time: rational rates, container timestamps and SMPTE timecodes.

GoPro records at 60000/1001 fps; treating that as 60.00 drifts 1 ms per second.
Rates stay ``fractions.Fraction`` until the last moment, and timecodes are parsed in both
the non-drop-frame ``HH:MM:SS:FF`` form and the drop-frame ``HH:MM:SS;FF`` form.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from fractions import Fraction

from maniwav_data.errors import InputError

_TIMECODE = re.compile(r"^(\d{1,2}):(\d{2}):(\d{2})([:;.,])(\d{2,3})$")


def parse_fraction(value: str | int | float | Fraction) -> Fraction:
    """``"60000/1001"`` (or a number) as an exact ``Fraction``."""
    if isinstance(value, Fraction):
        return value
    if isinstance(value, str) and "/" in value:
        num, den = value.split("/", 1)
        return Fraction(int(num), int(den))
    return Fraction(value).limit_denominator(1_000_000)


def fraction_str(value: Fraction) -> str:
    """A ``Fraction`` as ``"num/den"`` (how the manifest stores rates and time bases)."""
    return f"{value.numerator}/{value.denominator}"


@dataclass(frozen=True)
class Timecode:
    """A SMPTE timecode read from a recording.

    Attributes:
        text: the timecode exactly as the container stores it.
        drop_frame: True for the ``HH:MM:SS;FF`` drop-frame form.
        frame_number: frames since midnight, drop-frame labels accounted for.
        nominal_fps: the integer label rate (30 for 29.97 fps, 60 for 59.94 fps).
        seconds_of_day_s: the label read as wall-clock time since midnight,
            ``HH*3600 + MM*60 + SS + FF/nominal_fps``. GoPro sets the timecode from its clock
            when a recording starts, so the first label is wall-clock time in both forms.
    """

    text: str
    drop_frame: bool
    frame_number: int
    nominal_fps: int
    seconds_of_day_s: float


def parse_timecode(text: str, frame_rate: Fraction) -> Timecode:
    """Parse a SMPTE timecode at ``frame_rate``.

    Drop-frame timecode skips labels ``;00`` and ``;01`` (``;00``-``;03`` at 59.94) at the
    start of every minute except every tenth, so that the labels track wall-clock time.

    Raises:
        InputError: when ``text`` is not a timecode or a field is out of range.
    """
    match = _TIMECODE.match(text.strip())
    if not match:
        raise InputError(f"not a timecode: {text!r} (expected HH:MM:SS:FF or HH:MM:SS;FF)")
    hh, mm, ss, sep, ff = match.groups()
    hours, minutes, seconds, frames = int(hh), int(mm), int(ss), int(ff)
    drop_frame = sep in ";,"
    nominal = max(1, round(float(frame_rate)))
    if minutes > 59 or seconds > 59 or frames >= nominal:
        raise InputError(f"timecode field out of range: {text!r} at {nominal} fps labels")
    total_minutes = 60 * hours + minutes
    frame_number = (3600 * hours + 60 * minutes + seconds) * nominal + frames
    if drop_frame:
        dropped_per_minute = round(nominal / 15)  # 2 at 29.97, 4 at 59.94
        if seconds == 0 and frames < dropped_per_minute and minutes % 10 != 0:
            raise InputError(f"drop-frame timecode names a dropped label: {text!r}")
        frame_number -= dropped_per_minute * (total_minutes - total_minutes // 10)
    return Timecode(
        text=text,
        drop_frame=drop_frame,
        frame_number=frame_number,
        nominal_fps=nominal,
        seconds_of_day_s=3600 * hours + 60 * minutes + seconds + frames / nominal,
    )


def ticks_to_seconds(ticks: int, time_base: Fraction) -> float:
    """A container timestamp in ``time_base`` units as seconds."""
    return float(ticks * time_base)
