"""``maniwav ingest``: discover GoPro/UMI sessions, probe every MP4, build a workspace.

:mod:`.discover` finds sessions and chapters in folders or object-storage prefixes;
:mod:`.identity` matches them to the workspace's recordings by content; :mod:`.run`
probes each recording (a pure task per recording) and writes the workspace; :mod:`.arrays`
writes a recording's frame times, audio and telemetry. Python equivalent of the command::

    from maniwav_data import ingest
    summary = ingest(["./gopro"], "./ws")
"""

from maniwav_data.config.ingest import IngestConfig

from .run import IngestSummary, ingest, ingest_recording

__all__ = ["IngestConfig", "IngestSummary", "ingest", "ingest_recording"]
