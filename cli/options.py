"""Command options built from the library's config dataclasses (``maniwav_data.config``).

A command names, for each config field it exposes, the option's flags; the default, the
help and any fixed choices are the field's own (declared once, with
``maniwav_data.config.setting``). In the command's signature a parameter whose default is
a :class:`ConfigOptions` stands for all of them: :func:`maniwav_cli.app.command` puts one
option per field in its place and hands the command the config object built from them::

    EXPORT = ConfigOptions(ExportConfig, {"image_size": Flag("--image-size"), ...})

    @command("export", examples=[...])
    def export_command(..., config: ExportConfig = EXPORT, ...) -> Done: ...
"""

from __future__ import annotations

import dataclasses
import inspect
import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import typer
from typer._types import TyperChoice

from maniwav_data.config import choices_of, default_of, field_of, help_of


@dataclass(frozen=True, init=False)
class Flag:
    """How one config field reads on the command line.

    Attributes:
        decls: the option's names (``"--workers", "-j"``).
        words: the words the option takes, each standing for a field value
            (``{"auto": None, "fast": True}``); the default is the word of the field's default.
        parse: turns the option's text into the field's value (a ``ConfigError`` naming
            the option when it cannot); the option is then a string, None by default.
        help: the help, where the command words it otherwise than the field (it names
            other options); default: the field's.
        lead: words put before the field's help (``"Alignment: "``).
        extra: more ``typer.Option`` arguments (``metavar``, ``click_type``).
    """

    decls: tuple[str, ...]
    words: Mapping[str, Any] | None = None
    parse: Callable[[str], Any] | None = None
    help: str | None = None
    lead: str = ""
    extra: Mapping[str, Any] = field(default_factory=dict)

    def __init__(
        self,
        *decls: str,
        words: Mapping[str, Any] | None = None,
        parse: Callable[[str], Any] | None = None,
        help: str | None = None,
        lead: str = "",
        **extra: Any,
    ) -> None:
        object.__setattr__(self, "decls", decls)
        object.__setattr__(self, "words", words)
        object.__setattr__(self, "parse", parse)
        object.__setattr__(self, "help", help)
        object.__setattr__(self, "lead", lead)
        object.__setattr__(self, "extra", extra)

    def help_of(self, cls: type, name: str) -> str:
        """The option's help: its own, or the field's after :attr:`lead`."""
        text = self.help or help_of(cls, name)
        return self.lead + text[:1].lower() + text[1:] if self.lead else text

    @property
    def param_name(self) -> str:
        """The Python name of the command's parameter, from the long flag."""
        long = next(d for d in self.decls if d.startswith("--"))
        return long[2:].replace("-", "_")


def _field_type(cls: type, name: str) -> Any:
    """The resolved annotation of the (dotted) field ``name`` of ``cls``."""
    head, _, rest = name.partition(".")
    hint = typing.get_type_hints(cls)[head]
    return _field_type(hint, rest) if rest else hint


def _word_of(words: Mapping[str, Any], value: Any) -> str:
    return next(word for word, v in words.items() if v is value or v == value)


@dataclass(frozen=True)
class ConfigOptions:
    """The options of one config class: ``{field name (dotted into a nested config):
    Flag}``, in the order they are listed in ``--help``."""

    cls: type
    flags: Mapping[str, Flag]

    def parameters(self, kind: Any = inspect.Parameter.KEYWORD_ONLY) -> list[inspect.Parameter]:
        """One parameter (of ``kind``) a field, with the field's default and help."""
        params = []
        for name, flag in self.flags.items():
            default = default_of(self.cls, name)
            annotation = _field_type(self.cls, name)
            kwargs: dict[str, Any] = dict(flag.extra)
            if flag.words is not None:
                annotation, default = str, _word_of(flag.words, default)
                kwargs.setdefault("click_type", TyperChoice(tuple(flag.words)))
            elif flag.parse is not None:
                annotation, default = str | None, None
            elif (choices := choices_of(self.cls, name)) is not None:
                kwargs.setdefault("click_type", TyperChoice(choices))
            info = typer.Option(
                default,
                *flag.decls,
                help=flag.help_of(self.cls, name),
                **kwargs,
            )
            params.append(
                inspect.Parameter(
                    flag.param_name,
                    kind,
                    default=info,
                    annotation=annotation,
                )
            )
        return params

    def option_names(self) -> dict[str, str]:
        """``{field name: "--flag"}``, for naming the option in a library message."""
        return {name: flag.decls[0] for name, flag in self.flags.items() if "_" in name}

    def build(self, values: dict[str, Any]) -> Any:
        """The config from the parsed options (popped from ``values``); the fields no
        option names keep their defaults."""
        given: dict[str, Any] = {}
        for name, flag in self.flags.items():
            value = values.pop(flag.param_name)
            if flag.words is not None:
                value = flag.words[value]
            elif flag.parse is not None:
                value = None if value is None else flag.parse(value)
                if value is None:
                    continue  # not given: the field's default
            given[name] = value
        return _construct(self.cls, given)


def _construct(cls: type, given: dict[str, Any]) -> Any:
    """``cls(**given)`` where a dotted name sets a field of a nested config."""
    top: dict[str, Any] = {}
    inner: dict[str, dict[str, Any]] = {}
    for name, value in given.items():
        head, _, rest = name.partition(".")
        if rest:
            inner.setdefault(head, {})[rest] = value
        else:
            top[name] = value
    for head, values in inner.items():
        factory = field_of(cls, head).default_factory
        assert isinstance(factory, type) and dataclasses.is_dataclass(factory)
        top[head] = _construct(factory, values)
    return cls(**top)
