"""Command-line locations: a local path or an object-storage URL (``s3://bucket/ws``)."""

from __future__ import annotations

from pathlib import Path

from maniwav_data.errors import ConfigError
from maniwav_data.store.remote import is_url


def local_path(text: str | None, option: str) -> Path | None:
    """An option that must name a local file or folder (``--esc50``): a URL is refused
    with a clear message instead of being folded into a path that does not exist."""
    if text is None:
        return None
    if is_url(text):
        raise ConfigError(f"{option} takes a local folder, not a URL; copy it here first", text)
    return Path(text.removeprefix("file://"))
