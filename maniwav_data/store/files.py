"""Names of a workspace's files that modules name without reading them.

A module of its own that imports nothing: ingest names the episodes table to see whether
it exists, and importing :mod:`maniwav_data.store.episodes` for that would load pandas
and pyarrow into every ingest.
"""

EPISODES_FILE = "episodes.parquet"
"""The episodes table (:mod:`maniwav_data.store.episodes` reads and writes it)."""
