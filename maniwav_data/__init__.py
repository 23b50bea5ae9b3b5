"""maniwav-data: GoPro gripper recordings to training-ready audio-visual datasets.

Every CLI command is also a Python call::

    from maniwav_data import ingest, Workspace
    summary = ingest(["./gopro"], "./ws")
    ws = Workspace.open("./ws")

The public names, listed once in ``__init__.pyi``, are imported on first use rather than
with the package: the stages pull in scipy, librosa, zarr, pandas and matplotlib, and
``maniwav --help`` must start in well under a second.
"""

import lazy_loader

__getattr__, __dir__, __all__ = lazy_loader.attach_stub(__name__, __file__)
