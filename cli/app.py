"""The ``maniwav`` command line: arguments, progress and error messages; no logic.

Each command parses its options, calls one library function and prints a summary. Errors
from the library (``ManiwavError``) are mapped to a one-line message and an exit code in
:func:`main`, the one place that does so; ``--debug`` shows the traceback instead.

Start-up is kept short (``maniwav --help`` is well under a second): the command modules
import only Typer and this package's light modules at the top; the library stages (scipy,
librosa, zarr, pandas, matplotlib) are imported inside the command that runs.
"""

from __future__ import annotations

import functools
import importlib
import inspect
import os
import re
import sys
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import typer
from typer._types import TyperChoice
from typer.core import TyperArgument
from typer.models import ArgumentInfo, OptionInfo

from maniwav_data.errors import ExportError, ManiwavError, StorageError
from maniwav_data.version import __version__, tool_record

from . import output
from .options import ConfigOptions
from .output import MODE

app = typer.Typer(
    name="maniwav",
    help="Turn GoPro/UMI gripper recordings into training-ready audio-visual datasets.",
    no_args_is_help=True,
    add_completion=True,
    pretty_exceptions_enable=False,
    # plain Click help: no `<bool>` type column, no box drawing, and no rich import
    rich_markup_mode=None,
    context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100},
)


def _usage_pieces(self: TyperArgument, ctx: Any) -> list[str]:
    """An argument in the usage line as Click and man pages write it (``SOURCE...``,
    ``[WORKSPACE]``); Typer writes a required one as ``{source}``, which reads as a
    placeholder to fill in with braces. ``get_usage_pieces`` is Click's hook for the usage
    line, the same in every Typer that vendors Click (0.26 on)."""
    name = self.metavar or (self.name or "").upper()
    if not self.required:
        name = f"[{name}]"
    return [name + ("..." if self.nargs != 1 else "")]


TyperArgument.get_usage_pieces = _usage_pieces  # type: ignore[method-assign]


def _invalid_choice(self: TyperChoice[Any], value: Any, ctx: Any) -> str:
    """``'fil' is not one of 'file', 'csv'. Did you mean 'file'?``: Click suggests close
    option names but not close values; every choice (Enum, Literal or :func:`choice`) of
    every command goes through this one hook."""
    import difflib

    names = [str(v) for v in self._normalized_mapping(ctx=ctx).values()]
    close = difflib.get_close_matches(str(value), names, n=1, cutoff=0.6)
    hint = f" Did you mean {close[0]!r}?" if close else ""
    return f"{value!r} is not one of {', '.join(map(repr, names))}.{hint}"


TyperChoice.get_invalid_choice_message = _invalid_choice  # type: ignore[method-assign]


def choice(*values: str) -> TyperChoice[str]:
    """An option's fixed set of string values, listed in its help (``<local|dask>``) and
    checked while parsing: ``typer.Option(..., click_type=choice("local", "dask"))``."""
    return TyperChoice(values)


# Command modules register themselves on `app`; each is one file in cli/.
COMMAND_MODULES = (
    "ingest",
    "demo",
    "calibrate",
    "split",
    "augment",
    "export",
    "report",
    "tags",
    "info",
    "edit",
    "deploy",
)
# Each command, in `maniwav --help` order, and the module that registers it: a run of one
# command imports and builds only that one (the others cost ~0.04 s of every run); help,
# completion and unknown names get them all. tests/test_cli.py checks this table.
COMMANDS = {
    "ingest": "ingest",
    "demo": "demo",
    "calibrate-latency": "calibrate",
    "split": "split",
    "augment": "augment",
    "build-noise-bank": "augment",
    "export": "export",
    "report": "report",
    "detect-tags": "tags",
    "info": "info",
    "remove": "edit",
    "exclude": "edit",
    "merge": "edit",
    "check-deploy": "deploy",
}

_DEBUG_ENV = "MANIWAV_DEBUG"
WORKSPACE_DEFAULT = "workspace"
"""The workspace argument's default in every command that takes one (``./workspace``,
where ``maniwav ingest`` writes by default)."""

EXIT_INTERRUPTED = 130


def workspace_argument(after: str) -> Any:
    """The WORKSPACE argument, the same in every command; ``after`` says what it must
    have been through (``"after maniwav split"``)."""
    return typer.Argument(
        WORKSPACE_DEFAULT,
        metavar="WORKSPACE",
        help=f"Workspace folder or URL (s3://bucket/ws), {after}. Default: ./{WORKSPACE_DEFAULT}.",
        show_default=False,
    )


def episodes_option(what: str = "to process") -> Any:
    """``-e/--episodes``, repeatable and comma-separated, the same in every command."""
    return typer.Option(
        None,
        "--episodes",
        "-e",
        metavar="ID[,ID...]",
        help=f"Episode ids or indices {what} (repeat or comma-separate). Default: all.",
    )


def split_list(values: Sequence[str] | str | None) -> list[str] | None:
    """``-e a,b -e c`` as ``[a, b, c]``; None when nothing was given."""
    if not values:
        return None
    if isinstance(values, str):
        values = [values]
    items = [v.strip() for value in values for v in value.split(",") if v.strip()]
    return items or None


def next_step(command: str, workspace: str, *rest: str) -> str:
    """``next: maniwav split ws``: the command to run after this one, for the text
    summary (``--json`` and ``-q`` print no summary). The workspace is left out when it
    is the default, and quoted for a shell when it needs it."""
    import shlex

    args = [] if workspace == WORKSPACE_DEFAULT else [shlex.quote(workspace)]
    return "next: " + " ".join(["maniwav", command, *args, *rest])


@dataclass(frozen=True)
class Done:
    """What a command returns: its ``--json`` result and, when part of the work failed
    (some recordings, a quality gate), the error to exit with after reporting."""

    data: dict[str, Any] = field(default_factory=dict)
    failure: Exception | None = None


class InterruptError(Exception):
    """Ctrl-C inside a command (Typer would turn the KeyboardInterrupt into exit 130 and
    swallow it; this carries it to :func:`main`)."""


def _version_callback(value: bool) -> None:
    if value:
        if MODE.json:  # `maniwav --json --version`: the summary object, command "version"
            MODE.command = "version"
            output.emit_json("ok", 0, tool_record(), None)
        else:
            typer.echo(f"maniwav-data {__version__}")
        raise typer.Exit()


_ROOT_OPTIONS = {"quiet": False, "json": False}
"""``-q`` and ``--json`` given before the command name (``maniwav -q split``)."""


@app.callback()
def _root(
    quiet: bool = typer.Option(
        False, "--quiet", "-q", help="Print errors only: no progress, no summary."
    ),
    json_summary: bool = typer.Option(
        False, "--json", help="Write one JSON summary object to stdout (any command)."
    ),
    debug: bool = typer.Option(
        False, "--debug", help="Show full tracebacks on errors (also MANIWAV_DEBUG=1)."
    ),
    version: bool = typer.Option(
        False,
        "--version",
        "-V",
        callback=_version_callback,
        is_eager=True,
        help="Print the version and exit.",
    ),
) -> None:
    """maniwav: ingest, calibrate, split, augment, export and report on gripper recordings.

    Results go to stdout, progress and logs to stderr; every command takes -q (errors
    only), --json (one JSON summary object on stdout) and --debug, before or after its
    name.
    """
    _ROOT_OPTIONS.update(quiet=quiet, json=json_summary)
    if debug:
        MODE.debug = True


_COMMON = (
    (
        "quiet",
        typer.Option(False, "--quiet", "-q", help="Print errors only: no progress, no summary."),
    ),
    (
        "json_summary",
        typer.Option(
            False,
            "--json",
            help="Write one JSON summary object to stdout instead of the text summary "
            "(schema: schemas/cli_summary.schema.json).",
        ),
    ),
    (
        "debug",
        typer.Option(
            False, "--debug", help="Show full tracebacks on errors (also MANIWAV_DEBUG=1)."
        ),
    ),
)


def _option_names(params: Sequence[inspect.Parameter], aliases: dict[str, str]) -> dict[str, str]:
    """``{python_name: "--cli-name"}`` for the identifiers a library message may name
    (only names with an underscore: plain words in a message are left alone)."""
    names = dict(aliases)
    for param in params:
        info = param.default
        if isinstance(info, OptionInfo) and "_" in param.name:
            long = [d for d in info.param_decls or () if d.startswith("--")]
            if long:
                names.setdefault(param.name, long[0].split("/")[0])
    return names


def _in_option_names(err: ManiwavError, names: dict[str, str]) -> None:
    """Say ``--image-size must be even``, not ``image_size must be even``: the library
    checks its config objects, whose fields are named as in Python."""
    if names:
        longest_first = sorted(names, key=len, reverse=True)
        pattern = re.compile(r"(?<![\w-])(" + "|".join(map(re.escape, longest_first)) + r")(?!\w)")
        err.message = pattern.sub(lambda m: names[m.group(1)], err.message)


def with_default(info: OptionInfo) -> str | None:
    """An option's help ending with its default, in words, where the text does not say
    it already (``Default: 224.``); a flag that is off unless given says nothing."""
    text = info.help or ""
    value = info.default
    if "Default" in text or value is ... or value is False:
        return info.help
    if value is None:
        return f"{text.rstrip()} Default: none.".strip()
    if value == "" or value == []:
        return text  # an empty default is explained by the option's own words
    shown = value.value if hasattr(value, "value") else value
    if isinstance(value, float):
        shown = f"{value:g}"  # 12, not 12.0
    if value is True:
        shown = "on"
    return f"{text.rstrip()} Default: {shown}.".strip()


def _with_config_options(
    params: list[inspect.Parameter],
) -> tuple[list[inspect.Parameter], dict[str, ConfigOptions]]:
    """``params`` with each parameter whose default is a :class:`ConfigOptions` replaced,
    in place, by its options; and those parameters' names with their options."""
    out: list[inspect.Parameter] = []
    configs: dict[str, ConfigOptions] = {}
    for param in params:
        if isinstance(param.default, ConfigOptions):
            configs[param.name] = param.default
            out += param.default.parameters(param.kind)
        else:
            out.append(param)
    return out, configs


def command(
    name: str, examples: Sequence[str], aliases: dict[str, str] | None = None
) -> Callable[[Callable[..., Done]], Any]:
    """Register ``fn`` as ``maniwav NAME`` with the options every command shares (``-q``,
    ``--json``, ``--debug``), ``examples`` at the end of its ``--help``, and its result
    reported (text or JSON) before a partial failure is raised.

    ``aliases``: library field names whose option is named otherwise
    (``{"prop_decrease": "--noise-reduce-prop"}``); same-named ones, and the fields of a
    :class:`~.options.ConfigOptions`, are found by themselves. A parameter whose default is
    a ``ConfigOptions`` stands for that config's options, and receives the config built
    from them (cli/options.py).
    """

    def register(fn: Callable[..., Done]) -> Callable[..., Done]:
        signature = inspect.signature(fn)
        params, configs = _with_config_options(list(signature.parameters.values()))
        names = _option_names(params, aliases or {})
        for options in configs.values():
            names.update(options.option_names())
        for param in params:
            # the help texts say their defaults in words; Click's "[default: x]" repeated them
            if isinstance(param.default, OptionInfo | ArgumentInfo):
                param.default.show_default = False
            if isinstance(param.default, OptionInfo):
                param.default.help = with_default(param.default)
        params += [
            inspect.Parameter(n, inspect.Parameter.KEYWORD_ONLY, default=o, annotation=bool)
            for n, o in _COMMON
        ]

        @functools.wraps(fn)
        def run(*args: Any, quiet: bool, json_summary: bool, debug: bool, **kwargs: Any) -> None:
            debug = MODE.debug or debug  # `maniwav --debug CMD` set it already
            output.reset()  # a run of its own, also when called in-process (CliRunner)
            MODE.command = name
            MODE.quiet = quiet or _ROOT_OPTIONS["quiet"]
            MODE.json = json_summary or _ROOT_OPTIONS["json"]
            MODE.debug = debug
            try:
                for param_name, options in configs.items():
                    build = options.pop if options.deferred else options.build
                    kwargs[param_name] = build(kwargs)
                done = fn(*args, **kwargs)
            except KeyboardInterrupt as err:
                raise InterruptError() from err
            except ManiwavError as err:
                _in_option_names(err, names)
                raise
            failure = done.failure
            if MODE.json:
                code = _exit_code(failure) if failure else 0
                message = _one_line(failure) if failure else None
                output.emit_json("failed" if failure else "ok", code, done.data, message)
            if failure is not None:
                raise failure

        run.__signature__ = signature.replace(parameters=params)  # type: ignore[attr-defined]
        epilog = "\b\nExamples:\n" + "\n".join(f"  {e}" for e in examples)
        app.command(name, epilog=epilog)(run)
        return fn

    return register


def _first_sentence(doc: str) -> str:
    paragraph = " ".join(doc.strip().split("\n\n")[0].split())
    head, dot, _ = paragraph.partition(". ")
    return head + ("." if dot else "")


def _register(command: str | None = None) -> None:
    """Register ``command`` (a name in :data:`COMMANDS`), or every command."""
    for name in COMMAND_MODULES if command is None else (COMMANDS[command],):
        try:
            importlib.import_module(f"maniwav_cli.{name}")
        except ModuleNotFoundError as err:
            if err.name != f"maniwav_cli.{name}":
                raise
    # in one process (tests) a single command may have been registered before the rest
    order = list(COMMANDS)
    app.registered_commands.sort(
        key=lambda c: order.index(c.name) if c.name in order else len(order)
    )
    # `maniwav --help` lists each command by the first sentence of its docstring; the
    # full text stays for `maniwav COMMAND --help`.
    for command_info in app.registered_commands:
        doc = command_info.help or (
            command_info.callback.__doc__ if command_info.callback else None
        )
        if doc and not command_info.short_help:
            command_info.short_help = _first_sentence(doc)


# A write the stage could not make (disk full, read-only) exits with the stage's own code
# where the README gives the stage one (6: export), else StorageError's (1).
_STAGE_EXIT_CODES = {"export": ExportError.exit_code}


def _exit_code(err: BaseException) -> int:
    """The exit code of a failed run: the error class's, or the stage's (above)."""
    if isinstance(err, StorageError) and MODE.command in _STAGE_EXIT_CODES:
        return _STAGE_EXIT_CODES[MODE.command]
    return int(getattr(err, "exit_code", 1))


def _one_line(err: BaseException) -> str:
    one_line = getattr(err, "one_line", None)
    return one_line() if callable(one_line) else f"{type(err).__name__}: {err}"


def _before_separator(args: list[str]) -> list[str]:
    return args[: args.index("--")] if "--" in args else args


ERROR_PREFIX = "ERROR: "
"""How every error line starts on stderr (library errors, usage errors, system errors);
the ``--json`` object's ``error`` field carries the message without it."""


def _fail(code: int, message: str, status: str = "error", prefix: str = ERROR_PREFIX) -> int:
    """Report a failed run: one line on stderr, and the JSON object if asked."""
    output.error(prefix + message)
    if MODE.json:
        output.emit_json(status, code, None, message)
    return code


def _usage_message(err: Any) -> str:
    """A usage error (Typer's vendored Click) as one line in our style: the problem, then
    where the options are listed, instead of Click's usage block and ``Error:`` line."""
    message = " ".join(err.format_message().split())
    ctx = getattr(err, "ctx", None)
    path = getattr(ctx, "command_path", None) or "maniwav"
    return f"{message} (see '{path} -h')"


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``maniwav`` console script; returns the exit code."""
    args = list(sys.argv[1:] if argv is None else argv)
    options = _before_separator(args)
    output.reset()  # a fresh run (tests call main repeatedly)
    # known before parsing, so a usage error is also reported as asked
    MODE.debug = "--debug" in options or os.environ.get(_DEBUG_ENV) == "1"
    MODE.json = "--json" in options
    # the command, for the JSON object of a usage error (the wrapper sets it otherwise)
    MODE.command = next((a for a in options if a in COMMANDS), None)
    _register(MODE.command)
    _ROOT_OPTIONS.update(quiet=False, json=False)
    try:
        code = app(args=args, prog_name="maniwav", standalone_mode=False)
    except ManiwavError as err:
        if MODE.debug:
            traceback.print_exc()
        return _fail(_exit_code(err), err.one_line())
    except typer.Exit as exc:
        return int(exc.exit_code or 0)
    except (InterruptError, KeyboardInterrupt, typer.Abort):
        return _fail(EXIT_INTERRUPTED, "Interrupted.", status="interrupted", prefix="")
    except Exception as err:  # usage errors (Typer's vendored Click) and library bugs
        if isinstance(err, typer.TyperException) and hasattr(err, "format_message"):
            if MODE.debug:
                traceback.print_exc()
            return _fail(int(getattr(err, "exit_code", 2)), _usage_message(err))
        if isinstance(err, OSError) and err.filename and err.strerror:
            # the system refused a file (disk full, permissions) where no stage named it
            if MODE.debug:
                traceback.print_exc()
            return _fail(1, f"{err.filename}: {err.strerror}")
        if MODE.debug:
            traceback.print_exc()
        return _fail(
            70,
            f"internal error: {type(err).__name__}: {err} (run with --debug for the traceback)",
        )
    if code == EXIT_INTERRUPTED:  # Ctrl-C while Typer itself ran (parsing, callbacks)
        return _fail(EXIT_INTERRUPTED, "Interrupted.", status="interrupted", prefix="")
    return int(code or 0)
