from fractions import Fraction

import pytest

from maniwav_data.errors import InputError
from maniwav_data.media.timebase import parse_fraction, parse_timecode

NTSC30 = Fraction(30000, 1001)
NTSC60 = Fraction(60000, 1001)


def test_non_drop_frame_timecode_counts_labels():
    tc = parse_timecode("11:12:47:22", NTSC30)
    assert not tc.drop_frame
    assert tc.frame_number == ((11 * 60 + 12) * 60 + 47) * 30 + 22
    assert tc.seconds_of_day_s == pytest.approx(11 * 3600 + 12 * 60 + 47 + 22 / 30)


def test_drop_frame_timecode_skips_labels_except_every_tenth_minute():
    # At 29.97 DF, 00:01:00;02 is the 1800th frame (labels ;00 and ;01 are skipped).
    assert parse_timecode("00:01:00;02", NTSC30).frame_number == 1800
    # Ten minutes hold 17982 frames at 29.97 fps.
    assert parse_timecode("00:10:00;00", NTSC30).frame_number == 17982
    # At 59.94 DF four labels are skipped per minute: 00:01:00;04 is frame 3600.
    assert parse_timecode("00:01:00;04", NTSC60).frame_number == 3600
    assert parse_timecode("00:01:00;04", NTSC60).drop_frame


def test_drop_frame_label_that_cannot_exist_is_an_error():
    with pytest.raises(InputError, match="dropped label"):
        parse_timecode("00:01:00;01", NTSC30)


@pytest.mark.parametrize("text", ["11:12:47", "aa:bb:cc:dd", "11:72:47:22", "11:12:47:30"])
def test_malformed_timecodes_are_rejected(text):
    with pytest.raises(InputError):
        parse_timecode(text, NTSC30)


def test_fractions_stay_exact():
    assert parse_fraction("60000/1001") == NTSC60
    assert parse_fraction(48000) == 48000
