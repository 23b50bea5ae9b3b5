"""Every JSON Schema we ship is a valid Draft 2020-12 schema.

``load_schema`` does not check this at run time (it would cost every command ~0.1 s), so
it is checked here, for every file in schemas/ and every name readers ask for.
"""

from __future__ import annotations

import json
from pathlib import Path

import jsonschema
import pytest

from maniwav_data.store.schema import SCHEMA_NAMES, load_schema

SCHEMAS = Path(__file__).resolve().parent.parent / "schemas"
FILES = sorted(SCHEMAS.glob("*.schema.json"))


def test_the_schemas_folder_is_not_empty() -> None:
    assert len(FILES) >= len(SCHEMA_NAMES)


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.name)
def test_each_schema_file_is_a_valid_2020_12_schema(path: Path) -> None:
    jsonschema.Draft202012Validator.check_schema(json.loads(path.read_text()))


@pytest.mark.parametrize("name", SCHEMA_NAMES)
def test_each_named_schema_loads_as_installed_and_is_valid(name: str) -> None:
    schema = load_schema(name)
    assert schema == json.loads((SCHEMAS / f"{name}.schema.json").read_text())
    jsonschema.Draft202012Validator.check_schema(schema)


def test_a_broken_schema_fails_the_check() -> None:
    with pytest.raises(jsonschema.SchemaError):
        jsonschema.Draft202012Validator.check_schema({"type": "not-a-type"})
