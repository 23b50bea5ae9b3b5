"""``maniwav ingest``: discover GoPro/UMI sessions, probe every MP4, build a workspace.

:mod:`.discover` finds sessions and chapters in folders or object-storage prefixes;
:mod:`.run` probes each recording (a pure task per recording), extracts its audio and
telemetry and writes the workspace. Python equivalent of the command::

    from maniwav_data import ingest
    summary = ingest(["./gopro"], "./ws")
"""

from .run import IngestConfig, IngestSummary, ingest, ingest_recording

__all__ = ["IngestConfig", "IngestSummary", "ingest", "ingest_recording"]
