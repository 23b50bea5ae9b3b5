"""The provenance table: one row per mixed window, enough to rebuild it exactly.

``WORKSPACE/augment/provenance.parquet`` has the columns :data:`PROVENANCE_SCHEMA` (one
row per episode x copy x window, sorted that way) and a ``maniwav`` key in its parquet
metadata holding a JSON document validated against ``schemas/augmentation.schema.json``
(kind ``augmentation-provenance``: format version, columns, the run's configuration).
The table holds no timestamps, so the same inputs and seed give the same bytes.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from maniwav_data.errors import SchemaError, WorkspaceError
from maniwav_data.store.augmented import AUGMENT_DIR
from maniwav_data.store.location import Location, parent_and_name
from maniwav_data.store.schema import read_parquet_meta, validate
from maniwav_data.store.workspace import Workspace

from .mixer import SOURCES

PROVENANCE_FILE = "provenance.parquet"
FORMAT_VERSION = 1

_WINDOW_FIELDS: list[tuple[str, pa.DataType]] = [
    ("episode_id", pa.string()),
    ("recording_id", pa.string()),
    ("episode_index", pa.int64()),
    ("copy_index", pa.int64()),
    ("window_index", pa.int64()),
    ("window_start_sample", pa.int64()),  # relative to the episode's audio_start_sample
    ("n_samples", pa.int64()),
    ("n_channels", pa.int64()),
    ("sample_rate_hz", pa.int64()),
    ("seed", pa.int64()),
    ("reference_rms", pa.float64()),
    ("output_gain", pa.float64()),
    ("clipped_samples", pa.int64()),
]
_SOURCE_FIELDS: list[tuple[str, pa.DataType]] = [
    ("p", pa.float64()),
    ("draw", pa.float64()),
    ("fired", pa.bool_()),
    ("applied", pa.bool_()),
    ("clip_id", pa.string()),
    ("clip_sha256", pa.string()),
    ("clip_n_samples", pa.int64()),
    ("offset_samples", pa.int64()),
    ("snr_db", pa.float64()),
    ("gain", pa.float64()),
    ("gain_db", pa.float64()),
    ("noise_rms", pa.float64()),
]
PROVENANCE_SCHEMA = pa.schema(
    [pa.field(n, t, nullable=False) for n, t in _WINDOW_FIELDS]
    + [
        pa.field(
            f"{s}_{n}",
            t,
            nullable=n in ("clip_id", "clip_sha256", "snr_db", "gain_db", "noise_rms"),
        )
        for s in SOURCES
        for n, t in _SOURCE_FIELDS
    ]
)
PROVENANCE_COLUMNS = tuple(PROVENANCE_SCHEMA.names)
SORT_KEY = ("episode_index", "copy_index", "window_index")


def _meta(config: dict[str, Any]) -> bytes:
    doc = {
        "format_version": FORMAT_VERSION,
        "kind": "augmentation-provenance",
        "columns": list(PROVENANCE_COLUMNS),
        "config": config,
    }
    validate(doc, "augmentation")
    return json.dumps(doc, sort_keys=True).encode()


def write_provenance(
    folder: Location,
    rows: list[dict[str, Any]],
    config: dict[str, Any],
    name: str = PROVENANCE_FILE,
) -> str | Path:
    """Write the rows (any order; sorted here) atomically with the run's config, as
    ``name`` in ``folder`` (the run's ``augment/`` being built); returns its path or URL."""
    path = folder.child(name)
    missing = [c for c in PROVENANCE_COLUMNS if rows and c not in rows[0]]
    if missing:
        raise SchemaError(f"provenance rows lack columns {missing}", path)
    ordered = sorted(rows, key=lambda r: tuple(r[k] for k in SORT_KEY))
    table = pa.Table.from_pylist(
        [{c: r[c] for c in PROVENANCE_COLUMNS} for r in ordered], schema=PROVENANCE_SCHEMA
    )
    table = table.replace_schema_metadata({b"maniwav": _meta(config)})
    with folder.output(name) as tmp:
        pq.write_table(table, tmp)
    return path.path


def read_provenance_meta(path: str | Path) -> dict[str, Any]:
    """The validated ``maniwav`` metadata document of a provenance table (path or URL)."""
    return _read(*parent_and_name(path))[0]


def _read(folder: Location, name: str) -> tuple[dict[str, Any], pa.Table]:
    path = folder.child(name)
    try:
        data = folder.read_bytes(name)
    except (FileNotFoundError, IsADirectoryError, NotADirectoryError):
        raise WorkspaceError(
            "no augmentation provenance; run `maniwav augment` first", path
        ) from None
    doc = read_parquet_meta(
        path, "augmentation", "augmentation-provenance", "augment", pa.BufferReader(data)
    )
    return doc, pq.read_table(pa.BufferReader(data))


def _frame(folder: Location, name: str) -> pd.DataFrame:
    df = _read(folder, name)[1].to_pandas()
    missing = [c for c in PROVENANCE_COLUMNS if c not in df.columns]
    if missing:
        raise SchemaError(f"provenance table lacks columns {missing}", folder.child(name))
    return df


def read_provenance(path: str | Path) -> pd.DataFrame:
    """The provenance table (path or URL) as a DataFrame (validated metadata and columns)."""
    return _frame(*parent_and_name(path))


def run_provenance(workspace: Workspace, name: str = PROVENANCE_FILE) -> pd.DataFrame:
    """The provenance table of an opened workspace's augment run (``augment/<name>``; the
    run names it in ``augment.json``), read through the workspace's location.

    Raises:
        WorkspaceError: the workspace has no provenance table.
        SchemaError: it is not ours, or lacks columns.
    """
    return _frame(workspace.location, f"{AUGMENT_DIR}/{name}")
