"""The settings of ``maniwav demo`` (:class:`DemoConfig`)."""

from __future__ import annotations

from dataclasses import dataclass

from maniwav_data.errors import ConfigError

from . import setting

DEFAULT_DEMO_DIR = "maniwav-demo"
"""Where ``maniwav demo`` writes when given no folder (replaced on every run)."""
MIN_DURATION_S = 4.0
"""The generated recordings' taps need this long."""


@dataclass(frozen=True)
class DemoConfig:
    """Options of :func:`maniwav_data.demo.run_demo`."""

    n_demos: int = setting(2, "Generated demonstrations.")
    duration_s: float = setting(6.0, "Length of each demonstration, seconds.")
    force: bool = setting(
        False, "Replace an -o folder that holds an earlier demo (never a folder of your own)."
    )

    def __post_init__(self) -> None:
        if self.duration_s < MIN_DURATION_S:
            raise ConfigError(
                f"demo recordings need at least {MIN_DURATION_S:g} s for their taps, "
                f"got {self.duration_s} s"
            )
