"""maniwav-data: GoPro gripper recordings to training-ready audio-visual datasets.

Every CLI command is also a Python call::

    from maniwav_data import ingest, Workspace
    summary = ingest(["./gopro"], "./ws")
    ws = Workspace.open("./ws")

The public names below are imported on first use, not with the package: the stages pull
in scipy, librosa, zarr, pandas and matplotlib, and ``maniwav --help`` (which imports this
package for ``__version__``) must start in well under a second.
"""

from __future__ import annotations

import importlib
import sys
import types
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

# public name -> the module that defines it
_PUBLIC = {
    "ManiwavError": ".errors",
    "IngestConfig": ".ingest",
    "IngestSummary": ".ingest",
    "ingest": ".ingest",
    "Recording": ".store.workspace",
    "Workspace": ".store.workspace",
    "calibrate_latency": ".calibrate",
    "split_workspace": ".split",
    "augment_workspace": ".augment",
    "export_workspace": ".export",
    "build_report": ".report",
    "run_demo": ".demo",
    "workspace_info": ".store.inventory",
    "remove_recordings": ".store.editing",
    "exclude_episodes": ".store.editing",
    "merge_workspaces": ".store.editing",
}

__all__ = [
    "IngestConfig",
    "IngestSummary",
    "ManiwavError",
    "Recording",
    "Workspace",
    "__version__",
    "augment_workspace",
    "build_report",
    "calibrate_latency",
    "exclude_episodes",
    "export_workspace",
    "ingest",
    "merge_workspaces",
    "remove_recordings",
    "run_demo",
    "split_workspace",
    "workspace_info",
]

if TYPE_CHECKING:
    from .augment import augment_workspace
    from .calibrate import calibrate_latency
    from .demo import run_demo
    from .errors import ManiwavError
    from .export import export_workspace
    from .ingest import IngestConfig, IngestSummary, ingest
    from .report import build_report
    from .split import split_workspace
    from .store.editing import exclude_episodes, merge_workspaces, remove_recordings
    from .store.inventory import workspace_info
    from .store.workspace import Recording, Workspace


def __getattr__(name: str) -> Any:
    module = _PUBLIC.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(module, __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_PUBLIC})


class _Package(types.ModuleType):
    """The package's module type: ``maniwav_data.ingest`` is the function, as documented.

    The function shares its name with its module, and importing a submodule binds it on
    the package: once anything imports ``maniwav_data.ingest`` (the module), a plain
    attribute would become the module and ``maniwav_data.ingest([...], ws)`` would fail.
    A property is looked up before the package's namespace, so the name stays the
    function whichever import came first.
    """

    @property
    def ingest(self) -> Any:
        from .ingest import ingest

        return ingest

    @ingest.setter
    def ingest(self, _module: Any) -> None:
        # the import system binding the submodule; it stays in sys.modules, where
        # `from maniwav_data.ingest.run import ...` finds it
        pass


sys.modules[__name__].__class__ = _Package
