"""maniwav-data: GoPro gripper recordings to training-ready audio-visual datasets.

Every CLI command is also a Python call::

    from maniwav_data import ingest, Workspace
    summary = ingest(["./gopro"], "./ws")
    ws = Workspace.open("./ws")
"""

from __future__ import annotations

__version__ = "0.1.0"

from .errors import ManiwavError
from .ingest import IngestConfig, IngestSummary, ingest
from .workspace import Recording, Workspace

__all__ = [
    "IngestConfig",
    "IngestSummary",
    "ManiwavError",
    "Recording",
    "Workspace",
    "__version__",
    "ingest",
]
