"""The stages' settings as plain frozen dataclasses, one module a stage.

Each field is declared once, with :func:`setting`: its default and the one-line help that
both the Python documentation and the ``maniwav`` command's ``--help`` show (the CLI builds
its options from these fields, ``cli/options.py``). The modules import nothing but the
standard library and :mod:`maniwav_data.errors`, so the CLI can read them at start-up
without loading a stage; each stage re-exports its own (``maniwav_data.export.ExportConfig``).
"""

from __future__ import annotations

from dataclasses import MISSING, Field, field, fields
from typing import Any, TypeVar

T = TypeVar("T")


def setting(default: T, help: str, *, choices: tuple[str, ...] | None = None) -> T:
    """A dataclass field with its ``help`` (and, for a string, its allowed ``choices``),
    read by :func:`help_of` and by the CLI. Typed as the default, as a plain default is."""
    metadata: dict[str, Any] = {"help": help}
    if choices is not None:
        metadata["choices"] = choices
    value: Any = field(default=default, metadata=metadata)
    return value  # a dataclasses.Field, which @dataclass reads as the default


def field_of(cls: type, name: str) -> Field[Any]:
    """The field ``name`` of the dataclass ``cls``; ``name`` may be dotted into a nested
    config (``"mcap.video"``)."""
    head, _, rest = name.partition(".")
    found = {f.name: f for f in fields(cls)}
    if head not in found:
        raise KeyError(f"{cls.__name__} has no field {head!r}")
    if not rest:
        return found[head]
    factory = found[head].default_factory
    if factory is MISSING or not isinstance(factory, type):
        raise KeyError(f"{cls.__name__}.{head} is not a nested config")
    return field_of(factory, rest)


def default_of(cls: type, name: str) -> Any:
    """The default value of the field ``name`` of ``cls`` (dotted for a nested config)."""
    f = field_of(cls, name)
    if f.default is not MISSING:
        return f.default
    if f.default_factory is not MISSING:
        return f.default_factory()
    raise KeyError(f"{cls.__name__}.{name} has no default")


def help_of(cls: type, name: str) -> str:
    """The help of the field ``name`` of ``cls``, as declared with :func:`setting`."""
    return str(field_of(cls, name).metadata.get("help", ""))


def choices_of(cls: type, name: str) -> tuple[str, ...] | None:
    """The allowed values of a string field, or None."""
    value = field_of(cls, name).metadata.get("choices")
    return None if value is None else tuple(value)
