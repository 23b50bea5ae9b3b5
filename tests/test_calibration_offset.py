"""The audio-video offset resolver: numbers, calibration files, and what it refuses."""

from __future__ import annotations

from pathlib import Path

import pytest

from maniwav_data.errors import ConfigError
from maniwav_data.store.location import Location
from maniwav_data.store.offset import resolve_offset_s


@pytest.mark.parametrize("value", ["nan", "inf", "-inf", float("nan"), True])
def test_non_finite_or_boolean_latency_is_refused(value: object):
    with pytest.raises(ConfigError):
        resolve_offset_s(value)  # type: ignore[arg-type]


def test_numbers_are_taken_as_seconds_and_no_calibration_means_zero(tmp_path: Path):
    assert resolve_offset_s("0.06") == (0.06, "given")
    assert resolve_offset_s(-0.02) == (-0.02, "given")
    assert resolve_offset_s(None, Location(tmp_path)) == (0.0, "none")
    with pytest.raises(ConfigError, match="neither seconds nor a calibration file"):
        resolve_offset_s(tmp_path / "missing.json")
