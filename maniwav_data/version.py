"""The package's version, in a module that imports nothing, so every layer may read it."""

from __future__ import annotations

__version__ = "0.1.0"


def tool_record() -> dict[str, str]:
    """The ``tool`` entry every file we write carries: who wrote it, at which version
    (a new dict each call: the document it goes into is the caller's to change)."""
    return {"name": "maniwav-data", "version": __version__}
