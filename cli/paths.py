"""Command-line locations: a local path or an object-storage URL (``s3://bucket/ws``)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from maniwav_data.errors import ConfigError

if TYPE_CHECKING:
    from maniwav_data.store.location import Location


def location(text: str) -> Location:
    """A location argument: a local path (``file://`` stripped) or a URL, as the library's
    calls take it."""
    from maniwav_data.store.location import Location  # the store only when a command runs

    return Location.of(text)


def local_path(text: str | None, option: str) -> Path | None:
    """An option that must name a local file or folder (``--esc50``): a URL is refused
    with a clear message instead of being folded into a path that does not exist."""
    if text is None:
        return None
    if location(text).remote:
        raise ConfigError(f"{option} takes a local folder, not a URL; copy it here first", text)
    return Path(text.removeprefix("file://"))
