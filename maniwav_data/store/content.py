"""A recording's content identity: the fingerprints of its chapters, whatever their paths.

Ingest (:mod:`maniwav_data.ingestion.identity`) and merge (:mod:`.editing`) know a recording
by it: the same chapters copied, moved or mounted elsewhere are the same recording.
"""

from __future__ import annotations

from typing import Any


def content_key(sources: list[dict[str, Any]]) -> tuple[str, ...] | None:
    """The fingerprints of a manifest record's sources in order, or None when one is
    unknown (a file that could not be read)."""
    prints = tuple(str(s.get("fingerprint") or "") for s in sources)
    return prints if prints and all(prints) else None
