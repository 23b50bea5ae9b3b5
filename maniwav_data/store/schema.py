"""Load our JSON Schemas (package data) and validate what we read and write.

Every file maniwav-data writes has a schema in ``schemas/`` (installed as
``maniwav_data.schemas``) and a ``format_version``. Readers validate before use, so a file
from a newer or broken tool fails with a message that names the file and the field.
"""

from __future__ import annotations

import json
from functools import cache
from importlib import resources
from pathlib import Path
from typing import Any

import jsonschema

from maniwav_data.errors import SchemaError, Where

SCHEMA_NAMES = (
    "manifest",
    "episodes",
    "calibration",
    "augmentation",
    "report",
    "noise_bank",
    "export",
    "tags",
    "gripper_range",
    "cli_summary",
    "export_record",
    "info",
)


@cache
def load_schema(name: str) -> dict[str, Any]:
    """The JSON Schema ``schemas/<name>.schema.json`` as a dict."""
    try:
        text = resources.files("maniwav_data.schemas").joinpath(f"{name}.schema.json").read_text()
    except FileNotFoundError as err:
        raise SchemaError(f"no schema named {name!r}") from err
    # not checked against the 2020-12 meta-schema here: that is a noticeable part of every
    # command's start-up (docs/performance.md), and the schemas are package data checked once by tests/test_schemas.py
    schema: dict[str, Any] = json.loads(text)
    return schema


def validate(document: Any, name: str, path: Where | None = None) -> None:
    """Validate ``document`` against schema ``name``.

    Raises:
        SchemaError: naming ``path`` and the first offending field.
    """
    validator = jsonschema.Draft202012Validator(load_schema(name))
    error = jsonschema.exceptions.best_match(validator.iter_errors(document))
    if error is not None:
        where = "/".join(str(p) for p in error.absolute_path) or "(top level)"
        raise SchemaError(f"does not match the {name} schema at {where}: {error.message}", path)


def read_parquet_meta(
    path: Where, name: str, kind: str, writer: str, source: Any = None
) -> dict[str, Any]:
    """The ``maniwav`` document in a parquet file's metadata, validated against schema
    ``name`` and required to be of ``kind``.

    Args:
        writer: the command that writes such files, for the error message.
        source: what to read instead of ``path`` (a file object of a remote table);
            ``path`` then only names it in errors.

    Raises:
        SchemaError: when the file is not parquet, not ours, or of another kind.
    """
    import pyarrow as pa  # here: most readers of this module never touch parquet
    import pyarrow.parquet as pq

    try:
        meta = pq.read_schema(str(path) if source is None else source).metadata or {}
    except (OSError, pa.ArrowInvalid) as err:
        raise SchemaError(f"not a parquet file ({err})", path) from err
    if b"maniwav" not in meta:
        raise SchemaError(f"parquet file has no maniwav metadata (not written by {writer})", path)
    document = json.loads(meta[b"maniwav"])
    validate(document, name, path)
    if document["kind"] != kind:
        raise SchemaError(f"expected a {kind} table, found {document['kind']}", path)
    return document  # type: ignore[no-any-return]


def parse_json(data: bytes | str, name: str, path: Where | None = None) -> dict[str, Any]:
    """Parse a JSON document we wrote and validate it against schema ``name``.

    Raises:
        SchemaError: when it is not JSON or does not validate (naming ``path``).
    """
    try:
        document = json.loads(data)
    except json.JSONDecodeError as err:
        raise SchemaError(f"not valid JSON ({err.msg} at line {err.lineno})", path) from err
    except UnicodeDecodeError as err:
        raise SchemaError(f"not valid JSON ({err.reason})", path) from err
    validate(document, name, path)
    return document  # type: ignore[no-any-return]


def read_json(path: str | Path, name: str) -> dict[str, Any]:
    """Read a JSON file we wrote and validate it against schema ``name``.

    Raises:
        SchemaError: when the file is not JSON or does not validate.
        WorkspaceError: never; a missing file raises ``FileNotFoundError`` for the caller
            to turn into a stage-specific message.
    """
    path = Path(path)
    return parse_json(path.read_bytes(), name, path)
