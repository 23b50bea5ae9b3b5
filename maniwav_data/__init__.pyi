# The package's public names: the only list of them. `__init__.py` reads it at import time
# (lazy_loader.attach_stub) to import each on first use; type checkers read it as the stub.
from .augment import augment_workspace as augment_workspace
from .calibrate import calibrate_latency as calibrate_latency
from .demo import run_demo as run_demo
from .errors import ManiwavError as ManiwavError
from .export import export_workspace as export_workspace
from .ingestion import IngestConfig as IngestConfig
from .ingestion import IngestSummary as IngestSummary
from .ingestion import ingest as ingest
from .report import build_report as build_report
from .split import split_workspace as split_workspace
from .store.editing import exclude_episodes as exclude_episodes
from .store.editing import merge_workspaces as merge_workspaces
from .store.editing import remove_recordings as remove_recordings
from .store.inventory import workspace_info as workspace_info
from .store.workspace import Recording as Recording
from .store.workspace import Workspace as Workspace
from .version import __version__ as __version__
