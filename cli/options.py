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
import functools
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
        parse: turns the option's value into the field's (a ``ConfigError`` naming the
            option when it cannot); the option is then a string (the field's default
            written out: ``0,1``), or of ``type``.
        type: the option's type where ``parse`` takes other than a string.
        unparse: the field's default as the option's value, where ``parse`` changes units
            (``--jitter-ms``: ``lambda s: 1000 * s``).
        help: the help, where the command words it otherwise than the field (it names
            other options); default: the field's.
        lead: words put before the field's help (``"Alignment: "``).
        extra: more ``typer.Option`` arguments (``metavar``, ``click_type``).
    """

    decls: tuple[str, ...]
    words: Mapping[str, Any] | None = None
    parse: Callable[[Any], Any] | None = None
    help: str | None = None
    lead: str = ""
    type: Any = None
    unparse: Callable[[Any], Any] | None = None
    extra: Mapping[str, Any] = field(default_factory=dict)

    def __init__(
        self,
        *decls: str,
        words: Mapping[str, Any] | None = None,
        parse: Callable[[Any], Any] | None = None,
        help: str | None = None,
        lead: str = "",
        type: Any = None,
        unparse: Callable[[Any], Any] | None = None,
        **extra: Any,
    ) -> None:
        object.__setattr__(self, "decls", decls)
        object.__setattr__(self, "words", words)
        object.__setattr__(self, "parse", parse)
        object.__setattr__(self, "help", help)
        object.__setattr__(self, "lead", lead)
        object.__setattr__(self, "type", type)
        object.__setattr__(self, "unparse", unparse)
        object.__setattr__(self, "extra", extra)

    def help_of(self, cls: type, name: str) -> str:
        """The option's help: its own, or the field's after :attr:`lead`."""
        text = self.help or help_of(cls, name)
        return self.lead + text[:1].lower() + text[1:] if self.lead else text

    @property
    def param_name(self) -> str:
        """The Python name of the command's parameter, from the long flag."""
        return self.long[2:].replace("-", "_")

    @property
    def long(self) -> str:
        """The long flag (``--trim-silence`` of ``--trim-silence/--no-trim-silence``)."""
        return next(d for d in self.decls if d.startswith("--")).split("/")[0]


@functools.cache
def _type_hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)  # evaluates every annotation: once a class


def _field_type(cls: type, name: str) -> Any:
    """The resolved annotation of the (dotted) field ``name`` of ``cls``."""
    head, _, rest = name.partition(".")
    hint = _type_hints(cls)[head]
    return _field_type(hint, rest) if rest else hint


def _word_of(words: Mapping[str, Any], value: Any) -> str:
    return next(word for word, v in words.items() if v is value or v == value)


@dataclass(frozen=True)
class ConfigOptions:
    """The options of one config class: ``{field name (dotted into a nested config):
    Flag}``, in the order they are listed in ``--help``. ``deferred``: the command gets a
    :class:`Builder` instead of the config."""

    cls: type
    flags: Mapping[str, Flag]
    deferred: bool = False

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
            elif flag.parse is not None and flag.type is not None:
                annotation = flag.type
                default = default if flag.unparse is None else flag.unparse(default)
            elif flag.parse is not None:
                annotation, default = str | None, _as_text(default)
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
        """``{field name: "--flag"}``, for naming the option in a library message (which
        names a nested field by its own name or dotted: ``threshold_db``, ``mcap.video``)."""
        names: dict[str, str] = {}
        for name, flag in self.flags.items():
            for key in (name, name.rpartition(".")[2]):
                if "_" in key or "." in key:
                    names.setdefault(key, flag.long)
        return names

    def build(self, values: dict[str, Any], **fixed: Any) -> Any:
        """The config from the parsed options (popped from ``values``) and the ``fixed``
        fields the command sets itself; the fields no option names keep their defaults."""
        given: dict[str, Any] = {}
        for name, flag in self.flags.items():
            value = values.pop(flag.param_name)
            if flag.words is not None:
                value = flag.words[value]
            elif flag.parse is not None:
                if value is None:
                    continue  # not given: the field's default
                value = flag.parse(value)
            given[name] = value
        return _construct(self.cls, {**given, **fixed})

    def pop(self, values: dict[str, Any]) -> Builder:
        """The options' values (popped from ``values``), to build the config with fields
        only the command knows (``deferred``)."""
        mine = {flag.param_name: values.pop(flag.param_name) for flag in self.flags.values()}
        return Builder(self, mine)


@dataclass(frozen=True)
class Builder:
    """What a command with a ``deferred`` :class:`ConfigOptions` gets: call it with the
    fields it sets itself to build the config (whose checks may need them all)."""

    options: ConfigOptions
    values: dict[str, Any]

    def __call__(self, **fixed: Any) -> Any:
        return self.options.build(dict(self.values), **fixed)


def _as_text(default: Any) -> str | None:
    """A field's default as the option text that parses back to it (``(0, 1)``: ``0,1``)."""
    if default is None:
        return None
    if isinstance(default, tuple | list):
        return ",".join(map(str, default))
    return str(default)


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
        if head in top:  # a whole nested config given, and fields of it
            top[head] = dataclasses.replace(top[head], **values)
            continue
        factory: Any = field_of(cls, head).default_factory  # a nested config's class
        assert isinstance(factory, type) and dataclasses.is_dataclass(factory)
        top[head] = _construct(factory, values)
    return cls(**top)


def config_option(cls: type, name: str, *decls: str, **kwargs: Any) -> Any:
    """One ``typer.Option`` with the default and help of the field ``name`` of ``cls``,
    for an option the command passes on itself (``--force``, ``--cache-dir``)."""
    kwargs.setdefault("help", help_of(cls, name))
    return typer.Option(default_of(cls, name), *decls, **kwargs)
